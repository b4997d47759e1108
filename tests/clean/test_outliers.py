"""Statistical and radius outlier filters: keep-masks on known clouds."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.clean import OutlierParams, remove_outliers
from curbside.errors import DataError, ParameterError


def _plane_with_outliers(seed=0):
    rng = np.random.default_rng(seed)
    a, b = np.meshgrid(np.arange(0, 4, 0.02), np.arange(0, 4, 0.02))
    plane = np.column_stack([a.ravel(), b.ravel(), rng.normal(0, 0.002, a.size)])
    outliers = np.column_stack([rng.uniform(0, 4, 50), rng.uniform(0, 4, 50), rng.uniform(0.5, 2.0, 50)])
    return np.vstack([plane, outliers]), len(plane)


@pytest.mark.parametrize("method", ["statistical", "radius", "both"])
def test_isolated_points_are_flagged_and_the_surface_kept(method):
    xyz, n_plane = _plane_with_outliers()
    keep = remove_outliers(Cloud(xyz), OutlierParams(method=method))
    assert keep.dtype == bool and keep.shape == (len(xyz),)
    assert not keep[n_plane:].any()           # every floating point flagged
    assert keep[:n_plane].mean() > 0.99       # the surface stays


def test_nothing_is_dropped_and_arrays_work():
    xyz, _ = _plane_with_outliers(1)
    keep = remove_outliers(xyz, OutlierParams(method="radius", radius=0.05, min_neighbours=3))
    assert len(keep) == len(xyz)


def test_bad_input_and_parameters_are_clear_errors():
    with pytest.raises(ParameterError, match="method"):
        OutlierParams(method="median")
    with pytest.raises(ParameterError, match="k = 0"):
        OutlierParams(k=0)
    bad = np.zeros((10, 3))
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="NaN"):
        remove_outliers(bad)
