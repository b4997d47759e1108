"""A tiled run of a vector stage (objects, markings): per-tile features (and points), merged without duplicates.

    >>> report = run_vector_tiled(["street/*.laz"], make_stage("objects.segment"), "out/", "street",
    ...                           tile_size=64, workers=2)
    >>> report.objects, report.products["gpkg"]

It runs on the engine's own parts: the catalogue and plan (:func:`curbside.pipeline.run.plan_run`),
the spill of each LAS/LAZ file into its tiles (:func:`curbside.pipeline.spill.bucket_file`), a
buffered tile's points (:func:`curbside.pipeline.worker.read_tile`), the executors (in-process,
local pool, Dask) and the resumable manifest.  Each tile writes its core points (with the stage's
columns) and every feature its buffer let it see; the merge keeps each feature once, by the tile
whose core holds its anchor (:func:`curbside.pipeline.merge.merge_features`), numbers the kept ones
1..K in tile order, and gives every point the number of its object, also where the object is owned
by a neighbouring tile (matched by anchor).  Objects' products: ``<stem>_objects.laz`` (streamed),
``.gpkg``/``.geojson``, ``.csv``, ``_top.png`` (drawn from a sample of at most 250,000 points) and a
provenance sidecar.  A stage without point output (``tile_result`` gives None for the points, as
markings do) gets ``<stem>_<product>.gpkg`` and the sidecar.  ``<stem>_<product>.tiles/`` keeps the
tiles and manifest for a resumed run.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CurbsideError
from .executor import make_executor
from .manifest import Manifest, run_key
from .run import TiledReport, TileFailure, bucket_and_run, plan_run, provenance_record
from .spill import spill_path
from .worker import TileJob, file_digest, read_tile, run_provenance

log = logging.getLogger(__name__)

# Two tiles' copies of one object have the same anchor up to rounding (their feature sums start from
# other origins); distinct objects' box centres lie further apart than this.
ANCHOR_MATCH_M = 0.01
PLOT_POINTS = 250_000


@dataclass
class VectorReport(TiledReport):
    """What a tiled vector run did."""

    objects: int = 0
    found: int = 0              # features found over all tiles, duplicates included
    truncated: int = 0          # kept objects that reach an inner buffer edge (larger than the buffer covers)
    unmatched_points: int = 0   # core points of an object no tile kept (instance 0 in the merged cloud)
    products: dict = field(default_factory=dict)


@dataclass(frozen=True)
class VectorTileOutcome:
    name: str
    points: int             # core points written (0 for a stage without point output)
    features: int
    size: int
    sha256: str
    seconds: float
    core_points: int = 0    # core points the tile held


def features_path(tile_output) -> Path:
    """The ``.features.json`` file beside a tile's ``.laz`` output, holding that tile's vector features."""
    return Path(str(tile_output)[: -len(".laz")] + ".features.json")


def process_vector_tile(job: TileJob) -> VectorTileOutcome:
    """One buffered tile: the stage's classified core points to ``job.output``, its features beside it."""
    with run_provenance(job.provenance):
        from .. import write
        from ..io.registry import atomic_output

        t0 = time.perf_counter()
        cloud = read_tile(job)
        core = job.tile.core_mask(cloud.xyz) if len(cloud) else np.zeros(0, bool)
        features = []
        out = Path(job.output)
        n = 0  # core points written
        if core.any():
            classified, features = job.stage.tile_result(cloud, job.origin, job.tile)
            if classified is not None:
                kept = classified.subset(core)
                kept.meta["pipeline_tile"] = job.tile.name
                write(kept, out)  # atomic
                n = len(kept)
                # a feature matters to this tile when it owns it or when one of its core points is on it
                on_core = set(np.unique(kept["instance"]).tolist())
                features = [f for f in features
                            if f["local_id"] in on_core or job.tile.core_mask(np.array([f["anchor"]]))[0]]
        with atomic_output(features_path(out)) as tmp:
            Path(tmp).write_text(json.dumps(features))
        size, digest = (out.stat().st_size, file_digest(out)) if n else (0, "")
        return VectorTileOutcome(job.tile.name, n, len(features), size, digest, time.perf_counter() - t0, int(core.sum()))


