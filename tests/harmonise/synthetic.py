"""Small synthetic scan + national tile in EPSG:7415 with known geometry (a flat street at z = 0.5)."""
from __future__ import annotations

import numpy as np

from curbside import Cloud

X0, Y0 = 121000.0, 487000.0
GPS_2023 = 1_362_000_000.0 - 1e9  # adjusted standard GPS time in March 2023


def scan_cloud(size: float = 3.0, spacing: float = 0.02, seed: int = 0, x0: float = X0 + 8, y0: float = Y0 + 8) -> Cloud:
    """A dense coloured patch (phone-like) on z = 0.5, in the national CRS, dated 2026-04-21."""
    rng = np.random.default_rng(seed)
    g = np.arange(0.0, size, spacing)
    xx, yy = np.meshgrid(g, g)
    n = xx.size
    xyz = np.column_stack([x0 + xx.ravel(), y0 + yy.ravel(), 0.5 + rng.normal(0, 0.002, n)])
    rgb = np.full((n, 3), 30000, np.uint16)
    return Cloud(xyz, {"rgb": rgb, "gps_time": np.linspace(0, 60, n), "classification": np.full(n, 11, np.uint8)},
                 crs="EPSG:7415", meta={"acquisition_date": "2026-04-21"})


def national_cloud(size: float = 20.0, density: float = 12.0, seed: int = 1, date: str | None = "2023-03-14") -> Cloud:
    """AHN-like points on z = 0.5 (+- 2 cm) over a size x size m tile: ground class, intensity, standard GPS time."""
    rng = np.random.default_rng(seed)
    n = int(size * size * density)
    xyz = np.column_stack([X0 + rng.uniform(0, size, n), Y0 + rng.uniform(0, size, n), 0.5 + rng.normal(0, 0.02, n)])
    meta = {"gps_time_type": "standard"}
    if date:
        meta["acquisition_date"] = date
    return Cloud(xyz, {"intensity": rng.integers(100, 5000, n).astype(np.uint16), "classification": np.full(n, 2, np.uint8),
                       "gps_time": GPS_2023 + np.sort(rng.uniform(0, 100, n)),
                       "number_of_returns": np.where(rng.random(n) < 0.1, 2, 1).astype(np.uint8),
                       "return_number": np.ones(n, np.uint8)}, crs="EPSG:7415", meta=meta)
