"""A tiled run from end to end: index -> plan -> (resume) -> bucket -> tiles -> merge -> provenance.

    >>> report = run_tiled(["ahn/*.laz"], make_stage("ground.smrf"), "out/", tile_size=500, workers=2)
    >>> report.failed          # [] when every tile finished

``output`` ending in ``.las``/``.laz`` gets one merged file (streamed tile by tile, in tile order; a
LAZ is the tiles' compressed chunks copied behind one header, :mod:`curbside.pipeline.lazmerge`);
any other ``output`` is a folder with one ``tile_CCCC_RRRR.laz`` per tile (lidR's output template).
Either way the work folder holds ``manifest.json``; a re-run skips the tiles it records as done.

On a Dask cluster the inputs and the output folder must lie on a file system every worker sees
(NFS, Lustre, a bucket mount): workers read the inputs and write the spill and tile files there,
and the driver only plans, collects outcomes and merges.
"""
from __future__ import annotations

import errno
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import CurbsideError, ParameterError
from .executor import make_executor, run_all
from .index import index_inputs
from .manifest import Manifest, run_key
from .spill import batches, bucket_files, spill_path
from .tiles import plan_tiles
from .worker import TileJob, process_tile, run_provenance

log = logging.getLogger(__name__)

DEFAULT_TILE_SIZE = 512.0
# Memory a worker holds per buffered point while a ground filter runs on its tile: the Cloud's columns
# (~60 bytes), the spilled records, the filter's grids and masks, the LAS record it writes; measured
# peak RSS over points on the AHN mosaic of benchmarks/scale_bench.py was below this.
BYTES_PER_TILE_POINT = 250
# Bucketing jobs (one per input file) are sent to the workers in this many batches per worker slot.
BUCKET_BATCHES_PER_SLOT = 4
# Tiles run in waves of whole rows, at least this many tiles per worker slot a wave (see tile_waves):
# enough to keep every worker busy, few enough that a wave's spill is about a row and a half of tiles
# (for inputs smaller than a wave: see bucket_and_run).
WAVE_TILES_PER_SLOT = 3


@dataclass
class TileFailure:
    """A tile that did not finish: its name, bounds, the files it reads and why."""

    tile: str
    bounds: tuple
    files: list
    reason: str

    def message(self) -> str:
        """One line naming the failed tile, its bounds, its input files and why it failed."""
        x0, y0, x1, y1 = self.bounds
        return (f"{self.tile} [{x0:.2f}, {y0:.2f}] - [{x1:.2f}, {y1:.2f}] (from {', '.join(self.files)}) failed: "
                f"{self.reason}")


@dataclass
class TiledReport:
    """What any tiled run did (a point stage's :class:`RunReport`, a vector stage's
    ``vector_run.VectorReport``): its stage, where it ran, its tiles and their times."""

    stage: dict
    executor: str
    tiles: int
    skipped: int = 0
    done: int = 0
    points: int = 0
    failed: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    buffer: float = 0.0
    tile_size: float = 0.0


@dataclass
class RunReport(TiledReport):
    """What a tiled point run did."""

    classes: dict = field(default_factory=dict)
    outputs: list = field(default_factory=list)
    peak_rss: int = 0
    cpu_seconds: float = 0.0  # CPU time of the jobs this run ran (reading, filtering, writing), in their workers
    # CPU time of every process of the run: this one's (planning, merging) and each local worker's
    # whole life up to its last job (start-up and imports included); None on a cluster
    process_cpu_seconds: float | None = None
    worker_peaks: dict = field(default_factory=dict)  # pid -> peak RSS (bytes) of each worker process


def resolve_buffer(stage, buffer: float | None, first_file: str) -> float:
    """The buffer to use: the stage's own when None; ParameterError when a given one is too small."""
    from .tiles import MAX_TILING_M, check_buffer

    need = stage.required_buffer()
    if need > MAX_TILING_M:
        raise ParameterError(f"{first_file}: {stage.name} needs a {need:g} m buffer ({stage.reach_reason()}), more than "
                             f"the {MAX_TILING_M:g} m a tile's buffer may be: lower the option that sets it")
    if buffer is None:
        return need
    check_buffer(buffer)
    if buffer + 1e-9 < need:
        raise ParameterError(f"{first_file}: --buffer {buffer:g} m is smaller than {stage.name} needs ({need:g} m: "
                             f"{stage.reach_reason()}); tiles would differ from an untiled run at their borders: "
                             f"use --buffer {need:g} or more")
    return float(buffer)


