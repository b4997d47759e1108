"""A value its type cannot hold is refused by name, never wrapped (70000 would be written as 4464)."""
import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import DataError, FormatError


def _xyz(n=50):
    return np.random.default_rng(0).uniform(0, 10, (n, 3))


@pytest.mark.parametrize("name, values, message", [
    ("intensity", np.full(50, 70000, np.int64), "column 'intensity' holds values 70000 to 70000, outside uint16's 0 to 65535"),
    ("intensity", np.full(50, -5.0), "column 'intensity' holds values -5 to -5"),
    ("classification", np.full(50, 300, np.int64), "column 'classification' holds values 300 to 300, outside uint8's"),
    ("intensity", np.r_[np.full(49, 3.0), np.nan], "column 'intensity' holds non-finite values"),
])
def test_a_standard_column_that_its_type_cannot_hold_is_refused(name, values, message):
    with pytest.raises(DataError, match=message):
        Cloud(_xyz(), columns={name: values})


def test_values_that_fit_keep_their_values():
    cloud = Cloud(_xyz(), columns={"intensity": np.arange(50, dtype=np.int64) * 1000, "classification": np.full(50, 2.0)})
    assert cloud["intensity"].dtype == np.uint16 and cloud["intensity"][-1] == 49000
    assert (cloud["classification"] == 2).all()


@pytest.mark.parametrize("suffix", [".las", ".laz", ".copc.laz"])
@pytest.mark.parametrize("name, value", [("user_data", -1), ("point_source_id", 70000)])
def test_a_record_field_that_cannot_hold_the_column_is_refused_and_nothing_is_written(tmp_path, suffix, name, value):
    out = tmp_path / f"o{suffix}"
    cloud = Cloud(_xyz(2000), columns={name: np.full(2000, value, np.int64)})
    with pytest.raises(FormatError, match=f"column '{name}' holds values {value} to {value}"):
        curbside.write(cloud, out)
    assert not out.exists()


def test_fitting_record_fields_round_trip(tmp_path):
    cloud = Cloud(_xyz(2000), columns={"user_data": np.full(2000, 255, np.int64), "point_source_id": np.full(2000, 65535)})
    back = curbside.read(curbside.write(cloud, tmp_path / "o.laz"))
    assert (back["user_data"] == 255).all() and (back["point_source_id"] == 65535).all()
