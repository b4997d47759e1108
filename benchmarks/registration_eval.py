"""Registration accuracy on simulated phone scans (``curbside simulate phone``), every point scored.

    python benchmarks/registration_eval.py SIM_DIR [SIM_DIR ...] [--json OUT.json] [--truth-corners] [--set NAME=VALUE]
        [--corner-cache DIR]

For each folder: the GNSS columns of control_points.csv (``gnss_x, gnss_y, gnss_z``, with the
simulated RTK error) become the control points (id,x,y,z; the truth columns are not shown to the
registration), marking corners come from ``curbside.markings.extract_markings`` (``--truth-corners``:
from the simulator's scene instead, for development), ``register_scan`` runs with its defaults,
and every point of the scan is compared with its true national position. Prints a table per
folder and the mean: RMSE 3D of all points (drift corrected, and the rigid transform alone), the
control-point residuals (fit and leave-one-out, against the GNSS and against the truth).
``--json`` also holds the height error per 10 s of walk (``z_error_by_time``: where a fit fails,
when). ``--corner-cache`` keeps the extracted corners between runs (the same corners, faster
registration tuning). Tuned on seeds 1-2 and 21 (simulated: 21-22, ``curbside simulate phone --seed N
--out DIR``, defaults); report on seeds 31-35, which nothing was tuned on, and on 11-15 for continuity
(looked at in earlier sessions; seed 15 was diagnosed on). Session 14 tuned the plan drift on 1, 2, 21
only (31-35 had been reported before it) and reports on seeds 41-45, simulated for it with the same
command (``curbside simulate phone --seed 4N --out DIR``, defaults) and scored once. Session 15 diagnosed
on 41-45 (they are development seeds from then on) and reports on seeds 51-55, simulated for it the same
way and scored once, the code before it (4c18df7) and after it in one job. Session 17 reports on
seeds 901-905, simulated for it the same way (``curbside simulate phone --seed 90N --out DIR``, defaults)
and scored once with the defaults; its tries (none kept) were scored on 1, 2 and 21 only. Session 18
tuned the post-foot control points (``pole_feet``) on 1, 2, 12, 21, 61, 64 (and tried ``fit_points``
150000 on 1, 2, 21, 64: worse on all four) and reports on seeds 906-915, simulated for it the same way and
scored once, the defaults and ``--set pole_feet=false`` in one job: RMSE 3D 0.0724 / 0.0203 / 0.0098 /
0.1258 / 0.0315 / 0.0244 (0.0300 without post feet) / 0.0145 / 0.0421 / 0.0505 / 0.0202 m, mean 0.0411
(0.0417), none refused; the misses are in plan while the control points' leave-one-out stays at 0.02-0.04.
Session 19 diagnosed on 906-915 (dev seeds from then on; their misses lie in stretches of the walk
with no control point and no paint shared with another pass) and tried ``unsupported_prior_xy``
there (kept, off by default); it reports on seeds 916-925, simulated for it after the simulator's
lamp-foot fix (f307135) the same way and scored once from a frozen export of 38b06b2, the prior on
(that tree's default) and ``--set unsupported_prior_xy=0`` (today's default) in one job. Without
it: RMSE 3D 0.0281 / 0.0211 / 0.0249 / 0.0350 / 0.0232 / 5.33 (921: 4 of 11 control points matched
in the wrong place, not refused) / 0.1136 / 0.0240 / refused (924: the pattern repeats) / 0.0208 m;
over the 8 others mean 0.0364, median 0.0245, none at or under 0.02 (with it: mean 0.0369, median 0.0242).
Session 20 chose the support check's thresholds (``min_matched_share`` 0.5, ``min_inside_share`` 0.8) on
dev walks 1, 2, 12, 21, 61, 64 and 906-925 (921 is refused by it now) and reports on seeds 926-935,
simulated for it from a frozen export of 8552e9f (simulator as f307135) the same way and scored once
from a frozen export of 0a7ceba: RMSE 3D 0.0194 / 0.0731 / 0.0110 / 0.0127 / 0.0137 / 0.0161 / 0.0114 /
refused (933: the pattern repeats) / 0.0169 / 0.0253 m; over the 9 registered mean 0.0222, median 0.0161,
7 at or under 0.02; none registered in the wrong place; leave-one-out against GNSS mean 0.0359
(0.0261-0.0505), against the truth 0.0201. The next fresh seeds are 936 and up.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def truth_corners(sim: Path, cloud) -> np.ndarray:
    """Marking corners in the drifted frame from the simulator's scene (development only)."""
    from scipy.spatial import cKDTree

    from curbside.simulate.phone import load_transform

    M, drift, _ = load_transform(sim / "transform.json")
    scene = json.loads((sim / "scene.json").read_text())
    origin = np.asarray(json.loads((sim / "meta.json").read_text())["origin"])
    true_local = drift.remove(cloud.xyz, cloud["gps_time"])
    paint = cloud["classification"] == 66
    tree, tp = cKDTree(true_local[paint, :2]), cloud["gps_time"][paint]
    inv = np.linalg.inv(M)
    out = []
    for m in scene["markings"]:
        if not (m.get("is_marking", True) and m.get("present", True)):
            continue
        for xy in m["corners"]:
            local = inv[:3, :3] @ np.array([xy[0] + origin[0], xy[1] + origin[1], 0.0]) + inv[:3, 3]
            near = tree.query_ball_point(local[:2], 0.05)
            if len(near) >= 3:
                local[2] = np.median(true_local[paint][near, 2])
                out.append(drift.apply(local, np.median(tp[near]))[0])
    return np.array(out)


