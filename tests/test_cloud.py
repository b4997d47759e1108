import numpy as np
import pytest

from curbside import Cloud
from curbside.errors import CRSError, DataError


def make(n=10, **cols):
    return Cloud(np.arange(n * 3, dtype=float).reshape(n, 3), **cols)


def test_columns_must_match_length():
    with pytest.raises(DataError, match="3 values for 10 points"):
        make(intensity=np.arange(3))


def test_standard_dtypes_and_subset_keep_columns():
    c = make(classification=np.arange(10), rgb=np.ones((10, 3)))
    assert c["classification"].dtype == np.uint8 and c["rgb"].dtype == np.uint16
    sub = c.subset(c["classification"] > 6)
    assert len(sub) == 3 and sub["classification"].tolist() == [7, 8, 9]


def test_missing_column_names_the_columns():
    with pytest.raises(DataError, match="no 'rgb' column; got columns xyz, intensity"):
        make(intensity=np.zeros(10))["rgb"]


def test_concat_fills_missing_columns_and_checks_crs():
    a = make(3, intensity=np.ones(3), crs="EPSG:28992")
    b = make(2, crs="EPSG:28992")
    c = Cloud.concat([a, b])
    assert len(c) == 5 and c["intensity"].tolist() == [1, 1, 1, 0, 0]
    with pytest.raises(DataError, match="different CRSs"):
        Cloud.concat([a, make(2, crs="EPSG:4326")])


def test_rigid_transform():
    c = make(1)
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    out = c.transformed(R, [1, 2, 3])
    assert np.allclose(out.xyz, [[-1 + 1, 0 + 2, 2 + 3]])
    assert np.allclose(c.xyz, [[0, 1, 2]])  # original untouched


def test_nan_check_and_bad_crs():
    c = Cloud(np.array([[0, 0, np.nan], [1, 1, 1]]))
    with pytest.raises(DataError, match="1 of 2 points have NaN"):
        c.check_finite()
    with pytest.raises(CRSError, match="EPSG:99999"):
        make(crs="EPSG:99999")


def test_finite_check_counts_infinities_and_passes_coordinates_whose_sum_overflows():
    with pytest.raises(DataError, match="2 of 3 points have NaN or infinite"):
        Cloud(np.array([[0, 0, np.inf], [1, -np.inf, 1], [2, 2, 2.0]])).check_finite()
    huge = Cloud(np.full((4, 3), 1e308))  # the sum overflows to inf; every value is finite
    assert huge.check_finite() is huge


def test_mask_index_and_slice_select_points_with_every_column():
    c = make(classification=np.arange(10), intensity=np.arange(10) * 10, crs="EPSG:28992")
    c.meta["source"] = "a.laz"
    picked = c[c["classification"] >= 7]
    assert isinstance(picked, Cloud) and len(picked) == 3
    assert picked["intensity"].tolist() == [70, 80, 90] and picked.crs.to_epsg() == 28992
    assert picked.meta["source"] == "a.laz"
    assert c[[4, 0]]["classification"].tolist() == [4, 0]
    assert c[np.array([9])].xyz.tolist() == [[27.0, 28.0, 29.0]]
    assert c[2:4]["classification"].tolist() == [2, 3]


def test_x_y_z_columns_read_the_coordinates():
    c = make()
    assert c["x"].tolist() == c.xyz[:, 0].tolist() and c["z"].tolist() == list(np.arange(2, 30, 3.0))
    assert "y" in c and "rgb" not in c
    masked = c[c["x"] > 20]
    assert masked["x"].min() > 20 and len(masked) == 3


def test_bad_selections_are_data_errors():
    c = make()
    with pytest.raises(DataError, match="one value per point"):
        c[np.ones(3, bool)]
    with pytest.raises(DataError, match=r"cloud\[\[3\]\] for one point"):
        c[3]
    with pytest.raises(DataError, match="out of range for 10 points"):
        c[[12]]
    with pytest.raises(DataError, match="array of float64"):
        c[np.array([0.5])]
