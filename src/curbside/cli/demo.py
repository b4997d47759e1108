"""``curbside demo``: the main job on the embedded default, no data needed.

Each workflow contributes a step ``curbside.cli.demo_<step>.run_demo(out_dir, seed) -> list[str]``
(summary lines); steps that have not landed are skipped and said so. The summary lines and every
PNG a step wrote are gathered into ``out_dir/index.html``.
"""
from __future__ import annotations

import importlib
import time
from pathlib import Path

STEPS = ["simulate", "ground", "roads", "objects"]


def add_parser(sub) -> None:
    parser = sub.add_parser("demo", help="simulate a street and run every workflow on it")
    parser.add_argument("--out", default="demo_output", help="output folder (default demo_output)")
    parser.add_argument("--seed", type=int, default=7, help="random seed of the simulated street")
    parser.set_defaults(run=run)


def run(args) -> int:
    from ..report.html import Section, write_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"curbside demo -> {out}/")
    sections = []
    for step in STEPS:
        try:
            module = importlib.import_module(f"curbside.cli.demo_{step}")
        except ModuleNotFoundError as exc:
            if exc.name == f"curbside.cli.demo_{step}":
                print(f"[{step}] not available yet")
                continue
            raise
        before = set(out.rglob("*.png"))
        t0 = time.perf_counter()
        lines = module.run_demo(out, args.seed)
        took = time.perf_counter() - t0
        print(f"[{step}] done in {took:.1f} s")
        for line in lines:
            print(f"    {line}")
        images = sorted(set(out.rglob("*.png")) - before)
        sections.append(Section(f"{step} ({took:.1f} s)", list(lines), [p.relative_to(out) for p in images]))
    report = write_report(out / "index.html", f"curbside demo (seed {args.seed})", sections)
    print(f"report: {report}")
    return 0