def stage_ring(stage):
    """(point reach m, cell m) when the stage says how far it needs whole points (``point_reach``,
    SMRF's per-point steps) and its labels depend on the rest of its buffer only through the
    lowest point per ``cell``; else None (whole points in the whole buffer)."""
    from .stages import GroundStage

    if hasattr(stage, "point_reach"):  # the stage's own word (None: whole points everywhere)
        reach = stage.point_reach() if callable(stage.point_reach) else stage.point_reach
    else:
        reach = None
        if isinstance(stage, GroundStage) and stage.method == "smrf":
            # SMRF's grid steps (minimum surface, openings, fills, slope) see only the lowest point per
            # cell, and its bilinear test labels each point from that grid alone: beyond the core only
            # the cells' lowest points matter (reach 0).  The plane refinement fits each ground point
            # to its nearest ground points, whole points around the core: 2 x window + 3 cells there.
            p = stage.params
            reach = 2.0 * p.window + 3.0 * p.cell if getattr(p, "refine_neighbours", 0) else 0.0
    return None if reach is None else (float(reach), float(stage.cell))


def _layout(output) -> tuple[Path, Path | None]:
    """(work folder holding the tiles and manifest, merged file or None)."""
    out = Path(output)
    if out.suffix.lower() in (".las", ".laz"):
        return out.with_name(out.name + ".tiles"), out
    return out, None


def _check_tile_memory(catalog, plan, workers: int = 1) -> None:
    """Refuse a tile size whose buffered tiles would not fit in memory, before a point is read."""
    from ..params import check_memory, memory_limit

    area = sum(max(f.footprint[2] - f.footprint[0], 1.0) * max(f.footprint[3] - f.footprint[1], 1.0) for f in catalog.files)
    density = catalog.point_count / max(area, 1.0)
    def buffered_points(tile: float) -> float:
        side = tile + 2 * plan.buffer
        if plan.ring is None:
            return density * side * side
        # beyond the point reach, at most one point per cell (and the few on cell lines)
        inner = tile + 2 * plan.ring[0]
        return density * inner * inner + min(density, 1.0 / plan.ring[1] ** 2) * (side * side - inner * inner)

    points = min(buffered_points(plan.tile_size), float(catalog.point_count))  # a tile larger than the data holds it all
    what = f"a {plan.tile_size:g} m tile with its {plan.buffer:g} m buffer"
    if plan.ring is not None:
        what += f" (whole points within {plan.ring[0]:g} m, the lowest per {plan.ring[1]:g} m cell beyond)"
    fix = "use a smaller --tile-size"
    if min(buffered_points(0.0), float(catalog.point_count)) * BYTES_PER_TILE_POINT * workers > memory_limit():  # no tile is small enough
        fix = "the buffer alone does not fit, a smaller tile cannot help: lower --buffer or what sets it (--max-hole, --max-object-size)"
    check_memory(points * BYTES_PER_TILE_POINT * workers, f"{what} ({points:.2e} points at {density:.1f} points/m2)", fix)