def run_vector_tiled(inputs, stage, out_dir, stem: str, tile_size: float, buffer: float | None = None,
                     workers: int = 1, scheduler: str | None = None, executor=None,
                     vector_format: str = "gpkg") -> VectorReport:
    """Run the vector ``stage`` tile by tile over ``inputs``; merged products into ``out_dir``.

    Parameters
    ----------
    inputs : str, Path or list
        Files, folders or glob patterns (LAS/LAZ/COPC).
    stage : ObjectStage
        A stage with ``tile_result`` (:mod:`curbside.pipeline.object_stage`).
    out_dir : str or Path
        The products' folder; ``<stem>_objects.tiles`` in it holds the tiles and the manifest.
    stem : str
        The products' name stem.
    tile_size, buffer : float
        Core side and halo, m; the buffer defaults to the stage's declared reach.
    workers, scheduler, executor
        As :func:`curbside.pipeline.run.run_tiled`.
    vector_format : str
        ``gpkg`` or ``geojson``.

    Returns
    -------
    VectorReport
        ``failed`` lists tiles that did not finish; the products are written only when none failed.
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    product = getattr(stage, "product", "objects")
    catalog, plan, work, _ = plan_run(inputs, stage, out_dir / f"{stem}_{product}.tiles", tile_size, buffer)
    own = executor is None
    executor = executor or make_executor(workers, scheduler)  # first: a refused scheduler leaves no work folder
    try:
        work.mkdir(parents=True, exist_ok=True)
        manifest = Manifest(work, run_key(catalog, stage, plan))
        manifest.ensure_provenance(provenance_record(stage, plan, "objects"))
        pending = [t for t in plan.tiles if not _tile_done(manifest, work, t.name)]
        report = VectorReport(stage.describe(), executor.name, len(plan), skipped=len(plan) - len(pending),
                              buffer=plan.buffer, tile_size=plan.tile_size)
        # each file streamed once, the tiles in waves, as run_tiled does
        _, bucket_s, tiles_s = bucket_and_run(
            catalog, plan, pending, work / ".spill", executor,
            lambda wave, spill: _run_tiles(catalog, plan, wave, work, spill, stage, executor, manifest, report))
        t2 = time.perf_counter()
    finally:
        if own:
            executor.close()
    if not report.failed:
        with run_provenance(manifest.provenance):
            if product == "objects":
                _merge_products(catalog, plan, work, out_dir, stem, vector_format, report)
            else:
                _merge_features_only(catalog, plan, work, out_dir, f"{stem}_{product}", product, vector_format, report)
    report.seconds = {"bucket": bucket_s, "tiles": tiles_s, "merge": time.perf_counter() - t2,
                      "total": time.perf_counter() - t0}
    return report


def _tile_done(manifest, work, name: str) -> bool:
    return manifest.is_done(name, work / f"{name}.laz") and features_path(work / f"{name}.laz").exists()


def _run_tiles(catalog, plan, pending, work, spill_dir, stage, executor, manifest, report) -> None:
    jobs = []
    for t in pending:
        sources = tuple((catalog.files[k].path, catalog.files[k].is_copc,
                         None if catalog.files[k].is_copc else str(spill_path(spill_dir, t.name, k))) for k in t.files)
        jobs.append(TileJob(t, stage, sources, str(work / f"{t.name}.laz"), plan.origin, manifest.provenance))
    for k, result, error in executor.map(process_vector_tile, jobs):
        tile = jobs[k].tile
        if error is not None:
            failure = TileFailure(tile.name, tile.core, [catalog.files[i].path for i in tile.files],
                                  str(error) or type(error).__name__)
            log.error("%s", failure.message())
            report.failed.append(failure)
            continue
        manifest.record(tile.name, {"points": result.points, "features": result.features, "size": result.size,
                                    "sha256": result.sha256, "seconds": round(result.seconds, 3), "classes": {},
                                    "core_points": result.core_points})
        report.done += 1


def _load_features(plan, work) -> dict[str, list]:
    return {t.name: json.loads(features_path(work / f"{t.name}.laz").read_text()) for t in plan.tiles}


def merged_objects(plan, by_tile: dict[str, list], scene_bounds) -> tuple[list, dict]:
    """(the kept features numbered 1..K, per tile a lookup local id -> merged id (0: no tile kept it)).

    A ``truncated`` flag stays only where the object reaches a buffer edge inside the scene's bounds."""
    from scipy.spatial import cKDTree

    from .merge import merge_features

    kept = merge_features(plan, by_tile)
    x0, y0, x1, y1 = scene_bounds
    tiles = {t.name: t for t in plan.tiles}
    for k, f in enumerate(kept, start=1):
        f["properties"] = {**f["properties"], "id": k}
        f["truncated"] = bool(f.get("truncated")) and _inner_edge(tiles[f["properties"]["tile"]].buffered, scene_bounds)
    anchors = np.array([f["anchor"] for f in kept]) if kept else np.zeros((0, 2))
    counts = np.array([f["properties"]["point_count"] for f in kept])
    tree = cKDTree(anchors) if len(kept) else None
    luts = {}
    for name, features in by_tile.items():
        top = max([f["local_id"] for f in features], default=0)
        lut = np.zeros(top + 1, np.int64)
        for f in features:
            if tree is None:
                break
            dist, j = tree.query(f["anchor"])
            if dist <= ANCHOR_MATCH_M and counts[j] == f["properties"]["point_count"]:
                lut[f["local_id"]] = j + 1
        luts[name] = lut
    return kept, luts


