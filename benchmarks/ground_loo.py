"""Leave-one-out choice of the airborne ground filter's settings on the ISPRS samples.

The five ISPRS filter-test samples in ../shared/data/isprs (samp11, 21, 31, 51, 61; Sithole &
Vosselman 2004) are each scored with the SMRF settings that give the lowest mean total error on
the other four.  Three protocols: the slope alone (cell 1 m, window 18 m, threshold 0.5 m, scalar
1.25: the paper's values), all five settings on a grid, and the slope alone with curbside's plane
refinement (``refine_neighbours=12``, the airborne preset; its threshold and scalar are SMRF's),
and the slope together with the refinement (off or 12, 16, 24 neighbours) chosen in each fold.  The script prints the settings
chosen per fold, the held-out total error per sample and the mean, then the same samples
through ``curbside ground`` with its defaults (``--method auto``), whose airborne slope was
chosen on all five samples (so that last figure is not held out).

It ends with the check of the other branch of ``--method auto``: the street-frame CSF against
the paper's CSF and the airborne SMRF on one real HDL-64 scan of each SemanticKITTI sequence in
../shared/data (frames 000000; nothing was tuned on them: the street-frame settings come from
simulated VLP-16 frames).

    python benchmarks/ground_loo.py [--quick] [--cache /work/data/NAME/ground_loo.npz]
    python benchmarks/ground_loo.py --segments [--cache FILE.npz]   (the shipped airborne protocol)
    python benchmarks/ground_loo.py --variants        (also runs --low-outliers)
    python benchmarks/ground_loo.py --low-outliers
    python benchmarks/ground_loo.py --tiled [--cache FILE.npz]   (the airborne default through the tile engine)
    python benchmarks/ground_loo.py --steepness [--cache FILE.npz]  (the shipped airborne protocol)

``--steepness`` scores the shipped airborne SMRF: its slope is a factor of the sample's measured
terrain steepness (curbside.ground.smrf.terrain_steepness), with the terrain-segment test; the
factor, terrain slope, gradient, link and edge are all chosen per fold, over SEGMENT_GRID's link and
edge (2, 2.5, 3 spacings, chosen apart) and then with link = edge over 2-6 spacings (the shipped
protocol: every fold's choice inside the grid); the setting best on all five is scored on the AHN
tile, which no fold sees.

``--segments`` scores SMRF's terrain-segment test (curbside.ground.segments, on in the airborne
preset) against the slope alone, both with the plane refinement, in one run: the slope, terrain
slope and segment gradient chosen per fold with link and edge at their defaults (the shipped
protocol), the same with the AHN tile in ../shared/data/ahn (its producer's class 2 as truth,
never scored) added to every fold's choice, and with link and edge chosen per fold too; then
the fold means with link and edge fixed at each grid value, and the shipped and the previous
airborne settings on the five samples (in-sample: set on all five).

``--tiled`` runs the airborne default through the tile engine: each held-out sample through
``curbside ground --preset airborne ... --tile 256`` with the settings the ``--steepness`` protocol
chose on the other four (its tables: give the same ``--cache``), then ``curbside ground --tile
256`` with its defaults (in-sample); each tiled result is compared point for point with the
untiled run of the same settings.  ``--block-shift M`` moves the segment test's blocks M m west
and south of each sample's corner (how much the figures depend on where the block lines fall).

``--low-outliers`` scores SMRF's low-outlier depth chosen per fold with the slope.
``--variants`` scores the steps tried on top of the airborne SMRF for issue 14 (plane and step
growth, a local slope threshold, a single-step drop test, line openings, the cell size, SMRF
combined with CSF), each with its settings chosen per fold; none lowered the held-out mean, so
none is shipped.

The per-sample error tables are kept in the cache file, so a rerun only re-prints.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import time
from pathlib import Path

import numpy as np

import curbside
from curbside.evaluation.ground import ground_errors
from curbside.ground import SMRFParams, classify_ground
from curbside.ground.smrf import minimum_surface, opening_slopes, provisional_dtm

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
SAMPLES = ("samp11", "samp21", "samp31", "samp51", "samp61")
GRID = {
    "cell": (0.5, 1.0, 1.5, 2.0),
    "window": (6.0, 10.0, 14.0, 18.0, 24.0, 30.0),
    "slope": (0.025, 0.0375, 0.05, 0.075, 0.1, 0.125, 0.15, 0.2, 0.25, 0.3, 0.4),
    "threshold": (0.2, 0.3, 0.4, 0.5, 0.65, 0.8, 1.0),
    "scalar": (0.0, 0.5, 1.0, 1.25, 1.75, 2.5),
}
QUICK = dict(GRID, cell=(1.0,), window=(10.0, 18.0), threshold=(0.3, 0.5, 0.8), scalar=(0.5, 1.25, 2.5))
#: the slope-only protocol: the paper's cell, window, threshold and scalar
PAPER = {"cell": 1.0, "window": 18.0, "threshold": 0.5, "scalar": 1.25}


def sample_errors(xyz: np.ndarray, truth: np.ndarray, grid: dict) -> np.ndarray:
    """Total error (%) of SMRF for every combination of ``grid``, in itertools.product order.

    Parameters
    ----------
    xyz : (n, 3) array
        One sample's points.
    truth : (n,) bool array
        Its ground points.
    grid : dict
        Setting name -> values (cell, window, slope, threshold, scalar).

    Returns
    -------
    array
        Total error %, one axis per setting of ``grid``.
    """
    shape = tuple(len(v) for v in grid.values())
    out = np.full(shape, np.nan)
    for ci, cell in enumerate(grid["cell"]):
        base = SMRFParams(cell=cell, window=max(grid["window"]))
        surface, known, lo = minimum_surface(xyz, base)
        need = opening_slopes(surface, cell, max(grid["window"]))
        for wi, window in enumerate(grid["window"]):
            level = need[min(int(np.ceil(window / cell)), len(need)) - 1]
            for si, slope in enumerate(grid["slope"]):
                dtm, slope_grid = provisional_dtm(surface, known, ~known | (level > slope), lo, cell)
                # sampled once per surface: the thresholds only compare against these
                offset = np.abs(xyz[:, 2] - dtm.sample(xyz[:, 0], xyz[:, 1]))
                local_slope = slope_grid.sample(xyz[:, 0], xyz[:, 1])
                for (ti, threshold), (ki, scalar) in itertools.product(enumerate(grid["threshold"]),
                                                                      enumerate(grid["scalar"])):
                    mask = offset <= threshold + scalar * local_slope
                    out[ci, wi, si, ti, ki] = 100.0 * np.count_nonzero(mask != truth) / len(truth)
    return out


def settings(grid: dict, flat_index: int) -> dict:
    """The settings at one flat index of the table over ``grid``.

    Parameters
    ----------
    grid : dict
        Setting name -> values.
    flat_index : int
        An index into the raveled table over ``grid``.

    Returns
    -------
    dict
        Setting name -> value at that index.
    """
    idx = np.unravel_index(flat_index, tuple(len(v) for v in grid.values()))
    return {name: values[i] for (name, values), i in zip(grid.items(), idx)}


def leave_one_out(tables: dict[str, np.ndarray], grid: dict):
    """Per held-out sample: the settings with the lowest mean error on the others, and its error there.

    Parameters
    ----------
    tables : dict
        Sample name -> total error % over ``grid`` (same shape for all).
    grid : dict
        Setting name -> values.

    Returns
    -------
    dict
        Held-out sample -> (settings chosen, its total error there, the mean error on the others).
    """
    rows = {}
    for held in tables:
        others = np.mean([t for name, t in tables.items() if name != held], axis=0)
        best = int(np.nanargmin(others))
        rows[held] = (settings(grid, best), float(tables[held].ravel()[best]), float(others.ravel()[best]))
    return rows


def refined_slope_errors(cloud, slopes, neighbours: int = 12) -> np.ndarray:
    """Total error (%) of the airborne SMRF (plane refinement with ``neighbours``, the terrain-segment
    test off) for each slope: the shipped code path before the segment test.

    Parameters
    ----------
    cloud : Cloud
        One sample (class 2 = ground).
    slopes : sequence of float
        SMRF slopes to try.
    neighbours : int
        Plane refinement neighbours.

    Returns
    -------
    (len(slopes),) array
        Total error % per slope.
    """
    from curbside.ground import AIRBORNE_PARAMS

    truth = cloud["classification"] == 2
    out = []
    for slope in slopes:
        params = dataclasses.replace(AIRBORNE_PARAMS["smrf"], slope=slope, slope_steepness=0.0,
                                     refine_neighbours=neighbours, terrain_slope=0.0)
        mask = classify_ground(cloud, "smrf", params).mask
        out.append(100.0 * np.count_nonzero(mask != truth) / len(truth))
    return np.asarray(out)


def slope_only(grid: dict, tables: dict):
    """The grid and tables restricted to the paper's cell, window, threshold and scalar.

    Parameters
    ----------
    grid : dict
        The full grid.
    tables : dict
        Sample name -> total error % over ``grid``.

    Returns
    -------
    (dict, dict)
        ``{"slope": ...}`` and the tables over the slope alone (empty where the grid lacks the
        paper's values).
    """
    if not all(PAPER[k] in grid[k] for k in PAPER):
        return {"slope": grid["slope"]}, {n: t.reshape(-1)[:0] for n, t in tables.items()}
    index = tuple(grid[k].index(PAPER[k]) if k in PAPER else slice(None) for k in grid)
    return {"slope": grid["slope"]}, {n: t[index] for n, t in tables.items()}


def parse_options():
    """The command line's options.

    Returns
    -------
    argparse.Namespace
        The parsed options.
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a small grid (a minute)")
    ap.add_argument("--cache", type=Path, default=None, help="npz file keeping the per-sample tables")
    ap.add_argument("--variants", action="store_true",
                    help="only the variants tried for issue 14, each scored leave-one-out (about 10 minutes)")
    ap.add_argument("--low-outliers", action="store_true",
                    help="only SMRF's low-outlier depth with the slope, scored leave-one-out (a few minutes)")
    ap.add_argument("--segments", action="store_true",
                    help="only SMRF's terrain-segment test against the slope alone, each scored leave-one-out "
                         "(about 10 minutes; --cache keeps its tables)")
    ap.add_argument("--tiled", action="store_true",
                    help="only the airborne default through the tile engine, scored leave-one-out with the "
                         "--steepness protocol's choices (its --cache), each run compared with its untiled run")
    ap.add_argument("--steepness", action="store_true",
                    help="only SMRF's slope as a factor of the measured terrain steepness, with the terrain-segment "
                         "test, every setting chosen per fold (about 10 minutes; --cache keeps its tables)")
    ap.add_argument("--tile", type=float, default=256.0, help="--tiled: the tile size, m (default 256)")
    ap.add_argument("--block-shift", type=float, default=0.0, metavar="M",
                    help="--steepness/--segments: the segment test's blocks start M m west and south of each sample's "
                         "corner, not at it (how much the figure depends on where block lines fall)")
    return ap.parse_args()


def main() -> int:
    """Parse the options and print the chosen protocol's tables.

    Returns
    -------
    int
        The exit status (0).
    """
    global BLOCK_SHIFT, BOUNDS_KEY
    args = parse_options()
    if args.block_shift:
        BLOCK_SHIFT, BOUNDS_KEY = args.block_shift, f"{BOUNDS_KEY}_s{args.block_shift:g}"
    grid = QUICK if args.quick else GRID
    clouds = {s: curbside.read(SHARED / "isprs" / f"{s}-utm.laz") for s in SAMPLES}
    if args.tiled:
        print_tiled(clouds, args.tile, args.cache)
        return 0
    if args.segments:
        print_segments(clouds, args.cache)
        return 0
    if args.steepness:
        print_steepness(clouds, args.cache)
        return 0
    if args.variants:
        print_variants(clouds)
    if args.variants or args.low_outliers:
        print_low_outlier_depths(clouds)
        print_point_low_outliers(clouds)
        return 0
    cached = np.load(args.cache) if args.cache and args.cache.exists() else {}
    tables = {}
    for name, cloud in clouds.items():
        key = name + ("_quick" if args.quick else "")
        if key in cached and cached[key].shape == tuple(len(v) for v in grid.values()):
            tables[name] = cached[key]
            continue
        t0 = time.perf_counter()
        tables[name] = sample_errors(cloud.xyz, cloud["classification"] == 2, grid)
        print(f"{name}: {tables[name].size} settings in {time.perf_counter() - t0:.0f} s", flush=True)
    if args.cache:
        keep = {k: cached[k] for k in cached} if cached else {}
        keep.update({n + ("_quick" if args.quick else ""): t for n, t in tables.items()})
        np.savez(args.cache, **keep)

    slope_grid, slope_tables = slope_only(grid, tables)
    refined = {name: refined_slope_errors(cloud, grid["slope"]) for name, cloud in clouds.items()}
    # the refinement itself as a choice made in each fold: off, or 12, 16, 24 neighbours
    options = (0, 12, 16, 24)
    joint_grid = {"refine_neighbours": options, "slope": grid["slope"]}
    joint = {name: np.stack([slope_tables[name] if k == 0 else refined[name] if k == 12
                             else refined_slope_errors(cloud, grid["slope"], k) for k in options])
             for name, cloud in clouds.items()}
    for title, g, t in (("the slope alone (cell 1, window 18, threshold 0.5, scalar 1.25)", slope_grid, slope_tables),
                        ("all five settings on the grid", grid, tables),
                        ("the slope alone, with the plane refinement (12 neighbours, the shipped setting)",
                         slope_grid, refined),
                        ("the slope and the refinement (off, 12, 16, 24 neighbours)", joint_grid, joint)):
        print(f"\nSMRF, leave one sample out, {title}: settings chosen on the other four")
        print(f"{'held out':9s} {'total error %':>13s} {'(others)':>9s}  settings")
        rows = leave_one_out(t, g)
        for name, (chosen, held, others) in rows.items():
            print(f"{name:9s} {held:13.2f} {others:9.2f}  " + ", ".join(f"{k} {v:g}" for k, v in chosen.items()))
        print(f"{'mean':9s} {np.mean([r[1] for r in rows.values()]):13.2f}")
        allmean = np.mean(list(t.values()), axis=0)
        best = int(np.nanargmin(allmean))
        print("chosen on all five: " + ", ".join(f"{k} {v:g}" for k, v in settings(g, best).items())
              + f" -> mean {allmean.ravel()[best]:.2f} % (in-sample)")

    print("\ncurbside ground defaults (--method auto) on the same samples (in-sample: set on all five):")
    from curbside.datakind import describe
    from curbside.ground import choose_method

    errors = []
    for name, cloud in clouds.items():
        kind = describe(cloud)
        method, params, why = choose_method(kind)
        e = ground_errors(classify_ground(cloud, method, params).mask, cloud["classification"])
        errors.append(e["total_error"])
        print(f"{name:9s} {e['total_error']:6.2f} % (type I {e['type_i_error']:.2f}, II {e['type_ii_error']:.2f})  "
              f"{kind.kind} -> {method}")
    print(f"{'mean':9s} {np.mean(errors):6.2f} %")
    street_frames()
    return 0


def street_frames() -> None:
    """Total error of three filters on frame 000000 of each SemanticKITTI sequence (ground: road,
    parking, sidewalk, other-ground, lane marking, terrain)."""
    from curbside.ground import AIRBORNE_PARAMS, STREET_FRAME_PARAMS, CSFParams
    from curbside.objects.dataset import read_semantickitti

    folder = SHARED / "semantickitti" / "sequences"
    scans = sorted(folder.glob("*/velodyne/000000.bin"))
    if not scans:
        print(f"\nno SemanticKITTI scans under {folder}: street-frame check skipped")
        return
    filters = {"street-frame CSF (auto)": ("csf", STREET_FRAME_PARAMS["csf"]), "paper CSF": ("csf", CSFParams()),
               "airborne SMRF": ("smrf", AIRBORNE_PARAMS["smrf"])}
    print("\nframes from a sensor at the origin, total error % on frame 000000 of sequences "
          + ", ".join(p.parent.parent.name for p in scans))
    for name, (method, params) in filters.items():
        errors = []
        for scan in scans:
            xyz, semantic, _ = read_semantickitti(scan)
            truth = np.isin(semantic, (40, 44, 48, 49, 60, 72))
            errors.append(ground_errors(classify_ground(xyz, method, params).mask, truth)["total_error"])
        print(f"{name:24s} " + " ".join(f"{e:6.2f}" for e in errors) + f"   mean {np.mean(errors):6.2f}")


# --- variants tried for issue 14 (none lowered the leave-one-out mean; none is shipped) --------------
# Each variant adds one step to the airborne SMRF (plane refinement on) and its settings are chosen
# per fold together with the slope; ``--variants`` prints each one's leave-one-out mean.
V_SLOPES = (0.05, 0.075, 0.1, 0.125, 0.15, 0.2, 0.25, 0.3)


def _plane_offsets(xyz, mask, query, k):
    """Height of each ``query`` point above the plane of its ``k`` nearest ``mask`` points in plan,
    that plane's slope, and the distance to the nearest of them."""
    from scipy.spatial import cKDTree

    ground = xyz[mask]
    dist, idx = cKDTree(ground[:, :2]).query(xyz[query, :2], k=k)
    q, nb = xyz[query], ground[idx]
    dx, dy = nb[:, :, 0] - q[:, None, 0], nb[:, :, 1] - q[:, None, 1]
    design = np.stack([np.ones_like(dx), dx, dy], axis=2)
    normal = np.einsum("nki,nkj->nij", design, design) + 1e-9 * np.eye(3)
    coef = np.linalg.solve(normal, np.einsum("nki,nk->ni", design, nb[:, :, 2])[..., None])[..., 0]
    return q[:, 2] - coef[:, 0], np.hypot(coef[:, 1], coef[:, 2]), dist[:, 0]


def plane_growth(xyz, mask, k, threshold, scalar, max_gap=2.0, passes=10):
    """PTD-like densification: a non-ground point within ``threshold + scalar * slope`` of the plane
    of its ``k`` nearest ground points (the nearest within ``max_gap`` m) becomes ground; repeated.

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    mask : (n,) bool array
        The ground to grow from.
    k : int
        Plane points.
    threshold, scalar : float
        Allowed height above the plane, m, and its growth per unit of plane slope.
    max_gap : float
        Largest plan distance to the nearest ground point, m.
    passes : int
        Most repetitions.

    Returns
    -------
    (n,) bool array
        The grown ground.
    """
    out = mask.copy()
    for _ in range(passes):
        cand = np.flatnonzero(~out)
        if not len(cand):
            break
        height, slope, gap = _plane_offsets(xyz, out, cand, k)
        accept = (np.abs(height) <= threshold + scalar * slope) & (gap <= max_gap)
        if not accept.any():
            break
        out[cand[accept]] = True
    return out


def step_growth(xyz, mask, rise, tolerance, radius=3.0, k=8, passes=30):
    """Slope-limited connectivity: a non-ground point whose height differs from a ground point
    within ``radius`` m by at most ``tolerance + rise * distance`` becomes ground; repeated.

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    mask : (n,) bool array
        The ground to grow from.
    rise : float
        Allowed height difference per metre of distance.
    tolerance : float
        Allowed height difference at distance 0, m.
    radius : float
        Search radius, m.
    k : int
        Ground neighbours looked at.
    passes : int
        Most repetitions.

    Returns
    -------
    (n,) bool array
        The grown ground.
    """
    from scipy.spatial import cKDTree

    out = mask.copy()
    for _ in range(passes):
        ground, cand = np.flatnonzero(out), np.flatnonzero(~out)
        if not len(cand):
            break
        dist, idx = cKDTree(xyz[ground, :2]).query(xyz[cand, :2], k=k, distance_upper_bound=radius)
        found = np.isfinite(dist)
        dz = np.abs(xyz[cand, 2][:, None] - xyz[ground[np.where(found, idx, 0)], 2])
        accept = np.where(found, dz - rise * dist, np.inf).min(axis=1) <= tolerance
        if not accept.any():
            break
        out[cand[accept]] = True
    return out


def _smrf_stages(xyz):
    """The airborne SMRF's minimum surface and, per cell, the largest drop-over-radius and the largest
    single-step drop (m) under the progressive openings."""
    from curbside.ground import AIRBORNE_PARAMS
    from curbside.ground.smrf import _disk_opening

    base = AIRBORNE_PARAMS["smrf"]
    surface, known, lo = minimum_surface(xyz, base)
    radii = min(int(np.ceil(base.window / base.cell)), max(surface.shape))
    last, need, jump = surface, np.zeros(surface.shape), np.zeros(surface.shape)
    for r in range(1, radii + 1):
        opened = _disk_opening(last, r)
        np.maximum(need, (last - opened) / (r * base.cell), out=need)
        np.maximum(jump, last - opened, out=jump)
        last = opened
    return base, surface, known, lo, need, jump


def _labels_from_objects(xyz, stages, objects):
    """Steps 3-5 of the airborne SMRF (DTM, threshold, plane refinement) for given object cells."""
    from curbside.ground.smrf import classify_against_dtm, refine_ground

    base, surface, known, lo = stages[:4]
    _, mask = classify_against_dtm(xyz, surface, known, ~known | objects, lo, base)
    return refine_ground(xyz, mask, base.refine_neighbours, base.threshold, base.scalar)


def _line_opening_need(surface, cell, longest, orientations=4):
    """Drop-over-radius under progressive openings by line segments (radii 1, 2, 4 ... ``longest``
    cells), the smallest over ``orientations`` directions: a long embankment survives along its axis."""
    from scipy import ndimage

    radii = [r for r in (1, 2, 4, 8, 16, 32, 64) if r < longest] + [longest]
    need = None
    for a in range(orientations):
        angle, last, n = np.pi * a / orientations, surface, np.zeros(surface.shape)
        for r in radii:
            t = np.linspace(-r, r, 4 * r + 1)
            fp = np.zeros((2 * r + 1, 2 * r + 1), dtype=bool)
            fp[np.round(t * np.sin(angle)).astype(int) + r, np.round(t * np.cos(angle)).astype(int) + r] = True
            opened = ndimage.grey_dilation(ndimage.grey_erosion(last, footprint=fp, mode="nearest"),
                                           footprint=fp, mode="nearest")
            np.maximum(n, (last - opened) / (r * cell), out=n)
            last = opened
        need = n if need is None else np.minimum(need, n)
    return need


def _airborne(cloud, **change):
    from curbside.ground import AIRBORNE_PARAMS

    # the airborne SMRF without its terrain-segment test, with ``change`` on top
    return classify_ground(cloud, "smrf", dataclasses.replace(AIRBORNE_PARAMS["smrf"], **{
        "terrain_slope": 0.0, "slope_steepness": 0.0, **change})).mask


def _error(mask, truth):
    return 100.0 * np.count_nonzero(mask != truth) / len(truth)


def growth_variants(cloud, truth):
    """Tables (grid, errors) of the growth variants on one sample.

    Parameters
    ----------
    cloud : Cloud
        One sample (class 2 = ground).
    truth : (n,) bool array
        Its ground points.

    Returns
    -------
    dict
        Variant title -> (grid of its settings, array of total errors % over that grid).
    """
    xyz = cloud.xyz
    base = {s: _airborne(cloud, slope=s) for s in V_SLOPES + (0.4, 0.6)}
    plane = [None] + list(itertools.product((8, 16), (0.3, 0.5), (0.5, 1.25)))
    t1 = np.array([[_error(base[s] if g is None else plane_growth(xyz, base[s], *g), truth) for g in plane]
                   for s in V_SLOPES])
    step = [None] + [(rise, 0.1) for rise in (0.3, 0.5, 1.0)]
    t2 = np.array([[_error(base[s] if g is None else step_growth(xyz, base[s], *g), truth) for g in step]
                   for s in V_SLOPES[:6]])
    lows, highs = V_SLOPES[:4], (0.2, 0.3, 0.4, 0.6)
    grow = list(itertools.product((12, 24), (0.3, 0.5), (1.25,)))
    t3 = np.zeros((len(lows), len(highs), len(grow)))
    for (a, low), (g, cfg) in itertools.product(enumerate(lows), enumerate(grow)):
        grown = plane_growth(xyz, base[low], *cfg, passes=20, max_gap=3.0)
        for b, high in enumerate(highs):
            t3[a, b, g] = _error(base[low] | (grown & base[high]), truth)
    return {
        "plane growth after SMRF (k 8/16, threshold 0.3/0.5, scalar 0.5/1.25, or off)":
            ({"slope": V_SLOPES, "growth": plane}, t1),
        "slope-limited step growth (rise 0.3/0.5/1.0 per m, tolerance 0.1 m, or off)":
            ({"slope": V_SLOPES[:6], "growth": step}, t2),
        "low-slope SMRF + (plane growth from it within high-slope SMRF's ground)":
            ({"low": lows, "high": highs, "growth": grow}, t3),
    }


def surface_variants(cloud, truth):
    """Tables of the variants that change SMRF's object cells: a local slope from a first DTM, a
    single-step drop test, line openings.

    Parameters
    ----------
    cloud : Cloud
        One sample (class 2 = ground).
    truth : (n,) bool array
        Its ground points.

    Returns
    -------
    dict
        Variant title -> (grid of its settings, array of total errors % over that grid).
    """
    from scipy import ndimage

    from curbside.ground.smrf import provisional_dtm

    xyz = cloud.xyz
    stages = _smrf_stages(xyz)
    base, surface, known, lo, need, jump = stages
    s0s, ks, widths = V_SLOPES[:4], (0.0, 0.5, 0.75, 1.0, 1.5), (5, 11, 21)
    t1 = np.zeros((len(s0s), len(ks), len(widths)))
    for a, s0 in enumerate(s0s):
        _, slope_grid = provisional_dtm(surface, known, ~known | (need > s0), lo, base.cell)
        for w, width in enumerate(widths):
            local = ndimage.maximum_filter(ndimage.median_filter(slope_grid.heights, size=3), size=width)
            for b, k in enumerate(ks):
                t1[a, b, w] = _error(_labels_from_objects(xyz, stages, need > np.maximum(s0, k * local)), truth)
    lows, highs, steps = V_SLOPES[:5], (0.2, 0.3, 0.4, 0.6, np.inf), (0.5, 1.0, 1.5, 2.0, 3.0)
    t2 = np.full((len(lows), len(highs), len(steps)), np.nan)
    for (a, low), (b, high), (h, step) in itertools.product(enumerate(lows), enumerate(highs), enumerate(steps)):
        t2[a, b, h] = _error(_labels_from_objects(xyz, stages, (need > high) | ((need > low) & (jump > step))), truth)
    line = _line_opening_need(surface, base.cell, int(2 * base.window / base.cell))
    t3 = np.array([[_error(_labels_from_objects(xyz, stages, need > s), truth) for s in V_SLOPES[:7]],
                   [_error(_labels_from_objects(xyz, stages, (need > s) & (line > s)), truth) for s in V_SLOPES[:7]]])
    return {
        "slope threshold max(s0, k x local slope of a first DTM), k 0-1.5, over 5/11/21 cells":
            ({"s0": s0s, "k": ks, "width": widths}, t1),
        "object only with a single-step drop > h (or drop-over-radius > high slope)":
            ({"low": lows, "high": highs, "step": steps}, t2),
        "line openings (4 directions, 36 m) as well as the disk (or the disk alone)":
            ({"lines": (0, 1), "slope": V_SLOPES[:7]}, t3),
    }


def other_variants(cloud, truth):
    """Tables of the cell size with the slope, and of SMRF combined with the airborne CSF.

    Parameters
    ----------
    cloud : Cloud
        One sample (class 2 = ground).
    truth : (n,) bool array
        Its ground points.

    Returns
    -------
    dict
        Variant title -> (grid of its settings, array of total errors % over that grid).
    """
    from curbside.ground import CSFParams

    cells, slopes = (0.5, 1.0, 1.5, 2.0, 2.5), V_SLOPES + (0.4,)
    t1 = np.array([[_error(_airborne(cloud, slope=s, cell=c), truth) for s in slopes] for c in cells])
    lows, highs = V_SLOPES[:5], (0.2, 0.3, 0.6)
    smrf = {s: _airborne(cloud, slope=s) for s in lows + highs}
    csfs = list(itertools.product((1.0, 2.0), (1, 2, 3)))
    csf = [classify_ground(cloud, "csf", CSFParams(cloth_resolution=r, rigidness=g, slope_scalar=1.0)).mask
           for r, g in csfs]
    combine = ("SMRF alone", "SMRF & CSF", "SMRF | CSF", "SMRF | (high-slope SMRF & CSF)")
    t2 = np.zeros((len(lows), len(highs), len(csfs), len(combine)))
    for (a, low), (b, high), (k, cloth) in itertools.product(enumerate(lows), enumerate(highs), enumerate(csf)):
        low_mask = smrf[low]
        for v, mask in enumerate((low_mask, low_mask & cloth, low_mask | cloth, low_mask | (smrf[high] & cloth))):
            t2[a, b, k, v] = _error(mask, truth)
    return {
        "cell size (0.5-2.5 m) with the slope": ({"cell": cells, "slope": slopes}, t1),
        "SMRF combined with CSF (cloth 1/2 m, rigidness 1-3; four ways)":
            ({"low": lows, "high": highs, "csf": csfs, "combine": combine}, t2),
    }


def print_variants(clouds: dict) -> None:
    """Score every variant leave-one-out (its settings and the slope chosen in each fold) and print
    the held-out total error per sample, the mean, and the best mean with settings set on all five.

    Parameters
    ----------
    clouds : dict
        Sample name -> Cloud (class 2 = ground).
    """
    tables = {}
    for name, cloud in clouds.items():
        truth = cloud["classification"] == 2
        t0 = time.perf_counter()
        for build in (growth_variants, surface_variants, other_variants):
            for title, (_, table) in build(cloud, truth).items():
                tables.setdefault(title, {})[name] = np.asarray(table, dtype=float).ravel()
        print(f"{name}: variants in {time.perf_counter() - t0:.0f} s", flush=True)
    print("\nvariants of the airborne SMRF, each with its settings chosen on the other four samples:")
    print(f"{'':84s} " + " ".join(f"{s:>6s}" for s in SAMPLES) + "   mean (in-sample best)")
    for title, flat in tables.items():
        held = []
        for name in SAMPLES:
            others = np.nanmean([flat[n] for n in SAMPLES if n != name], axis=0)
            held.append(flat[name][int(np.nanargmin(others))])
        best = np.nanmin(np.nanmean(list(flat.values()), axis=0))
        print(f"{title[:84]:84s} " + " ".join(f"{e:6.2f}" for e in held) + f" {np.mean(held):6.2f} ({best:.2f})")


#: SMRF's low-outlier depth (0 = the test off) tried with the slope for issue 14
DEPTHS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 12.0, 20.0)


