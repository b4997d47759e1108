import numpy as np
import pytest

from curbside import Cloud
from curbside.crs import parse_crs, reproject, require_projected
from curbside.errors import CRSError


def test_reproject_horizontal_round_trip():
    c = Cloud([[121000.0, 487000.0, 1.0]], crs="EPSG:28992")
    g = reproject(c, "EPSG:4326")
    assert 4.8 < g.x[0] < 4.95 and 52.3 < g.y[0] < 52.4
    back = reproject(g, "EPSG:28992")
    assert np.allclose(back.xyz, c.xyz, atol=1e-6)


def test_vertical_change_changes_z():
    # geographic 3D -> geocentric: Z must change (no grid needed)
    c = Cloud([[4.9, 52.37, 10.0]], crs="EPSG:4979")
    out = reproject(c, "EPSG:4978")
    assert abs(out.z[0] - c.z[0]) > 1e5


def test_missing_geoid_grid_is_refused_not_silent():
    c = Cloud([[121000.0, 487000.0, 0.0]], crs="EPSG:7415")
    import pyproj

    if pyproj.network.is_network_enabled():
        pytest.skip("PROJ network enabled: the NAP grid may be fetched")
    with pytest.raises(CRSError, match="vertical datum changes"):
        reproject(c, "EPSG:7931")


def test_bad_crs_and_geographic_guard():
    with pytest.raises(CRSError, match="not one pyproj knows"):
        parse_crs("EPSG:nonsense")
    with pytest.raises(CRSError, match="projected CRS in metres"):
        require_projected(Cloud([[4.9, 52.3, 0]], crs="EPSG:4326"), "curb extraction")
    with pytest.raises(CRSError, match="no CRS"):
        reproject(Cloud([[0, 0, 0.0]]), "EPSG:4326")
