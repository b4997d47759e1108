"""``curbside evaluate TASK ...``: one module per task, ``curbside.cli.evaluate_<task>``."""
from __future__ import annotations

import importlib

TASKS = ["ground", "roads", "objects", "harmonise", "detection", "tracking"]


def add_parser(sub) -> None:
    parser = sub.add_parser("evaluate", help="score results against ground truth (the papers' tables)")
    tasks = parser.add_subparsers(dest="task", metavar="TASK")
    for task in TASKS:
        try:
            module = importlib.import_module(f"curbside.cli.evaluate_{task}")
        except ModuleNotFoundError as exc:
            if exc.name == f"curbside.cli.evaluate_{task}":
                continue
            raise
        module.add_parser(tasks)
    parser.set_defaults(run=lambda args: parser.print_help() or 2)