def print_low_outlier_depths(clouds: dict) -> None:
    """The airborne SMRF (refinement on) over the slope and the low-outlier depth: the error per
    sample at slope 0.125, and the leave-one-out mean with the depth chosen per fold from a
    narrow (0.5-5 m) and a wide (0-20 m) grid and with each depth fixed.

    Parameters
    ----------
    clouds : dict
        Sample name -> Cloud (class 2 = ground).
    """
    tables = {name: np.array([[_error(_airborne(cloud, slope=s, low_outlier_depth=d), cloud["classification"] == 2)
                               for s in V_SLOPES] for d in DEPTHS]) for name, cloud in clouds.items()}
    print("\nairborne SMRF at slope 0.125 by low-outlier depth (m), total error %:")
    for k, depth in enumerate(DEPTHS):
        row = [tables[n][k, V_SLOPES.index(0.125)] for n in SAMPLES]
        print(f"depth {depth:4g}: " + " ".join(f"{e:6.2f}" for e in row) + f"   mean {np.mean(row):.2f}")
    narrow = [k for k, d in enumerate(DEPTHS) if 0 < d <= 5]
    choices = [("depth 0.5-5 m and slope chosen per fold", narrow), ("depth 0-20 m and slope chosen per fold",
                                                                     list(range(len(DEPTHS))))]
    choices += [(f"depth {d:g} m fixed, slope chosen per fold", [k]) for k, d in enumerate(DEPTHS)]
    for title, rows in choices:
        grid = {"low_outlier_depth": tuple(DEPTHS[k] for k in rows), "slope": V_SLOPES}
        chosen = leave_one_out({n: t[rows] for n, t in tables.items()}, grid)
        held = [chosen[n][1] for n in SAMPLES]
        picks = "; ".join(f"{chosen[n][0]['low_outlier_depth']:g}/{chosen[n][0]['slope']:g}" for n in SAMPLES)
        print(f"{title:44s} " + " ".join(f"{e:6.2f}" for e in held) + f"   mean {np.mean(held):.2f}  (depth/slope {picks})")



