"""Known geometry for the ground tests: planes, slopes and boxes with exact truth."""
from __future__ import annotations

import numpy as np


def plane_with_boxes(seed: int = 0, size: float = 40.0, spacing: float = 0.5, slope: float = 0.0,
                     boxes=((10.0, 10.0, 3.0, 2.0), (28.0, 25.0, 4.0, 6.0), (20.0, 32.0, 1.5, 1.2))):
    """A regular grid of ground points (z = slope * x + noise) with box objects standing on it
    (``(cx, cy, half_width, height)``: roof and four walls sampled).  Returns xyz, is_ground."""
    rng = np.random.default_rng(seed)
    g = np.arange(0.0, size, spacing)
    gx, gy = np.meshgrid(g, g)
    gx = gx.ravel() + rng.uniform(-0.1, 0.1, gx.size)
    gy = gy.ravel() + rng.uniform(-0.1, 0.1, gy.size)
    gz = slope * gx + rng.normal(0.0, 0.02, gx.size)
    parts = [np.column_stack([gx, gy, gz])]
    truth = [np.ones(gx.size, dtype=bool)]
    under_box = np.zeros(gx.size, dtype=bool)
    for cx, cy, half, height in boxes:
        base = slope * cx
        under_box |= (np.abs(gx - cx) < half) & (np.abs(gy - cy) < half)
        r = np.arange(-half, half + 1e-9, spacing)
        rx, ry = np.meshgrid(r, r)
        roof = np.column_stack([cx + rx.ravel(), cy + ry.ravel(), np.full(rx.size, base + height)])
        hz = np.arange(spacing, height, spacing)
        walls = []
        for t in r:
            for zz in hz:
                walls += [(cx + t, cy - half, base + zz), (cx + t, cy + half, base + zz),
                          (cx - half, cy + t, base + zz), (cx + half, cy + t, base + zz)]
        obj = np.vstack([roof, np.array(walls)]) if walls else roof
        parts.append(obj)
        truth.append(np.zeros(len(obj), dtype=bool))
    # The ground under a box is not seen from above: drop it.
    parts[0] = parts[0][~under_box]
    truth[0] = truth[0][~under_box]
    return np.vstack(parts), np.concatenate(truth)
