"""A small analytic street seen by a VLP-16: road with camber, curbs (steps or ramps), sidewalks, terrain.

Used by the roads tests (and the benchmark when curbside.simulate is absent): the geometry is known
exactly, so the expected answer is known. Curvature bends the street around the sensor; the
lateral coordinate is measured from the sensor's path.
"""
from __future__ import annotations

import numpy as np

from curbside import Cloud, classes


def street_height(x, y, left=3.0, right=None, height=0.12, walk_width=2.5, ramp=0.0, camber=0.02,
                  radius=np.inf, terrain_rough=0.04, rng=None):
    """Surface height and class at (x, y) in the sensor frame (road surface at z = 0 under the sensor)."""
    if np.isfinite(radius):
        # Street bending left around centre (0, radius): lateral = radius - distance to centre.
        dist = np.hypot(x, y - radius)
        lat = radius - dist
    else:
        lat = y
    z = -camber * np.abs(lat)  # crown at the sensor's path
    cls = np.full(np.shape(x), classes.ROAD, np.uint8)
    for sign, curb in ((1, left), (-1, right)):
        if curb is None:
            # No sidewalk: road to 6 m then rough terrain at road level.
            edge = sign * lat > 6.0
            cls[edge] = classes.GROUND
            if rng is not None:
                z = np.where(edge, z + rng.normal(0, terrain_rough, np.shape(x)), z)
            continue
        off = sign * lat - curb
        if ramp > 0:
            rise = np.clip((off + 0.5 * ramp) / ramp, 0, 1) * height
        else:
            rise = np.where(off >= 0, height, 0.0)
        walk = off >= (0.5 * ramp if ramp > 0 else 0.0)
        ramped = (np.abs(off) < 0.5 * ramp) if ramp > 0 else np.zeros(np.shape(x), bool)
        beyond = off > walk_width
        z = np.where(sign * lat > curb - 0.5 * ramp - 1e-9, -camber * curb + rise, z)
        cls[walk] = classes.SIDEWALK
        cls[ramped & (off >= 0)] = classes.SIDEWALK
        cls[beyond] = classes.GROUND
        if rng is not None:
            z = np.where(beyond, z + rng.normal(0, terrain_rough, np.shape(x)), z)
    return z, cls


def vlp16_frame(seed=0, sensor_height=1.8, n_azimuth=1800, noise=0.01, cones=0, **street):
    """(Cloud, truth classes, ground mask) of one VLP-16 rotation over the analytic street.

    Rays march to the surface by bisection; at a step the root lands on the face, whose points get
    the CURB class. A building wall stands 2 m beyond each sidewalk (non-ground points).
    """
    rng = np.random.default_rng(seed)
    elev = np.deg2rad(np.arange(-15, 16, 2))
    az = np.linspace(-np.pi, np.pi, n_azimuth, endpoint=False)
    E, A = np.meshgrid(elev, az, indexing="ij")
    dirs = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    ring = np.repeat(np.arange(16), n_azimuth)
    down = dirs[:, 2] < -1e-3
    dirs, ring = dirs[down], ring[down]
    origin = np.array([0.0, 0.0, sensor_height])
    lo = np.zeros(len(dirs))
    hi = np.full(len(dirs), 80.0)

    def g(t):
        p = origin + t[:, None] * dirs
        zs, _ = street_height(p[:, 0], p[:, 1], **street)
        return p[:, 2] - zs

    valid = g(hi) < 0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        above = g(mid) > 0
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    t = hi[valid]
    pts = origin + t[:, None] * dirs[valid]
    ring = ring[valid]
    zs, cls = street_height(pts[:, 0], pts[:, 1], **street)
    # On a face the surface above and below differ: the ray hit the curb.
    z_lo, _ = street_height(pts[:, 0] - 0.0, pts[:, 1] - 0.02 * np.sign(pts[:, 1]), **street)
    z_hi, _ = street_height(pts[:, 0], pts[:, 1] + 0.02 * np.sign(pts[:, 1]), **street)
    face = (np.abs(z_hi - z_lo) > 0.04) & (pts[:, 2] > np.minimum(z_lo, z_hi) + 0.01) & (pts[:, 2] < np.maximum(z_lo, z_hi) - 0.01)
    if street.get("ramp", 0.0) == 0.0:
        cls = cls.copy()
        cls[face] = classes.CURB
    # Terrain noise is part of the surface (bisection saw the noiseless one): add it now.
    if "rng" not in street:
        zn, _ = street_height(pts[:, 0], pts[:, 1], rng=np.random.default_rng(seed + 1), **street)
        pts[:, 2] += (zn - zs)
    pts += rng.normal(0, noise, pts.shape)
    ground = np.ones(len(pts), bool)
    extra = []
    extra_cls = []
    # Walls beyond the sidewalks (non-ground).
    for sign, curb in ((1, street.get("left", 3.0)), (-1, street.get("right"))):
        if curb is None:
            continue
        y = sign * (curb + street.get("walk_width", 2.5) + 2.0)
        xw = rng.uniform(-30, 30, 3000)
        zw = rng.uniform(0.2, 4.0, 3000)
        extra.append(np.column_stack([xw, np.full(3000, y), zw]))
        extra_cls.append(np.full(3000, classes.BUILDING, np.uint8))
    # Cones the ground filter let through: counted as ground in the mask, CONE in the truth.
    for i in range(cones):
        cx, cy = rng.uniform(7, 15), rng.uniform(-2.0, 2.0)
        m = 60
        pc = np.column_stack([cx + rng.normal(0, 0.1, m), cy + rng.normal(0, 0.1, m), rng.uniform(0.0, 0.6, m)])
        extra.append(pc)
        extra_cls.append(np.full(m, classes.CONE, np.uint8))
    n_ground = len(pts)
    if extra:
        pts = np.vstack([pts] + extra)
        cls = np.concatenate([cls] + extra_cls)
        ground = np.concatenate([ground, np.zeros(len(pts) - n_ground, bool)])
        cone = cls == classes.CONE
        ground[cone] = True
        ring = np.concatenate([ring, np.zeros(len(pts) - n_ground, int)])
    cloud = Cloud(pts, intensity=rng.integers(0, 255, len(pts)).astype(np.uint16), ring=ring.astype(np.uint16))
    return cloud, cls, ground


