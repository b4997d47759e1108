"""``curbside evaluate TASK ...``: one module per task, ``curbside.cli.evaluate_<task>``."""
from __future__ import annotations


TASKS = ["ground", "roads", "objects", "harmonise", "detection", "tracking"]


def add_parser(sub) -> None:
    """Add ``curbside evaluate``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("evaluate", help="score results against ground truth (the papers' tables)")
    tasks = parser.add_subparsers(dest="task", metavar="TASK")
    from .args import add_subcommands

    add_subcommands(tasks, "curbside.cli.evaluate_", TASKS)
    parser.set_defaults(run=lambda args: parser.print_help() or 2)
