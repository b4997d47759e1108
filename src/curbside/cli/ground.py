"""``curbside ground IN... OUT [--method auto|csf|histogram|plane|smrf] [--METHOD-PARAMETER ...] [--dtm DTM.tif]
[--tile M] [--buffer M] [--workers N] [--scheduler tcp://HOST:PORT]``.

Writes OUT with class 2 on ground points; every input point is kept.  Each method's
parameters come from its dataclass, prefixed by the method name (``--csf-cloth-resolution``).
``--method auto`` (the default) measures what the data is (:mod:`curbside.datakind`) and picks
the method and settings for it (:func:`curbside.ground.choose_method`); the log and the summary
say which and why.  A CRS in degrees or feet is refused with the fix (as ``curbside objects`` does).

One small file is read whole and written in its own point order, as always.  Several files, a
folder, a glob, a tiling option (``--tile``, ``--buffer``, ``--workers`` > 1, ``--scheduler``), an
output folder or a file too large for memory run on the tile engine (:func:`curbside.pipeline.run_tiled`):
tiles with the stage's declared buffer, bounded memory, a local pool or Dask, resumable; OUT is one
merged LAS/LAZ (``.copc.laz``: COPC) or, for a folder, one file per tile.  SMRF and CSF declare their
buffer and run tiled; the other methods have no declared reach and run untiled only.  What SMRF's
airborne settings measure on the cloud (the slope from the terrain steepness, the terrain-segment
test's point spacing) a tiled run measures once and gives every tile: one file whole, as its untiled run
does; several, on up to 16 files spread over the mosaic (each on its central 256 m), pooled; the
segment test links points only within blocks of ``terrain_block`` m (tiles are whole blocks) and
searches ground within ``terrain_search`` m (in the buffer), so a tiled run of one file gives the
untiled run's labels.  Both paths print the method, why, and every parameter as the options that
give it (the measured values as plain numbers).
"""
from __future__ import annotations

import dataclasses

from .args import add_max_memory, apply_max_memory
from .args import workers as _workers

METHOD_NAMES = ["csf", "histogram", "plane", "smrf"]
DTM_SUFFIXES = (".tif", ".tiff", ".asc", ".npz")
TILED_METHODS = ("csf", "smrf")  # the methods the tile engine has as stages (pipeline.stages)
# Memory an untiled ground run holds per point, as the tile engine budgets a buffered tile's point
# (pipeline.run.BYTES_PER_TILE_POINT): measured, peak RSS grew 124 bytes a point with SMRF from 124,668 to
# 497,918 points (SemanticKITTI frames, x y z only); twice that leaves room for a LAS file's other columns.
UNTILED_BYTES_PER_POINT = 250


def _param_classes():
    # Light imports only: ground.params holds the dataclasses without the numba kernels.
    from ..ground.params import PARAM_CLASSES

    return {name: PARAM_CLASSES[name] for name in METHOD_NAMES}


def add_parser(sub) -> None:
    """Add ``curbside ground``'s parser (its options and help) to the subparsers ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``curbside`` command's subparsers.
    """
    from .. import params

    parser = sub.add_parser(
        "ground", help="classify ground points (CSF, histogram threshold, local plane, SMRF)",
        description="Classify ground: OUT gets class 2 on ground points, every other point keeps its class "
                    "(1 where it had none). Parameters of each method carry its name as prefix.")
    parser.add_argument("input", metavar="IN", nargs="+",
                        help="input point cloud; several files, a folder or a glob (LAS/LAZ/COPC) run tile by tile")
    parser.add_argument("output", metavar="OUT", help="output point cloud (format from the extension); a tiled run "
                                                      "writes one merged .las/.laz/.copc.laz, or a folder of tiles")
    parser.add_argument("--method", choices=["auto"] + METHOD_NAMES, default="auto",
                        help="auto (default): from what the data is, SMRF with airborne settings on an airborne tile, "
                             "the street-frame CSF on a frame from a sensor at the origin, CSF otherwise; csf: cloth "
                             "simulation (tiled, not exact: the cloth is not local, tiles can differ from an untiled "
                             "run); histogram: height threshold above the elevation peak; plane: RANSAC local "
                             "planes; smrf: morphological, best on airborne tiles")
    parser.add_argument("--data-kind", default="auto", choices=["auto", "airborne_tile", "street_frame", "ground_scan"],
                        help="what the data is, for --method auto (default: measured from the points)")
    parser.add_argument("--preset", choices=["airborne", "street-frame"],
                        help="start from a measured parameter set: airborne (ISPRS samples; csf, smrf) or "
                             "street-frame (VLP-16 frames; csf); options given explicitly still win")
    parser.add_argument("--dtm", metavar="DTM", help="also write the fitted surface: .tif (Cloud Optimized GeoTIFF with "
                                                     "the CRS and nodata), .asc (ESRI ASCII grid + .prj) or .npz")
    add_max_memory(parser)
    add_tile_options(parser)
    from ..pipeline.stages import SMRFReach

    params.add_arguments(parser, SMRFReach, only_given=True)  # tiled SMRF's hole term
    for name, cls in _param_classes().items():
        params.add_arguments(parser, cls, prefix=f"{name}_", only_given=True)  # a preset yields to what is given
    parser.set_defaults(run=run)


