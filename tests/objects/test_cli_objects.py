"""The object commands on a small synthetic scene: products, same points same order, clear errors."""
import json

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.main import main

from .conftest import synthetic_street


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    xyz, cls, inst = synthetic_street(123)
    xyz = xyz + [121000.0, 487000.0, 1.0]
    path = tmp_path_factory.mktemp("scene") / "street.laz"
    curbside.write(Cloud(xyz, classification=cls.astype(np.uint8), instance=inst.astype(np.int32),
                         intensity=np.arange(len(xyz)) % 65535, crs="EPSG:28992"), path)
    return path


def test_objects_command_writes_products(scene_file, model_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["objects", str(scene_file), str(out), "--model", str(model_file)]) == 0
    assert "objects (" in capsys.readouterr().out
    src = curbside.read(scene_file)
    res = curbside.read(out / "street_objects.laz")
    assert len(res) == len(src)
    assert np.allclose(res.xyz, src.xyz, atol=1e-3)  # same points, same order
    assert np.array_equal(res["intensity"], src["intensity"])
    assert np.array_equal(res["input_classification"], src["classification"])  # the input labels are kept
    codes = set(np.unique(res["classification"]).tolist())
    assert codes <= {1, 2, 4, 5, 67, 68, 69, 70} and 2 in codes and 70 in codes
    rows = (out / "street_objects.csv").read_text().strip().splitlines()
    header = rows[0].split(",")
    assert header[:4] == ["id", "class", "class_code", "probability"]
    ids = {int(r.split(",")[0]) for r in rows[1:]}
    assert ids == set(np.unique(res["instance"][res["instance"] > 0]).tolist())
    import pyogrio

    info = pyogrio.read_info(out / "street_objects.gpkg")
    assert info["features"] == len(rows) - 1 and info["crs"].endswith("28992")
    bounds = pyogrio.read_bounds(out / "street_objects.gpkg")[1]
    assert 120_900 < bounds[0].min() and bounds[2].max() < 121_100
    assert (out / "street_objects_top.png").read_bytes()[:4] == b"\x89PNG"


def test_dataset_and_train_commands(scene_file, tmp_path, capsys):
    data = tmp_path / "set.npz"
    assert main(["objects", "dataset", str(data), "--labelled", str(scene_file), "--labelled", str(scene_file)]) == 0
    from curbside.objects.dataset import ObjectDataset

    d = ObjectDataset.load(data)
    assert len(d) >= 16 and {5, 67, 70} <= set(d.y.tolist())
    model = tmp_path / "m.joblib"
    assert main(["objects", "train", str(data), str(model), "--method", "decision_tree"]) == 0
    assert "decision_tree on 5 paper features" in capsys.readouterr().out
    from curbside.objects.classify import load_model

    assert load_model(model).method == "decision_tree"


