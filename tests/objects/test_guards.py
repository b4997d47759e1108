"""The data-kind guards of `curbside objects` and `curbside ground`, through the command line:
exit 2 and one line naming the problem and the fix, or a run that keeps what it must."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.demo_ground import synthetic_street_frame
from curbside.cli.main import main


def airborne_tile(with_classes: bool, crs="EPSG:28992"):
    """A 60 x 60 m tile at 4 points/m2 seen from above: ground, a 12 x 10 m flat roof 7 m up, a crown."""
    rng = np.random.default_rng(5)
    x, y = rng.uniform(0, 60, 14400), rng.uniform(0, 60, 14400)
    z = 0.02 * x + rng.normal(0, 0.03, x.size)
    roof = (x > 20) & (x < 32) & (y > 25) & (y < 35)
    crown = np.hypot(x - 45, y - 15) < 3.0
    z[roof] += 7.0
    z[crown] += 4.0 + rng.uniform(0, 2, crown.sum())
    cls = np.where(roof, 6, np.where(crown, 5, 2)).astype(np.uint8)
    cols = {"classification": cls} if with_classes else {}
    return Cloud(np.column_stack([x, y, z]) + [121000.0, 487000.0, 0.0], cols, crs=crs), roof


def one_line_error(capsys, *words):
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if "error" in line]
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], (word, err[0])


def test_objects_refuses_an_airborne_tile_without_buildings_to_keep(tmp_path, capsys):
    cloud, _ = airborne_tile(with_classes=False)
    curbside.write(cloud, tmp_path / "tile.laz")
    assert main(["objects", str(tmp_path / "tile.laz"), str(tmp_path / "out")]) == 2
    one_line_error(capsys, "airborne tile", "class 6", "--data-kind")
    assert not (tmp_path / "out").exists()


def test_objects_keeps_an_airborne_tiles_buildings(tmp_path, caplog):
    cloud, roof = airborne_tile(with_classes=True)
    curbside.write(cloud, tmp_path / "tile.laz")
    assert main(["objects", str(tmp_path / "tile.laz"), str(tmp_path / "out")]) == 0
    out = curbside.read(tmp_path / "out" / "tile_objects.laz")
    assert np.array_equal(out["classification"][roof], np.full(roof.sum(), 6))  # every building point stays 6
    assert not (out["instance"][roof] > 0).any()
    assert "airborne tile" in caplog.text and "keep their class" in caplog.text


@pytest.mark.parametrize("command", [["objects"], ["ground"]])
def test_feet_are_refused_alike_by_ground_and_objects(tmp_path, capsys, command):
    cloud, _ = airborne_tile(with_classes=True, crs="EPSG:2992")  # Oregon Lambert, international feet
    cloud.xyz = cloud.xyz - [121000.0, 487000.0, 0.0] + [2_100_000.0, 800_000.0, 0.0]
    curbside.write(cloud, tmp_path / "feet.laz")
    out = tmp_path / ("out" if command == ["objects"] else "out.laz")
    assert main([*command, str(tmp_path / "feet.laz"), str(out)]) == 2
    one_line_error(capsys, "foot", "reproject", "curbside convert", "--crs EPSG:326", "0.3048")
    assert not out.exists()


def test_ground_auto_picks_smrf_on_a_tile_and_the_street_csf_on_a_frame(tmp_path, capsys):
    cloud, roof = airborne_tile(with_classes=False)
    curbside.write(cloud, tmp_path / "tile.laz")
    assert main(["ground", str(tmp_path / "tile.laz"), str(tmp_path / "g.laz")]) == 0
    said = capsys.readouterr().out
    assert "smrf:" in said and "airborne tile -> SMRF" in said and "seen from above" in said
    labels = curbside.read(tmp_path / "g.laz")["classification"]
    assert not (labels[roof] == 2).any()

    xyz, truth, _ = synthetic_street_frame(0)
    curbside.write(Cloud(xyz), tmp_path / "frame.laz")
    assert main(["ground", str(tmp_path / "frame.laz"), str(tmp_path / "f.laz")]) == 0
    said = capsys.readouterr().out
    assert "csf:" in said and "street-frame CSF" in said and "sensor at (0, 0, 0)" in said
    assert np.mean((curbside.read(tmp_path / "f.laz")["classification"] == 2) == truth) > 0.9

    # the user's word wins: a named kind, or options that name a method
    assert main(["ground", str(tmp_path / "frame.laz"), str(tmp_path / "f2.laz"), "--data-kind", "airborne_tile"]) == 0
    assert "smrf:" in capsys.readouterr().out
    # ... but a kind the points cannot be (a street frame's sensor at (0, 0, 0) far off the tile) is one line, exit 2
    assert main(["ground", str(tmp_path / "tile.laz"), str(tmp_path / "g2.laz"), "--data-kind", "street_frame"]) == 2
    one_line_error(capsys, "--data-kind street_frame", "sensor")
    assert not (tmp_path / "g2.laz").exists()
    assert main(["ground", str(tmp_path / "tile.laz"), str(tmp_path / "g3.laz"), "--csf-rigidness", "2"]) == 0
    assert "csf:" in capsys.readouterr().out
    assert main(["ground", str(tmp_path / "tile.laz"), str(tmp_path / "g4.laz"), "--smrf-window", "5",
                 "--csf-rigidness", "2"]) == 2
    one_line_error(capsys, "several methods", "--method")


def test_the_ahn_tiles_buildings_stay_buildings(tmp_path):
    from ..conftest import shared_file

    tile = shared_file("ahn/ahn_2386_9702.laz")
    assert main(["objects", str(tile), str(tmp_path / "out")]) == 0
    out = curbside.read(tmp_path / "out" / "ahn_2386_9702_objects.laz")
    buildings = out["input_classification"] == 6
    assert buildings.sum() == 11992 and (out["classification"][buildings] == 6).all()  # 7,738 became tree before
