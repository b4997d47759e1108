"""Datum: the control points' compound CRS is kept, and a vertical-datum change must move Z."""
import logging

import numpy as np
import pytest

from curbside.errors import CRSError
from curbside.registration import national_crs, reproject_points


def test_compound_crs_is_kept_and_a_2d_crs_is_warned_about(caplog):
    crs = national_crs("EPSG:7415")
    assert crs.is_compound and crs.to_epsg() == 7415
    with caplog.at_level(logging.WARNING):
        national_crs("EPSG:28992")
    assert "no vertical datum" in caplog.text


def test_nap_to_ellipsoidal_heights_moves_z_or_refuses():
    xyz = np.array([[121000.0, 487000.0, 1.0]])
    try:
        out = reproject_points(xyz, "EPSG:7415", "EPSG:7931")  # ETRS89 3D: ellipsoidal heights ~ NAP + 43 m
    except CRSError as exc:  # the geoid grid is not installed: refused, never a silent Z copy
        assert "vertical datum" in str(exc)
        return
    assert abs(out[0, 2] - 1.0) > 1.0


def test_same_datum_reprojection_keeps_height():
    xyz = np.array([[121000.0, 487000.0, 1.0]])
    out = reproject_points(xyz, "EPSG:7415", "EPSG:7415")
    assert np.allclose(out, xyz)