def plan_run(inputs, stage, output, tile_size: float = DEFAULT_TILE_SIZE, buffer: float | None = None):
    """(catalog, plan, work folder, merged file) of a run, validated, before anything is read.

    Parameters
    ----------
    inputs : list of str
        Input point files, folders or glob patterns.
    stage
        The tiled stage; gives the buffer it needs, its grid alignment and its reduced ring.
    output : str or pathlib.Path
        A folder (one file per tile) or a .las/.laz file (the tiles merged into it, kept in ``<name>.tiles``).
    tile_size : float
        Tile side in metres.
    buffer : float, optional
        Buffer in metres around each tile; None for the stage's own.

    Returns
    -------
    tuple
        (catalog, tile plan, work folder of the tiles and manifest, merged file or None).

    Raises
    ------
    ParameterError
        Where the output or the work folder is one of the inputs.
    """
    whole = getattr(stage, "whole_input", False)
    if whole:
        _check_one_input(stage, inputs)
    catalog = index_inputs(inputs)
    for part in getattr(stage, "stages", (stage,)):  # a stage's own check of the headers (roads.split: a frame)
        if hasattr(part, "check_catalog"):
            part.check_catalog(catalog)
    buffer = resolve_buffer(stage, buffer, catalog.files[0].path)
    plan = plan_tiles(catalog, tile_size, buffer, align=stage.grid_align(), ring=stage_ring(stage))
    if whole and len(plan) != 1:
        x0, y0, x1, y1 = catalog.bounds
        raise ParameterError(f"{catalog.files[0].path}: {stage.name} reads the whole frame as one tile, and its "
                             f"{x1 - x0:.0f} x {y1 - y0:.0f} m need {len(plan)} tiles of {plan.tile_size:g} m: give a "
                             f"tile_size (--tile-size) of {max(x1 - x0, y1 - y0) + 1:.0f} m or more")
    _check_tile_memory(catalog, plan)
    work, merged = _layout(output)
    inputs_resolved = {Path(f.path).resolve() for f in catalog.files}
    for target in filter(None, (merged, work)):
        if target.resolve() in inputs_resolved:
            raise ParameterError(f"{target}: is an input of this run; an input is never overwritten")
    return catalog, plan, work, merged


def _check_one_input(stage, inputs) -> None:
    """A stage that reads its input whole (roads.split: one frame around its sensor) takes one file."""
    from .index import expand_inputs

    paths = expand_inputs(inputs)
    if len(paths) != 1:
        raise ParameterError(f"{stage.name} splits one frame (its sensor at 0, 0, 0), and the pipeline names "
                             f"{len(paths)} input files; a folder of frames is a ride: curbside roads FOLDER OUT")


def run_tiled(inputs, stage, output, tile_size: float = DEFAULT_TILE_SIZE, buffer: float | None = None,
              workers: int = 1, scheduler: str | None = None, executor=None, provenance: dict | None = None) -> RunReport:
    """Run ``stage`` tile by tile over ``inputs`` into ``output``.

    Parameters
    ----------
    inputs : str, Path or list
        Files, folders or glob patterns (LAS/LAZ/COPC).
    stage : GroundStage
        From :func:`curbside.pipeline.stages.make_stage`.
    output : str or Path
        A ``.las``/``.laz`` file (merged) or a folder (one file per tile).
    tile_size, buffer : float
        Core side and halo, m; the buffer defaults to what the stage declares.
    workers : int
        Local processes (1: this process).
    scheduler : str, optional
        A Dask scheduler address; DASK_SCHEDULER_ADDRESS is used when unset.
    executor : optional
        An executor object (tests); overrides workers and scheduler.
    provenance : dict, optional
        The record stamped into every output (default: the current CLI run's, kept in the manifest
        so a resumed run stamps the same); two runs given the same record write the same bytes.

    Returns
    -------
    RunReport
        ``failed`` lists the tiles that did not finish (the others did); the merged file is only
        written when none failed.
    """
    t0, cpu0 = time.perf_counter(), time.process_time()
    from ..io.registry import check_writable, output_transaction

    catalog, plan, work, merged = plan_run(inputs, stage, output, tile_size, buffer)
    for product in filter(None, (merged, sidecar_path(merged or work))):  # before the work, not after it
        check_writable(product)
    own = executor is None
    # before the work folder is made: a bad or unreachable scheduler leaves nothing behind
    executor = executor or make_executor(workers, scheduler)
    try:
        work.mkdir(parents=True, exist_ok=True)
        manifest = Manifest(work, run_key(catalog, stage, plan))
        manifest.ensure_provenance(provenance or provenance_record(stage, plan))
        pending = [t for t in plan.tiles if not manifest.is_done(t.name, work / f"{t.name}.laz")]
        report = RunReport(stage.describe(), executor.name, len(plan), skipped=len(plan) - len(pending),
                           buffer=plan.buffer, tile_size=plan.tile_size)
        usage: dict = {}
        cpu, bucket_s, tiles_s = bucket_and_run(
            catalog, plan, pending, work / ".spill", executor,
            lambda wave, spill: _run_tiles(catalog, plan, wave, work, spill, stage, executor, manifest, report, usage),
            usage)
        report.cpu_seconds += cpu
        t2 = time.perf_counter()
    finally:
        if own:
            executor.close()
    for t in plan.tiles:
        entry = manifest.tiles.get(t.name)
        if entry:
            report.points += entry["points"]
            for code, n in entry["classes"].items():
                report.classes[int(code)] = report.classes.get(int(code), 0) + n
    parts = [work / f"{t.name}.laz" for t in plan.tiles if manifest.tiles.get(t.name, {}).get("points")]
    # the merged file and its sidecar appear together or not at all (the tiles stay for a re-run)
    with output_transaction(files=[p for p in (merged, sidecar_path(merged or work)) if p is not None]):
        if merged is not None and not report.failed:
            with run_provenance(manifest.provenance):
                files = catalog.files
                bounds = ([min(f.bounds[k] for f in files) for k in range(3)], [max(f.bounds[k] for f in files) for k in range(3, 6)])
                merge_tiles(parts, merged, bounds=bounds)
            report.outputs = [str(merged)]
        else:
            report.outputs = [str(p) for p in parts]
        report.seconds = {"bucket": bucket_s, "tiles": tiles_s, "merge": time.perf_counter() - t2,
                          "total": time.perf_counter() - t0}
        if not report.executor.startswith("dask"):
            # a pool's worker counts from its start; a pid equal to ours ran in this process, counted here
            report.process_cpu_seconds = time.process_time() - cpu0 + sum(c for pid, c in usage.items() if pid != os.getpid())
        _write_provenance(report, merged or work)
    return report


