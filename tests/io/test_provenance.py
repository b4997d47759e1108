"""Provenance: curbside, its version, the command and the parameters, in a LAS VLR and JSON sidecars."""
import json
from dataclasses import dataclass, field

import laspy
import numpy as np
import pytest

import curbside
from curbside import Cloud, provenance
from curbside.params import validate


@dataclass(frozen=True)
class _DemoParams:
    cell: float = field(default=0.5, metadata={"help": "cell size, m", "range": (0, None)})
    rounds: int = field(default=3, metadata={"help": "passes", "range": (1, 10)})

    def __post_init__(self):
        validate(self)


@pytest.fixture
def run():
    rec = provenance.begin(["ground", "in.laz", "out.laz", "--csf-cloth-resolution", "0.25"],
                           {"input": "in.laz", "csf_cloth_resolution": 0.25, "run": print, "_cli_parser": object()})
    provenance.add_parameters(_DemoParams(cell=0.25))
    yield rec
    provenance.end()


def _cloud(classes_by=None):
    rng = np.random.default_rng(1)
    c = Cloud(rng.uniform(0, 10, (50, 3)) + [121000, 487000, 0], classification=np.full(50, 65, np.uint8), crs="EPSG:28992")
    if classes_by:
        c.meta["classes_by"] = classes_by
    return c


def test_record_holds_version_command_and_params():
    rec = provenance.record("curbside roads a.laz OUT", [_DemoParams()])
    assert rec["software"] == "curbside" and rec["version"] == curbside.__version__
    assert rec["command"] == "curbside roads a.laz OUT" and rec["argv"][1] == "roads"
    assert rec["parameters"]["_DemoParams"] == {"cell": 0.5, "rounds": 3}
    json.dumps(rec)  # JSON-able as it stands


def test_las_vlr_and_software_field_read_back_with_laspy(tmp_path, run):
    path = curbside.write(_cloud("curbside"), tmp_path / "a.laz")
    with laspy.open(path) as r:
        header = r.header
    assert header.generating_software == f"curbside {curbside.__version__}"
    vlr = next(v for v in header.vlrs if v.user_id == "curbside")
    rec = json.loads(vlr.record_data)
    assert rec["command"] == "curbside ground in.laz out.laz --csf-cloth-resolution 0.25"
    assert rec["parameters"]["options"] == {"input": "in.laz", "csf_cloth_resolution": 0.25}  # no callables, no _private
    assert rec["parameters"]["_DemoParams"] == {"cell": 0.25, "rounds": 3}
    assert rec["classes_by"] == "curbside"
    assert curbside.read(path).meta["curbside_provenance"]["version"] == curbside.__version__


def test_copc_carries_the_vlr_too(tmp_path, run):
    path = curbside.write(_cloud(), tmp_path / "a.copc.laz")
    with laspy.CopcReader.open(path) as r:
        header = r.header
    rec = json.loads(next(v for v in header.vlrs if v.user_id == "curbside").record_data)
    assert rec["argv"][:2] == ["curbside", "ground"] and rec["classes_by"] == "source"
    assert header.generating_software.startswith("curbside ")


def test_json_sidecar_is_stamped(tmp_path, run):
    path = provenance.write_sidecar({"points": 12}, tmp_path / "summary.json")
    doc = json.loads(path.read_text())
    assert doc["points"] == 12 and doc["provenance"]["command"].startswith("curbside ground")


def test_library_use_without_a_run():
    assert provenance.current() is None
    rec = provenance.for_output()
    assert rec["command"] is None and rec["software"] == "curbside"


def test_class_names_follow_who_assigned_them(tmp_path, run):
    from curbside import classes

    ours = curbside.read(curbside.write(_cloud("curbside"), tmp_path / "ours.laz"))
    theirs = _cloud()
    theirs.meta["las_class_lookup"] = None  # a producer's file that named nothing
    theirs = curbside.read(curbside.write(theirs, tmp_path / "theirs.laz"))
    assert classes.file_class_names([65], ours.meta) == {65: "curb"}
    assert classes.file_class_names([65], theirs.meta) == {65: "user class 65"}


def test_content_digest_ignores_only_the_provenance(tmp_path):
    from curbside.io.vector import write_vector

    cloud = _cloud("curbside")
    feature = {"type": "Feature", "properties": {"n": 1}, "geometry": {"type": "Point", "coordinates": [121000.0, 487000.0]}}
    paths = []
    for k, argv in enumerate((["roads", "in", "OUT_A"], ["roads", "in", "OUT_B", "--workers", "2"])):
        provenance.begin(argv, {"workers": k + 1})
        try:
            paths.append((curbside.write(cloud, tmp_path / f"{k}.laz"), curbside.write(cloud, tmp_path / f"{k}.copc.laz"),
                          write_vector([feature], tmp_path / f"{k}.gpkg", crs="EPSG:28992", layer="p")))
        finally:
            provenance.end()
    for a, b in zip(*paths):
        assert a.read_bytes() != b.read_bytes()  # the records differ
        assert provenance.content_digest(a) == provenance.content_digest(b)
    moved = cloud.copy()
    moved.xyz[0, 2] += 0.01
    assert provenance.content_digest(curbside.write(moved, tmp_path / "m.laz")) != provenance.content_digest(paths[0][0])