def add_tile_options(parser, default_tile: float = 512.0) -> None:
    """--tile/--tile-size, --buffer, --workers, --scheduler: the tile engine's options of a stage command.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The stage command's parser.
    default_tile : float
        The tile size (m) the help names as the default.
    """
    tiles = parser.add_argument_group("tiled runs (the tile engine: many files, files larger than memory, clusters)")
    tiles.add_argument("--tile", "--tile-size", dest="tile_size", type=float, metavar="M",
                       help=f"run tile by tile with tiles of M metres (default for a tiled run: {default_tile:g} m, or "
                            "the largest tile that fits the memory limit)")
    tiles.add_argument("--buffer", type=float, metavar="M",
                       help="tile buffer, m (default: what the stage declares; a smaller one is refused)")
    tiles.add_argument("--workers", type=_workers, metavar="N", help="local worker processes for the tiles (default 1)")
    tiles.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the tiles on a Dask cluster, tcp://HOST:PORT (needs curbside[cluster])")


def check_tile_options(args) -> None:
    """ParameterError in one line for a --tile that is not a positive number of metres (0 included: it is
    not 'the default') or a --scheduler that is not a Dask address, before anything is read or made.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options (``tile_size``, ``buffer``, ``scheduler`` where the command has them).
    """
    import math

    from ..errors import ParameterError
    from ..pipeline.executor import check_scheduler_address

    from ..pipeline.tiles import check_buffer

    tile = getattr(args, "tile_size", None)
    if tile is not None and not (tile > 0 and math.isfinite(tile)):
        raise ParameterError(f"--tile {tile:g}: the tile size must be a positive number of metres; leave --tile out "
                             "for the default (the largest tile that fits the memory limit)")
    if getattr(args, "buffer", None) is not None:
        check_buffer(args.buffer)  # NaN, infinite or negative: one line, not a traceback from the tile planner
    check_scheduler_address(getattr(args, "scheduler", None))


def check_tile_for(stage, args) -> None:
    """A given --tile against the stage's grid: from one grid block (a smaller one was rounded up to a
    block without a word) to the engine's largest tile (pipeline.tiles.check_tile_size).

    Parameters
    ----------
    stage
        The tiled stage (gives ``grid_align()`` and ``name``).
    args : argparse.Namespace
        The parsed options; nothing is checked where --tile was not given.
    """
    from ..pipeline.tiles import check_tile_size

    if getattr(args, "tile_size", None) is not None:
        check_tile_size(args.tile_size, stage.grid_align(), "--tile", stage.name)


def options_on_top(base, given: dict, source: str, args=None):
    """``base`` with the options ``given`` on top, where a steeper ``--smrf-slope`` than the terrain-segment slope
    ``base`` brings is named as the user's option (SMRFParams would name its fields).

    Parameters
    ----------
    base : dataclass
        The preset's or the data's settings.
    given : dict
        Field name -> value of the options given on the command line.
    source : str
        Where ``base`` came from, for the error.
    args : argparse.Namespace, optional
        The parsed options (not read; kept for the callers).

    Returns
    -------
    dataclass
        ``base`` with ``given`` replaced.
    """
    from ..errors import ParameterError

    if "slope" in given and given.get("slope_steepness"):
        # the measured slope replaces the one given: running both would drop --smrf-slope without a word
        raise ParameterError("--smrf-slope and --smrf-slope-steepness both set the slope: give one of them "
                             "(--smrf-slope-steepness 0 keeps the given slope)")
    if "slope" in given and "slope_steepness" not in given and getattr(base, "slope_steepness", 0.0):
        given = {**given, "slope_steepness": 0.0}  # a slope given wins over the measured one
    terrain = getattr(base, "terrain_slope", 0.0)
    if "terrain_slope" not in given and "slope" in given and 0 < terrain <= given["slope"]:
        raise ParameterError(f"--smrf-slope {given['slope']:g} is not below the terrain-segment slope {terrain:g} of "
                             f"{source}: give a steeper --smrf-terrain-slope, or --smrf-terrain-slope 0 to turn the "
                             "segment test off")
    return dataclasses.replace(base, **given)