def provenance_record(stage, plan, command: str = "pipeline") -> dict:
    """The run's provenance: the CLI's record (command, options) or a library one naming ``command``,
    plus the stages, the tile size and the buffer."""
    from .. import provenance

    record = provenance.current() or provenance.record([command], None)
    record.setdefault("parameters", {})["pipeline"] = {**stage.describe(), "tile_size_m": plan.tile_size,
                                                        "buffer_m": plan.buffer}
    return record


def bucket_inputs(catalog, plan, pending, spill_dir, executor, usage: dict | None = None, files=None,
                  clear: bool = True) -> float:
    """Stream each non-COPC file once into the spill files of the ``pending`` tiles it feeds
    (:func:`curbside.pipeline.spill.bucket_file` on ``executor``).

    Parameters
    ----------
    catalog
        The indexed inputs.
    plan
        The tile plan (origin, tile size, buffer, grid shape, ring).
    pending : list
        The tiles still to run; only their spill files are written.
    spill_dir : pathlib.Path
        Folder of the spill files; an earlier (killed) run's is removed first.
    executor
        Runs the bucketing jobs (InProcess, LocalPool or DaskCluster).
    usage : dict, optional
        Collects {worker pid: its CPU seconds so far}.
    files : set of int, optional
        Catalogue indices of the files to stream (default: every file a pending tile reads).
    clear : bool
        Remove ``spill_dir`` first (a killed run's spill is not trusted); False when earlier waves
        of this run left spill files for tiles still to run.

    Returns
    -------
    float
        The jobs' CPU seconds.

    Raises
    ------
    CurbsideError
        Naming a file that cannot be read.
    """
    jobs = []
    for k, f in enumerate(catalog.files):
        if f.is_copc or (files is not None and k not in files):
            continue
        wanted = {(t.col, t.row): t.name for t in pending if k in t.files}
        if wanted:
            job = (k, f.path, plan.origin, plan.tile_size, plan.buffer, wanted, str(spill_dir), plan.shape)
            jobs.append(job if plan.ring is None else job + (plan.ring,))
    if clear:
        shutil.rmtree(spill_dir, ignore_errors=True)  # a killed run's spill is not trusted
    # a few batches per slot: small files (replicated sheets, a city's thousands of tiles) would
    # otherwise cost a task's round trip each, and the batches still balance over the workers
    groups = batches(jobs, [catalog.files[job[0]].point_count for job in jobs], BUCKET_BATCHES_PER_SLOT * getattr(executor, "slots", 1))
    results = []
    for group, (outcome, error) in zip(groups, run_all(executor, bucket_files, groups)):
        results += outcome if error is None else [(None, error)] * len(group)
    cpu = 0.0
    for job, (result, error) in zip(jobs, results):
        if error is not None:
            if isinstance(error, OSError) and error.errno == errno.ENOSPC:  # the spill's disk, not the input
                raise CurbsideError(f"{spill_dir}: no space left on its disk while {job[1]} was spilled there (about "
                                    f"1.5 rows of tiles' points at their record size, or the whole of an input that "
                                    f"spans more rows): free space there, or split a large input into sheets") from error
            raise _as_error(error, f"{job[1]}: could not be read")
        cpu += result[1]
        if usage is not None and len(result) > 2:
            pid, seconds = result[2]
            usage[pid] = max(usage.get(pid, 0.0), seconds)
    return cpu


