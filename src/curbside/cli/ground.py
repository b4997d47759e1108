"""``curbside ground IN OUT [--method auto|csf|histogram|plane|smrf] [--METHOD-PARAMETER ...] [--dtm DTM.tif]``.

Writes OUT with class 2 on ground points; every input point is kept, in order.  Each method's
parameters come from its dataclass, prefixed by the method name (``--csf-cloth-resolution``).
``--method auto`` (the default) measures what the data is (:mod:`curbside.datakind`) and picks
the method and settings for it (:func:`curbside.ground.choose_method`); the log and the summary
say which and why.  A CRS in degrees or feet is refused with the fix (as ``curbside objects`` does).
"""
from __future__ import annotations

import dataclasses

from .args import add_max_memory, apply_max_memory

METHOD_NAMES = ["csf", "histogram", "plane", "smrf"]
DTM_SUFFIXES = (".tif", ".tiff", ".asc", ".npz")


def _param_classes():
    # Light imports only: ground.params holds the dataclasses without the numba kernels.
    from ..ground.params import PARAM_CLASSES

    return {name: PARAM_CLASSES[name] for name in METHOD_NAMES}


def add_parser(sub) -> None:
    from .. import params

    parser = sub.add_parser(
        "ground", help="classify ground points (CSF, histogram threshold, local plane, SMRF)",
        description="Classify ground: OUT gets class 2 on ground points, every other point keeps its class "
                    "(1 where it had none). Parameters of each method carry its name as prefix.")
    parser.add_argument("input", metavar="IN", help="input point cloud")
    parser.add_argument("output", metavar="OUT", help="output point cloud (format from the extension)")
    parser.add_argument("--method", choices=["auto"] + METHOD_NAMES, default="auto",
                        help="auto (default): from what the data is, SMRF with airborne settings on an airborne tile, "
                             "the street-frame CSF on a frame from a sensor at the origin, CSF otherwise; csf: cloth "
                             "simulation; histogram: height threshold above the elevation peak; plane: RANSAC local "
                             "planes; smrf: morphological, best on airborne tiles")
    parser.add_argument("--data-kind", default="auto", choices=["auto", "airborne_tile", "street_frame", "ground_scan"],
                        help="what the data is, for --method auto (default: measured from the points)")
    parser.add_argument("--preset", choices=["airborne", "street-frame"],
                        help="start from a measured parameter set: airborne (ISPRS samples; csf, smrf) or "
                             "street-frame (VLP-16 frames; csf); options given explicitly still win")
    parser.add_argument("--dtm", metavar="DTM", help="also write the fitted surface: .tif (Cloud Optimized GeoTIFF with "
                                                     "the CRS and nodata), .asc (ESRI ASCII grid + .prj) or .npz")
    add_max_memory(parser)
    for name, cls in _param_classes().items():
        params.add_arguments(parser, cls, prefix=f"{name}_", only_given=True)  # a preset yields to what is given
    parser.set_defaults(run=run)


def method_params(args, method: str | None = None, why: str = ""):
    """The chosen method's parameters; an option of another method that was changed is an error.

    ``method`` is the method --method auto picked (``why`` says why), None for an explicit --method."""
    from .. import params
    from ..errors import ParameterError

    method = method or (args.method if args.method != "auto" else implied_method(args))
    chosen = None
    for name, cls in _param_classes().items():
        if name == method:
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
                picked = f" (picked by --method auto: {why})" if why else ""
                raise ParameterError(f"--{name}-{f.name.replace('_', '-')} applies to --method {name}, "
                                     f"not --method {method}{picked}; give --method {name}")
    return chosen


