"""LAS outputs keep the input's version and point format where the data fit; --las-version / --point-format choose."""
import logging

import laspy
import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.main import main
from curbside.errors import FormatError, ParameterError
from curbside.io.las import las_output
from tests.conftest import shared_file


def _legacy(tmp_path, version="1.2", point_format=1, classes=(1, 2, 6)):
    """A small LAS file as an older producer writes it (laspy directly, GeoTIFF CRS keys)."""
    rng = np.random.default_rng(4)
    header = laspy.LasHeader(version=version, point_format=point_format)
    header.scales, header.offsets = [0.01, 0.01, 0.01], [85000, 445000, 0]
    header.add_crs(__import__("pyproj").CRS.from_epsg(28992))
    las = laspy.LasData(header)
    n = 300
    las.x, las.y, las.z = rng.uniform(85000, 85050, n), rng.uniform(445000, 445050, n), rng.uniform(0, 5, n)
    las.classification = rng.choice(classes, n)
    las.intensity = rng.integers(0, 4000, n)
    las.scan_angle_rank = rng.integers(-20, 20, n)
    if point_format in (1, 3):
        las.gps_time = rng.uniform(0, 1e4, n)
    path = tmp_path / f"legacy_{version}_{point_format}.las"
    las.write(path)
    return path


def _header(path):
    with laspy.open(path) as r:
        return r.header


def test_las12_format1_stays_12_format1_with_extra_bytes(tmp_path):
    src = _legacy(tmp_path)
    cloud = curbside.read(src)
    cloud["ring"] = (np.arange(len(cloud)) % 16).astype(np.uint8)
    out = curbside.write(cloud, tmp_path / "out.laz")
    h = _header(out)
    assert str(h.version) == "1.2" and h.point_format.id == 1
    assert list(h.point_format.extra_dimension_names) == ["ring"]
    assert h.parse_crs().to_epsg() == 28992  # GeoTIFF keys, as LAS 1.2 readers expect
    back = laspy.read(out)
    orig = laspy.read(src)
    assert np.array_equal(back.X, orig.X) and np.array_equal(back.classification, orig.classification)
    assert np.array_equal(back.scan_angle_rank, orig.scan_angle_rank) and np.allclose(back.gps_time, orig.gps_time)
    assert np.array_equal(back["ring"], cloud["ring"])


def test_classes_over_31_move_to_14_format6_with_a_reason(tmp_path, caplog):
    cloud = curbside.read(_legacy(tmp_path))
    cloud["classification"][:5] = 65
    with caplog.at_level(logging.INFO, logger="curbside.io.las"):
        out = curbside.write(cloud, tmp_path / "up.laz")
    h = _header(out)
    assert str(h.version) == "1.4" and h.point_format.id == 6 and h.global_encoding.wkt
    assert "classes up to 65" in caplog.text
    back = laspy.read(out)
    assert (np.asarray(back.classification) == 65).sum() == 5
    # scan angle rank (degrees) became the 1.4 scan angle (0.006 degree units)
    assert np.allclose(np.asarray(back.scan_angle) * 0.006, cloud["scan_angle_rank"], atol=0.006)


def test_requested_version_and_format(tmp_path):
    cloud = curbside.read(_legacy(tmp_path))
    with las_output("1.4", 7):
        h = _header(curbside.write(cloud, tmp_path / "a.laz"))
    assert str(h.version) == "1.4" and h.point_format.id == 7
    modern = Cloud(cloud.xyz, classification=cloud["classification"], gps_time=cloud["gps_time"], crs=cloud.crs)
    with las_output("1.2"):
        h = _header(curbside.write(modern, tmp_path / "b.laz"))
    assert str(h.version) == "1.2" and h.point_format.id == 1  # the legacy format with the same fields
    with pytest.raises(ParameterError, match="does not exist in LAS 1.2"), las_output("1.2", 6):
        pass
    high = modern.copy()
    high["classification"][0] = 70
    with pytest.raises(ParameterError, match="classes up to 70"), las_output(None, 3):
        curbside.write(high, tmp_path / "c.laz")
    assert not (tmp_path / "c.laz").exists()


def test_convert_options_keep_and_choose(tmp_path, capsys):
    src = shared_file("ahn/ahn_2386_9702.laz")  # LAS 1.2, point format 1
    assert main(["convert", str(src), str(tmp_path / "kept.laz")]) == 0
    h = _header(tmp_path / "kept.laz")
    assert (str(h.version), h.point_format.id) == ("1.2", 1)
    assert main(["convert", str(src), str(tmp_path / "six.laz"), "--point-format", "6"]) == 0
    h = _header(tmp_path / "six.laz")
    assert (str(h.version), h.point_format.id) == ("1.4", 6)
    assert main(["convert", str(src), str(tmp_path / "bad.laz"), "--las-version", "1.2", "--point-format", "7"]) == 2
    assert "does not exist in LAS 1.2" in capsys.readouterr().err


def test_copc_is_always_14_format_678(tmp_path):
    cloud = curbside.read(_legacy(tmp_path, "1.2", 3))
    cloud["rgb"] = np.full((len(cloud), 3), 1000, np.uint16)
    h = _header(curbside.write(cloud, tmp_path / "a.copc.laz"))  # the legacy format 3's fields in 1.4 format 7
    assert str(h.version) == "1.4" and h.point_format.id == 7 and h.global_encoding.wkt
    with las_output(None, 8):
        h = _header(curbside.write(cloud, tmp_path / "b.copc.laz"))
    assert h.point_format.id == 8
    with pytest.raises(ParameterError, match="COPC is LAS 1.4"), las_output("1.2", 3):
        curbside.write(cloud, tmp_path / "c.copc.laz")


def test_legacy_bit_field_overflow_is_one_line(tmp_path):
    cloud = curbside.read(_legacy(tmp_path))
    from curbside.io.las import LasStreamWriter

    with LasStreamWriter(tmp_path / "s.las", cloud) as w:  # the header comes from the first chunk
        high = cloud.copy()
        high["classification"][0] = 40
        with pytest.raises(FormatError, match="point format 6"):
            w.write(high)