def test_bad_input_gives_one_line_errors(scene_file, tmp_path, capsys):
    bad_model = tmp_path / "old.joblib"
    bad_model.write_bytes(b"garbage")
    assert main(["objects", str(scene_file), str(tmp_path / "o"), "--model", str(bad_model)]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "not a loadable curbside object model" in err and "Traceback" not in err
    assert main(["objects", str(tmp_path / "missing.laz"), str(tmp_path / "o")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["objects", "train", str(tmp_path / "nothing.npz")]) == 2
    assert "usage" in capsys.readouterr().err
    assert main(["objects", "dataset", str(tmp_path / "d.npz")]) == 2
    assert "no sources" in capsys.readouterr().err


def test_scene_with_nan_and_scene_without_objects(model_file, tmp_path, capsys):
    rng = np.random.default_rng(0)
    flat = np.column_stack([rng.uniform(0, 20, 5000), rng.uniform(0, 20, 5000), rng.normal(0, 0.01, 5000)])
    path = tmp_path / "flat.laz"
    curbside.write(Cloud(flat), path)
    # a bare plane is as much an airborne tile as a street's ground: say which
    assert main(["objects", str(path), str(tmp_path / "flat_out"), "--model", str(model_file),
                 "--data-kind", "ground_scan"]) == 0
    assert "0 objects (none)" in capsys.readouterr().out
    rows = (tmp_path / "flat_out" / "flat_objects.csv").read_text().strip().splitlines()
    assert len(rows) == 1  # the header only
    text = tmp_path / "nan.xyz"
    text.write_text("0 0 0\n1 1 nan\n2 2 1\n")
    code = main(["objects", str(text), str(tmp_path / "nan_out"), "--model", str(model_file)])
    assert code == 2 and "NaN" in capsys.readouterr().err


def _kitti_scan(folder, seed=123):
    """A synthetic street written as a SemanticKITTI scan: velodyne/000000.bin + labels/000000.label."""
    from curbside import classes as C

    xyz, cls, _ = synthetic_street(seed)
    to_kitti = {C.GROUND: 40, C.TREE: 70, C.BUSH: 70, C.POLE: 80, C.PEDESTRIAN: 30, C.VEHICLE: 10, C.WALL: 50}
    labels = np.array([to_kitti.get(int(c), 0) for c in cls], dtype=np.uint32)
    (folder / "velodyne").mkdir(parents=True)
    (folder / "labels").mkdir()
    scan = folder / "velodyne" / "000000.bin"
    np.column_stack([xyz, np.zeros(len(xyz))]).astype(np.float32).tofile(scan)
    labels.tofile(folder / "labels" / "000000.label")
    return scan


def test_evaluate_objects_on_a_real_scan_simulates_nothing(tmp_path, capsys, monkeypatch):
    from curbside.objects import dataset as ds

    def no_simulation(*args, **kwargs):
        raise AssertionError("evaluate objects --kitti simulated a street")

    monkeypatch.setattr(ds, "simulated_scene", no_simulation)
    scan = _kitti_scan(tmp_path / "seq")
    out = tmp_path / "ev"
    assert main(["evaluate", "objects", "--kitti", str(scan), "--out", str(out)]) == 0
    report = json.loads((out / "objects_evaluation.json").read_text())
    assert "paper_experiment" not in report and not (out / "objects_set.npz").exists()
    (scored,) = report["real_scans"]
    assert scored["scan"] == str(scan) and scored["model"].endswith("default.joblib")
    assert scored["scores"]["pole"]["truth_points"] > 0 and 0.0 <= scored["scores"]["wall"]["recall"] <= 1.0
    assert "shipped" in capsys.readouterr().out


def test_evaluate_objects_names_a_missing_label_file_before_any_work(tmp_path, capsys):
    scan = _kitti_scan(tmp_path / "seq")
    (tmp_path / "seq" / "labels" / "000000.label").unlink()
    assert main(["evaluate", "objects", "--kitti", str(scan), "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no label file" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "ev").exists()


@pytest.fixture(scope="module")
def sensor_scene(tmp_path_factory):
    """The synthetic street in national coordinates, saved without a CRS (a georeferenced scan's export)."""
    xyz, cls, _ = synthetic_street(123)
    path = tmp_path_factory.mktemp("nocrs") / "street.laz"
    curbside.write(Cloud(xyz + [121000.0, 487000.0, 1.0], classification=cls.astype(np.uint8)), path)
    return path


def test_objects_geojson_is_rfc7946_in_wgs84(scene_file, model_file, tmp_path):
    import geopandas as gpd

    out = tmp_path / "out"
    assert main(["objects", str(scene_file), str(out), "--model", str(model_file), "--vector-format", "geojson"]) == 0
    assert not (out / "street_objects.gpkg").exists()
    doc = json.loads((out / "street_objects.geojson").read_text())
    assert "crs" not in doc  # RFC 7946: WGS 84 by definition
    frame = gpd.read_file(out / "street_objects.geojson")
    assert frame.crs.to_epsg() == 4326 and len(frame) > 0
    # RD New (121000, 487000) lies in Amsterdam: 4.88 E, 52.37 N
    lon, lat = frame.total_bounds[[0, 2]].mean(), frame.total_bounds[[1, 3]].mean()
    assert 4.85 < lon < 4.92 and 52.34 < lat < 52.40
    assert "frame" not in frame.columns  # placed, not sensor metres


def test_objects_crs_labels_a_scan_without_one(sensor_scene, model_file, tmp_path, caplog):
    import geopandas as gpd

    out = tmp_path / "placed"
    assert main(["objects", str(sensor_scene), str(out), "--model", str(model_file), "--crs", "EPSG:28992"]) == 0
    frame = gpd.read_file(out / "street_objects.gpkg")
    assert frame.crs.to_epsg() == 28992 and "frame" not in frame.columns
    assert 120_900 < frame.total_bounds[0] and frame.total_bounds[2] < 121_100
    assert curbside.read(out / "street_objects.laz").crs.to_epsg() == 28992
    # without --crs: sensor-frame footprints that say so, and the warning names --crs
    out = tmp_path / "sensor"
    assert main(["objects", str(sensor_scene), str(out), "--model", str(model_file)]) == 0
    frame = gpd.read_file(out / "street_objects.gpkg")
    assert frame.crs is None and set(frame["frame"]) == {"sensor"}
    assert "--crs" in caplog.text


def test_objects_refuses_geojson_without_crs_and_a_contradicting_crs(sensor_scene, scene_file, model_file, tmp_path,
                                                                    capsys):
    out = tmp_path / "o"
    assert main(["objects", str(sensor_scene), str(out), "--model", str(model_file), "--vector-format", "geojson"]) == 2
    err = capsys.readouterr().err
    assert "RFC 7946" in err and "--crs" in err and len(err.strip().splitlines()) == 1
    assert not any(out.glob("*")) if out.exists() else True  # nothing written
    assert main(["objects", str(scene_file), str(out), "--model", str(model_file), "--crs", "EPSG:4326"]) == 2
    err = capsys.readouterr().err
    assert "--crs only labels" in err and "Amersfoort" in err


def test_objects_json_summary_counts_the_inventory(scene_file, model_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["objects", str(scene_file), str(out), "--model", str(model_file), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)  # the one JSON object, no human lines on stdout
    rows = (out / "street_objects.csv").read_text().strip().splitlines()[1:]
    assert doc["command"] == "objects" and doc["exit_code"] == 0
    assert doc["objects"] == len(rows) > 0 and sum(doc["object_classes"].values()) == len(rows)
    assert doc["points"] == len(curbside.read(scene_file))
    assert any(p.endswith("street_objects.laz") for p in doc["products"].values())