def tile_waves(pending, slots: int) -> list[list]:
    """``pending`` (in plan order, row by row) cut into waves of whole tile rows, each of at least
    WAVE_TILES_PER_SLOT x ``slots`` tiles so that every worker has tiles to run; a short last
    wave joins the one before it."""
    rows: dict[int, list] = {}
    for tile in pending:
        rows.setdefault(tile.row, []).append(tile)
    waves, current = [], []
    for row in sorted(rows):
        current += rows[row]
        if len(current) >= WAVE_TILES_PER_SLOT * max(1, slots):
            waves.append(current)
            current = []
    if current:
        if waves:
            waves[-1] += current
        else:
            waves.append(current)
    return waves


def bucket_and_run(catalog, plan, pending, spill_dir, executor, run_wave, usage: dict | None = None):
    """Bucket the inputs and run the ``pending`` tiles wave by wave (:func:`tile_waves`).

    Before a wave, the files its tiles read that no earlier wave streamed are bucketed (into the
    spill of every tile still to run that they feed, so no file is read twice); each tile's spill
    is removed as soon as the tile is done.  Where the input files are smaller than a wave (a folder
    of sheets), the spill on disk is then about a row and a half of tiles' records, not the whole
    run's: about 1.35 x the points' records (28 bytes each for AHN), 7.5 GB for 200 M points, eight
    times the LAZ input.  A file that spans more rows than a wave (one long mobile-mapping LAZ, a
    merged block) is still spilled whole, into every tile it feeds, in the first wave that reads it.

    Parameters
    ----------
    catalog, plan
        The indexed inputs and the tile plan.
    pending : list
        The tiles to run, in plan order.
    spill_dir : pathlib.Path
        Folder of the spill files; an earlier (killed) run's is removed first, this run's at the end.
    executor
        Runs the bucketing jobs (InProcess, LocalPool or DaskCluster).
    run_wave : callable
        ``run_wave(tiles, spill_dir)`` runs one wave's tiles.
    usage : dict, optional
        Collects {worker pid: its CPU seconds so far}.

    Returns
    -------
    tuple
        (the bucketing jobs' CPU seconds, bucketing wall seconds, tiles' wall seconds).
    """
    shutil.rmtree(spill_dir, ignore_errors=True)  # a killed run's spill is not trusted
    cpu = bucket_s = tiles_s = 0.0
    streamed: set = set()
    remaining = list(pending)
    try:
        for wave in tile_waves(pending, getattr(executor, "slots", 1)):
            t0 = time.perf_counter()
            files = {k for tile in wave for k in tile.files} - streamed
            cpu += bucket_inputs(catalog, plan, remaining, spill_dir, executor, usage, files=files, clear=False)
            streamed |= files
            t1 = time.perf_counter()
            run_wave(wave, spill_dir)
            names = {tile.name for tile in wave}
            for name in names:
                shutil.rmtree(spill_dir / name, ignore_errors=True)
            remaining = [tile for tile in remaining if tile.name not in names]
            bucket_s, tiles_s = bucket_s + t1 - t0, tiles_s + time.perf_counter() - t1
    finally:
        shutil.rmtree(spill_dir, ignore_errors=True)
    return cpu, bucket_s, tiles_s


def _as_error(error: BaseException, what: str) -> CurbsideError:
    if isinstance(error, CurbsideError):
        return type(error)(f"{what}: {error}") if what not in str(error) else error
    return CurbsideError(f"{what}: {type(error).__name__}: {error}")


