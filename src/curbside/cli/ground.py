"""``curbside ground IN OUT [--method csf|histogram|plane|smrf] [--METHOD-PARAMETER ...] [--dtm DTM.asc]``.

Writes OUT with class 2 on ground points; every input point is kept, in order.  Each method's
parameters come from its dataclass, prefixed by the method name (``--csf-cloth-resolution``).
"""
from __future__ import annotations

import dataclasses

from .args import add_max_memory, apply_max_memory

METHOD_NAMES = ["csf", "histogram", "plane", "smrf"]


def _param_classes():
    # Light imports only: the dataclasses live beside numba kernels, but the kernels compile lazily.
    from ..ground import METHODS

    return {name: METHODS[name][0] for name in METHOD_NAMES}


def add_parser(sub) -> None:
    from .. import params

    parser = sub.add_parser(
        "ground", help="classify ground points (CSF, histogram threshold, local plane, SMRF)",
        description="Classify ground: OUT gets class 2 on ground points, every other point keeps its class "
                    "(1 where it had none). Parameters of each method carry its name as prefix.")
    parser.add_argument("input", metavar="IN", help="input point cloud")
    parser.add_argument("output", metavar="OUT", help="output point cloud (format from the extension)")
    parser.add_argument("--method", choices=METHOD_NAMES, default="csf",
                        help="csf: cloth simulation (default); histogram: height threshold above the elevation "
                             "peak; plane: RANSAC local planes; smrf: morphological, best on airborne tiles")
    parser.add_argument("--preset", choices=["airborne", "street-frame"],
                        help="start from a measured parameter set: airborne (ISPRS samples; csf, smrf) or "
                             "street-frame (VLP-16 frames; csf); options given explicitly still win")
    parser.add_argument("--dtm", metavar="DTM", help="also write the fitted surface as .asc (ESRI ASCII grid) or .npz")
    add_max_memory(parser)
    for name, cls in _param_classes().items():
        params.add_arguments(parser, cls, prefix=f"{name}_", only_given=True)  # a preset yields to what is given
    parser.set_defaults(run=run)


def method_params(args):
    """The chosen method's parameters; an option of another method that was changed is an error."""
    from .. import params
    from ..errors import ParameterError

    chosen = None
    for name, cls in _param_classes().items():
        if name == args.method:
            chosen = params.from_args(cls, args, prefix=f"{name}_")
            preset = getattr(args, "preset", None)
            if preset:
                from ..ground import PRESETS

                if name not in PRESETS[preset]:
                    raise ParameterError(f"preset {preset!r} has no parameters for --method {name}; it covers "
                                         f"{', '.join(PRESETS[preset])}")
                base = PRESETS[preset][name]
                given = {f.name: getattr(chosen, f.name) for f in dataclasses.fields(cls) if hasattr(args, f"{name}_{f.name}")}
                chosen = dataclasses.replace(base, **given)
            continue
        for f in dataclasses.fields(cls):
            if hasattr(args, f"{name}_{f.name}"):
                raise ParameterError(f"--{name}-{f.name.replace('_', '-')} applies to --method {name}, "
                                     f"not --method {args.method}")
    return chosen


def run(args) -> int:
    from pathlib import Path

    import curbside
    from ..errors import InputFileError, ParameterError
    from ..ground import apply_ground, classify_ground
    from ..io.registry import check_writable, output_transaction

    apply_max_memory(args)
    params = method_params(args)
    if args.dtm and Path(args.dtm).suffix.lower() not in (".asc", ".npz"):
        raise ParameterError(f"--dtm {args.dtm}: the DTM is written as .asc (ESRI ASCII grid) or .npz; "
                             "GeoTIFF needs rasterio, which is not installed")
    src, dst = Path(args.input), Path(args.output)
    check_writable(dst, inputs=[src])
    if args.dtm:
        check_writable(args.dtm, inputs=[src])
    # OUT and the DTM appear together or not at all (a full disk while writing the DTM removes OUT)
    with output_transaction(files=[dst] + ([Path(args.dtm)] if args.dtm else [])):
        cloud = curbside.read(src)
        result = classify_ground(cloud, args.method, params)
        if args.dtm and result.surface is None:
            raise InputFileError(f"method {args.method} makes no surface to write to {args.dtm}")
        curbside.write(apply_ground(cloud, result), dst)
        if args.dtm:
            result.surface.write(args.dtm)
    print(f"{result.summary()}; wrote {dst}")
    if args.dtm:
        ny, nx = result.surface.shape
        print(f"wrote the {nx} x {ny} surface at {result.surface.resolution:g} m to {args.dtm}")
    return 0