def method_params(args, method: str | None = None, why: str = ""):
    """The chosen method's parameters; an option of another method that was changed is an error.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options (an option given is an attribute; --preset where given).
    method : str, optional
        The method --method auto picked; None for an explicit --method (or the method the options imply).
    why : str
        Why --method auto picked it, for the error.

    Returns
    -------
    dataclass or None
        The method's parameters: the preset's (where given) with the options given on top, or the
        dataclass defaults with them; None where no method is named or implied.
    """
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
                chosen = options_on_top(base, given, f"preset {preset!r}", args)
            continue
        for f in dataclasses.fields(cls):
            if hasattr(args, f"{name}_{f.name}"):
                picked = f" (picked by --method auto: {why})" if why else ""
                raise ParameterError(f"--{name}-{f.name.replace('_', '-')} applies to --method {name}, "
                                     f"not --method {method}{picked}; give --method {name}")
    return chosen


def implied_method(args) -> str | None:
    """Under --method auto, the method the options name: the only one whose options were given, or
    the only one a --preset covers; None where the data must decide.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.

    Returns
    -------
    str or None
        The method's name (ParameterError for options of several methods, or of a method the preset
        does not cover).
    """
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
    """(method, params, why): the explicit --method with its options, or what auto picks for the data.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.
    cloud : Cloud or (N, 3) array
        The data --method auto measures (:func:`curbside.datakind.resolve`).

    Returns
    -------
    method : str
        The ground method.
    params : dataclass
        Its parameters.
    why : str
        Why (the data's kind and its measures, or the options given).
    """
    if args.method != "auto":
        return args.method, method_params(args), f"--method {args.method}"
    from ..datakind import resolve
    from ..ground import choose_method

    kind = resolve(cloud, args.data_kind)
    if args.data_kind == "street_frame":
        check_sensor_at_origin(cloud)
    method, params, why = choose_method(kind)
    implied = implied_method(args)
    if implied:
        given = method_params(args, implied)
        if implied == method and not getattr(args, "preset", None):
            # the data's settings for that method, with the options given on top
            names = [f.name for f in dataclasses.fields(given) if hasattr(args, f"{implied}_{f.name}")]
            return implied, options_on_top(params, {n: getattr(given, n) for n in names}, "the airborne settings", args), \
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


def check_sensor_at_origin(cloud) -> None:
    """DataKindError in one line where ``--data-kind street_frame`` is given for points whose sensor is plainly not at
    (0, 0, 0): the footprint lies more than datakind.MAX_ORIGIN_GAP m from it (a frame moved by its pose, a tile in
    national coordinates).  The street-frame settings were chosen on frames around their sensor.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array
        The points.
    """
    from ..datakind import MAX_ORIGIN_GAP, STREET_FRAME, DataKindError, describe

    measured = describe(cloud)
    gap = measured.measures.get("origin_to_footprint_m", 0.0)
    if measured.kind != STREET_FRAME and gap > MAX_ORIGIN_GAP:
        raise DataKindError(f"--data-kind street_frame names a frame from a sensor at (0, 0, 0), but (0, 0) lies "
                            f"{gap:.0f} m from these points ({measured.words}): give the frame in its sensor's "
                            "coordinates (before a pose moved it), or leave --data-kind out to measure what it is")


def run(args) -> int:
    """Run ``curbside ground`` with the parsed ``args``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit status: 0, or 1 where a tile failed (bad options and input raise CurbsideError).
    """
    from pathlib import Path

    from ..errors import ParameterError

    apply_max_memory(args)
    why_tiled = tiled_reason(args.input, args, Path(args.output))
    # bad options are reported before the input is read
    if args.method != "auto":
        method_params(args)
    else:
        implied_method(args)
    _smrf_reach(args, args.method if args.method != "auto" else implied_method(args) or "smrf")
    if args.dtm and Path(args.dtm).suffix.lower() not in DTM_SUFFIXES:
        raise ParameterError(f"--dtm {args.dtm}: name the DTM .tif (GeoTIFF), .asc (ESRI ASCII grid) or .npz")
    if why_tiled:
        return _run_tiled(args, why_tiled)
    return _run_whole(args, Path(args.input[0]), Path(args.output))