def point_low_outliers(xyz, depth, spacings):
    """Points more than ``depth`` m below every other point within ``spacings`` times the median
    nearest-neighbour distance in plan (a point test, instead of SMRF's 8-cell ring).

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    depth : float
        How far below all its neighbours a point must lie, m.
    spacings : float
        The neighbourhood radius in median point spacings.

    Returns
    -------
    (n,) bool array
        The low outliers.
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(xyz[:, :2])
    radius = spacings * float(np.median(tree.query(xyz[:, :2], k=2)[0][:, 1]))
    low = np.zeros(len(xyz), dtype=bool)
    for i, near in enumerate(tree.query_ball_point(xyz[:, :2], radius)):
        others = [j for j in near if j != i]
        low[i] = bool(others) and xyz[others, 2].min() - xyz[i, 2] > depth
    return low


def print_point_low_outliers(clouds: dict) -> None:
    """SMRF (its cell test off) after a point low-outlier test, the slope chosen per fold.

    Parameters
    ----------
    clouds : dict
        Sample name -> Cloud (class 2 = ground).
    """
    print("\npoint low-outlier test (depth m, radius in point spacings) then SMRF, slope chosen per fold:")
    for depth, spacings in ((1.0, 2), (1.0, 3), (1.0, 4), (2.0, 3), (0.5, 3)):
        tables = {}
        for name, cloud in clouds.items():
            xyz, truth = cloud.xyz, cloud["classification"] == 2
            keep = ~point_low_outliers(xyz, depth, spacings)
            row = []
            for slope in V_SLOPES:
                mask = np.zeros(len(xyz), dtype=bool)
                mask[keep] = _airborne(xyz[keep], slope=slope, low_outlier_depth=0.0)
                row.append(_error(mask, truth))
            tables[name] = np.asarray(row)
        chosen = leave_one_out(tables, {"slope": V_SLOPES})
        held = [chosen[n][1] for n in SAMPLES]
        print(f"depth {depth:g}, {spacings} spacings: " + " ".join(f"{e:6.2f}" for e in held)
              + f"   mean {np.mean(held):.2f}  (slopes " + ", ".join(f"{chosen[n][0]['slope']:g}" for n in SAMPLES)
              + f"; at 0.125 on all five {np.mean([tables[n][3] for n in SAMPLES]):.2f})")



# --- SMRF's terrain-segment test (curbside.ground.segments), issue 14 ----------------------------
#: the grid each fold chooses from: segment link and edge (point spacings), SMRF's slope, the
#: terrain slope (0 = the test off: the slope alone) and the segment gradient
SEGMENT_GRID = {
    "terrain_link": (2.0, 2.5, 3.0),
    "terrain_edge": (2.0, 2.5, 3.0),
    "slope": (0.025, 0.0375, 0.05, 0.075, 0.1, 0.125, 0.15),
    "terrain_slope": (0.0, 0.15, 0.2, 0.3, 0.4, 0.6),
    "terrain_gradient": (0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0),
}


def _shipped_bounds() -> dict:
    from curbside.ground import AIRBORNE_PARAMS

    p = AIRBORNE_PARAMS["smrf"]
    return {"block": p.terrain_block, "search": p.terrain_search}


#: the shipped test's tile-safe bounds (segments linked within blocks, nearest ground searched within a
#: distance), which every table scores; in the cache keys, so a table of other bounds is not reused
BOUNDS = _shipped_bounds()
BOUNDS_KEY = "" if not any(BOUNDS.values()) else f"_b{BOUNDS['block']:g}_r{BOUNDS['search']:g}"
#: the blocks' grid starts this far (m) west and south of each sample's corner (--block-shift)
BLOCK_SHIFT = 0.0


def segment_bounds(xyz: np.ndarray) -> dict:
    """segment_gradients' block and search options of the shipped SMRF, the blocks from the sample's corner
    (SMRF's grid origin on an untiled run), and the spacing the shipped SMRF measures."""
    from curbside.ground.smrf import measured_spacing

    return {**BOUNDS, "origin": tuple(xyz[:, :2].min(axis=0) - BLOCK_SHIFT), "spacing": measured_spacing(xyz)}


def segment_errors(xyz: np.ndarray, truth: np.ndarray, slopes=None, **axes) -> np.ndarray:
    """Total error (%) of the airborne SMRF with the terrain-segment test over SEGMENT_GRID (itertools.product
    order); the test's labels are the shipped code's (the two SMRF masks, then segment_gradients).

    Parameters
    ----------
    xyz : (n, 3) array
        One sample's points.
    truth : (n,) bool array
        Its ground points.
    slopes : sequence of float, optional
        SMRF slopes in place of SEGMENT_GRID's (the steepness protocol: its factors times the
        sample's measured steepness).
    **axes : sequence of float
        Other SEGMENT_GRID axes replaced (e.g. ``terrain_link=(3.5,)``).

    Returns
    -------
    array
        Total error %, one axis per setting of SEGMENT_GRID (NaN where the terrain slope is not
        steeper than the slope).
    """
    from curbside.ground.segments import segment_gradients

    g = {**SEGMENT_GRID, **({} if slopes is None else {"slope": tuple(slopes)}), **axes}
    masks = {s: _airborne(xyz, slope=s) for s in set(g["slope"]) | set(g["terrain_slope"]) - {0.0}}
    out = np.full(tuple(len(v) for v in g.values()), np.nan)
    bounds = segment_bounds(xyz)
    for (a, link), (b, edge), (c, slope), (d, steep) in itertools.product(*(enumerate(g[k]) for k in list(g)[:4])):
        if steep == 0.0:
            out[a, b, c, d, :] = _error(masks[slope], truth)
            continue
        if steep <= slope:
            continue  # SMRFParams refuses a terrain slope that is not steeper
        candidates, gradients = segment_gradients(xyz, masks[slope], masks[steep], link, edge, **bounds)
        for e, limit in enumerate(g["terrain_gradient"]):
            mask = masks[slope].copy()
            mask[candidates[gradients <= limit]] = True
            out[a, b, c, d, e] = _error(mask, truth)
    return out


def _loo_rows(tables: dict, grid: dict, extra: dict | None = None):
    """leave_one_out over SAMPLES, with ``extra`` tables (never scored) added to every fold's choice."""
    rows = {}
    for held in SAMPLES:
        train = [tables[n] for n in SAMPLES if n != held] + list((extra or {}).values())
        best = int(np.nanargmin(np.mean(train, axis=0)))
        rows[held] = (settings(grid, best), float(tables[held].ravel()[best]))
    return rows


def print_segments(clouds: dict, cache: Path | None) -> None:
    """The slope alone (the shipped protocol before the segment test) and SMRF with the terrain-segment
    test, both with the plane refinement, each with its settings chosen on the other four samples; then
    the same with the AHN tile (its producer's class 2 as truth) added to every fold's choice.

    Parameters
    ----------
    clouds : dict
        Sample name -> Cloud (class 2 = ground).
    cache : Path or None
        npz file keeping the per-sample tables (a rerun only re-prints).
    """
    cached = dict(np.load(cache)) if cache and cache.exists() else {}
    shape = tuple(len(v) for v in SEGMENT_GRID.values())
    ahn = curbside.read(SHARED / "ahn" / "ahn_2386_9702.laz")
    data = {**{n: (c.xyz, c["classification"] == 2) for n, c in clouds.items()},
            "ahn": (ahn.xyz, np.asarray(ahn["classification"]) == 2)}
    tables, slope_tables = {}, {}
    for name, (xyz, truth) in data.items():
        key = f"segments_{name}{BOUNDS_KEY}"
        if key not in cached or cached[key].shape != shape:
            t0 = time.perf_counter()
            cached[key] = segment_errors(xyz, truth)
            print(f"{name}: {cached[key].size} settings in {time.perf_counter() - t0:.0f} s", flush=True)
            if cache:
                np.savez(cache, **cached)
        tables[name] = cached[key]
        slope_tables[name] = np.array([_error(_airborne(xyz, slope=s), truth) for s in GRID["slope"]])
    old = _loo_rows(slope_tables, {"slope": GRID["slope"]})
    # the shipped protocol: link and edge at their defaults (2.5 spacings, set before any score was
    # seen), the slope, terrain slope and gradient chosen per fold
    fixed = {"terrain_link": 2.5, "terrain_edge": 2.5}
    index = tuple(SEGMENT_GRID[k].index(fixed[k]) if k in fixed else slice(None) for k in SEGMENT_GRID)
    sub_grid = {k: v for k, v in SEGMENT_GRID.items() if k not in fixed}
    sub = {n: t[index] for n, t in tables.items()}
    new = _loo_rows(sub, sub_grid)
    new_ahn = _loo_rows(sub, sub_grid, {"ahn": sub["ahn"]})
    free = _loo_rows(tables, SEGMENT_GRID)
    print("\nairborne SMRF (refinement 12), total error % per held-out sample, settings chosen on the other four:")
    print(f"{'':58s} " + " ".join(f"{s:>7s}" for s in SAMPLES) + "    mean")
    for title, rows in (("slope alone (before)", old), ("terrain-segment test (shipped protocol)", new),
                        ("terrain-segment test, AHN tile in every fold", new_ahn),
                        ("terrain-segment test, link and edge chosen per fold too", free)):
        print(f"{title:58s} " + " ".join(f"{rows[s][1]:7.2f}" for s in SAMPLES)
              + f"  {np.mean([rows[s][1] for s in SAMPLES]):6.2f}")
    print("\nsettings chosen per fold (shipped protocol):")
    for s in SAMPLES:
        print(f"  {s}: " + ", ".join(f"{k} {v:g}" for k, v in new[s][0].items()))
    print("\nleave-one-out mean with link and edge fixed at each value (the rest chosen per fold):")
    for a, link in enumerate(SEGMENT_GRID["terrain_link"]):
        means = [np.mean([r[1] for r in _loo_rows({n: t[a, b] for n, t in tables.items()}, sub_grid).values()])
                 for b in range(len(SEGMENT_GRID["terrain_edge"]))]
        print(f"  link {link:g}: " + " ".join(f"edge {e:g} {m:.2f}" for e, m in zip(SEGMENT_GRID["terrain_edge"], means)))
    allmean = np.mean([sub[s] for s in SAMPLES], axis=0)
    best = int(np.nanargmin(allmean))
    print("chosen on all five (link, edge 2.5): " + ", ".join(f"{k} {v:g}" for k, v in settings(sub_grid, best).items())
          + f" -> mean {allmean.ravel()[best]:.2f} % (in-sample), AHN {sub['ahn'].ravel()[best]:.2f} %")
    from curbside.ground import AIRBORNE_PARAMS

    shipped = AIRBORNE_PARAMS["smrf"]
    errors = {n: _error(classify_ground(xyz, "smrf", shipped).mask, truth) for n, (xyz, truth) in data.items()}
    named = ("slope_steepness",) + tuple(k for k in SEGMENT_GRID if k != "slope" or not shipped.slope_steepness)
    print("shipped airborne SMRF (" + ", ".join(f"{k} {getattr(shipped, k):g}" for k in named)
          + "): " + " ".join(f"{n} {e:.2f}" for n, e in errors.items())
          + f"; mean of the five {np.mean([errors[s] for s in SAMPLES]):.2f} % (in-sample)")
    before = dataclasses.replace(shipped, slope=0.125, slope_steepness=0.0, terrain_slope=0.0)
    errors = {n: _error(classify_ground(xyz, "smrf", before).mask, truth) for n, (xyz, truth) in data.items()}
    print("previous airborne SMRF (slope 0.125, no segment test): " + " ".join(f"{n} {e:.2f}" for n, e in errors.items())
          + f"; mean of the five {np.mean([errors[s] for s in SAMPLES]):.2f} % (in-sample)")



# --- SMRF's slope from the tile's measured terrain steepness (curbside.ground.smrf.terrain_steepness) ----
#: the factors each fold chooses from: SMRF's slope is this times the sample's measured steepness
#: (a ladder of sqrt(2) steps); the other settings as SEGMENT_GRID
STEEPNESS_FACTORS = (0.125, 0.1768, 0.25, 0.3536, 0.5, 0.7071, 1.0)


def steepness_tables(data: dict, cache: Path | None) -> tuple[dict, dict]:
    """Per sample, its measured steepness and the total error % over SEGMENT_GRID with the slope axis
    replaced by STEEPNESS_FACTORS times that steepness.

    Parameters
    ----------
    data : dict
        Name -> (xyz, truth).
    cache : Path or None
        npz file keeping the tables (keys ``steep_NAME``, ``steepness_NAME``).

    Returns
    -------
    (dict, dict)
        Name -> steepness, name -> table (axes link, edge, factor, terrain slope, gradient).
    """
    from curbside.ground.smrf import terrain_steepness

    cached = dict(np.load(cache)) if cache and cache.exists() else {}
    shape = tuple(len(v) for v in SEGMENT_GRID.values())
    shape = shape[:2] + (len(STEEPNESS_FACTORS),) + shape[3:]
    steep, tables = {}, {}
    for name, (xyz, truth) in data.items():
        steep[name] = terrain_steepness(xyz)
        key = f"steep_{name}{BOUNDS_KEY}"
        if key not in cached or cached[key].shape != shape or float(cached[f"steepness_{name}"]) != steep[name]:
            t0 = time.perf_counter()
            cached[key] = segment_errors(xyz, truth, [f * steep[name] for f in STEEPNESS_FACTORS])
            cached[f"steepness_{name}"] = np.float64(steep[name])
            print(f"{name}: steepness {steep[name]:.4f}, {cached[key].size} settings in {time.perf_counter() - t0:.0f} s",
                  flush=True)
            if cache:
                np.savez(cache, **cached)
        table = cached[key]
        # where the terrain slope is not steeper than the measured slope, SMRF runs without the test
        # (smrf.with_measured_slope): the cell scores what the slope alone scores
        tables[name] = np.where(np.isnan(table), np.broadcast_to(table[:, :, :, :1, :1], table.shape), table)
    return steep, tables


#: link = edge values beyond SEGMENT_GRID's, scored for the steepness protocol (the grid's top, 3, is chosen)
STEEPNESS_BEYOND = (3.5, 4.0, 5.0, 6.0)


def _cached_table(cache: Path | None, key: str, make):
    """``make()``, kept under ``key`` in the npz file ``cache`` (a rerun reads it)."""
    cached = dict(np.load(cache)) if cache and cache.exists() else {}
    if key not in cached:
        t0 = time.perf_counter()
        cached[key] = make()
        print(f"{key}: {cached[key].size} settings in {time.perf_counter() - t0:.0f} s", flush=True)
        if cache:
            np.savez(cache, **cached)
    table = cached[key]
    return np.where(np.isnan(table), np.broadcast_to(table[:, :1, :1], table.shape), table)


def shipped_protocol(data: dict, cache: Path | None, steep: dict | None = None, tables: dict | None = None):
    """The shipped protocol's grid and tables: link = edge over 2-6 spacings (SEGMENT_GRID's 2-3, whose top was
    chosen, and STEEPNESS_BEYOND), the slope factor, terrain slope and gradient.

    Parameters
    ----------
    data : dict
        Name -> (xyz, truth).
    cache : Path or None
        The npz file of the tables.
    steep, tables : dict, optional
        steepness_tables' answer, where already made.

    Returns
    -------
    (dict, dict)
        The grid (setting -> values) and name -> table over it.
    """
    if tables is None:
        steep, tables = steepness_tables(data, cache)
    links = SEGMENT_GRID["terrain_link"]
    beyond = {}
    for name, (xyz, truth) in data.items():
        rows = [tables[name][i, i] for i in range(len(links))]
        for spacing in STEEPNESS_BEYOND:
            rows.append(_cached_table(cache, f"steep_{name}_le{spacing:g}{BOUNDS_KEY}", lambda: segment_errors(
                xyz, truth, [f * steep[name] for f in STEEPNESS_FACTORS], terrain_link=(spacing,),
                terrain_edge=(spacing,))[0, 0]))
        beyond[name] = np.stack(rows)
    g = {"terrain_link": links + STEEPNESS_BEYOND, "slope_steepness": STEEPNESS_FACTORS,
         "terrain_slope": SEGMENT_GRID["terrain_slope"], "terrain_gradient": SEGMENT_GRID["terrain_gradient"]}
    return g, beyond


def print_steepness(clouds: dict, cache: Path | None) -> None:
    """SMRF's slope as a factor of the tile's measured terrain steepness, the factor and every other
    setting of the terrain-segment test chosen on the other four samples; beside it the absolute
    slope (SEGMENT_GRID) under the same protocols, and the AHN tile (never in a fold) under the
    setting chosen on all five.

    Parameters
    ----------
    clouds : dict
        Sample name -> Cloud (class 2 = ground).
    cache : Path or None
        npz file keeping the per-sample tables.
    """
    ahn = curbside.read(SHARED / "ahn" / "ahn_2386_9702.laz")
    data = {**{n: (c.xyz, c["classification"] == 2) for n, c in clouds.items()},
            "ahn": (ahn.xyz, np.asarray(ahn["classification"]) == 2)}
    steep, tables = steepness_tables(data, cache)
    grid = {**SEGMENT_GRID, "slope_steepness": STEEPNESS_FACTORS}
    grid = {k: grid[k] for k in ("terrain_link", "terrain_edge", "slope_steepness", "terrain_slope", "terrain_gradient")}
    print("\nmeasured terrain steepness (median DTM slope at SMRF slope 0.15): "
          + ", ".join(f"{n} {v:.3f}" for n, v in steep.items()))
    protocols = {
        "every setting chosen per fold": (grid, tables),
        "link = edge chosen per fold": ({"terrain_link": grid["terrain_link"], **{k: grid[k] for k in list(grid)[2:]}},
                                       {n: np.stack([t[i, i] for i in range(len(grid["terrain_link"]))])
                                        for n, t in tables.items()}),
        "link, edge fixed at 2.5": ({k: grid[k] for k in list(grid)[2:]}, {n: t[1, 1] for n, t in tables.items()}),
        "no segment test (slope factor alone)": ({"slope_steepness": STEEPNESS_FACTORS},
                                                 {n: t[1, 1, :, 0, 0] for n, t in tables.items()}),
    }
    print(f"\nSMRF slope = factor x steepness, total error % held out (settings chosen on the other four):")
    print(f"{'':42s} " + " ".join(f"{s:>7s}" for s in SAMPLES) + "    mean  cells  all-five: in-sample, AHN")
    for title, (g, t) in protocols.items():
        rows = _loo_rows(t, g)
        allmean = np.mean([t[s] for s in SAMPLES], axis=0)
        best = int(np.nanargmin(allmean))
        print(f"{title:42s} " + " ".join(f"{rows[s][1]:7.2f}" for s in SAMPLES)
              + f"  {np.mean([rows[s][1] for s in SAMPLES]):6.2f}  {t[SAMPLES[0]].size:5d}  "
              + f"{allmean.ravel()[best]:.2f}, {t['ahn'].ravel()[best]:.2f}")
        print("    per fold: " + "; ".join(f"{s} " + "/".join(f"{v:g}" for v in rows[s][0].values()) for s in SAMPLES)
              + "\n    all five: " + ", ".join(f"{k} {v:g}" for k, v in settings(g, best).items()))
    g, beyond = shipped_protocol(data, cache, steep, tables)
    rows = _loo_rows(beyond, g)
    allmean = np.mean([beyond[s] for s in SAMPLES], axis=0)
    best = int(np.nanargmin(allmean))
    print(f"{'link = edge over ' + ', '.join(f'{v:g}' for v in g['terrain_link']):42s} "
          + " ".join(f"{rows[s][1]:7.2f}" for s in SAMPLES) + f"  {np.mean([rows[s][1] for s in SAMPLES]):6.2f}  "
          + f"{beyond[SAMPLES[0]].size:5d}  {allmean.ravel()[best]:.2f}, {beyond['ahn'].ravel()[best]:.2f}")
    print("    per fold: " + "; ".join(f"{s} " + "/".join(f"{v:g}" for v in rows[s][0].values()) for s in SAMPLES)
          + "\n    all five: " + ", ".join(f"{k} {v:g}" for k, v in settings(g, best).items()))
    from curbside.ground import AIRBORNE_PARAMS

    shipped = AIRBORNE_PARAMS["smrf"]
    runs = {n: classify_ground(xyz, "smrf", shipped) for n, (xyz, _) in data.items()}
    errors = {n: _error(runs[n].mask, truth) for n, (_, truth) in data.items()}
    print("shipped airborne SMRF (" + ", ".join(f"{k} {getattr(shipped, k):g}" for k in grid) + "): "
          + " ".join(f"{n} {e:.2f} (slope {runs[n].params.slope:.4f})" for n, e in errors.items())
          + f"; mean of the five {np.mean([errors[s] for s in SAMPLES]):.2f} % (in-sample)")


# --- the airborne default through the tile engine ----------------------------------------------------------
def tiled_labels(cloud, options: list[str], tile: float, folder: Path) -> np.ndarray:
    """Ground mask of ``cloud`` (in its own order) from ``curbside ground --tile TILE OPTIONS``.

    Parameters
    ----------
    cloud : Cloud
        One ISPRS sample.
    options : list of str
        ``curbside ground`` options (method, preset, parameters).
    tile : float
        The tile size, m.
    folder : Path
        Scratch folder for the numbered input and the merged output.

    Returns
    -------
    (n,) bool array
        True where the tiled run wrote class 2.
    """
    import contextlib
    import io

    from curbside.cli.main import main as cli

    numbered = cloud.copy()
    numbered["gps_time"] = np.arange(len(cloud), dtype=np.float64)  # each point's number: the merge reorders
    import tempfile

    run = Path(tempfile.mkdtemp(dir=folder))  # a fresh folder: nothing for the engine to resume
    src, out = run / "in.laz", run / "out.laz"
    curbside.write(numbered, src)
    with contextlib.redirect_stdout(io.StringIO()):  # the command's summary; the table says it all
        status = cli(["ground", str(src), str(out), *options, "--tile", f"{tile:g}", "-q"])
    if status != 0:
        raise RuntimeError(f"curbside ground {' '.join(options)} --tile {tile:g} failed on {len(cloud)} points")
    result = curbside.read(out)
    mask = np.zeros(len(cloud), dtype=bool)
    mask[result["gps_time"].astype(np.int64)] = result["classification"] == 2
    return mask


def print_tiled(clouds: dict, tile: float, cache: Path | None) -> None:
    """The airborne default run through the tile engine: each held-out sample with the settings the shipped
    protocol (--steepness) chose on the other four, tiled, against the same settings untiled (point for
    point); then the default itself (``curbside ground --tile``, --method auto: in-sample) tiled and untiled.

    Parameters
    ----------
    clouds : dict
        Sample name -> Cloud (class 2 = ground).
    tile : float
        The tile size, m (a whole number of the segment test's blocks).
    cache : Path or None
        The --steepness tables' npz file.
    """
    import logging
    import tempfile

    logging.getLogger("curbside").setLevel(logging.ERROR)
    data = {n: (c.xyz, c["classification"] == 2) for n, c in clouds.items()}
    g, tables = shipped_protocol(data, cache)
    rows = _loo_rows(tables, g)
    print(f"\nthe airborne default tiled (curbside ground --tile {tile:g}), total error % per sample")
    print(f"{'sample':9s} {'held out, tiled':>16s} {'untiled':>8s} {'agree %':>8s} {'default tiled':>14s} "
          f"{'untiled':>8s} {'agree %':>8s}")
    held, default = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for name, cloud in clouds.items():
            truth = cloud["classification"] == 2
            chosen = rows[name][0]
            chosen = {**chosen, "terrain_edge": chosen["terrain_link"]}  # the protocol ties them
            options = ["--preset", "airborne"]
            for k, v in chosen.items():
                options += [f"--smrf-{k.replace('_', '-')}", f"{v:g}"]
            tiled = tiled_labels(cloud, options, tile, Path(tmp))
            params = dataclasses.replace(_shipped(), **chosen)
            untiled = classify_ground(cloud, "smrf", params).mask
            auto = tiled_labels(cloud, [], tile, Path(tmp))
            base = classify_ground(cloud, "smrf", _shipped()).mask
            held.append(_error(tiled, truth))
            default.append(_error(auto, truth))
            print(f"{name:9s} {held[-1]:16.2f} {_error(untiled, truth):8.2f} "
                  f"{100.0 * np.mean(tiled == untiled):8.3f} {default[-1]:14.2f} {_error(base, truth):8.2f} "
                  f"{100.0 * np.mean(auto == base):8.3f}")
    print(f"{'mean':9s} {np.mean(held):16.2f} {'':8s} {'':8s} {np.mean(default):14.2f}")
    print("held out: the settings chosen on the other four (link = edge, slope factor, terrain slope, gradient), run "
          "tiled; default tiled: curbside ground --tile with its defaults (chosen on all five: in-sample)")


def _shipped():
    from curbside.ground import AIRBORNE_PARAMS

    return AIRBORNE_PARAMS["smrf"]


if __name__ == "__main__":
    raise SystemExit(main())
