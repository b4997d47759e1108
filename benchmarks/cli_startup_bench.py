"""Start-up of ``curbside --help`` and ``curbside info --help``: curbside's own dataclass-to-argparse
layer (curbside.params + cli/args.py) against a prototype on jsonargparse, built from the same
command modules and the same Params dataclasses, in one run on the same machine.

    .venv/bin/pip install jsonargparse        # for this benchmark only; curbside does not need it
    .venv/bin/python benchmarks/cli_startup_bench.py [--repeats 7]

The prototype swaps the one call the modules make into the layer, ``params.add_arguments(parser,
Params, prefix)``, for jsonargparse's ``add_class_arguments(Params, nested_key=prefix)`` (options
become ``--csf.cloth_resolution``, help from the docstrings, config files through ``--config``),
and gives jsonargparse's sub-commands the ``sub.add_parser`` face the modules call. Each timing is
a fresh interpreter (what a user waits for), the median of the repeats in wall and CPU time, the two layers
interleaved so machine load falls on both alike. ``--proto ARGS...`` runs the prototype itself.

Measured 2026-12-21 (2 shared cores, load ~12, 7 repeats, jsonargparse 4.54.0; CPU medians):
``--help`` 0.641 s vs 0.822 s (1.28x), ``info --help`` 0.626 vs 0.787 s (1.26x), ``ground --help``
0.668 vs 0.974 s (1.46x); ``import jsonargparse`` alone 0.125 s CPU. A second run (05:31, load ~9):
1.15x, 1.28x, 1.19x. Beyond the time, the prototype
spells options ``--csf.cloth_resolution`` (every documented command line changes), shows no
``metadata["help"]`` (it reads docstrings) and checks no ``range`` while parsing, so curbside keeps
its own layer and gained ``--config FILE`` (cli/args.py) instead.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def build_jsonargparse_parser():
    """The curbside command tree on jsonargparse; returns (parser, names of commands that failed)."""
    import importlib

    from jsonargparse import ActionConfigFile, ArgumentParser

    from curbside import params
    from curbside.cli import main as cli_main

    class Parser(ArgumentParser):
        def add_subparsers(self, dest="subcommand", metavar=None, **kwargs):  # evaluate TASK
            return SubCommands(self.add_subcommands(required=False, dest=dest))

        def set_defaults(self, *args, **kwargs):
            # jsonargparse takes defaults of declared options only; ``run=`` is kept beside them
            self.run = kwargs.pop("run", None)
            if kwargs:
                super().set_defaults(*args, **kwargs)

    class SubCommands:
        """argparse's ``sub.add_parser(name, help=...)`` on jsonargparse's sub-commands."""

        def __init__(self, action):
            self.action = action

        def add_parser(self, name, help=None, **kwargs):
            parser = Parser(**kwargs)
            self.action.add_subcommand(name, parser, help=help)
            return parser

    def add_class_arguments(parser, cls, prefix="", only_given=False):
        parser.add_class_arguments(cls, nested_key=prefix.rstrip("_") or None)

    params.add_arguments = add_class_arguments  # the modules' one call into curbside's layer
    top = Parser(prog="curbside", description="Street LiDAR to maps people use.")
    top.add_argument("--config", action=ActionConfigFile, help="options from a YAML/JSON file")
    top.add_argument("-v", "--verbose", action="count", default=0)
    sub = SubCommands(top.add_subcommands(required=False, dest="command"))
    failed = []
    for name in cli_main.COMMANDS:
        try:
            module = importlib.import_module(f"curbside.cli.{name}")
            module.add_parser(sub)
        except ModuleNotFoundError:
            continue
        except Exception as exc:  # an argparse feature the prototype does not carry over
            failed.append(f"{name} ({type(exc).__name__}: {str(exc).splitlines()[0][:80]})")
    return top, failed


def run_prototype(argv: list[str]) -> int:
    parser, failed = build_jsonargparse_parser()
    if failed:
        print("not built on jsonargparse: " + "; ".join(failed), file=sys.stderr)
    try:
        parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def time_command(cmd: list[str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of one fresh run: CPU time is the figure a loaded machine spoils least."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env={"PYTHONPATH": str(SRC), "PATH": ""})
    elapsed = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return elapsed, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def medians(runs) -> tuple[float, float]:
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def main() -> None:
    if sys.argv[1:2] == ["--proto"]:
        sys.exit(run_prototype(sys.argv[2:]))
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--repeats", type=int, default=7)
    args = cli.parse_args()
    try:
        import jsonargparse
    except ImportError:
        raise SystemExit("jsonargparse is not installed: .venv/bin/pip install jsonargparse (for this benchmark only)")
    py = sys.executable
    current = [py, "-m", "curbside.cli.main"]
    proto = [py, __file__, "--proto"]
    import_only = {"argparse": [py, "-c", "import argparse"], "jsonargparse": [py, "-c", "import jsonargparse"]}
    _, failed = build_jsonargparse_parser()
    print(f"jsonargparse {jsonargparse.__version__}; commands the prototype could not build: {failed or 'none'}")
    for label, tail in (("curbside --help", ["--help"]), ("curbside info --help", ["info", "--help"]),
                        ("curbside ground --help", ["ground", "--help"])):
        ours, theirs = [], []
        for _ in range(args.repeats):
            ours.append(time_command(current + tail))
            theirs.append(time_command(proto + tail))
        (wa, ca), (wb, cb) = medians(ours), medians(theirs)
        print(f"{label:24s} wall: curbside layer {wa:6.3f} s, jsonargparse {wb:6.3f} s, ratio {wb / wa:4.2f}x | "
              f"CPU: {ca:6.3f} s vs {cb:6.3f} s, ratio {cb / ca:4.2f}x")
    for name, cmd in import_only.items():
        wall, cpu = medians([time_command(cmd) for _ in range(args.repeats)])
        print(f"import {name:17s} wall {wall:6.3f} s, CPU {cpu:6.3f} s")


if __name__ == "__main__":
    main()