def evaluate(sim: Path, use_truth_corners: bool, params=None, corner_cache: Path | None = None) -> dict:
    import curbside
    from curbside.evaluation.registration import score_simulated
    from curbside.registration import ControlPoints, read_control_points, register_scan

    gnss = read_control_points(sim / "control_points.csv", columns=("gnss_x", "gnss_y", "gnss_z"))
    control = ControlPoints(gnss.ids, gnss.xyz, gnss.crs)
    cloud = curbside.read(sim / "phone.laz")
    corners = truth_corners(sim, cloud) if use_truth_corners else None
    if corners is None and corner_cache is not None:
        # the extracted corners depend on the markings stage only: kept between runs that tune registration
        from curbside.registration.core import marking_corners

        cached = corner_cache / f"{sim.name}_corners.npy"
        if not cached.is_file():
            corner_cache.mkdir(parents=True, exist_ok=True)
            np.save(cached, marking_corners(cloud))
        corners = np.load(cached)
    t0 = time.perf_counter()
    reg = register_scan(cloud, control, params, corners=corners)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    reg.apply(cloud.xyz, cloud["gps_time"])
    apply_s = time.perf_counter() - t0
    score = score_simulated(reg, sim, control)
    score.update({"sim": str(sim), "fit_s": fit_s, "apply_s": apply_s, "apply_mpts_per_s": len(cloud) / apply_s / 1e6,
                  "corners": "truth" if use_truth_corners else "extracted", "stats": {k: v for k, v in reg.stats.items()
                                                                                      if k != "corner_times"}})
    return score


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sims", nargs="+", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--truth-corners", action="store_true")
    ap.add_argument("--corner-cache", type=Path, help="keep the extracted marking corners here between runs (registration tuning)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a RegistrationParams field other than its default (repeatable)")
    args = ap.parse_args()
    import dataclasses

    from curbside.registration import RegistrationParams

    base = RegistrationParams()
    changes = {}
    for item in args.set:
        name, value = item.split("=", 1)
        kind = type(getattr(base, name))
        changes[name] = value.lower() in ("1", "true", "yes") if kind is bool else kind(value)
    params = dataclasses.replace(base, **changes)
    rows = []
    print(f"{'scan':>8} {'points':>10} {'RMSE3D':>7} {'xy':>6} {'z':>6} {'rigid':>6} {'GCP':>3} {'fit':>6} {'LOO':>6} "
          f"{'LOO-true':>8} {'GNSS':>6} {'fit s':>6} {'Mpt/s':>6}")
    from curbside.errors import CurbsideError

    for sim in args.sims:
        try:
            s = evaluate(sim, args.truth_corners, params, args.corner_cache)
        except CurbsideError as exc:  # a refusal is a result too: it is counted, not hidden
            print(f"{sim.name:>8} refused: {exc}", flush=True)
            rows.append({"sim": str(sim), "refused": str(exc)})
            continue
        rows.append(s)
        r, g, c = s["registered"], s["rigid_only"], s["control"]
        print(f"{sim.name:>8} {s['points']:>10,} {r['rmse_3d_m']:7.4f} {r['rmse_xy_m']:6.4f} {r['rmse_z_m']:6.4f} "
              f"{g['rmse_3d_m']:6.4f} {c['matched']:>3} {c['rmse_3d_m']:6.4f} {c['loo_rmse_3d_m']:6.4f} "
              f"{c['loo_vs_truth_rmse_3d_m']:8.4f} {c['gnss_error_rmse_3d_m']:6.4f} {s['fit_s']:6.1f} {s['apply_mpts_per_s']:6.1f}",
              flush=True)
    scored = [s for s in rows if "refused" not in s]
    print(f"scored {len(scored)} of {len(rows)} scans ({len(rows) - len(scored)} refused)")
    mean = {k: float(np.mean([f(s) for s in scored])) if scored else None for k, f in {
        "rmse_3d_m": lambda s: s["registered"]["rmse_3d_m"], "rigid_rmse_3d_m": lambda s: s["rigid_only"]["rmse_3d_m"],
        "loo_rmse_3d_m": lambda s: s["control"]["loo_rmse_3d_m"],
        "loo_vs_truth_rmse_3d_m": lambda s: s["control"]["loo_vs_truth_rmse_3d_m"]}.items()}
    print("mean over the scored: " + ", ".join(f"{k} {v:.4f}" for k, v in mean.items() if v is not None))
    if args.json:
        args.json.write_text(json.dumps({"scans": rows, "mean": mean}, indent=1))


if __name__ == "__main__":
    main()