def _inner_edge(buffered, scene) -> bool:
    """Whether a buffered box has an edge inside the scene (beyond which the data goes on)."""
    bx0, by0, bx1, by1 = buffered
    x0, y0, x1, y1 = scene
    return bx0 > x0 or by0 > y0 or bx1 <= x1 or by1 <= y1


def _merge_products(catalog, plan, work, out_dir, stem, vector_format, report) -> None:
    from ..io.vector import vector_path, write_vector

    by_tile = _load_features(plan, work)
    kept, luts = merged_objects(plan, by_tile, catalog.bounds)
    report.found = sum(len(v) for v in by_tile.values())
    report.objects = len(kept)
    report.truncated = sum(bool(f["truncated"]) for f in kept)
    parts = [(t.name, work / f"{t.name}.laz") for t in plan.tiles if (work / f"{t.name}.laz").exists()]
    out_dir.mkdir(parents=True, exist_ok=True)
    laz = out_dir / f"{stem}_objects.laz"
    sample = _write_points(parts, luts, laz, report)
    vector = vector_path(out_dir, f"{stem}_objects", vector_format)
    write_vector(kept, vector, crs=catalog.crs, layer="objects")
    csv = _write_csv(kept, out_dir / f"{stem}_objects.csv")
    png = _plot(sample, kept, out_dir / f"{stem}_objects_top.png", f"{stem}: {len(kept)} objects", catalog.crs)
    report.products = {"laz": str(laz), "csv": str(csv), vector_format: str(vector), "png": str(png)}
    _write_sidecar(report, out_dir / f"{stem}_objects.provenance.json")


