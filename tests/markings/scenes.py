"""Synthetic painted roads with known marking geometry (for the markings tests)."""
from __future__ import annotations

import numpy as np

from curbside.cloud import Cloud

ASPHALT = np.array([62, 62, 66]) * 257
PAINT = np.array([242, 242, 238]) * 257


def rect(centre, heading, length, width) -> np.ndarray:
    """(4, 2) corners, counter-clockwise from the rear right, as Marking.corners run."""
    u = np.array([np.cos(heading), np.sin(heading)])
    v = np.array([-u[1], u[0]])
    c = np.asarray(centre, dtype=np.float64)
    return np.array([c - length / 2 * u - width / 2 * v, c + length / 2 * u - width / 2 * v,
                     c + length / 2 * u + width / 2 * v, c - length / 2 * u + width / 2 * v])


def inside(xy, poly) -> np.ndarray:
    from matplotlib.path import Path

    return Path(poly).contains_points(xy)


def road(length=16.0, width=2.4, heading=0.0, spacing=0.012, seed=0, slope=0.01):
    """Asphalt points on a gently sloping road strip along ``heading``, jittered grid: (xy, z, u, v)."""
    rng = np.random.default_rng(seed)
    a, b = np.meshgrid(np.arange(0, length, spacing), np.arange(-width / 2, width / 2, spacing))
    a = a.ravel() + rng.uniform(0, spacing, a.size)
    b = b.ravel() + rng.uniform(0, spacing, b.size)
    u = np.array([np.cos(heading), np.sin(heading)])
    v = np.array([-u[1], u[0]])
    xy = a[:, None] * u + b[:, None] * v + np.array([100.0, 50.0])
    z = 2.0 + slope * a + rng.normal(0, 0.003, a.size)
    return xy, z, u, v


def painted_cloud(xy, z, polys, shadow=None, shadow_factor=0.4, colour=None, intensity=False, seed=1):
    """A Cloud whose points inside ``polys`` are paint; ``shadow`` (a polygon) darkens everything under it."""
    rng = np.random.default_rng(seed)
    rgb = np.tile(ASPHALT.astype(np.float64), (len(xy), 1))
    for poly in polys:
        rgb[inside(xy, poly)] = PAINT if colour is None else colour
    if shadow is not None:
        rgb[inside(xy, shadow)] *= shadow_factor
    rgb *= rng.normal(1.0, 0.03, rgb.shape)
    xyz = np.column_stack([xy, z])
    if intensity:
        paint = np.zeros(len(xy), dtype=bool)
        for poly in polys:
            paint |= inside(xy, poly)
        inten = np.where(paint, 3000.0, 800.0) * rng.normal(1.0, 0.05, len(xy))
        return Cloud(xyz, {"intensity": np.clip(inten, 0, 65535).astype(np.uint16)})
    return Cloud(xyz, {"rgb": np.clip(rgb, 0, 65535).astype(np.uint16)})
