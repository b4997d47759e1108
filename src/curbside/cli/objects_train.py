"""``curbside objects train SCANS... --out MODEL``: the learned per-point classifier for objects.

The same model and options as ``curbside roads train`` (:mod:`curbside.cli.roads_train`); the
training set must hold pole, wall, trunk and vehicle. Until the lead wires it into
``cli/objects.py``, run it as ``python -m curbside.cli.objects_train SCANS... --out MODEL``.
"""
from __future__ import annotations

import sys

from . import roads_train

USE = "objects"


def add_train_arguments(parser) -> None:
    """Options of ``objects train`` (those of ``roads train``)."""
    roads_train.add_train_arguments(parser)


def run_train(args) -> int:
    """Train on ``args.scans`` (pole, wall, trunk and vehicle required) and write ``args.out``."""
    return roads_train.run_train(args, USE)


def main(argv=None) -> int:
    """Standalone entry: parse ``argv`` and run, CurbsideError -> exit 2."""
    return roads_train.main(argv, USE)


if __name__ == "__main__":
    sys.exit(main())
