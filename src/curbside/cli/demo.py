"""``curbside demo``: the main job on the embedded default, no data needed.

Each workflow contributes a step ``curbside.cli.demo_<step>.run_demo(out_dir, seed) -> list[str]``
(summary lines); steps that have not landed are skipped and said so. The summary lines and every
PNG a step wrote are gathered into ``out_dir/index.html``; ``out_dir/report.html`` is the interactive
page of every product (3D clouds, maps per frame, metrics, tables, pictures), linked from the index.
"""
from __future__ import annotations

import importlib
import time
from pathlib import Path

from .args import seed

STEPS = ["simulate", "ground", "roads", "objects", "smartphone", "aerial"]


def add_parser(sub) -> None:
    """Add ``curbside demo``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("demo", help="simulate a street and run every workflow on it")
    parser.add_argument("--out", default="demo_output", help="output folder (default demo_output)")
    parser.add_argument("--seed", type=seed, default=7, help="random seed of the simulated street")
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside demo`` with the parsed ``args``; returns the exit status."""
    from ..report.html import Section, write_report

    from ..errors import ParameterError

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {out} is a file, not a folder: name a folder (it is made if missing)")
    out.mkdir(parents=True, exist_ok=True)
    print(f"curbside demo -> {out}/")
    sections = []
    claimed: set[Path] = set()
    for step in STEPS:
        try:
            module = importlib.import_module(f"curbside.cli.demo_{step}")
        except ModuleNotFoundError as exc:
            if exc.name == f"curbside.cli.demo_{step}":
                print(f"[{step}] not available yet")
                continue
            raise
        # The step's pictures are those it writes now (a re-run into the same folder rewrites them);
        # a second's slack for the file system's coarse clock, and none claimed by an earlier step.
        started = time.time_ns() - 1_000_000_000
        t0 = time.perf_counter()
        lines = module.run_demo(out, args.seed)
        took = time.perf_counter() - t0
        print(f"[{step}] done in {took:.1f} s")
        for line in lines:
            print(f"    {line}")
        images = sorted(p for p in out.rglob("*.png") if p.stat().st_mtime_ns >= started and p not in claimed)
        claimed.update(images)
        sections.append(Section(f"{step} ({took:.1f} s)", list(lines), [p.relative_to(out) for p in images]))
    t0 = time.perf_counter()
    from ..report import build_report

    page = build_report(out, f"curbside demo (seed {args.seed}): every product")
    print(f"[report] {page} ({page.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
    sections.insert(0, Section("interactive report", [f"3D views, maps, metrics and every product: {page.name}"]))
    report = write_report(out / "index.html", f"curbside demo (seed {args.seed})", sections)
    print(f"report: {report}")
    return 0
