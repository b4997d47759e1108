"""CRS parsing and reprojection through pyproj, with the vertical-datum check users need.

PROJ silently falls back to a "ballpark" transform that leaves heights untouched when the
geoid grid for a vertical datum change is missing (NAP -> ETRS89 ellipsoidal needs
nl_nsgi_nlgeo2018.tif). A survey tool must not do that quietly, so :func:`transformer_for`
tries the transform on a sample point and refuses when Z should change but did not.
"""
from __future__ import annotations

import numpy as np

from .errors import CRSError


def parse_crs(text):
    """A pyproj CRS from 'EPSG:7415', WKT, PROJ strings ...; CRSError naming the string otherwise."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError as _PyprojCRSError

    if isinstance(text, CRS):
        return text
    try:
        return CRS.from_user_input(text)
    except (_PyprojCRSError, TypeError) as exc:
        raise CRSError(f"CRS {text!r} is not one pyproj knows ({str(exc).splitlines()[0]}); use e.g. EPSG:28992 or EPSG:7415") from None


def vertical_part(crs):
    """The vertical reference of a CRS: a vertical CRS, the geographic-3D CRS itself, or None (2D)."""
    if crs.is_compound:
        for sub in crs.sub_crs_list:
            if sub.is_vertical:
                return sub
        return None
    if crs.is_vertical:
        return crs
    if len(crs.axis_info) == 3:
        return crs.geodetic_crs if crs.is_geographic else crs
    return None


def transformer_for(src, dst, sample_xyz=None):
    """A pyproj Transformer (always_xy) from ``src`` to ``dst``, refusing silent vertical no-ops."""
    from pyproj import Transformer

    src, dst = parse_crs(src), parse_crs(dst)
    transformer = Transformer.from_crs(src, dst, always_xy=True)
    v_src, v_dst = vertical_part(src), vertical_part(dst)
    if v_src is not None and v_dst is None:
        import logging

        logging.getLogger(__name__).warning(
            "%s has no vertical datum: Z stays as %s and the output names none; to keep it, give a "
            "compound or 3D CRS (e.g. %s+%s)", dst.name, v_src.name, f"EPSG:{dst.to_epsg()}" if dst.to_epsg() else "CRS",
            v_src.to_epsg() or "<vertical EPSG>")
    if sample_xyz is not None and v_src is not None and v_dst is not None and not v_src.equals(v_dst):
        x, y, z = (float(v) for v in sample_xyz)
        _, _, z2 = transformer.transform(x, y, z)
        if not np.isfinite(z2) or abs(z2 - z) < 1e-6:
            raise CRSError(
                f"the vertical datum changes ({v_src.name} -> {v_dst.name}) but PROJ left Z unchanged: "
                "the geoid/height grid is missing; install it (projsync --all, or PROJ_NETWORK=ON) "
                "or keep the source vertical datum"
            )
    return transformer


def reproject_xyz(xyz: np.ndarray, transformer) -> np.ndarray:
    """``xyz`` (N, 3) through a pyproj ``transformer``; a CRSError when any point falls outside
    the area where the transformation is defined."""
    x, y, z = transformer.transform(xyz[:, 0], xyz[:, 1], xyz[:, 2])
    out = np.column_stack([x, y, z])
    if not np.isfinite(out).all():
        bad = int((~np.isfinite(out).all(axis=1)).sum())
        raise CRSError(f"{bad} points fall outside the area where the transformation is defined")
    return out


def reproject(cloud, dst):
    """A copy of ``cloud`` in CRS ``dst``; the source CRS must be known."""
    if cloud.crs is None:
        raise CRSError("cloud has no CRS: cannot reproject; assign one first (convert --assign-crs EPSG:...)")
    if len(cloud) == 0:
        out = cloud.copy()
        out.crs = parse_crs(dst)
        return out
    transformer = transformer_for(cloud.crs, dst, sample_xyz=cloud.xyz.mean(axis=0))
    out = cloud.copy()
    out.xyz = reproject_xyz(cloud.xyz, transformer)
    out.crs = parse_crs(dst)
    for key in ("las_offsets", "las_scales"):
        out.meta.pop(key, None)  # the old scale/offset mean nothing in the new CRS
    if out.crs.is_geographic:
        out.meta["las_scales"] = [1e-7, 1e-7, 0.001]
    return out


def require_projected(cloud, stage: str) -> None:
    """Raise when a metric stage is handed geographic (degree) coordinates or a CRS in feet: its
    cells, thresholds and outputs are metres."""
    crs = cloud.crs
    if crs is None:
        return
    if crs.is_geographic:
        raise CRSError(f"{stage} needs a projected CRS in metres; the cloud is in {crs.name} (degrees): reproject it first")
    unit = horizontal_unit(crs)
    if unit is not None and unit[1] != 1.0:
        raise CRSError(f"{stage} needs a projected CRS in metres; the unit of {crs.name} is the {unit[0]}: reproject it first "
                       "(e.g. curbside convert IN OUT --crs EPSG:<a metric CRS of the area>)")


def horizontal_unit(crs) -> tuple[str, float] | None:
    """(name, metres per unit) of a CRS's first horizontal axis; None where it has no axis information."""
    for axis in crs.axis_info:
        if axis.direction.lower() in ("east", "north", "west", "south"):
            return axis.unit_name, float(axis.unit_conversion_factor)
    return None
