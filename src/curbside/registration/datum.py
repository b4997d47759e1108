"""Local -> national datum: the control points' CRS (default EPSG:7415 = RD New + NAP), checked.

The registration maps the phone's local frame onto the control points' coordinates, so the
output CRS is theirs. Two checks guard it: the control points must lie inside the declared CRS's
area of use (coordinates in another CRS than declared usually fall outside it), and a
reprojection that changes the vertical datum must move Z (:func:`curbside.crs.transformer_for`).
"""
from __future__ import annotations

import logging

import numpy as np

from ..crs import parse_crs, reproject_xyz, transformer_for, vertical_part
from ..errors import CRSError

logger = logging.getLogger(__name__)

DEFAULT_CRS = "EPSG:7415"


def national_crs(crs=DEFAULT_CRS):
    """The control points' CRS, parsed; it must be projected (metres). A CRS without a vertical
    datum is accepted with a warning (Z then carries no named datum)."""
    from ..crs import horizontal_unit

    c = parse_crs(crs)
    horizontal = c.sub_crs_list[0] if c.is_compound else c
    if not horizontal.is_projected:
        raise CRSError(f"control points in {c.name}: registration needs a projected CRS in metres "
                       "(e.g. EPSG:7415 = RD New + NAP); convert the control points first")
    unit = horizontal_unit(horizontal)
    if unit is not None and unit[1] != 1.0:
        raise CRSError(f"control points in {c.name} are in {unit[0]}: registration needs metres")
    if vertical_part(c) is None:
        logger.warning("%s has no vertical datum: heights are written without one (EPSG:7415 = RD New + NAP names it)", c.name)
    return c


def check_in_area(xyz, crs, margin_deg: float = 0.5) -> None:
    """Raise CRSError when points lie outside ``crs``'s area of use: control points in another CRS
    than declared (UTM or WGS 84 numbers read as RD, say) land there."""
    c = parse_crs(crs)
    area = c.area_of_use
    if area is None:
        return
    from pyproj import Transformer

    horizontal = c.sub_crs_list[0] if c.is_compound else c
    to_geo = Transformer.from_crs(horizontal, horizontal.geodetic_crs, always_xy=True)
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    lon, lat = to_geo.transform(xyz[:, 0], xyz[:, 1])
    lon, lat = np.asarray(lon), np.asarray(lat)
    inside = (np.isfinite(lon) & np.isfinite(lat) & (lon >= area.west - margin_deg) & (lon <= area.east + margin_deg)
              & (lat >= area.south - margin_deg) & (lat <= area.north + margin_deg))
    if not inside.all():
        k = int(np.flatnonzero(~inside)[0])
        raise CRSError(f"control points are not in {c.name} as declared: {int((~inside).sum())} of {len(xyz)} lie outside "
                       f"its area of use ({area.name}), e.g. ({xyz[k, 0]:.3f}, {xyz[k, 1]:.3f}); give their real CRS with --crs")


def reproject_points(xyz, src, dst) -> np.ndarray:
    """``xyz`` from ``src`` to ``dst`` through PROJ; refuses a vertical-datum change that leaves Z
    unchanged (a missing geoid grid)."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) == 0:
        return xyz.copy()
    transformer = transformer_for(src, dst, sample_xyz=xyz.mean(axis=0))
    return reproject_xyz(xyz, transformer)


def vertical_datum_name(crs) -> str | None:
    """The name of ``crs``'s vertical part (a compound CRS's), or None where it has none."""
    v = vertical_part(parse_crs(crs))
    return None if v is None else v.name
