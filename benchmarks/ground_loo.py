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
    "slope": (0.05, 0.075, 0.1, 0.125, 0.15, 0.2, 0.25, 0.3, 0.4),
    "threshold": (0.2, 0.3, 0.4, 0.5, 0.65, 0.8, 1.0),
    "scalar": (0.0, 0.5, 1.0, 1.25, 1.75, 2.5),
}
QUICK = dict(GRID, cell=(1.0,), window=(10.0, 18.0), threshold=(0.3, 0.5, 0.8), scalar=(0.5, 1.25, 2.5))
#: the slope-only protocol: the paper's cell, window, threshold and scalar
PAPER = {"cell": 1.0, "window": 18.0, "threshold": 0.5, "scalar": 1.25}


def sample_errors(xyz: np.ndarray, truth: np.ndarray, grid: dict) -> np.ndarray:
    """Total error (%) of SMRF for every combination of ``grid``, in itertools.product order."""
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
    idx = np.unravel_index(flat_index, tuple(len(v) for v in grid.values()))
    return {name: values[i] for (name, values), i in zip(grid.items(), idx)}


def leave_one_out(tables: dict[str, np.ndarray], grid: dict):
    """Per held-out sample: the settings with the lowest mean error on the others, and its error there."""
    rows = {}
    for held in tables:
        others = np.mean([t for name, t in tables.items() if name != held], axis=0)
        best = int(np.nanargmin(others))
        rows[held] = (settings(grid, best), float(tables[held].ravel()[best]), float(others.ravel()[best]))
    return rows


def refined_slope_errors(cloud, slopes, neighbours: int = 12) -> np.ndarray:
    """Total error (%) of the airborne SMRF (plane refinement with ``neighbours``) for each slope:
    the shipped code path."""
    from curbside.ground import AIRBORNE_PARAMS

    truth = cloud["classification"] == 2
    out = []
    for slope in slopes:
        params = dataclasses.replace(AIRBORNE_PARAMS["smrf"], slope=slope, refine_neighbours=neighbours)
        mask = classify_ground(cloud, "smrf", params).mask
        out.append(100.0 * np.count_nonzero(mask != truth) / len(truth))
    return np.asarray(out)


def slope_only(grid: dict, tables: dict):
    """The grid and tables restricted to the paper's cell, window, threshold and scalar."""
    if not all(PAPER[k] in grid[k] for k in PAPER):
        return {"slope": grid["slope"]}, {n: t.reshape(-1)[:0] for n, t in tables.items()}
    index = tuple(grid[k].index(PAPER[k]) if k in PAPER else slice(None) for k in grid)
    return {"slope": grid["slope"]}, {n: t[index] for n, t in tables.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a small grid (a minute)")
    ap.add_argument("--cache", type=Path, default=None, help="npz file keeping the per-sample tables")
    args = ap.parse_args()
    grid = QUICK if args.quick else GRID
    clouds = {s: curbside.read(SHARED / "isprs" / f"{s}-utm.laz") for s in SAMPLES}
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


if __name__ == "__main__":
    raise SystemExit(main())
