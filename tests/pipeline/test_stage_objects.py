"""The objects stage on the tile engine: each object once across tile borders, tiled equal to untiled.

The synthetic street (64 x 24 m, flat ground, trees, poles, vehicles, bushes, a pedestrian) has a
tree centred on the border of two 32 m tiles and a vehicle 0.5 m from it; ``gps_time`` numbers the
points, so tiled and untiled runs are compared point for point."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.main import main
from curbside.errors import ParameterError
from curbside.pipeline import make_stage
from curbside.pipeline.vector_run import run_vector_tiled

from ..objects import shapes as S

ORIGIN = np.array([121_000.0, 487_000.0, 1.0])
BORDER_TREE = (32.0, 12.0)  # on the border x = 32 m of the two 32 m tiles


def street(seed: int = 5, wall: bool = False) -> Cloud:
    rng = np.random.default_rng(seed)
    parts = [S.ground(rng, x=(0, 64), y=(0, 24), n=40_000),
             S.tree(rng, *BORDER_TREE, n=4000), S.tree(rng, 10, 6, n=3000), S.pole(rng, 20, 18, n=500),
             S.pole(rng, 47, 5, n=500), S.box(rng, 54, 16, 4.3, 1.8, 0.3, 1.6, 2500, yaw=0.4),
             S.bush(rng, 40, 20, n=1000), S.pedestrian(rng, 26, 8, n=600), S.bush(rng, 5, 19, n=800),
             S.box(rng, 31.5, 3.0, 4.2, 1.8, 0.3, 1.5, 2500, yaw=1.2)]
    if wall:
        parts.append(S.wall(rng, 4.0, 60.0, 22.5, 4.0, 12_000))
    xyz = np.vstack(parts) + ORIGIN
    return Cloud(xyz, gps_time=np.arange(len(xyz), dtype=np.float64), crs="EPSG:28992")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """(the street as one LAZ, the untiled objects run's folder)."""
    root = tmp_path_factory.mktemp("street")
    path = curbside.write(street(), root / "street.laz")
    assert main(["objects", str(path), str(root / "untiled"), "-q"]) == 0
    return path, root / "untiled"


def rows(folder) -> list[dict]:
    with open(next(folder.glob("*_objects.csv")), encoding="utf-8") as fh:
        return sorted(csv.DictReader(fh), key=lambda r: (float(r["cx"]), float(r["cy"])))


def by_key(path):
    """(class, instance or None, xyz) of a written cloud's points in gps_time order."""
    cloud = curbside.read(path)
    order = np.argsort(cloud["gps_time"], kind="stable")
    instance = cloud["instance"][order] if "instance" in cloud.columns else None
    return cloud["classification"][order], instance, cloud.xyz[order]


def assert_same_objects(untiled, tiled) -> None:
    """Same inventory rows (all but the id; numbers to the CSV's last digit: a tile sums an object's points
    from another origin), same class per point, and the instances a one-to-one relabelling."""
    a, b = rows(untiled), rows(tiled)
    assert len(a) == len(b) > 5
    for x, y in zip(a, b):
        assert (x["class"], x["point_count"]) == (y["class"], y["point_count"])
        for k in ("cx", "cy", "cz", "length", "width", "height", "top_above_ground", "probability"):
            assert abs(float(x[k]) - float(y[k])) <= 1.001e-3, (k, x, y)
    ca, ia, _ = by_key(next(untiled.glob("*_objects.laz")))
    cb, ib, _ = by_key(next(tiled.glob("*_objects.laz")))
    assert np.array_equal(ca, cb)
    pairs = set(zip(ia.tolist(), ib.tolist()))
    assert len(pairs) == len(set(ia.tolist())) == len(set(ib.tolist()))


def test_tiled_objects_equal_the_untiled_run_and_the_border_tree_is_kept_once(scene, tmp_path, capsys):
    path, untiled = scene
    out = tmp_path / "tiled"
    assert main(["objects", str(path), str(out), "--tile", "32", "--max-object-size", "8", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["tiles"] == 2 and summary["buffer_m"] == 8 + 4 * 4.0
    assert summary["found_in_tiles"] > summary["objects"]  # the border objects were found by both tiles
    assert summary["truncated"] == 0
    assert_same_objects(untiled, out)
    near = [r for r in rows(out) if np.hypot(float(r["cx"]) - ORIGIN[0] - BORDER_TREE[0],
                                             float(r["cy"]) - ORIGIN[1] - BORDER_TREE[1]) < 1.0]
    assert len(near) == 1 and near[0]["class"] == "tree"
    import pyogrio

    info = pyogrio.read_info(out / "street_objects.gpkg")
    assert info["features"] == len(rows(out)) and info["crs"] == "EPSG:28992"
    # the tree's points on both sides of the border carry the one id the merged inventory gives it
    _, instance, xyz = by_key(out / "street_objects.laz")
    tree = np.hypot(*(xyz[:, :2] - ORIGIN[:2] - BORDER_TREE).T) < 0.5
    assert (xyz[tree, 0] - ORIGIN[0] < 32).any() and (xyz[tree, 0] - ORIGIN[0] >= 32).any()
    assert set(instance[tree & (instance > 0)].tolist()) == {int(near[0]["id"])}


def test_two_files_on_the_local_pool_and_a_resumed_run(scene, tmp_path, capsys):
    path, untiled = scene
    cloud = curbside.read(path)
    west = cloud.xyz[:, 0] < ORIGIN[0] + 30.0
    files = [curbside.write(cloud.subset(west), tmp_path / "a.laz"), curbside.write(cloud.subset(~west), tmp_path / "b.laz")]
    out = tmp_path / "two"
    # --data-kind: measured alone, the west half (trees, no walls) reads as seen from above
    args = ["objects", *map(str, files), str(out), "--tile", "32", "--max-object-size", "8", "--data-kind", "ground_scan",
            "--workers", "2", "--json"]
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["executor"].startswith("local pool") and first["tiles_run"] == 2
    assert_same_objects(untiled, out)
    assert main(args[:-3] + ["--json"]) == 0  # in this process now: the tiles are done, nothing reruns
    again = json.loads(capsys.readouterr().out)
    assert again["skipped"] == 2 and again["objects"] == first["objects"]


def test_an_object_longer_than_the_buffer_is_counted_as_truncated(tmp_path):
    """A 56 m wall with a 2 m max_object_size: the buffer does not hold it, and the report says so."""
    path = curbside.write(street(wall=True), tmp_path / "walled.laz")
    stage = make_stage("objects.segment", {"max_object_size": 2.0})
    report = run_vector_tiled(path, stage, tmp_path / "out", "walled", tile_size=32)
    assert report.tiles == 2 and report.buffer == 18.0
    assert report.truncated >= 1


def test_the_stage_declares_its_buffer_and_checks_its_options():
    stage = make_stage("filters.objects", {"cell_size": 0.25, "max_object_size": 10.0})
    assert stage.name == "objects.segment" and stage.params.cell_size == 0.25
    assert stage.required_buffer() == 10.0 + 4 * stage.params.ground_tile
    with pytest.raises(ParameterError, match="has no option 'cel_size'"):
        make_stage("objects.segment", {"cel_size": 0.25})
    with pytest.raises(ParameterError, match="ground_method 'csf' cannot run tile by tile"):
        make_stage("objects.segment", {"ground_method": "csf"})


def test_a_pipeline_with_the_objects_stage_writes_classified_points(scene, tmp_path, capsys):
    """As a point stage (run_tiled through ``label``): every point's class equals the untiled run's."""
    path, untiled = scene
    spec = tmp_path / "objects.json"
    spec.write_text(json.dumps({"pipeline": [str(path), {"type": "filters.objects", "max_object_size": 8},
                                             str(tmp_path / "classified.laz")], "tile_size": 32}))
    assert main(["pipeline", "run", str(spec), "-q"]) == 0
    classes, _, _ = by_key(tmp_path / "classified.laz")
    assert np.array_equal(classes, by_key(untiled / "street_objects.laz")[0])


def test_tiled_objects_refuse_crs_relabelling_and_geojson_without_crs(scene, tmp_path, capsys):
    path, _ = scene
    assert main(["objects", str(path), str(tmp_path / "o"), "--tile", "32", "--crs", "EPSG:28992"]) == 2
    assert "--crs labels one scene read whole" in capsys.readouterr().err
    bare = curbside.write(Cloud(curbside.read(path).xyz - ORIGIN), tmp_path / "bare.laz")
    assert main(["objects", str(bare), str(tmp_path / "g"), "--tile", "32", "--vector-format", "geojson"]) == 2
    assert "RFC 7946" in capsys.readouterr().err


def test_a_failed_tile_is_reported_and_a_rerun_finishes_only_it(scene, tmp_path):
    """One tile raises: it is reported with its bounds and file, nothing is merged; the re-run resumes."""
    import dataclasses

    from curbside.pipeline.object_stage import ObjectStage

    @dataclasses.dataclass(frozen=True)
    class FailingEast(ObjectStage):
        def tile_result(self, cloud, origin, tile):
            if tile.col == 1:
                raise RuntimeError("disk full")
            return super().tile_result(cloud, origin, tile)

    path, untiled = scene
    good = make_stage("objects.segment", {"max_object_size": 8.0})
    failing = FailingEast(good.params, good.tile_params)
    report = run_vector_tiled(path, failing, tmp_path, "street", tile_size=32)
    assert [f.tile for f in report.failed] == ["tile_0001_0000"] and report.done == 1 and not report.products
    message = report.failed[0].message()
    assert "disk full" in message and "street.laz" in message and "[121032.00, 487000.00]" in message
    again = run_vector_tiled(path, good, tmp_path, "street", tile_size=32)
    assert again.skipped == 1 and again.done == 1 and not again.failed
    assert_same_objects(untiled, tmp_path)


def test_a_pipeline_ending_in_a_geopackage_writes_the_merged_objects(scene, tmp_path, capsys):
    """A vector stage's output named .gpkg: the objects merged across tile borders, as `curbside objects`
    tiled writes them; `pipeline show` names that product; a chain or a markings stage to .laz is refused."""
    import pyogrio

    path, untiled = scene
    spec = tmp_path / "objects.json"
    doc = {"pipeline": [str(path), {"type": "filters.objects", "max_object_size": 8},
                        str(tmp_path / "out" / "street_objects.gpkg")], "tile_size": 32}
    spec.write_text(json.dumps(doc))
    assert main(["pipeline", "show", str(spec)]) == 0
    assert "street_objects.gpkg (features merged across tile borders" in capsys.readouterr().out
    assert main(["pipeline", "run", str(spec), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["tiles"] == 2 and summary["found_in_tiles"] > summary["features"]
    gpkg = tmp_path / "out" / "street_objects.gpkg"
    assert pyogrio.read_info(gpkg)["features"] == summary["features"] == len(rows(untiled))
    assert_same_objects(untiled, tmp_path / "out")
    for pipeline, message in (
            ([str(path), {"type": "ground.smrf"}, {"type": "filters.objects"}, str(tmp_path / "x.gpkg")],
             "features of one vector stage"),
            ([str(path), {"type": "markings.extract"}, str(tmp_path / "x.laz")], "labels no points")):
        spec.write_text(json.dumps({"pipeline": pipeline}))
        assert main(["pipeline", "run", str(spec)]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_buffer_too_large_for_memory_names_max_object_size_not_the_tile_size(scene, tmp_path, capsys):
    """No --tile given: the fitting tile size finds no room beside a 1e9 m buffer and says which option set it."""
    path, _ = scene
    assert main(["objects", str(path), str(tmp_path / "o"), "--workers", "2", "--data-kind", "ground_scan",
                 "--max-object-size", "1e9"]) == 2
    err = capsys.readouterr().err
    assert "no tile fits the memory limit" in err and "lower --max-object-size" in err
    assert "tile size must be" not in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_refused_tiled_run_leaves_no_out_dir_it_made_and_keeps_one_that_was_there(scene, tmp_path, capsys):
    path, _ = scene
    made = tmp_path / "new"
    assert main(["objects", str(path), str(made), "--tile", "32", "--crs", "EPSG:28992"]) == 2
    assert main(["objects", str(path), str(made), "--workers", "2", "--data-kind", "ground_scan",
                 "--max-object-size", "1e9"]) == 2
    assert not made.exists()
    there = tmp_path / "there"
    there.mkdir()
    assert main(["objects", str(path), str(there), "--tile", "32", "--crs", "EPSG:28992"]) == 2
    assert there.is_dir() and list(there.iterdir()) == []
    capsys.readouterr()


@pytest.mark.parametrize("tile", ["0", "-5"])
def test_a_tile_of_zero_is_refused_like_a_negative_one(scene, tmp_path, tile, capsys):
    path, _ = scene
    assert main(["objects", str(path), str(tmp_path / "o"), "--tile", tile, "--data-kind", "ground_scan"]) == 2
    err = capsys.readouterr().err
    assert f"--tile {tile}: the tile size must be a positive number of metres" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_tiled_objects_check_their_options_before_reading_the_input(tmp_path, capsys):
    """--max-object-size out of range is named at once, even on inputs that do not exist (nothing is read)."""
    missing = tmp_path / "nothere"
    missing.mkdir()
    assert main(["objects", str(missing), str(tmp_path / "o"), "--max-object-size", "-3"]) == 2
    err = capsys.readouterr().err
    assert "--max-object-size -3.0 is out of range" in err and not (tmp_path / "o").exists()


def test_an_unreachable_scheduler_leaves_no_work_folder_in_an_existing_out_dir(scene, tmp_path, monkeypatch):
    """The executor is made before the tiles' work folder: a refused scheduler leaves OUT_DIR as it was."""
    from curbside.pipeline import vector_run
    from curbside.pipeline.executor import SchedulerUnreachable

    def unreachable(workers, scheduler):
        raise SchedulerUnreachable(f"cannot reach the Dask scheduler at {scheduler}")

    monkeypatch.setattr(vector_run, "make_executor", unreachable)
    path, _ = scene
    out = tmp_path / "existing"
    out.mkdir()
    with pytest.raises(SchedulerUnreachable):
        run_vector_tiled(path, make_stage("objects.segment", {"max_object_size": 8.0}), out, "street", tile_size=32,
                         scheduler="tcp://127.0.0.1:9")
    assert list(out.iterdir()) == []