def tiled_reason(inputs, args, out=None, bytes_per_point: float = UNTILED_BYTES_PER_POINT) -> str:
    """Why this run goes on the tile engine ("" for one small file read whole, as before).

    Parameters
    ----------
    inputs : list of str
        The input paths or glob patterns as given on the command line.
    args : argparse.Namespace
        Carries the tiling options (tile_size, buffer, workers, scheduler).
    out : pathlib.Path, optional
        The output point file or folder (a folder of tiles is tiled), or None where the output is always a folder.
    bytes_per_point : float
        Memory one point takes when the file is read whole; a file whose header count times this exceeds
        the memory limit is tiled.

    Returns
    -------
    str
        The reason (e.g. "3 inputs", "--workers 2"), or "" where the input is read whole.
    """
    from pathlib import Path

    if len(inputs) > 1:
        return f"{len(inputs)} inputs"
    first = Path(inputs[0])
    if first.is_dir() or (not first.exists() and any(ch in inputs[0] for ch in "*?[")):
        return f"{inputs[0]} names several files"
    given = [f"--{name.replace('_size', '')} {value}" for name, value in
             (("tile_size", args.tile_size), ("buffer", args.buffer), ("scheduler", args.scheduler)) if value is not None]
    if (args.workers or 1) > 1:
        given.append(f"--workers {args.workers}")
    if given:
        return ", ".join(given)
    if out is not None and (out.is_dir() or not out.suffix):
        return f"{out} is a folder (one file per tile)"
    points = _header_points(first)
    if points is not None:
        from ..params import memory_limit

        if points * bytes_per_point > memory_limit():
            return f"{first} ({points:,} points) is larger than the memory limit allows whole"
    return ""


def _header_points(path) -> int | None:
    """The point count a LAS/LAZ header states, None for other formats or an unreadable header."""
    if path.suffix.lower() not in (".las", ".laz") or not path.is_file():
        return None
    import laspy

    try:
        with laspy.open(path) as reader:
            return int(reader.header.point_count)
    except Exception:  # noqa: BLE001 - the whole-file reader then gives the file's own error
        return None


def _run_whole(args, src, dst) -> int:
    """One file in memory, its points in their own order (the command as it always ran)."""
    import logging
    from pathlib import Path

    import curbside
    from ..datakind import require_metres
    from ..errors import InputFileError
    from ..ground import apply_ground, classify_ground
    from ..io.registry import check_writable, output_transaction
    from .args import emit_summary

    check_writable(dst, inputs=[src])
    if args.dtm:
        check_writable(args.dtm, inputs=[src])
    # OUT and the DTM appear together or not at all (a full disk while writing the DTM removes OUT)
    with output_transaction(files=[dst] + ([Path(args.dtm)] if args.dtm else [])):
        cloud = curbside.read(src)
        require_metres(cloud, "ground", src)  # cloth, cells and thresholds are metres
        method, params, why = pick(args, cloud)
        logging.getLogger(__name__).info("ground: %s", why)
        _max_hole_untiled(args, method, why)
        result = classify_ground(cloud, method, params)
        if args.dtm and result.surface is None:
            raise InputFileError(f"method {method} makes no surface to write to {args.dtm}")
        curbside.write(apply_ground(cloud, result), dst)
        if args.dtm:
            result.surface.write(args.dtm)
    if "steepness" in result.info:  # the slope measured (smrf slope_steepness): the settings run are printed
        why = f"{why}; {measured_slope_words(params, result.params, result.info['steepness'])}"
    if method == "smrf":  # what SMRF measured (slope, point spacing) made plain: the line repeats the run
        params = result.params
    text = f"{result.summary()}; wrote {dst}\nmethod: {why}\n{params_line(method, params)}"
    summary = {"method": method, "why": why, "params": dataclasses.asdict(params), "points": len(result.mask),
               "ground_points": result.n_ground, "output": str(dst)}
    if args.dtm:
        ny, nx = result.surface.shape
        text += f"\nwrote the {nx} x {ny} surface at {result.surface.resolution:g} m to {args.dtm}"
        summary["dtm"] = str(args.dtm)
    emit_summary(args, summary, text)
    return 0


