"""One tile's work, as a worker process (local pool or Dask) runs it: read the buffered points, run
the stage, keep the core, write the tile's output.  Everything it needs travels in its job, so the
same function runs on any machine that sees the files."""
from __future__ import annotations

import contextlib
import hashlib
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .usage import process_usage, settle_allocator


@dataclass(frozen=True)
class TileJob:
    """What a worker needs for one tile (picklable)."""

    tile: object            # pipeline.tiles.Tile
    stage: object           # pipeline.stages.GroundStage
    sources: tuple          # per file of the tile: (path, is_copc, spill file or None[, (record dtype, scales, offsets)])
    output: str             # the tile's LAS/LAZ output
    origin: tuple           # the untiled grid's origin
    provenance: dict | None = None  # the run's record, stamped into the output (same bytes on any worker)
    # (scales, offsets) of the run's first input: a tile is written in this frame where its points allow
    # (same scales, offsets whole steps apart, int32 kept), so that every tile of a run has one frame and
    # the merged LAZ is made of the tiles' compressed chunks (pipeline.lazmerge); None: the tile's own
    frame: tuple | None = None


@dataclass(frozen=True)
class TileOutcome:
    """What a worker reports for one finished tile."""

    name: str
    points: int             # core points written
    buffer_points: int      # halo points read, used and dropped
    classes: dict           # class code -> count in the core
    size: int
    sha256: str
    seconds: float
    peak_rss: int           # bytes, the worker's peak resident memory so far
    host: str
    cpu_seconds: float = 0.0  # CPU time of the tile in its worker (its codec threads included)
    process: tuple = (0, 0.0)  # (pid, the worker process's CPU seconds so far): its start-up and imports too


def file_digest(path) -> str:
    """SHA-256 hex digest of the file at ``path``, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _peak_rss() -> int:
    import resource

    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024  # Linux reports KiB


def read_tile(job: TileJob):
    """The buffered tile's points (every file meeting it, in catalogue order) as one Cloud."""
    from ..cloud import Cloud
    from .spill import read_copc_box, read_spilled

    parts = []
    for path, is_copc, spill, *_ in job.sources:
        cloud = read_copc_box(path, job.tile.buffered) if is_copc else read_spilled(path, spill)
        if is_copc and len(cloud):
            cloud = cloud.subset(job.tile.buffered_mask(cloud.xyz))  # the box query is closed; tiles are half-open
        if len(cloud):
            parts.append(cloud)
    if not parts:
        return Cloud(np.empty((0, 3)))
    return parts[0] if len(parts) == 1 else Cloud.concat(parts)


_PROVENANCE_LOCK = threading.Lock()


@contextlib.contextmanager
def run_provenance(record: dict | None):
    """Make ``record`` the current provenance while a tile is written.

    Why: writers stamp :func:`curbside.provenance.current` (with its creation time) into every
    LAS file; a worker process has none of its own, and a record made per worker or per retry would
    make the same tile's bytes differ between the local pool, Dask and a resumed run.  The record is
    set once per process and left in place: a Dask worker runs tiles in threads, and restoring the
    previous record after one tile would unset it under a neighbour thread still writing (seen as
    one tile's bytes differing now and then)."""
    from .. import provenance

    if record is not None:
        with _PROVENANCE_LOCK:
            if provenance.current() != record:
                provenance.begin(record.get("argv", [])).update(record)  # begin() returns the record it keeps
    yield


def process_tile(job: TileJob) -> TileOutcome:
    """Run ``job.stage`` on one buffered tile and write the core's labelled points to ``job.output``."""
    settle_allocator()
    with run_provenance(job.provenance):
        return _process_tile(job)


def _process_tile(job: TileJob) -> TileOutcome:
    t0, cpu0 = time.perf_counter(), time.process_time()
    from .tileio import read_tile_records

    records = read_tile_records(job.sources)
    if records is None:
        n_core, n_all, classes = _label_clouds(job)
    else:
        n_core, n_all, classes = _label_records(job, records)
    out = Path(job.output)
    size, digest = (out.stat().st_size, file_digest(out)) if n_core else (0, "")
    return TileOutcome(job.tile.name, n_core, n_all - n_core, classes, size, digest,
                       time.perf_counter() - t0, _peak_rss(), os.uname().nodename, time.process_time() - cpu0,
                       process_usage())


def _tile_meta(job: TileJob) -> dict:
    return {"classes_by": "curbside", "pipeline_tile": job.tile.name}


