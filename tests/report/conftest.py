"""A small run folder with one product of each kind, made once per session."""
from __future__ import annotations

import json

import numpy as np
import pytest

ORIGIN = np.array([121_200.0, 486_900.0])  # Amersfoort / RD New metres


def _street_cloud(seed: int = 0):
    """A 40 x 20 m road (class 11) with a 10 m building block (class 6) beside it, in EPSG:28992."""
    from curbside.cloud import Cloud

    rng = np.random.default_rng(seed)
    road = np.c_[rng.uniform(0, 40, 3000), rng.uniform(0, 8, 3000), rng.normal(0, 0.02, 3000)]
    block = np.c_[rng.uniform(5, 15, 3000), rng.uniform(12, 20, 3000), rng.uniform(0, 10, 3000)]
    xyz = np.vstack([road, block]) + np.r_[ORIGIN, 0.0]
    codes = np.r_[np.full(3000, 11), np.full(3000, 6)].astype(np.uint8)
    intensity = rng.integers(100, 4000, len(xyz)).astype(np.uint16)
    return Cloud(xyz, classification=codes, intensity=intensity, crs="EPSG:28992")


def _geojson(features, epsg=None, **extra) -> dict:
    doc = {"type": "FeatureCollection", "features": features, **extra}
    if epsg:
        doc["crs"] = {"type": "name", "properties": {"name": f"urn:ogc:def:crs:EPSG::{epsg}"}}
    return doc


def line(xy, **props) -> dict:
    return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [list(map(float, p)) for p in xy]},
            "properties": props}


@pytest.fixture(scope="session")
def run_folder(tmp_path_factory):
    """OUT/: scan.laz, curbs.geojson (EPSG:28992), objects.geojson (sensor frame, no CRS, near 0,0),
    metrics.json, tracks.csv, plot.png, 5 frame clouds under frames_out/."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from curbside.io import write

    out = tmp_path_factory.mktemp("run")
    write(_street_cloud(), out / "scan.laz")
    curb = [ORIGIN + [x, 8.0] for x in (0.0, 20.0, 40.0)]
    (out / "curbs.geojson").write_text(json.dumps(_geojson([line(curb, side="left")], 28992)), encoding="utf-8")
    box = [[1, 1], [3, 1], [3, 2], [1, 2], [1, 1]]
    objects = [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [box]},
                "properties": {"class": "vehicle", "frame": "sensor"}}]
    (out / "objects.geojson").write_text(json.dumps(_geojson(objects)), encoding="utf-8")
    (out / "metrics.json").write_text(json.dumps({"road": {"precision": 0.968, "recall": 0.988}, "frames": 150}),
                                      encoding="utf-8")
    (out / "tracks.csv").write_text("track_id,frame,x,y\n1,0,1.0,2.0\n1,1,1.5,2.1\n", encoding="utf-8")
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1], [0, 1])
    fig.savefig(out / "plot.png")
    plt.close(fig)
    frames = out / "frames_out"
    frames.mkdir()
    small = _street_cloud(1).subset(slice(0, 50))
    for k in range(5):
        write(small, frames / f"{k:06d}.laz")
    return out