def _run_tiled(args, reason: str) -> int:
    """The inputs tile by tile on the engine (pipeline.run_tiled) into one merged file or a folder of tiles."""
    import logging
    from pathlib import Path

    from ..errors import ParameterError
    from ..pipeline import GroundStage, index_inputs
    from ..pipeline.run import DEFAULT_TILE_SIZE, run_tiled
    from .args import emit_summary

    log = logging.getLogger(__name__)
    if args.dtm:
        raise ParameterError(f"--dtm is written by an untiled run only ({reason} makes this one tiled): run one file "
                             "without --tile/--buffer/--workers/--scheduler, or leave --dtm out")
    dst = Path(args.output)
    check_tiled_output(dst)
    check_tile_options(args)  # a typo is one line before the inputs are read
    catalog = index_inputs(args.input)  # headers only: CRSs, overlaps and unreadable files named before any work
    require_metres_catalog(catalog, "ground")
    method, params, why = _pick_tiled(args, catalog)
    stage = GroundStage(method, params, _smrf_reach(args, method))
    check_tile_for(stage, args)
    if method == "csf":
        from ..pipeline.stages import CSF_WARNING

        log.warning("%s", CSF_WARNING)
    log.info("ground on the tile engine (%s): %s", reason, why)
    tile_size = args.tile_size or fitting_tile_size(catalog, stage, args.buffer, DEFAULT_TILE_SIZE, args.workers or 1,
                                                    "--max-hole" if method == "smrf" else "--buffer")
    report = run_tiled(args.input, stage, dst, tile_size, args.buffer, args.workers or 1, args.scheduler)
    ground = report.classes.get(2, 0)
    total = report.seconds.get("total", 0.0)
    lines = [f"{stage.name}: {ground:,} of {report.points:,} points ground ({100 * ground / max(report.points, 1):.1f} %) "
             f"in {report.tiles} tiles of {report.tile_size:g} m, buffer {report.buffer:g} m ({report.done} run, "
             f"{report.skipped} already done) on {report.executor} in {total:.1f} s"]
    lines += [f"  FAILED {f.message()}" for f in report.failed]
    wrote = report.outputs[0] if len(report.outputs) == 1 and not report.failed else f"{len(report.outputs)} tiles to {dst}"
    lines += [f"wrote {wrote}", f"method: {why}", params_line(method, params)]
    emit_summary(args, {"method": method, "why": why, "params": dataclasses.asdict(params), "points": report.points,
                        "ground_points": ground, "output": str(dst), "tiled": reason, "tiles": report.tiles,
                        "tiles_run": report.done, "skipped": report.skipped, "tile_size_m": report.tile_size,
                        "buffer_m": report.buffer, "executor": report.executor,
                        "failed": [f.message() for f in report.failed], "outputs": report.outputs}, "\n".join(lines))
    return 1 if report.failed else 0


def fitting_tile_size(catalog, stage, buffer, default: float, workers: int = 1, reach_option: str = "--buffer") -> float:
    """``default``, or the largest tile (a whole number of the stage's grid blocks) whose buffered points fit
    the memory limit with ``workers`` tiles at once.

    Where the buffer alone leaves no tile room, a ParameterError naming the buffer and ``reach_option`` (the
    option that sets it, e.g. --max-object-size): a smaller tile cannot help then.

    Parameters
    ----------
    catalog
        The input catalog; its ``bounds`` and ``point_count`` give the mean point density.
    stage
        The tiled stage; gives ``grid_align()``, ``required_buffer()`` and ``reach_reason()``.
    buffer : float or None
        The buffer (m) asked for with --buffer, or None for the stage's required buffer.
    default : float
        The tile size (m) used where it fits.
    workers : int
        Tiles held in memory at once.
    reach_option : str
        The option named in the error when the stage's own reach is what does not fit.

    Returns
    -------
    float
        The tile side in metres.
    """
    import math

    from ..errors import ParameterError
    from ..params import format_bytes, memory_limit
    from ..pipeline.run import BYTES_PER_TILE_POINT
    from ..pipeline.tiles import round_up

    align = stage.grid_align()
    halo = round_up(stage.required_buffer() if buffer is None else buffer, align)
    x0, y0, x1, y1 = catalog.bounds
    density = catalog.point_count / max((x1 - x0) * (y1 - y0), 1.0)
    side = math.sqrt(memory_limit() / (BYTES_PER_TILE_POINT * max(workers, 1) * max(density, 1e-9)))
    fits = math.floor((side - 2 * halo) / align) * align if align > 0 else side - 2 * halo
    if fits >= align and fits > 0:
        return float(min(default, fits))
    if align > 0 and _smallest_tile_fits(stage, halo, align, density, workers):
        return float(min(default, align))  # the engine's budget (a reduced ring) lets the smallest tile run
    why = f"--buffer {buffer:g}" if buffer is not None else f"{stage.name} needs: {stage.reach_reason()}"
    options = reach_option if buffer is None else "--buffer"
    raise ParameterError(f"no tile fits the memory limit ({format_bytes(memory_limit())} for {max(workers, 1)} "
                         f"worker(s)): the {halo:g} m buffer ({why}) alone holds more points than that at "
                         f"{density:.1f} points/m2; lower {options} or raise --max-memory")


def _smallest_tile_fits(stage, halo: float, tile: float, density: float, workers: int) -> bool:
    """Whether a ``tile`` m tile with its ``halo`` fits the memory limit as the engine budgets it
    (pipeline.run._check_tile_memory: beyond a reduced ring's point reach, one point per cell)."""
    from ..params import memory_limit
    from ..pipeline.run import BYTES_PER_TILE_POINT, stage_ring

    side = tile + 2 * halo
    points = density * side * side
    ring = stage_ring(stage)
    if ring is not None:
        inner = tile + 2 * ring[0]
        points = density * inner * inner + min(density, 1.0 / ring[1] ** 2) * (side * side - inner * inner)
    return points * BYTES_PER_TILE_POINT * max(workers, 1) <= memory_limit()