def stage_columns(stage) -> tuple | None:
    """The Cloud columns ``stage.label`` reads (None: all of them).

    A stage may say so itself (a ``columns`` attribute); the ground filters read only the
    coordinates and the classes (GroundStage.label hands them nothing else), which spares a tile
    the unpacking of the other bit fields (return numbers, flags) it would not look at."""
    from .stages import GroundStage, StageChain

    own = getattr(stage, "columns", None)
    if own is not None:
        return tuple(own)
    parts = stage.stages if isinstance(stage, StageChain) else (stage,)
    return ("classification",) if all(isinstance(p, GroundStage) for p in parts) else None


def _label_records(job: TileJob, tile) -> tuple[int, int, dict]:
    """The fast path (pipeline.tileio): one record array in, the core's records out."""
    from .tileio import as_cloud, write_core

    core = job.tile.core_mask(tile.xyz)
    n_core = int(core.sum())
    if not n_core:
        return 0, len(tile.xyz), {}  # only halo points: nothing to write, the manifest records the tile as empty
    cloud = as_cloud(tile, stage_columns(job.stage))
    labels = job.stage.label(cloud, job.origin) if len(cloud) >= 3 else cloud["classification"]
    del cloud
    classes = write_core(in_frame(tile, job.frame), core, labels, job.output, _tile_meta(job))  # atomic
    return n_core, len(tile.xyz), classes


def _label_clouds(job: TileJob) -> tuple[int, int, dict]:
    """The general path: every source as a Cloud (COPC queries, mixed layouts), written by curbside.write."""
    from .. import write

    cloud = read_tile(job)
    core = job.tile.core_mask(cloud.xyz) if len(cloud) else np.zeros(0, bool)
    n_core = int(core.sum())
    if not n_core:
        return 0, len(cloud), {}
    labels = job.stage.label(cloud, job.origin) if len(cloud) >= 3 else cloud["classification"]
    kept = cloud.subset(core)
    kept["classification"] = np.asarray(labels)[core].astype(np.uint8)
    kept.meta.update(_tile_meta(job))
    if _frame_steps(kept.meta.get("las_scales"), kept.meta.get("las_offsets"), job.frame) is not None:
        kept.meta["las_offsets"] = [float(v) for v in job.frame[1]]  # whole steps: every point keeps its place
    write(kept, Path(job.output))  # atomic: a killed worker leaves no half tile under the final name
    codes, counts = np.unique(kept["classification"], return_counts=True)
    return n_core, len(cloud), {int(c): int(n) for c, n in zip(codes, counts)}


def _frame_steps(scales, offsets, frame) -> np.ndarray | None:
    """The whole number of scale steps from ``offsets`` to the ``frame``'s offsets, per axis; None
    where there is no frame, the scales differ or the difference is no whole number of steps."""
    if frame is None or scales is None or offsets is None:
        return None
    scales, offsets = np.asarray(scales, dtype=np.float64), np.asarray(offsets, dtype=np.float64)
    to_scales, to_offsets = (np.asarray(v, dtype=np.float64) for v in frame)
    if not np.array_equal(scales, to_scales):
        return None
    steps = (offsets - to_offsets) / scales
    whole = np.round(steps)
    return whole.astype(np.int64) if np.all(np.abs(steps - whole) < 1e-6) else None


def in_frame(tile, frame):
    """``tile`` (tileio.TileRecords) with its records moved into ``frame`` (scales, offsets) and its
    header saying so; the tile as it is where that cannot be done exactly (see :func:`_frame_steps`)
    or a coordinate would leave int32.  The records are moved in place: the tile is written once."""
    import copy
    import dataclasses

    steps = _frame_steps(tile.header.scales, tile.header.offsets, frame)
    if steps is None or not steps.any():
        return tile
    for k, raw in enumerate(("X", "Y", "Z")):
        column = tile.records[raw]
        if steps[k] and len(column) and not (-2 ** 31 <= int(column.min()) + int(steps[k])
                                             and int(column.max()) + int(steps[k]) <= 2 ** 31 - 1):
            return tile  # checked on every axis before any is moved
    for k, raw in enumerate(("X", "Y", "Z")):
        if steps[k]:
            view = tile.records[raw]
            view += np.int32(steps[k])  # a view of the records: moved in place
    header = copy.deepcopy(tile.header)
    header.offsets = np.asarray(frame[1], dtype=np.float64)
    return dataclasses.replace(tile, header=header)
