"""Small tiled data sets for the pipeline tests: a synthetic terrain with buildings cut into files."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside.cloud import Cloud

CRS = "EPSG:28992"
ORIGIN = (120_000.0, 485_000.0)


def terrain(n_per_m2: float = 2.0, size=(192.0, 128.0), seed: int = 0, origin=ORIGIN) -> Cloud:
    """Rolling terrain with flat-roofed buildings; ``gps_time`` numbers the points (a unique key)."""
    rng = np.random.default_rng(seed)
    n = int(n_per_m2 * size[0] * size[1])
    x, y = rng.uniform(0, size[0], n), rng.uniform(0, size[1], n)
    z = 0.02 * x + 1.5 * np.sin(y / 17.0) + rng.normal(0, 0.03, n)
    truth = np.full(n, 2, np.uint8)
    for _ in range(int(size[0] * size[1] / 1500)):
        cx, cy, w, h = rng.uniform(0, size[0]), rng.uniform(0, size[1]), rng.uniform(4, 12), rng.uniform(4, 12)
        inside = (np.abs(x - cx) < w / 2) & (np.abs(y - cy) < h / 2)
        z[inside] += rng.uniform(4, 9)
        truth[inside] = 6
    xyz = np.column_stack([x + origin[0], y + origin[1], z])
    cloud = Cloud(xyz, {"classification": np.zeros(n, np.uint8), "gps_time": np.arange(n, dtype=np.float64),
                        "truth_class": truth}, crs=CRS)
    cloud.meta["acquisition_date"] = "2024-05-01"
    return cloud


def write_sheets(cloud: Cloud, folder, sheet: float = 64.0, origin=ORIGIN, suffix=".laz") -> list:
    """Cut ``cloud`` into square sheets of ``sheet`` m (like AHN's), one file each."""
    folder.mkdir(parents=True, exist_ok=True)
    col = np.floor((cloud.xyz[:, 0] - origin[0]) / sheet).astype(int)
    row = np.floor((cloud.xyz[:, 1] - origin[1]) / sheet).astype(int)
    paths = []
    for c in np.unique(col):
        for r in np.unique(row):
            sel = (col == c) & (row == r)
            if sel.any():
                paths.append(curbside.write(cloud.subset(sel), folder / f"sheet_{c}_{r}{suffix}"))
    return paths


@pytest.fixture(scope="session")
def sheets(tmp_path_factory):
    """(folder of 3 x 2 LAZ sheets, the whole cloud as read back from them)."""
    folder = tmp_path_factory.mktemp("sheets")
    paths = write_sheets(terrain(), folder)
    whole = Cloud.concat([curbside.read(p) for p in paths])
    return folder, whole


def by_key(cloud: Cloud) -> np.ndarray:
    """Classification ordered by gps_time (the points' unique number)."""
    order = np.argsort(cloud["gps_time"], kind="stable")
    return cloud["classification"][order]
