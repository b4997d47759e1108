"""Control-point CSV: id,x,y,z read, extra columns ignored, bad files refused in one line."""
import numpy as np
import pytest

from curbside.errors import CRSError, DataError, FormatError, InputFileError
from curbside.registration import ControlPoints, check_in_area, national_crs, read_control_points, write_control_points


def test_reads_id_xyz_and_ignores_extra_columns(tmp_path):
    p = tmp_path / "gcp.csv"
    p.write_text("id,kind,x,y,z,local_x\nA,corner,121000.5,487000.25,1.5,9\nB,corner,121003,487001,1.4,8\n")
    cp = read_control_points(p)
    assert cp.ids == ["A", "B"]
    assert np.allclose(cp.xyz, [[121000.5, 487000.25, 1.5], [121003, 487001, 1.4]])
    assert cp.crs.to_epsg() == 7415


def test_round_trip(tmp_path):
    cp = ControlPoints(["1", "2", "3"], [[121000, 487000, 1], [121001, 487000, 1], [121000, 487002, 1.2]], "EPSG:7415")
    back = read_control_points(write_control_points(cp, tmp_path / "g.csv"))
    assert back.ids == cp.ids and np.allclose(back.xyz, cp.xyz)


@pytest.mark.parametrize("text, message", [
    ("id,x,y\n1,2,3\n", "header lacks z"),
    ("id,x,y,z\n1,2,abc,3\n", "must be numbers"),
    ("", "empty"),
])
def test_bad_files(tmp_path, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(FormatError, match=message):
        read_control_points(p)


def test_missing_file_and_duplicate_ids(tmp_path):
    with pytest.raises(InputFileError):
        read_control_points(tmp_path / "nope.csv")
    with pytest.raises(DataError, match="unique"):
        ControlPoints(["a", "a"], np.zeros((2, 3)), "EPSG:7415")


def test_another_crs_than_declared_is_detected():
    utm = np.array([[600000.0, 5750000.0, 1.0], [600010.0, 5750000.0, 1.0]])  # UTM 31N numbers read as RD
    with pytest.raises(CRSError, match="not in .* as declared"):
        check_in_area(utm, "EPSG:7415")
    check_in_area(np.array([[121000.0, 487000.0, 1.0]]), "EPSG:7415")


def test_geographic_crs_is_refused():
    with pytest.raises(CRSError, match="projected"):
        national_crs("EPSG:4326")


def test_a_simulated_file_read_by_its_true_columns_is_warned_about(tmp_path, caplog):
    p = tmp_path / "control_points.csv"
    p.write_text("id,x,y,z,gnss_x,gnss_y,gnss_z\n0,100.0,200.0,1.0,100.01,199.99,1.02\n")
    with caplog.at_level("WARNING", logger="curbside.registration.control"):
        truth = read_control_points(p)
    assert "true positions" in caplog.text and "gnss_x,gnss_y,gnss_z" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="curbside.registration.control"):
        gnss = read_control_points(p, columns=("gnss_x", "gnss_y", "gnss_z"))
    assert caplog.text == ""
    np.testing.assert_allclose(gnss.xyz - truth.xyz, [[0.01, -0.01, 0.02]], atol=1e-12)
