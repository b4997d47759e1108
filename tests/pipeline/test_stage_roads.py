"""``roads.split`` as a pipeline stage: one whole VLP-16 frame labelled as ``curbside roads`` labels it."""
from __future__ import annotations

import json

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.cli.main import main
from curbside.errors import ParameterError
from curbside.pipeline import make_stage
from curbside.pipeline.spec import parse_pipeline

from ..roads.synthetic import vlp16_frame


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """(one synthetic VLP-16 frame with a 3 m sidewalk on its left, ``curbside roads``'s output of it)."""
    root = tmp_path_factory.mktemp("frame")
    cloud, _, _ = vlp16_frame(seed=10, left=3.0, right=None, n_azimuth=900)
    path = curbside.write(cloud, root / "frame.laz")
    assert main(["roads", str(path), str(root / "roads.laz"), "-q"]) == 0
    return path, root / "roads.laz"


def _by_position(cloud):
    order = np.lexsort(cloud.xyz.T[::-1])
    return cloud.xyz[order], cloud["classification"][order]


def test_the_stage_labels_a_frame_as_curbside_roads_does(frame, tmp_path, capsys):
    path, reference = frame
    spec = tmp_path / "p.json"
    spec.write_text(json.dumps([str(path), {"type": "roads.split"}, str(tmp_path / "split.laz")]))
    assert main(["pipeline", "run", str(spec), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tiles"] == 1
    xyz_a, cls_a = _by_position(curbside.read(reference))
    xyz_b, cls_b = _by_position(curbside.read(tmp_path / "split.laz"))
    assert np.array_equal(xyz_a, xyz_b) and np.array_equal(cls_a, cls_b)  # point for point
    assert (cls_b == classes.SIDEWALK).sum() > 500 and (cls_b == classes.ROAD).sum() > 500


def test_a_ground_stage_before_it_is_read_with_ground_column(frame, tmp_path):
    path, _ = frame
    doc = [str(path), {"type": "ground.csf"}, {"type": "roads.split", "ground": "column"}, str(tmp_path / "s.laz")]
    spec = tmp_path / "p.json"
    spec.write_text(json.dumps(doc))
    assert main(["pipeline", "run", str(spec), "-q"]) == 0
    assert (curbside.read(tmp_path / "s.laz")["classification"] == classes.SIDEWALK).any()


def test_a_folder_of_frames_or_a_cut_frame_is_refused_in_one_line(frame, tmp_path, capsys):
    path, _ = frame
    folder = tmp_path / "frames"
    folder.mkdir()
    for name in ("000000.laz", "000001.laz"):
        (folder / name).write_bytes(path.read_bytes())
    for source, extra, message in ((folder, [], "names 2 input files; a folder of frames is a ride: curbside roads"),
                                   (path, ["--tile-size", "8"], "reads the whole frame as one tile")):
        spec = tmp_path / "p.json"
        spec.write_text(json.dumps([str(source), {"type": "roads.split"}, str(tmp_path / "o.laz")]))
        assert main(["pipeline", "run", str(spec), *extra]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.laz").exists()


def test_a_georeferenced_tile_is_refused_from_its_header(tmp_path, capsys):
    from .conftest import terrain

    tile = curbside.write(terrain(size=(32.0, 32.0)), tmp_path / "ahn.laz")
    spec = tmp_path / "p.json"
    spec.write_text(json.dumps([str(tile), {"type": "roads.split"}, str(tmp_path / "o.laz")]))
    assert main(["pipeline", "run", str(spec)]) == 2  # was a failed tile after reading it, exit 1
    err = capsys.readouterr().err
    assert "roads.split splits a frame around its sensor at (0, 0, 0)" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.laz").exists() and not (tmp_path / "o.laz.tiles").exists()


def test_the_stage_checks_its_options_and_declares_no_buffer():
    stage = make_stage("roads.split", {"strip_width": 0.2, "branch_step_deg": 0, "ground": "column"})
    assert stage.required_buffer() == 0.0 and stage.whole_input and stage.split.strip_width == 0.2
    with pytest.raises(ParameterError, match=r"stage roads.split has no option 'strip'; its options are "):
        make_stage("roads.split", {"strip": 0.2})
    with pytest.raises(ParameterError, match=r"ground = 'plane'; use one of csf, smrf, column"):
        make_stage("roads.split", {"ground": "plane"})
    with pytest.raises(ParameterError, match=r"item 2: SplitParams.strip_width"):
        parse_pipeline(["a.laz", {"type": "roads.split", "strip_width": 0.0}, "b.laz"], source="p.json")
