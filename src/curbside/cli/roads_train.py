"""``curbside roads train SCANS... --out MODEL``: train the learned per-point classifier (issue 14).

SCANS are labelled scans in a sensor frame, or folders of them: KITTI velodyne ``.bin`` files with
their SemanticKITTI ``.label`` (``velodyne/`` + ``labels/``, as SemanticKITTI and ``curbside
simulate`` write them), or LAS/LAZ files whose classification holds curbside codes. The training
set must hold road and sidewalk; the model (joblib) is what ``curbside roads --method learned
--model MODEL`` reads. The lead wires :func:`add_train_arguments` / :func:`run_train` into
``cli/roads.py``; until then run it as ``python -m curbside.cli.roads_train SCANS... --out MODEL``.
"""
from __future__ import annotations

import argparse
import sys

USE = "roads"


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``roads train`` / ``objects train`` (the parameters from their dataclasses)."""
    from .. import params
    from ..semantic.features import FeatureParams
    from ..semantic.model import ModelParams

    parser.add_argument("scans", metavar="SCANS", nargs="+", help="labelled scans or folders of them")
    parser.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.joblib)")
    parser.add_argument("--label-set", default="auto", choices=["auto", "semantickitti", "curbside"],
                        help="what .label values are: SemanticKITTI ids or curbside codes (default: from the values)")
    parser.add_argument("--cache", metavar="DIR", help="folder for per-scan feature caches (default: none)")
    params.add_arguments(parser, ModelParams, prefix="model_")
    params.add_arguments(parser, FeatureParams, prefix="feature_")


def run_train(args, use: str = USE) -> int:
    """Train on ``args.scans`` and write ``args.out``; ``use`` ("roads" or "objects") names the
    classes the training set must hold."""
    from pathlib import Path

    from .. import params
    from ..io.registry import check_writable
    from ..semantic.features import FeatureParams
    from ..semantic.model import ModelParams
    from ..semantic.training import OBJECTS_CLASSES, ROADS_CLASSES, train

    model_params = params.from_args(ModelParams, args, prefix="model_")
    feature_params = params.from_args(FeatureParams, args, prefix="feature_")
    out = Path(args.out)
    check_writable(out, inputs=[Path(s) for s in args.scans])
    required = ROADS_CLASSES if use == "roads" else OBJECTS_CLASSES
    model = train(args.scans, out, model_params, feature_params, required=required, label_set=args.label_set,
                  cache_dir=args.cache, description=f"curbside {use} train on {len(args.scans)} inputs")
    t = model.training
    print(f"trained {model_params.method} on {t['samples']} voxels of {len(t['scans'])} scans "
          f"({t['fit_seconds']:.1f} s) -> {out}")
    return 0


def main(argv=None, use: str = USE) -> int:
    """Standalone entry (until the lead wires the command): parse ``argv`` and run, CurbsideError -> exit 2."""
    from ..errors import CurbsideError

    parser = argparse.ArgumentParser(prog=f"curbside {use} train", description=__doc__.splitlines()[0])
    add_train_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_train(args, use)
    except CurbsideError as exc:
        print(f"curbside {use} train: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