def implied_method(args) -> str | None:
    """Under --method auto, the method the options name: the only one whose options were given, or
    the only one a --preset covers; None where the data must decide."""
    from ..errors import ParameterError

    given = [name for name, cls in _param_classes().items()
             if any(hasattr(args, f"{name}_{f.name}") for f in dataclasses.fields(cls))]
    if len(given) > 1:
        raise ParameterError(f"options of several methods given ({', '.join(given)}); give --method and its options only")
    preset = getattr(args, "preset", None)
    if preset:
        from ..ground import PRESETS

        covered = list(PRESETS[preset])
        if given and given[0] not in covered:
            raise ParameterError(f"preset {preset!r} has no parameters for --method {given[0]}; it covers {', '.join(covered)}")
        if len(covered) == 1:
            return covered[0]
    return given[0] if given else None


def pick(args, cloud):
    """(method, params, why): the explicit --method with its options, or what auto picks for the data."""
    if args.method != "auto":
        return args.method, method_params(args), f"--method {args.method}"
    from ..datakind import resolve
    from ..ground import choose_method

    kind = resolve(cloud, args.data_kind)
    method, params, why = choose_method(kind)
    implied = implied_method(args)
    if implied:
        given = method_params(args, implied)
        if implied == method and not getattr(args, "preset", None):
            # the data's settings for that method, with the options given on top
            names = [f.name for f in dataclasses.fields(given) if hasattr(args, f"{implied}_{f.name}")]
            return implied, dataclasses.replace(params, **{n: getattr(given, n) for n in names}), \
                f"{why}, with the options given ({kind.summary()})"
        return implied, given, f"--method auto: {implied}, the method the options given name"
    preset = getattr(args, "preset", None)
    if preset:  # the preset's settings for the method the data asks for
        from ..errors import ParameterError
        from ..ground import PRESETS

        if method not in PRESETS[preset]:
            raise ParameterError(f"--method auto picked {method} ({why}), which preset {preset!r} does not cover; "
                                 "give --method")
        params = method_params(args, method, why)
    return method, params, f"{why} ({kind.summary()})"


def run(args) -> int:
    import logging
    from pathlib import Path

    import curbside
    from ..datakind import require_metres
    from ..errors import InputFileError, ParameterError
    from ..ground import apply_ground, classify_ground
    from ..io.registry import check_writable, output_transaction
    from .args import emit_summary

    apply_max_memory(args)
    # bad options are reported before the input is read
    if args.method != "auto":
        method_params(args)
    else:
        implied_method(args)
    if args.dtm and Path(args.dtm).suffix.lower() not in DTM_SUFFIXES:
        raise ParameterError(f"--dtm {args.dtm}: name the DTM .tif (GeoTIFF), .asc (ESRI ASCII grid) or .npz")
    src, dst = Path(args.input), Path(args.output)
    check_writable(dst, inputs=[src])
    if args.dtm:
        check_writable(args.dtm, inputs=[src])
    # OUT and the DTM appear together or not at all (a full disk while writing the DTM removes OUT)
    with output_transaction(files=[dst] + ([Path(args.dtm)] if args.dtm else [])):
        cloud = curbside.read(src)
        require_metres(cloud, "ground", src)  # cloth, cells and thresholds are metres
        method, params, why = pick(args, cloud)
        logging.getLogger(__name__).info("ground: %s", why)
        result = classify_ground(cloud, method, params)
        if args.dtm and result.surface is None:
            raise InputFileError(f"method {method} makes no surface to write to {args.dtm}")
        curbside.write(apply_ground(cloud, result), dst)
        if args.dtm:
            result.surface.write(args.dtm)
    text = f"{result.summary()}; wrote {dst}\nmethod: {why}"
    summary = {"method": method, "why": why, "params": dataclasses.asdict(params), "points": len(result.mask),
               "ground_points": result.n_ground, "output": str(dst)}
    if args.dtm:
        ny, nx = result.surface.shape
        text += f"\nwrote the {nx} x {ny} surface at {result.surface.resolution:g} m to {args.dtm}"
        summary["dtm"] = str(args.dtm)
    emit_summary(args, summary, text)
    return 0
