"""Labelled object sets: majority labels, file round trips, SemanticKITTI mapping, the paper's mix."""
import numpy as np
import pytest

from curbside import classes as C
from curbside.errors import DataError, InputFileError
from curbside.objects import dataset as ds

from ..conftest import shared_file


def test_majority_label_and_purity():
    instance = np.array([0, 1, 1, 1, 2, 2, 3, 3, 3, 3])
    truth = np.array([2, C.TREE, C.TREE, C.BUSH, C.BUILDING, C.WALL, C.ROAD, C.ROAD, C.ROAD, C.POLE])
    label, purity = ds.label_objects(instance, truth, 3)
    assert label.tolist() == [C.TREE, C.WALL, C.UNCLASSIFIED]  # building counts as wall; mostly road -> other
    assert purity == pytest.approx([2 / 3, 1.0, 0.75])


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_object_set_round_trip(synthetic_objects, tmp_path, suffix):
    path = synthetic_objects.save(tmp_path / f"set{suffix}")
    back = ds.ObjectDataset.load(path)
    assert back.feature_names == synthetic_objects.feature_names
    assert np.array_equal(back.y, synthetic_objects.y)
    assert np.allclose(back.X, synthetic_objects.X, rtol=1e-8)
    assert list(back.source) == list(synthetic_objects.source)


def test_object_set_bad_files(tmp_path):
    with pytest.raises(InputFileError, match="no such"):
        ds.ObjectDataset.load(tmp_path / "none.npz")
    p = tmp_path / "x.csv"
    p.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(InputFileError, match="not a curbside object set"):
        ds.ObjectDataset.load(p)
    with pytest.raises(InputFileError, match=".npz or .csv"):
        ds.ObjectDataset(np.zeros((0, len(ds.EXTENDED_FEATURES))), np.zeros(0)).save(tmp_path / "x.txt")


def test_semantickitti_mapping():
    sem = np.array([71, 70, 70, 30, 80, 81, 50, 51, 52, 10, 18, 20, 40, 48, 72, 99, 0])
    hag = np.array([1.0, 3.0, 1.0] + [0.5] * 14)
    codes = ds.semantickitti_to_curbside(sem, hag)
    assert codes.tolist() == [C.TREE, C.TREE, C.BUSH, C.PEDESTRIAN, C.POLE, C.POLE, C.WALL, C.WALL, C.WALL,
                              C.VEHICLE, C.VEHICLE, C.VEHICLE, C.ROAD, C.SIDEWALK, C.GROUND, C.UNCLASSIFIED, C.UNCLASSIFIED]


def test_semantickitti_scan_gives_labelled_objects():
    scan = shared_file("semantickitti/sequences/00/velodyne/000000.bin")
    data = ds.from_semantickitti(scan)
    counts = data.class_counts()
    assert counts.get(C.WALL, 0) >= 5 and counts.get(C.TREE, 0) >= 5 and counts.get(C.VEHICLE, 0) >= 5
    assert counts.get(C.POLE, 0) >= 3
    assert (data.purity >= 0.5).all()


def test_paper_mix(synthetic_objects):
    with pytest.raises(DataError, match="paper's mix needs"):
        ds.paper_mix(synthetic_objects)
    small = ds.paper_mix(synthetic_objects, total=50)
    assert small.class_counts() == {C.WALL: 14, C.POLE: 5, C.PEDESTRIAN: 2, C.TREE: 21, C.BUSH: 7}


def test_simulated_sweep_gives_labelled_objects():
    pytest.importorskip("curbside.simulate.scene")
    sweeps = ds.simulated_sweeps(3, length=40.0, spacing=40.0)
    assert len(sweeps) == 1
    cloud = sweeps[0]
    assert "classification" in cloud and "instance" in cloud and len(cloud) > 50_000
    data = ds.objects_from_cloud(cloud.xyz, cloud["classification"], source="s")
    assert len(data) >= 3 and (data.purity >= 0.5).all()
    assert set(data.class_counts()) <= {1, 4, 5, 67, 68, 69, 70}