def _smrf_reach(args, method: str, why: str = ""):
    """--max-hole for a tiled SMRF (the default where not given); an error with another method
    (``why``: why --method auto picked it) or a value out of range, naming --max-hole."""
    from .. import params
    from ..errors import ParameterError
    from ..pipeline.stages import SMRFReach

    if not hasattr(args, "max_hole"):
        return SMRFReach()
    if method != "smrf":
        picked = f" (picked by --method auto: {why})" if why else ""
        raise ParameterError(f"--max-hole applies to a tiled --method smrf, not {method}{picked}; leave --max-hole out "
                             "or give --method smrf")
    return params.from_args(SMRFReach, args)


def _max_hole_untiled(args, method: str, why: str) -> None:
    """--max-hole on a file read whole: an error with another method than SMRF, else a one-line warning.

    It is not applied, by design: --max-hole is how far a tile reads past its core so that SMRF's
    fill under a region without ground (Gauss-Seidel sweeps over the whole connected region, coarse
    to fine) sees what the untiled fill sees.  The untiled run is the reference a tiled run equals;
    a tile's fill is cut at its buffer's edge, which lies elsewhere for every tile, so no bound on
    the untiled fill could be "the same as tiled", and bounding it would only move the untiled
    labels away from Pingel et al.'s filter and from every tiled run whose buffer covers its holes."""
    import logging

    if not hasattr(args, "max_hole"):
        return
    _smrf_reach(args, method, why)  # another method: the same error as a tiled run's
    logging.getLogger(__name__).warning(
        "--max-hole %g only sizes a tiled SMRF run's buffer; this file is read whole, so every hole is filled from its "
        "whole rim (what a tiled run gives where --max-hole covers the widest hole): it has no effect here",
        args.max_hole)


def check_tiled_output(dst) -> None:
    """A tiled run writes one .las/.laz/.copc.laz or a folder of tiles; anything else is refused before work.

    Parameters
    ----------
    dst : pathlib.Path
        The output file or folder (ParameterError for another format or an unwritable place).
    """
    from ..errors import ParameterError
    from ..io.registry import check_folder_writable

    if dst.suffix and not dst.is_dir() and dst.suffix.lower() not in (".las", ".laz"):
        raise ParameterError(f"{dst}: a tiled run writes one merged .las, .laz or .copc.laz, or a folder of tiles "
                             "(a name without an extension); convert the result afterwards (curbside convert)")
    check_folder_writable(dst if not dst.suffix else dst.parent, target=dst)


def require_metres_catalog(catalog, command: str) -> None:
    """require_metres on the catalogue's CRS (a cloud of its two corners gives the UTM hint).

    Parameters
    ----------
    catalog
        The indexed inputs (``crs``, ``bounds``, ``files``).
    command : str
        The command's name, for the error.
    """
    import numpy as np

    from ..cloud import Cloud
    from ..datakind import require_metres

    if catalog.crs is None:
        return
    x0, y0, x1, y1 = catalog.bounds
    require_metres(Cloud(np.array([[x0, y0, 0.0], [x1, y1, 0.0]]), crs=catalog.crs), command, catalog.files[0].path)


def _pick_tiled(args, catalog):
    """(method, params, why) for every tile: the explicit --method, or what --method auto picks measuring the first file."""
    from ..errors import ParameterError

    first, xyz = catalog.files[0], None
    if args.method != "auto":
        method, params, why = args.method, method_params(args), f"--method {args.method}"
    else:
        xyz = _first_file_xyz(first)
        method, params, why = pick(args, xyz)
        why = f"{why}; measured on {first.path}"
    if method not in TILED_METHODS:
        raise ParameterError(f"--method {method} has no declared buffer, so it cannot run tile by tile; use --method "
                             f"{' or '.join(TILED_METHODS)}, or run one file untiled (no --tile/--workers/--scheduler)")
    if method == "smrf" and (params.slope_steepness or (params.terrain_slope and not params.terrain_spacing)):
        # one slope and one point spacing for every tile (a tile's own would differ from its neighbour's)
        params, words = measured_on_catalog(params, catalog, xyz)
        why = f"{why}; {words}"
    if method == "smrf" and params.terrain_slope:
        from ..pipeline.stages import check_segment_blocks

        check_segment_blocks(params)  # unbounded (--smrf-terrain-block 0 ...): one line before anything is read
    return method, params, why


#: A mosaic's slope and point spacing (what SMRF's airborne settings measure) come from at most MEASURE_FILES of its
#: files spread over its extent (the file nearest the centre of each cell of a 4 x 4 grid over the mosaic's bounds),
#: each on its central MEASURE_WINDOW m square (a smaller file whole), pooled: the median slope over all their DTM
#: cells and the median nearest distance over their points (every k-th kept, at most MEASURE_DISTANCES a file), the
#: medians an untiled run of the merged cloud takes, on a bounded sample of every part of it.  One file is measured
#: whole, as its untiled run measures it, so that one file tiled gives the untiled labels.  Set by design (a
#: bounded cost: 16 windows of 256 m, about 1 M points each at AHN's density), not tuned.
MEASURE_FILES = 16
MEASURE_WINDOW = 256.0
MEASURE_DISTANCES = 200_000
#: a central window with fewer points (a file flown or cut at its edge only, e.g. a coastal sheet) is laid
#: again on the file's points instead (centred on one of them, near their median), so it measures data, not a gap
MEASURE_MIN_POINTS = 1000