def _run_tiles(catalog, plan, pending, work, spill_dir, stage, executor, manifest, report, usage) -> None:
    jobs = []
    for t in pending:
        sources = tuple((catalog.files[k].path, catalog.files[k].is_copc,
                         None if catalog.files[k].is_copc else str(spill_path(spill_dir, t.name, k)),
                         (catalog.files[k].record_dtype, catalog.files[k].scales, catalog.files[k].offsets))
                        for k in t.files)
        first = catalog.files[0]
        frame = (tuple(first.scales), tuple(first.offsets)) if first.scales else None
        jobs.append(TileJob(t, stage, sources, str(work / f"{t.name}.laz"), plan.origin, manifest.provenance, frame))
    for k, result, error in executor.map(process_tile, jobs):
        tile = jobs[k].tile
        shutil.rmtree(spill_dir / tile.name, ignore_errors=True)  # its last use: a lost worker's tile is rerun before this
        if error is not None:
            reason = str(error) or type(error).__name__
            failure = TileFailure(tile.name, tile.core, [catalog.files[i].path for i in tile.files], reason)
            log.error("%s", failure.message())
            report.failed.append(failure)
            continue
        outcome = {"points": result.points, "buffer_points": result.buffer_points, "classes": result.classes,
                   "size": result.size, "sha256": result.sha256, "seconds": round(result.seconds, 3), "host": result.host}
        manifest.record(tile.name, outcome)
        report.done += 1
        report.cpu_seconds += result.cpu_seconds
        report.peak_rss = max(report.peak_rss, result.peak_rss)
        pid, seconds = result.process
        usage[pid] = max(usage.get(pid, 0.0), seconds)
        report.worker_peaks[pid] = max(report.worker_peaks.get(pid, 0), result.peak_rss)


