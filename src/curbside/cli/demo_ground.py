"""``curbside demo`` step "ground": CSF on a street frame, written as LAZ + DTM + a plot.

Uses a frame of ``curbside.simulate`` when that package offers one; otherwise a synthetic
VLP-16-like street frame built here (:func:`synthetic_street_frame`), which the ground tests
and ``benchmarks/ground_bench.py`` also use because its ground truth is exact.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..classes import GROUND_FAMILY

# VLP-16: 16 lasers from -15 to +15 degrees, 2 degrees apart; 0.2 degree azimuth steps at 10 Hz.
VLP16_ELEVATIONS_DEG = np.arange(-15.0, 16.0, 2.0)
ROAD_HALF_WIDTH = 3.5
CURB_HEIGHT = 0.15
FACADE_OFFSET = 7.5


def _ray_box(origin, dirs, lo, hi):
    """Entry distance of rays into an axis-aligned box (inf where missed), slab method."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / dirs
        t2 = (hi - origin) / dirs
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= tmin) & (tmin > 0)
    return np.where(hit, tmin, np.inf)


def synthetic_street_frame(seed: int = 0, azimuth_step_deg: float = 0.2, sensor_height: float = 1.5,
                           grade: float = 0.02, max_range: float = 100.0):
    """A VLP-16-like frame (16 rings x 1800 azimuths, about 29k points) of a street: a road of
    ``2 * ROAD_HALF_WIDTH`` m rising at ``grade``, curbs of ``CURB_HEIGHT``, sidewalks, facades
    ``FACADE_OFFSET`` m out, parked cars and poles; ground = road, curb face and sidewalk hits.

    Parameters
    ----------
    seed : int
        Seeds the placement of cars and poles and the range noise.
    azimuth_step_deg : float
        Angle between two firings of a ring, degrees (0.2: 1800 a turn).
    sensor_height : float
        The sensor's height above the road at the origin, m.
    grade : float
        The road's rise per metre along x.
    max_range : float
        Returns farther than this are dropped, m.

    Returns
    -------
    (array (N, 3), array (N,) of bool, array (N,) of int)
        ``(xyz, is_ground, ring)``.
    """
    rng = np.random.default_rng(seed)
    az = np.radians(np.arange(0.0, 360.0, azimuth_step_deg))
    el = np.radians(VLP16_ELEVATIONS_DEG)
    azg, elg = np.meshgrid(az, el)
    ring = np.repeat(np.arange(16, dtype=np.uint16)[:, None], az.size, axis=1).ravel()
    dirs = np.column_stack([(np.cos(elg) * np.cos(azg)).ravel(), (np.cos(elg) * np.sin(azg)).ravel(),
                            np.sin(elg).ravel()])
    origin = np.array([0.0, 0.0, sensor_height])
    n = len(dirs)
    best = np.full(n, np.inf)
    ground = np.zeros(n, dtype=bool)
    # Road plane z = grade * x, sidewalk plane 0.15 m higher beyond the curbs; the curb face between.
    with np.errstate(divide="ignore", invalid="ignore"):
        t_road = (origin[2]) / (grade * dirs[:, 0] - dirs[:, 2])
        t_walk = (origin[2] - CURB_HEIGHT) / (grade * dirs[:, 0] - dirs[:, 2])
        t_curb = (np.sign(dirs[:, 1]) * ROAD_HALF_WIDTH) / dirs[:, 1]
    y_road = dirs[:, 1] * t_road
    y_walk = dirs[:, 1] * t_walk
    t_ground = np.where((t_road > 0) & (np.abs(y_road) <= ROAD_HALF_WIDTH), t_road,
                        np.where((t_walk > 0) & (np.abs(y_walk) > ROAD_HALF_WIDTH), t_walk,
                                 np.where(t_road > 0, t_curb, np.inf)))
    t_ground = np.where(np.isfinite(t_ground) & (t_ground > 0), t_ground, np.inf)
    better = t_ground < best
    best[better] = t_ground[better]
    ground[better] = True
    # Facades on both sides, 12 m high, and objects: parked cars, poles, a pedestrian.
    boxes = [((-200.0, FACADE_OFFSET, -5.0), (200.0, FACADE_OFFSET + 1.0, 12.0)),
             ((-200.0, -FACADE_OFFSET - 1.0, -5.0), (200.0, -FACADE_OFFSET, 12.0))]
    for x in rng.uniform(-40, 40, size=6):
        side = rng.choice([-1.0, 1.0])
        yc = side * (ROAD_HALF_WIDTH - 1.2)
        boxes.append(((x - 2.2, yc - 0.9, grade * x), (x + 2.2, yc + 0.9, grade * x + 1.5)))
    for x in rng.uniform(-45, 45, size=5):
        yc = rng.choice([-1.0, 1.0]) * (ROAD_HALF_WIDTH + 0.6)
        boxes.append(((x - 0.1, yc - 0.1, grade * x), (x + 0.1, yc + 0.1, grade * x + 5.0)))
    x = rng.uniform(5, 20)
    boxes.append(((x - 0.25, 4.5, grade * x + CURB_HEIGHT), (x + 0.25, 4.9, grade * x + CURB_HEIGHT + 1.75)))
    for lo, hi in boxes:
        t = _ray_box(origin, dirs, np.array(lo), np.array(hi))
        better = t < best
        best[better] = t[better]
        ground[better] = False
    keep = best < max_range
    ranges = best[keep] + rng.normal(0.0, 0.02, size=n)[keep]
    xyz = origin + dirs[keep] * ranges[:, None]
    return xyz, ground[keep], ring[keep]