def jittered_grid(x0, x1, y0, y1, step, seed=0):
    """Ground sample positions on a regular grid, each moved up to 30 % of a step: (x, y, rng)."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step), indexing="ij")
    x, y = x.ravel(), y.ravel()
    x = x + rng.uniform(-0.3, 0.3, x.size) * step
    y = y + rng.uniform(-0.3, 0.3, y.size) * step
    return x, y, rng


# ---------------------------------------------------------------------------------------------
# the lateral scan's kernel on one profile, with the split's default rules

from curbside.roads.strips import ScanSettings, scan_profile  # noqa: E402

#: The split's defaults (SplitParams) at 0.25 m strips, material rule off, along the main axis.
SCAN = ScanSettings(min_step=0.05, max_curb=0.40, rough_thr=0.025, theta=float(np.deg2rad(15.0)), persist=3,
                    window=8, max_slope=0.06, max_gap=4, ramp_strips=6, material_change=0.0, off_crown=False)


def scan_row(level, centers, valid=None, rough=None, angle=None, bright=None, inten=None, vegetation=None, **rules):
    """:func:`curbside.roads.strips.scan_profile` on one lateral profile: all strips valid, smooth, of
    angle 0, not bright, without intensity unless given; ``rules`` override :data:`SCAN`'s fields.
    Returns the kernel's tuple (labels, curb_k, road_ref, walk_level, raised_start, after_gap, end_kind,
    road_end, by_step, face_k)."""
    level = np.asarray(level, float)
    K = level.size

    def given(v, fill, dtype):
        return np.full(K, fill, dtype) if v is None else np.asarray(v, dtype)

    return scan_profile(given(valid, True, bool), level, given(rough, 0.0, float), given(angle, 0.0, float),
                        given(bright, False, bool), given(inten, np.nan, float), given(vegetation, False, bool),
                        np.asarray(centers, float), SCAN._replace(**rules), np.zeros(K, bool))


def label_points_of(d, h, strip_labels, curb, present, road_ref, walk_level, seg=None, side=None, frac=None,
                    p=None, **rules):
    """:func:`curbside.roads.split.label_ground_points` for points at lateral ``d`` (all inside the grid,
    on side 0 and in segment 0 unless ``side`` / ``seg`` say otherwise) and heights ``h``, with the
    per (side, segment) ``curb``, ``present``, ``road_ref`` and ``walk_level``; ``rules`` its keyword
    inputs (behind, cells, intensity, materials, kerb_lines, walk_points)."""
    from curbside.roads.params import SplitParams
    from curbside.roads.split import GridPoints, SegmentLines, label_ground_points

    p = SplitParams() if p is None else p
    d = np.asarray(d, float)
    n = d.size
    K = strip_labels.shape[-1]
    strip = np.minimum((np.abs(d) / p.strip_width).astype(np.int64), K - 1)
    points = GridPoints(np.abs(d), np.zeros(n, np.int64) if side is None else np.asarray(side, np.int64),
                        np.zeros(n, np.int64) if seg is None else np.asarray(seg, np.int64), strip, np.ones(n, bool),
                        None if frac is None else np.asarray(frac, float))
    return label_ground_points(points, np.asarray(h, float), strip_labels,
                               SegmentLines(curb, present, road_ref, walk_level), p, **rules)