def merge_tiles(parts, path, chunk: int = 2_000_000, bounds=None) -> Path:
    """Stream the tile outputs, in order, into one LAS/LAZ file, or a COPC for ``.copc.laz``
    (bounded memory; atomic).  A LAZ is made of the tiles' compressed chunks where their layouts
    match (:mod:`curbside.pipeline.lazmerge`: nothing decoded), else decoded and re-encoded in the
    point format that holds every tile's dimensions (:func:`merge_template`).

    Parameters
    ----------
    parts : list of pathlib.Path
        The tile output files, in merge order.
    path : str or pathlib.Path
        The merged file to write.
    chunk : int
        Points read per chunk.
    bounds : tuple, optional
        (mins, maxs) of the data, for the COPC octree.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from ..io import iter_chunks
    from ..io.las import LasStreamWriter
    from ..io.registry import atomic_output

    if not parts:
        raise CurbsideError(f"{path}: no tile holds a point; nothing to merge")
    first = merge_template(parts)
    if str(path).lower().endswith(".copc.laz"):
        from ..io.copc import write_copc_streaming

        chunks = (cloud for part in parts for cloud in iter_chunks(part, chunk))
        write_copc_streaming(chunks, path, template=first, bounds=bounds)
        return Path(path)
    if str(path).lower().endswith(".laz"):
        from ..io.las import make_header
        from .lazmerge import merge_laz_chunks

        # the tiles' compressed chunks copied behind the header a re-encode would write: no point decoded
        if merge_laz_chunks(parts, path, make_header(first)):
            return Path(path)
    with atomic_output(path) as tmp:
        with LasStreamWriter(tmp, first) as writer:
            for part in parts:
                for cloud in iter_chunks(part, chunk):
                    writer.write(cloud)
    return Path(path)


def merge_template(parts):
    """A one-point Cloud whose header holds every tile's points: the first tile's first point,
    its point format widened to the smallest one holding every tile's standard dimensions
    (pf6 + pf3 with RGB -> pf7) and the extra dimensions of all tiles.

    Tiles of one run can differ in format: a tile fed only by a LAS 1.2 pf3 sheet with RGB stays
    pf3, one fed by a LAS 1.4 pf6 sheet is pf6, one fed by both is pf7; a header taken from the
    first tile alone cannot hold the others' fields.

    Parameters
    ----------
    parts : list of pathlib.Path
        The tile outputs, in merge order (at least one).

    Returns
    -------
    Cloud
        The template for :func:`curbside.io.las.make_header` / the COPC writer.

    Raises
    ------
    CurbsideError
        Where two tiles hold an extra dimension of one name with incompatible types.
    """
    import laspy

    from ..io import iter_chunks

    first = next(iter_chunks(parts[0], 1))
    layouts = []
    for part in parts:
        with laspy.open(str(part)) as reader:
            fmt = reader.header.point_format
        layouts.append((fmt.id, tuple((d.name, str(d.dtype)) for d in fmt.extra_dimensions)))
    if len(set(layouts)) == 1:
        return first
    pf = _widest_format({pf for pf, _ in layouts})
    first.meta["las_point_format"] = pf
    if pf >= 6:
        first.meta["las_version"] = "1.4"
    seen = {layouts[0]}
    for part, layout in zip(parts[1:], layouts[1:]):
        if layout[1] and layout not in seen:  # a tile with extra dimensions the template may lack
            seen.add(layout)
            _add_extra_columns(first, next(iter_chunks(part, 1)), parts[0], part)
    return first


def _widest_format(formats: set) -> int:
    """The smallest LAS point format holding every standard dimension of ``formats``: 6-10 where
    any is 6+ (LAS 1.4 fields, scan angle in 0.006 degrees), else 0-5."""
    from laspy import PointFormat

    def dims(pf: int) -> set:
        names = set(PointFormat(pf).standard_dimension_names)
        if pf < 6 and max(formats) >= 6:  # the legacy fields and their LAS 1.4 homes
            names = (names - {"scan_angle_rank", "classification_flags"}) | {"scan_angle"}
        return names

    need = set().union(*(dims(pf) for pf in formats))
    candidates = range(6, 11) if max(formats) >= 6 else range(0, 6)
    return next(pf for pf in candidates if dims(pf) >= need)


def _add_extra_columns(template, other, first_path, other_path) -> None:
    """Give ``template`` (one point) every extra-dimension column of ``other`` it lacks, in a
    type both tiles' values fit."""
    import numpy as np

    for name in other.meta.get("las_extra_dims") or ():
        values = np.asarray(other[name])
        if name not in template:
            template[name] = np.zeros((1,) + values.shape[1:], dtype=values.dtype)
            described = other.meta.get("las_extra_descriptions") or {}
            template.meta.setdefault("las_extra_descriptions", {})
            for key, text in described.items():
                template.meta["las_extra_descriptions"].setdefault(key, text)
            continue
        mine = np.asarray(template[name])
        try:
            if mine.shape[1:] != values.shape[1:]:
                raise TypeError("shapes differ")
            wide = np.promote_types(mine.dtype, values.dtype)
        except TypeError:
            raise CurbsideError(f"{first_path} and {other_path}: the extra dimension {name!r} is {mine.dtype}"
                                f"{list(mine.shape[1:])} in one and {values.dtype}{list(values.shape[1:])} in the "
                                f"other, one merged file cannot hold both: write a folder of tiles (an output "
                                f"without .las/.laz) or give the inputs one type for {name!r}") from None
        template[name] = mine.astype(wide)


def _write_provenance(report: RunReport, target: Path) -> None:
    """A JSON sidecar beside the product: the run's stage, parameters, tiles and timings."""
    from .. import provenance

    doc = {"product": str(target), "stage": report.stage, "tile_size_m": report.tile_size, "buffer_m": report.buffer,
           "tiles": report.tiles, "tiles_run": report.done, "tiles_skipped": report.skipped,
           "failed": [f.message() for f in report.failed], "points": report.points,
           "classes": {str(k): v for k, v in sorted(report.classes.items())}, "executor": report.executor,
           "seconds": report.seconds, "classes_by": "curbside"}
    provenance.write_sidecar(doc, sidecar_path(target))


def sidecar_path(target) -> Path:
    """The provenance sidecar of a run's product: ``OUT.laz.provenance.json``, or ``provenance.json`` in a folder of tiles."""
    target = Path(target)
    return target.with_name(target.name + ".provenance.json") if target.suffix else target / "provenance.json"