def synthetic_terrain(seed: int = 0, size: float = 60.0, density: float = 4.0):
    """An airborne-like tile of ``size`` x ``size`` m at ``density`` points/m^2: rolling terrain
    (a few m of relief), flat-roofed buildings and tree crowns (about one building per 1800 m^2
    and one tree per 450 m^2).  Returns ``(xyz, is_ground)``."""
    rng = np.random.default_rng(seed)
    n = int(size * size * density)
    x, y = rng.uniform(0, size, n), rng.uniform(0, size, n)

    def terrain(x, y):
        return 2.0 * np.sin(x / 15.0) + 1.5 * np.cos(y / 11.0) + 0.03 * x

    z = terrain(x, y) + rng.normal(0, 0.03, n)
    ground = np.ones(n, dtype=bool)
    buildings = [(15.0, 15.0, 6.0, 8.0), (42.0, 38.0, 8.0, 12.0)]
    n_buildings = int(size * size / 1800.0)
    for _ in range(max(n_buildings - 2, 0)):
        buildings.append((*rng.uniform(10, size - 10, 2), rng.uniform(4, 12), rng.uniform(4, 20)))
    for cx, cy, half, h in buildings:
        inside = (np.abs(x - cx) < half) & (np.abs(y - cy) < half)
        z[inside] = terrain(cx, cy) + h + rng.normal(0, 0.03, inside.sum())
        ground[inside] = False
    for _ in range(max(int(size * size / 450.0), 8)):
        cx, cy = rng.uniform(5, size - 5, 2)
        radius = rng.uniform(1.5, 4.0)
        near = np.flatnonzero((np.abs(x - cx) < radius) & (np.abs(y - cy) < radius))
        near = near[(np.hypot(x[near] - cx, y[near] - cy) < radius) & ground[near]]
        canopy = near[rng.random(near.size) < 0.7]  # 30 % of the pulses reach the ground
        z[canopy] = terrain(x[canopy], y[canopy]) + rng.uniform(3.0, 9.0, canopy.size)
        ground[canopy] = False
    return np.column_stack([x, y, z]), ground


#: Truth classes that are terrain for a ground filter (ground, road, sidewalk, curb, marking).
GROUND_TRUTH_CLASSES = GROUND_FAMILY


def simulated_frame(seed: int):
    """Frame 1 of a simulated VLP-16 bicycle ride (``curbside.simulate``): (cloud, is_ground, source)
    with the truth classes removed from the cloud; None when the simulator is not available."""
    try:
        from curbside.simulate.ride import simulate_ride
        from curbside.simulate.scene import generate_street
    except ImportError:
        return None
    frame = simulate_ride(generate_street(seed), seed, n_frames=2).frames[1]
    truth = np.isin(frame["classification"], GROUND_TRUTH_CLASSES)
    from curbside.cloud import Cloud

    cloud = Cloud(frame.xyz, {k: v for k, v in frame.columns.items() if k not in ("classification", "instance")},
                  crs=frame.crs, meta=frame.meta)
    return cloud, truth, "simulated VLP-16 bicycle frame (curbside.simulate)"


def run_demo(out_dir: Path, seed: int, frame=None) -> list[str]:
    """The demo's ground filters step, from ``seed``: writes its products under ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Where the LAZ, the DTM and the evaluation go.
    seed : int
        Seeds the frame.
    frame : (Cloud, bool array, str), optional
        The frame, its ground truth and its source in words, in place of the simulated one
        (:func:`simulated_frame`; the tests give the synthetic frame, which needs no simulator).

    Returns
    -------
    list of str
        The lines the step reports.
    """
    import curbside
    from curbside.cloud import Cloud
    from curbside.evaluation.ground import ground_errors, plot_errors, write_json
    from curbside.ground import STREET_FRAME_PARAMS, apply_ground, classify_ground

    out_dir = Path(out_dir)
    frame = frame or simulated_frame(seed)
    if frame is None:
        xyz, truth, ring = synthetic_street_frame(seed)
        frame = Cloud(xyz, ring=ring), truth, "synthetic VLP-16 street frame"
    cloud, truth, source = frame
    params = STREET_FRAME_PARAMS["csf"]
    classify_ground(cloud, "csf", params)  # compile (cached on disk after the first run)
    t0 = time.perf_counter()
    result = classify_ground(cloud, "csf", params)
    elapsed = time.perf_counter() - t0
    curbside.write(apply_ground(cloud, result), out_dir / "ground.laz")
    result.surface.write(out_dir / "ground_dtm.asc")
    errors = ground_errors(result.mask, truth)
    write_json(errors, out_dir / "ground_eval.json")
    plot_errors({"CSF": errors}, out_dir / "ground_eval.png", title=f"CSF on a {source.split(' (')[0]}")
    ny, nx = result.surface.shape
    return [
        f"{source}: {len(cloud)} points; CSF {1000 * elapsed:.1f} ms, {result.n_ground} ground "
        f"({100 * result.ground_fraction:.0f} %), cloth {nx} x {ny} at {params.cloth_resolution:g} m",
        f"errors vs truth (ISPRS convention): total {errors['total_error']:.2f} %, "
        f"type I {errors['type_i_error']:.2f} %, type II {errors['type_ii_error']:.2f} %",
        f"wrote {out_dir / 'ground.laz'}, the cloth DTM {out_dir / 'ground_dtm.asc'}, ground_eval.json/.png",
    ]