def _merge_features_only(catalog, plan, work, out_dir, name, layer, vector_format, report) -> None:
    """A stage without point output: its kept features (numbered 1..K) and the sidecar."""
    from ..io.vector import vector_path, write_vector
    from .merge import merge_features

    by_tile = _load_features(plan, work)
    kept = merge_features(plan, by_tile)
    for k, f in enumerate(kept, start=1):
        f["properties"] = {**f["properties"], "id": k}
        f["truncated"] = bool(f.get("truncated")) and _inner_edge(_tiles(plan)[f["properties"]["tile"]].buffered,
                                                                   catalog.bounds)
    report.found = sum(len(v) for v in by_tile.values())
    report.objects = len(kept)
    report.truncated = sum(bool(f["truncated"]) for f in kept)
    report.points = sum(t.get("core_points", 0) for t in _manifest_tiles(work))
    out_dir.mkdir(parents=True, exist_ok=True)
    vector = vector_path(out_dir, name, vector_format)
    write_vector(kept, vector, crs=catalog.crs, layer=layer)
    report.products = {vector_format: str(vector)}
    _write_sidecar(report, out_dir / f"{name}.provenance.json")


def _tiles(plan) -> dict:
    return {t.name: t for t in plan.tiles}


def _manifest_tiles(work) -> list[dict]:
    from .manifest import MANIFEST_NAME

    return list(json.loads((Path(work) / MANIFEST_NAME).read_text()).get("tiles", {}).values())


def _write_points(parts, luts, path, report, chunk: int = 2_000_000):
    """Stream the tiles' points into one LAZ with merged instance ids; a sample (xyz, class) for the plot."""
    from ..io import iter_chunks
    from ..io.las import LasStreamWriter
    from ..io.registry import atomic_output

    if not parts:
        raise CurbsideError(f"{path}: no tile holds a point; nothing to merge")
    total = sum(_header_count(p) for _, p in parts)
    stride = max(1, -(-total // PLOT_POINTS))
    xyz, cls = [], []
    first = next(iter_chunks(parts[0][1], 1))
    with atomic_output(path) as tmp:
        with LasStreamWriter(tmp, first) as writer:
            for name, part in parts:
                lut = luts.get(name, np.zeros(1, np.int64))
                for cloud in iter_chunks(part, chunk):
                    local = np.asarray(cloud["instance"], dtype=np.int64)
                    inside = local < len(lut)
                    merged = np.where(inside, lut[np.where(inside, local, 0)], 0)
                    report.unmatched_points += int(((local > 0) & (merged == 0)).sum())
                    cloud["instance"] = merged.astype(np.asarray(cloud["instance"]).dtype)
                    writer.write(cloud)
                    report.points += len(cloud)
                    xyz.append(cloud.xyz[::stride])
                    cls.append(np.asarray(cloud["classification"])[::stride])
    return np.concatenate(xyz), np.concatenate(cls)


def _header_count(path) -> int:
    import laspy

    with laspy.open(path) as reader:
        return int(reader.header.point_count)


def _write_csv(kept, path) -> Path:
    from ..io.registry import atomic_output
    from ..objects.inventory import COLUMNS

    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(",".join(COLUMNS) + "\n")
            for f in kept:
                fh.write(",".join(str(f["properties"][c]) for c in COLUMNS) + "\n")
    return Path(path)


def _plot(sample, kept, path, title, crs) -> Path:
    from types import SimpleNamespace

    from ..objects.inventory import plot_top_view

    p = [f["properties"] for f in kept]
    boxes = np.array([[r["cx"], r["cy"], r["cz"], r["length"], r["width"], r["height"], np.radians(r["yaw_deg"])]
                      for r in p]).reshape(-1, 7)
    result = SimpleNamespace(features=SimpleNamespace(box=boxes), object_class=np.array([r["class_code"] for r in p]))
    return plot_top_view(sample[0], sample[1], result, path, max_points=PLOT_POINTS, title=title, crs=crs)


def _write_sidecar(report: VectorReport, path) -> None:
    from .. import provenance

    doc = {"products": report.products, "stage": report.stage, "tile_size_m": report.tile_size,
           "buffer_m": report.buffer, "tiles": report.tiles, "tiles_run": report.done, "tiles_skipped": report.skipped,
           "points": report.points, "objects": report.objects, "found_in_tiles": report.found,
           "truncated": report.truncated, "unmatched_points": report.unmatched_points, "executor": report.executor}
    provenance.write_sidecar(doc, path)
