"""Dash validation on simulated phone scans (issue 12: >= 95 % of false white patches rejected, <= 2 %
of real dashes missed), clean and with light, shadows, noise and false white paint added
(``curbside.evaluation.markings.perturb``).  Also the plan corner error of the accepted dashes.

    .venv/bin/python benchmarks/markings_eval.py --seeds 11 12 13 14 15 [--data /work/data/markings] [--json OUT.json]
        [--set split_fused=false]

Scans are read from DATA/seedN (``curbside simulate phone --seed N --out DATA/seedN``; simulated
when missing), or from a folder given as ``--scan DIR`` (repeatable).  Tuned on seeds 1-3 (the
shape and pattern checks), 1-3, 11-17 (the fused-dash split) and 1-3, 11-21 plus the walks of
seeds 31 and 32 (the worn-dash check, ``accept_worn``); report on seeds the tuning never saw
(session 15: 61-69; session 16 looked at the misses of 61-69 too; session 17 reported on 81-104,
24 walks with 42 real dashes, and ran 61-69 as dev seeds (64 and 66 looked at closely); session 18 tuned on 61-73
and 81-104 as dev seeds (their misses looked at one by one: 84, 102, 70, the fused dashes) and scored 105-134 once,
never generated before (30 walks, 49 real dashes, library 43ad227: missed 3/49 clean, 11/49 perturbed; false patches
rejected 8/8 and 367/368; nobody looked at their misses); session 19 tuned on 61-73, 81-108, 117, 120, 128, 129 (45 walks, 78
real dashes; 105-134 became dev seeds, the misses of 106, 107, 117, 120, 128, 129 looked at one by one) and scored once, from
a ``git archive`` of dc7b345, 19 walks never run through a markings evaluation before: 135-143 (simulated in session 19 from
the session-start tree, ca89782, default ``simulate phone``) and 906-915 (session 18's registration walks, the same default
phone simulation, added with ``--scan``): 34 real dashes, missed 2/34 clean and 2/34 perturbed (5.9 %, 95 % CP 0.7-19.7 %,
both on the 694 s walk 909); false patches rejected 8/8 and 236/236 (98.4-100 %).  The session-start library (ca89782) on the
same prepared scans scores every one of the 38 scans identically (same counts, corners and summary): this session's pattern
changes met none of their cases on these walks.  Session 20 decided dc7b345's four rules on all 96 dev walks (61-73,
81-143, 906-925; 166 real dashes; candidates re-extracted with 8552e9f's extraction) and scored once, from a
``git archive`` of fcf8efa, 20 walks nobody had run a markings evaluation on: 144-153 (simulated in session 20 from
8552e9f, default ``simulate phone``) and 926-935 (session 20's registration walks, same commit and defaults, added with
``--scan``): 33 real dashes, missed 3/33 clean (9.1 %, 95 % CP 1.9-24.3 %) and 9/33 perturbed (27.3 %, 13.3-45.5 %);
false patches rejected 5/5 and 241/245 (95.9-99.6 %).  The session-19 start library (ca89782) on the same prepared
scans: missed 1/33 and 9/33, false patches 5/5 and 241/245; its one clean gain is walk 934, whose dash inside a zebra
bar the bar-arc rule (dc7b345) turns into bare road against its neighbour (looked at after the score; nothing
changed).  Report next on 154 and up and 936 and up (about 1.65 real dashes a walk).  ``--set NAME=VALUE`` overrides a :class:`MarkingParams` field (e.g. the run
before the fused-dash split: ``--set split_fused=false``; before the worn-dash check:
``--set accept_worn=false``; every threshold of the pattern check is a field, and the JSON's
``params`` lists them all).  ``--misses`` prints, for each real dash missed, the markings found
within 3 m of it (kind, status, reason, size), for per-miss inspection.  ``--prepared DIR`` keeps
each scan's truth and perturbed copy, so that an old library (``PYTHONPATH=OLD/src``) and the new
one score the same scans with the perturbation made once.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path


def main() -> int:
    import curbside
    from curbside.evaluation import markings as ev
    from curbside.markings import extract_markings

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="*", default=[11, 12, 13, 14, 15])
    ap.add_argument("--data", default="/work/data/markings")
    ap.add_argument("--fakes", type=int, default=12, help="false white patches painted per perturbed scan")
    ap.add_argument("--json", help="write every figure here")
    ap.add_argument("--scan", action="append", default=[], type=Path,
                    help="a `curbside simulate phone` folder to add (its seed is read from meta.json)")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE", help="MarkingParams overrides")
    ap.add_argument("--misses", action="store_true", help="print the markings near every real dash missed")
    ap.add_argument("--prepared", type=Path,
                    help="folder of each scan's truth and perturbed copy: read where there, else written (an old "
                         "and a new library scored on the same scans, the second run skips the perturbation)")
    args = ap.parse_args()
    params = _params(args.set)
    rows = {"clean": [], "perturbed": []}
    scans = [(seed, Path(args.data) / f"seed{seed}") for seed in args.seeds]
    scans += [(json.loads((d / "meta.json").read_text())["seed"], d) for d in args.scan]
    for seed, scan in scans:
        if not (scan / "scene.json").is_file():
            subprocess.run([sys.executable, "-m", "curbside.cli.main", "simulate", "phone", "--seed", str(seed),
                            "--out", str(scan)], check=True, stdout=subprocess.DEVNULL)
        cloud = curbside.read(scan / "phone.laz")
        truth, hard, fakes = _prepare(args.prepared, seed, scan, cloud, args.fakes)
        for name, c, f in (("clean", cloud, []), ("perturbed", hard, fakes)):
            t0 = time.process_time()
            result = extract_markings(c, params)
            s = ev.score(result, truth, f)
            s.update(seed=seed, cpu_s=time.process_time() - t0, summary=result.summary())
            rows[name].append(s)
            print(f"seed {seed} {name:9s}: dashes {s['real_dashes_found']}/{s['real_dashes']}, false rejected "
                  f"{s['false_patches_rejected']}/{s['false_patches']} {s['false_accepted_kinds']}, accepted on no "
                  f"marking {s['accepted_on_no_marking']}, corner rms {s['corner_error_rms_m']}, "
                  f"control points {s['control_point_error']}, {s['cpu_s']:.1f} s CPU; {s['summary']}", flush=True)
            if args.misses:
                _print_misses(result, truth)
    out = {name: {"per_scan": r, "total": ev.summarise(r)} for name, r in rows.items()}
    # every MarkingParams field of the run (thresholds included), so that the record says what was scored
    out["params"] = dataclasses.asdict(params)
    print("params: " + (", ".join(args.set) if args.set else "defaults"))
    for name in rows:
        tot = out[name]["total"]
        missed = tot["real_dashes"] - tot["real_dashes_found"]
        tot["real_missed_ci95"] = _interval(missed, tot["real_dashes"])
        tot["false_rejected_ci95"] = _interval(tot["false_patches_rejected"], tot["false_patches"])
        print(f"{name}: false patches rejected {tot['false_patches_rejected']}/{tot['false_patches']} "
              f"({_pct(tot['false_rejected_share'])}, 95 % interval {_span(tot['false_rejected_ci95'])}), real dashes "
              f"missed {missed}/{tot['real_dashes']} ({_pct(tot['real_missed_share'])}, 95 % interval "
              f"{_span(tot['real_missed_ci95'])}; {tot['real_dashes_fused']} painted into another "
              f"marking, of the others {_pct(tot['real_missed_share_not_fused'])}), accepted on no marking "
              f"{tot['accepted_on_no_marking']}, unpainted dashes predicted missing {tot['unpainted_predicted_missing']}"
              f"/{tot['unpainted_dashes']}, corner rms {tot['corner_error_rms_m']} p95 {tot['corner_error_p95_m']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


def _prepare(folder, seed, scan, cloud, n_fakes):
    """(truth, perturbed copy, fakes) of a scan, from ``folder`` where it holds them (the perturbed
    copy differs from the scan in ``rgb`` only), else computed and, with ``folder``, stored there."""
    import pickle

    import numpy as np
    from curbside.evaluation import markings as ev

    path = None if folder is None else folder / f"seed{seed}_{n_fakes}.pkl"
    if path is not None and path.is_file():
        truth, rgb, fakes = pickle.loads(path.read_bytes())
        hard = cloud.copy()
        hard["rgb"] = rgb
        return truth, hard, fakes
    truth = ev.load_truth(scan, cloud)
    hard, fakes = ev.perturb(cloud, truth, seed=1000 + seed, n_fakes=n_fakes)
    if path is not None:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps((truth, np.asarray(hard["rgb"]), fakes), protocol=pickle.HIGHEST_PROTOCOL))
        tmp.replace(path)
    return truth, hard, fakes


def _print_misses(result, truth, min_covered: float = 0.98) -> None:
    """Each real dash the scan covers with no accepted dash on it, and every marking within 3 m."""
    import numpy as np

    accepted = [m for m in result.markings if m.status == "accepted" and m.kind == "dash"]
    for t in truth.markings:
        if not (t.kind == "dash" and t.is_marking and t.present and t.covered >= min_covered):
            continue
        c = t.corners.mean(axis=0)
        if any(np.hypot(*(m.centroid[:2] - c)) < 0.5 for m in accepted):
            continue
        print(f"    missed: dash {t.scene_id} at {np.round(c, 2).tolist()}, {t.covered:.0%} covered", flush=True)
        for m in result.markings:
            d = float(np.hypot(*(m.centroid[:2] - c)))
            if d < 3.0:
                print(f"      {d:.2f} m away: {m.kind} {m.status} ({m.reason or 'no reason'}), {m.length:.2f} x "
                      f"{m.width:.3f} m, rectangularity {m.rectangularity:.2f}", flush=True)


def _params(items):
    """MarkingParams with NAME=VALUE overrides, each value parsed as its field's type."""
    from curbside.errors import ParameterError
    from curbside.markings import MarkingParams

    base, kw = MarkingParams(), {}
    for item in items:
        name, _, value = item.partition("=")
        if name not in {f.name for f in dataclasses.fields(base)}:
            raise SystemExit(f"--set {item}: {name!r} is no MarkingParams field; use one of "
                             + ", ".join(f.name for f in dataclasses.fields(base)))
        kind = type(getattr(base, name))
        try:
            kw[name] = value.lower() in ("1", "true", "yes") if kind is bool else kind(value)
        except ValueError:
            raise SystemExit(f"--set {item}: {name} takes a {kind.__name__}") from None
    try:
        return MarkingParams(**kw)
    except ParameterError as exc:
        raise SystemExit(f"--set: {exc}") from None


def _interval(k: int, n: int):
    """Clopper-Pearson 95 % interval of a share k / n (None without trials): how well the count
    resolves the figure (13 dashes cannot tell 2 % from 20 %)."""
    from scipy.stats import beta

    if not n:
        return None
    lo = float(beta.ppf(0.025, k, n - k + 1)) if k else 0.0
    hi = float(beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def _span(ci):
    return "n/a" if ci is None else f"{100 * ci[0]:.1f}-{100 * ci[1]:.1f} %"


def _pct(v):
    return "n/a" if v is None else f"{100 * v:.1f} %"


if __name__ == "__main__":
    sys.exit(main())