def measured_on_catalog(params, catalog, first_xyz=None):
    """SMRF's settings with what it measures made plain (:func:`measured_once`), measured on the catalogue: its
    one file whole, or a sample of its files (MEASURE_FILES, MEASURE_WINDOW) pooled.

    Parameters
    ----------
    params : SMRFParams
        The settings asked for.
    catalog : pipeline.index.Catalog
        The indexed inputs.
    first_xyz : (N, 3) array, optional
        The first file's points, where already read.

    Returns
    -------
    (SMRFParams, str)
        The settings every tile runs, and what was measured on which files, in words.
    """
    from pathlib import Path

    import numpy as np

    from ..ground.segments import nearest_distances
    from ..ground.smrf import rounded_spacing, steepness_cells

    files = catalog.files
    if len(files) == 1:
        params, words = measured_once(params, _first_file_xyz(files[0]) if first_xyz is None else first_xyz)
        return params, f"{words}, measured on {files[0].path} for every tile"
    chosen = spread_files(catalog, MEASURE_FILES)
    cells, distances, points = [], [], 0
    for f in chosen:
        xyz = _window_xyz(f, MEASURE_WINDOW)
        points += len(xyz)
        if params.slope_steepness and len(xyz) >= 3:
            cells.append(steepness_cells(xyz, params))
        if params.terrain_slope and not params.terrain_spacing:
            d = nearest_distances(xyz)
            distances.append(d[::max(1, -(-len(d) // MEASURE_DISTANCES))])
    if (params.slope_steepness and not cells) or (params.terrain_slope and not params.terrain_spacing and not distances):
        from ..errors import DataError

        raise DataError(f"the {len(chosen)} files measured for the mosaic's slope and point spacing hold {points} points "
                        f"in their {MEASURE_WINDOW:g} m windows, too few to measure: give --smrf-slope and "
                        f"--smrf-terrain-spacing (or check the inputs' point counts)")
    params, words = _with_measures(params, lambda: float(np.median(np.concatenate(cells))),
                                   lambda: rounded_spacing(np.concatenate(distances)))
    names = ", ".join(Path(f.path).name for f in chosen[:4]) + (", ..." if len(chosen) > 4 else "")
    return params, (f"{words}, measured on {len(chosen)} of the {len(files)} files spread over the mosaic "
                    f"({names}; {points:,} points, each file's central {MEASURE_WINDOW:g} m at most) for every tile")


def spread_files(catalog, count: int) -> list:
    """At most ``count`` files spread over the catalogue: per cell of a square grid of about ``count`` cells over
    its bounds, the file whose footprint centre is nearest the cell's centre (each file once, in catalogue order).

    Parameters
    ----------
    catalog : pipeline.index.Catalog
        The indexed inputs.
    count : int
        The most files taken (all of them where there are no more).

    Returns
    -------
    list of InputFile
        The files chosen.
    """
    import numpy as np

    files = catalog.files
    if len(files) <= count:
        return list(files)
    side = max(int(np.floor(np.sqrt(count))), 1)
    x0, y0, x1, y1 = catalog.bounds
    centres = np.array([((f.footprint[0] + f.footprint[2]) / 2, (f.footprint[1] + f.footprint[3]) / 2) for f in files])
    steps = (np.arange(side) + 0.5) / side
    targets = np.array([(x0 + (x1 - x0) * a, y0 + (y1 - y0) * b) for a in steps for b in steps])
    nearest = {int(np.argmin(np.hypot(*(centres - t).T))) for t in targets}
    return [files[k] for k in sorted(nearest)]


def _window_xyz(f, window: float):
    """The points of input file ``f`` in the ``window`` m square at its footprint's centre (the whole file where it
    is no larger), read in chunks (only x, y, z kept); where that square holds fewer than MEASURE_MIN_POINTS
    points, the square centred on the file's point nearest the median of a sample of its points instead."""
    import numpy as np

    from ..params import check_memory

    x0, y0, x1, y1 = f.footprint
    share = min(1.0, window * window / max((x1 - x0) * (y1 - y0), 1e-9))
    check_memory(f.point_count * share * 48.0, f"measuring {f.path}'s central {window:g} m",
                 "give --smrf-slope and --smrf-terrain-spacing")
    xyz = _square_xyz(f.path, (x0 + x1) / 2, (y0 + y1) / 2, window / 2)
    if len(xyz) < MEASURE_MIN_POINTS < f.point_count:
        sample = _square_xyz(f.path, 0.0, 0.0, np.inf, stride=max(1, f.point_count // 100_000))
        if len(sample):
            near = np.argmin(np.hypot(*(sample[:, :2] - np.median(sample[:, :2], axis=0)).T))
            xyz = _square_xyz(f.path, sample[near, 0], sample[near, 1], window / 2)
    return xyz


def _square_xyz(path, cx: float, cy: float, half: float, stride: int = 1):
    """The points of ``path`` (every ``stride``-th of each chunk) within ``half`` m of (cx, cy) in x and y."""
    import numpy as np

    from ..io import iter_chunks

    parts = []
    for c in iter_chunks(path, 2_000_000):
        xyz = np.asarray(c.xyz)[::stride]
        inside = (np.abs(xyz[:, 0] - cx) <= half) & (np.abs(xyz[:, 1] - cy) <= half)
        parts.append(xyz if inside.all() else xyz[inside])
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def measured_once(params, xyz):
    """SMRF's settings with what it measures on the cloud made plain: the slope from ``slope_steepness``
    and the terrain-segment test's point spacing (``terrain_spacing`` 0), as an untiled run of ``xyz``
    measures them.

    Parameters
    ----------
    params : SMRFParams
        The settings asked for.
    xyz : (N, 3) array
        The cloud measured (a tiled run's one file).

    Returns
    -------
    (SMRFParams, str)
        The settings every tile runs, and what was measured in words.
    """
    from ..ground.smrf import measured_spacing, terrain_steepness

    return _with_measures(params, lambda: terrain_steepness(xyz, params), lambda: measured_spacing(xyz))


def _with_measures(params, steepness, spacing):
    """(params, words) with the slope from ``slope_steepness`` x ``steepness()`` and the terrain-segment test's
    ``spacing()`` applied where ``params`` asks for them (each measured only then), the one place both the
    one-cloud and the mosaic measurement turn what they measured into settings."""
    from ..ground.smrf import with_measured_slope

    words = []
    if params.slope_steepness:
        measured_steepness = steepness()
        measured = with_measured_slope(params, measured_steepness)
        words.append(measured_slope_words(params, measured, measured_steepness))
        params = measured
    if params.terrain_slope and not params.terrain_spacing:
        params = dataclasses.replace(params, terrain_spacing=spacing())
        words.append(f"point spacing {params.terrain_spacing:g} m (the terrain-segment test's unit)")
    return params, "; ".join(words)


def measured_slope_words(given, run, steepness: float) -> str:
    """The sentence that says which slope SMRF's ``slope_steepness`` gave.

    Parameters
    ----------
    given : SMRFParams
        The settings asked for (``slope_steepness`` > 0).
    run : SMRFParams
        The settings run (:func:`curbside.ground.smrf.with_measured_slope`).
    steepness : float
        The terrain steepness measured.

    Returns
    -------
    str
        E.g. "slope 0.0181 = 0.3536 x the measured terrain steepness 0.0513".
    """
    words = f"slope {run.slope:.4g} = {given.slope_steepness:g} x the measured terrain steepness {steepness:.4g}"
    if given.terrain_slope and not run.terrain_slope:
        words += f" (not below the terrain slope {given.terrain_slope:g}: terrain-segment test off)"
    return words


def params_line(method: str, params) -> str:
    """The parameters a run used, spelled as the options that give them (copy them to repeat the run).

    Parameters
    ----------
    method : str
        The ground method (the options' prefix).
    params : dataclass
        Its parameter dataclass.

    Returns
    -------
    str
        ``"parameters: --method smrf --smrf-cell 1 ..."``, every field of ``params``.
    """
    options = []
    for f in dataclasses.fields(params):
        name, value = f"{method}-{f.name.replace('_', '-')}", getattr(params, f.name)
        if isinstance(value, bool):  # a flag pair: --NAME / --no-NAME
            options.append(f"--{name}" if value else f"--no-{name}")
        else:
            options.append(f"--{name} {value:g}" if isinstance(value, float) else f"--{name} {value}")
    return f"parameters: --method {method} " + " ".join(options)


def _first_file_xyz(first):
    """The coordinates of one input file, read in chunks (only x, y, z kept), for --method auto's measures."""
    import numpy as np

    from ..io import iter_chunks
    from ..params import check_memory

    check_memory(first.point_count * 48.0, f"--method auto measures {first.path} whole ({first.point_count:,} points)",
                 "give --method smrf or --method csf")
    parts = [np.asarray(c.xyz) for c in iter_chunks(first.path, 2_000_000)]
    return np.concatenate(parts) if parts else np.zeros((0, 3))
