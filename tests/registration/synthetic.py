"""A small synthetic phone walk with known drift, for the registration tests (no simulator run).

A gently undulating road 24 m x 6 m with painted dashes (white) and kerbs at both sides, walked in
four passes (boustrophedon, 1.5 m apart, 0.8 m/s); each frame sees the ground within 2.5 m of the
walker. The local frame drifts: observed = Rz(yaw(t)) true + d(t), smooth in t.
"""
from __future__ import annotations

import numpy as np

from curbside.cloud import Cloud

NATIONAL_OFFSET = np.array([121000.0, 487000.0, 1.5])
NATIONAL_YAW = 0.6


def _height(x, y):
    return 0.02 * np.sin(0.4 * x) + 0.01 * np.cos(0.9 * y) + np.where(np.abs(y - 3.0) > 3.0, 0.12, 0.0)


def _paint(x, y):
    """1 on the dashes (3 m long, 0.15 m wide, 9 m period, on lines y = 1.5 and 4.5, the second
    shifted by 1 m and a dash shorter so the layout has no symmetry), else 0."""
    first = (np.abs(y - 1.5) < 0.075) & (np.mod(x, 9.0) < 3.0)
    second = (np.abs(y - 4.5) < 0.075) & (np.mod(x - 1.0, 9.0) < 3.0) & (x < 16.0)
    return (first | second).astype(float)


def dash_corners() -> np.ndarray:
    """True local corners (K, 3) of the dashes inside the walked stretch."""
    out = []
    for yc, phase in ((1.5, 0.0), (4.5, 1.0)):
        for x0 in np.arange(phase, 22.0 if yc < 3 else 16.0, 9.0):
            for cx, cy in ((x0, yc - 0.075), (x0 + 3, yc - 0.075), (x0 + 3, yc + 0.075), (x0, yc + 0.075)):
                out.append((cx, cy, _height(cx, cy)))
    return np.array(out)


def to_national(xyz) -> np.ndarray:
    c, s = np.cos(NATIONAL_YAW), np.sin(NATIONAL_YAW)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return np.asarray(xyz) @ R.T + NATIONAL_OFFSET


def drift_at(t, z_max=0.3, xy_max=0.03, yaw_max=0.002, period=70.0):
    t = np.asarray(t, dtype=np.float64)
    u = t / period
    return (xy_max * np.sin(1.3 * u), xy_max * (1 - np.cos(0.9 * u)), z_max * np.sin(2.1 * u) * np.minimum(u * 3, 1),
            yaw_max * np.sin(1.7 * u))


def apply_drift(p, t, **kw):
    dx, dy, dz, yaw = drift_at(t, **kw)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([c * p[:, 0] - s * p[:, 1] + dx, s * p[:, 0] + c * p[:, 1] + dy, p[:, 2] + dz])


def walk(seed: int = 0, points_per_frame: int = 400, rate: float = 5.0, **drift):
    """(cloud with drifted local xyz, rgb, gps_time; true local xyz)."""
    rng = np.random.default_rng(seed)
    offsets = (0.75, 2.25, 3.75, 5.25)
    frames = []
    t = 0.0
    for k, y in enumerate(offsets):
        xs = np.arange(0.0, 24.0, 0.8 / rate)
        for x in (xs if k % 2 == 0 else xs[::-1]):
            frames.append((t, x, y))
            t += 1.0 / rate
        t += 3.0  # crossing to the next pass
    pts, times = [], []
    for t, x, y in frames:
        r = 2.5 * np.sqrt(rng.random(points_per_frame))
        a = rng.uniform(0, 2 * np.pi, points_per_frame)
        px, py = x + r * np.cos(a), y + r * np.sin(a)
        keep = (px > -1) & (px < 25) & (py > -1.0) & (py < 7.0)
        px, py = px[keep], py[keep]
        pts.append(np.column_stack([px, py, _height(px, py) + rng.normal(0, 0.003, len(px))]))
        times.append(np.full(len(px), t))
    true = np.concatenate(pts)
    t = np.concatenate(times)
    grey = np.where(_paint(true[:, 0], true[:, 1]) > 0, 60000, 16000)
    grey = np.where(np.abs(true[:, 1] - 3.0) > 3.0, 40000, grey)
    rgb = np.repeat(grey[:, None], 3, axis=1).astype(np.uint16)
    observed = apply_drift(true, t, **drift)
    return Cloud(observed, {"rgb": rgb, "gps_time": t}), true


def observed_corners(cloud, true, corners, best_pass: bool = False, **drift):
    """Corners in the drifted frame at the median time of the points near each (``best_pass``: of
    the pass with most points near it, as register_scan times a corner); ``drift`` as for walk."""
    from scipy.spatial import cKDTree

    tree = cKDTree(true[:, :2])
    t = cloud["gps_time"]
    out = []
    for c in corners:
        near = tree.query_ball_point(c[:2], 0.1)
        if len(near) < 3:
            continue
        tk = np.sort(t[near])
        if best_pass:
            tk = max(np.split(tk, np.flatnonzero(np.diff(tk) > 5.0) + 1), key=len)
        out.append(apply_drift(c[None], np.array([np.median(tk)]), **drift)[0])
    return np.array(out)
