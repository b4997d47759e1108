"""``harmonise_files``: scan file + national tiles -> harmonised COPC, DTM GeoTIFF, statistics.

One pass over the scan: each chunk is read, registered (where a registration is given), voted
(:class:`.engine.VoxelHarmoniser`) and handed to the streaming COPC writer; the DTM accumulates
the output's ground points on the way; a thinned sample of the registered scan is kept for the
report's pictures and the cloud-to-cloud figure. Peak memory: a chunk, the national points over
the scan's area, the contested points, the COPC writer's budget and the sample.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import DataError
from .dtm import DTMBuilder, DTMParams, ground_mask, write_geotiff
from .engine import HarmoniseParams, Schema, VoxelHarmoniser
from .score import Weights
from .sources import source_for
from .voxel import VoxelGrid
from .workflow import (HarmoniseResult, _output_meta, _run, area_box, check_overlap, common_crs, national_in_area,
                       national_outside, peek, registered_chunks, scan_chunks, table3_rows)

log = logging.getLogger(__name__)

COPC_NAME, DTM_NAME = "harmonised.copc.laz", "dtm.tif"
COPC_POINTS_IN_MEMORY = 3_000_000


class Sampler:
    """Every k-th point of a stream (k from the expected count), at most about ``budget`` points."""

    def __init__(self, expected: int | None, budget: int):
        self.step = max(1, int(np.ceil((expected or budget) / budget)))
        self.parts: list[Cloud] = []
        self._offset = 0

    def add(self, cloud: Cloud) -> None:
        """Take every k-th point of the next chunk ``cloud``, continuing the stride across chunks."""
        start = (-self._offset) % self.step
        self._offset += len(cloud)
        if start < len(cloud):
            # an index array, not a slice: a slice's columns would be views that keep the whole
            # chunk alive, so memory grew by one chunk's columns per chunk read (it grew with the scan)
            self.parts.append(cloud.subset(np.arange(start, len(cloud), self.step)))

    def cloud(self) -> Cloud:
        """The points sampled so far as one Cloud (in the first chunk's CRS); empty when none."""
        if not self.parts:
            return Cloud(np.zeros((0, 3)))
        out = Cloud.concat(self.parts)
        out.crs = self.parts[0].crs
        return out


@dataclass
class FileInputs:
    """Paths and dates of one harmonisation run."""

    scan: Path
    nationals: list[Path]
    national_dates: list = field(default_factory=list)
    scan_date: str | None = None
    crs: object = None  # CRS of sources whose files name none


def _sources(inputs: FileInputs, registration):
    """Peek at every file: dates (refused when missing), CRSs, bounds."""
    scan = peek(inputs.scan)
    nats = [peek(p) for p in inputs.nationals]
    dates = list(inputs.national_dates) + [None] * (len(nats) - len(inputs.national_dates))
    if len(inputs.national_dates) == 1 and len(nats) > 1:
        dates = [inputs.national_dates[0]] * len(nats)  # one --national-date for every tile
    scan_src = source_for(scan.first, 0, str(inputs.scan), "scan", inputs.scan_date)
    nat_srcs = [source_for(p.first, k + 1, str(p.path), "national", d) for k, (p, d) in enumerate(zip(nats, dates))]
    scan_crs = registration.crs if registration is not None else scan.first.crs
    names = [str(inputs.scan)] + [str(p) for p in inputs.nationals]
    crs = common_crs([scan_crs] + [p.first.crs for p in nats], names, default=inputs.crs)
    return scan, nats, scan_src, nat_srcs, crs


def _national_area(scan_path, nats, nat_srcs, crs, scan_bounds, params: HarmoniseParams):
    """The national tiles over the scan: (their bounds, the scan's area box, [(source, points in the box)]);
    a DataError where they do not overlap the scan. Each source observes its points in the box."""
    nat_bounds = [p.bounds if p.bounds is not None else _bounds_of(p.path) for p in nats]
    check_overlap(scan_bounds, nat_bounds, [str(p.path) for p in nats], str(scan_path))
    box = area_box(scan_bounds, params.area_margin)
    inside = [(src, national_in_area(p.path, box, params.chunk_points)) for src, p in zip(nat_srcs, nats)]
    for src, cloud in inside:
        cloud.crs = crs
        src.observe(cloud)  # the attributes over the whole area, not only the first points
    if sum(len(c) for _, c in inside) == 0:
        raise DataError(f"{scan_path} lies inside the national tiles' bounds but no national point lies over it; "
                        "the tiles do not cover the scan (no overlap)")
    return nat_bounds, box, inside


def harmonise_files(inputs: FileInputs, out_dir, registration=None, params: HarmoniseParams | None = None,
                    weights: Weights | None = None, dtm_params: DTMParams | None = None, scan_bounds=None,
                    sample_points: int = 300_000) -> HarmoniseResult:
    """Harmonise a scan file with national tiles; write ``harmonised.copc.laz`` and ``dtm.tif`` into ``out_dir``.

    Parameters
    ----------
    inputs : the scan, the national tiles and their dates
    out_dir : output folder (created)
    registration : maps the scan's local coordinates to the national CRS (``.apply(xyz, gps_time)``,
        ``.crs``); None when the scan already is in the national CRS
    params, weights, dtm_params : harmonisation, vote and DTM parameters
    scan_bounds : the scan's (mins, maxs) in the national CRS (needed with a registration; the
        file header's bounds otherwise)
    sample_points : size of the registered-scan sample kept for the report

    Returns
    -------
    HarmoniseResult (``cloud`` None: the points are in the file); ``extra`` holds the paths,
    timings, the DTM summary and ``samples`` (registered scan and national points over its area).
    """
    from ..io.copc import write_copc_streaming

    t0 = time.perf_counter()
    params, weights, dtm_params = params or HarmoniseParams(), weights or Weights(), dtm_params or DTMParams()
    out_dir = Path(out_dir)
    scan, nats, scan_src, nat_srcs, crs = _sources(inputs, registration)
    if scan_bounds is None:
        if registration is not None or scan.bounds is None:
            raise DataError(f"{inputs.scan}: the scan's bounds in the national CRS are needed (give scan_bounds)")
        scan_bounds = scan.bounds
    nat_bounds, box, inside = _national_area(inputs.scan, nats, nat_srcs, crs, scan_bounds, params)
    schema = Schema([scan.first] + [c for _, c in inside if len(c)] + [p.first for p in nats])
    gps_std = any(s.gps_standard for s in nat_srcs) and not scan_src.gps_standard and "gps_time" in scan.first
    centre = 0.5 * (np.asarray(scan_bounds[0]) + np.asarray(scan_bounds[1]))
    grid = VoxelGrid(params.voxel_size, tuple(np.round(centre / params.voxel_size) * params.voxel_size))
    harm = VoxelHarmoniser(scan_src, inside, schema, params, weights, grid, gps_to_standard=gps_std)
    dtm = DTMBuilder(dtm_params, crs)
    sampler = Sampler(scan.count, sample_points)

    def sink(out: Cloud) -> None:
        # take, not boolean indexing: numpy's mask on an (n, 3) array was 5x slower
        dtm.add(out.xyz.take(np.flatnonzero(ground_mask(out, dtm_params)), axis=0))

    def scan_stream():
        for chunk in registered_chunks(inputs.scan, params.chunk_points, registration, crs, chunks):
            sampler.add(chunk)
            yield chunk

    def outside():
        for src, p in zip(nat_srcs, nats):
            for part in national_outside(p.path, box, params.chunk_points, schema, src.source_id):
                yield harm.pass_through(part, src.source_id)

    meta = _output_meta([scan_src] + nat_srcs, gps_std)
    out_dir.mkdir(parents=True, exist_ok=True)
    copc_path = out_dir / COPC_NAME
    expected = (scan.count or 0) + sum(p.count or 0 for p in nats)
    bounds, copc_params = copc_layout([scan_bounds] + nat_bounds, params.area_margin + 1.0, expected)
    # opened before run_ahead's thread starts, so that the LAZ decoder may fork (scan_chunks)
    chunks = scan_chunks(inputs.scan, params.chunk_points)
    try:  # the vote (and the reading, registering and DTM) runs one chunk ahead of the COPC writer, in a
        # thread: both sides spend most of their time in numba and numpy code that lets go of the GIL
        written = write_copc_streaming(run_ahead(_run(harm, scan_stream(), outside, sink)), copc_path,
                                       template=schema.template(crs, meta), bounds=bounds, crs=crs,
                                       point_count=expected or None, params=copc_params)
    finally:
        chunks.close()
    t_copc = time.perf_counter()
    dtm_info = _write_dtm(dtm, out_dir / DTM_NAME)
    extra = {"outputs": {"copc": str(copc_path), "dtm": dtm_info.get("path")}, "points_written": int(written),
             "dtm": dtm_info, "crs": crs.name if crs is not None else None, "weights": weights.to_text(),
             "params": {k: getattr(params, k) for k in params.__dataclass_fields__},
             "seconds": {"harmonise_and_copc": t_copc - t0, "total": time.perf_counter() - t0},
             "samples": {"scan": sampler.cloud(), "national": [c for _, c in inside]}}
    return HarmoniseResult(None, harm.sources, harm.counts, harm.voxels, table3_rows(harm), extra)


def run_ahead(items: Iterator, depth: int = 1) -> Iterator:
    """The items of the iterator ``items``, computed in a thread at most ``depth`` items ahead of the
    caller: the producer's work on the next item overlaps the caller's on this one (a second core).

    An exception in the producer is raised here; when the caller stops early (an error of its own,
    or it closes this generator) the producer stops after its current item and ``items`` is closed
    in its thread, so its clean-up (e.g. a decoder child) runs.

    Parameters
    ----------
    items : iterator
        The producer.
    depth : int
        How many items the thread may hold ready ahead of the caller.

    Returns
    -------
    iterator
        The same items, in order.
    """
    import queue
    import threading

    box: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    end = object()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                box.put(entry, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put((None, item)):
                    break
            else:
                put((None, end))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller, which raises it
            put((exc, None))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    worker = threading.Thread(target=produce, name="curbside-harmonise-ahead", daemon=True)
    worker.start()
    try:
        while True:
            exc, item = box.get()
            if exc is not None:
                raise exc
            if item is end:
                return
            yield item
    finally:
        stop.set()
        worker.join()


def copc_layout(bounds_list: list, margin: float, expected: int):
    """Bounds and writer budget for the COPC file: a cube with whole-metre corners around every source.

    Why a cube of whole metres, and why always the writer's out-of-core path (the only one that
    takes given bounds): ``curbside.io.copc._Cube.around`` fails to fit a cube around about one
    in ten float bounds in RD coordinates (it nudges by one ulp of the half side, 200 times at
    most, while the side is rounded at the ulp of the coordinates), and exact corners need no nudge.
    """
    from ..io.copc import CopcParams

    lo = np.min([np.asarray(b[0], float) for b in bounds_list], axis=0) - margin
    hi = np.max([np.asarray(b[1], float) for b in bounds_list], axis=0) + margin
    side = 2.0 * np.ceil((float((hi - lo).max()) + 2.0) / 2.0)
    mins = np.floor(lo) - 1.0
    # 3 M records in the writer's memory (its default is 6 M): the harmonised output then stays under
    # 2 GiB peak with the vote's own state (benchmarks/harmonise_bench.py)
    default = min(CopcParams().points_in_memory, COPC_POINTS_IN_MEMORY)
    budget = default if expected > default else max(1000, expected // 2)
    return (mins, mins + side), CopcParams(points_in_memory=budget)


def _write_dtm(dtm: DTMBuilder, path: Path) -> dict:
    if dtm.points == 0:
        log.warning("no ground points (classes %s) in the harmonised cloud: no DTM written", dtm.params.ground_classes)
        return {"path": None, "ground_points": 0}
    raster = dtm.finish()
    write_geotiff(raster, path)
    return {"path": str(path), "ground_points": int(dtm.points), "resolution": raster.resolution,
            "width": raster.shape[1], "height": raster.shape[0], "pixels_with_height": int(raster.valid().sum())}


def _bounds_of(path) -> tuple:
    from ..io.registry import iter_chunks

    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for chunk in iter_chunks(path, 2_000_000):
        lo, hi = np.minimum(lo, chunk.xyz.min(axis=0)), np.maximum(hi, chunk.xyz.max(axis=0))
    return lo, hi


def quality_figures(result: HarmoniseResult, out_dir, corners=None, pictures: bool = True, crs=None) -> dict:
    """C2C, plane deviation and cross-profiles of the registered scan sample; the PNGs (Figures 5-7).

    ``corners``: marking corners in the national CRS (the plane of Figure 5); None: no Figure 5.
    ``crs``: the CRS of the registered scan (named on Figure 5's map furniture).

    Parameters
    ----------
    result : HarmoniseResult
        The harmonisation, with its samples of the scan and the national clouds.
    out_dir : path-like
        Folder for the PNGs.
    corners : (k, 3) array, optional
        As above.
    pictures : bool
        False computes the figures without writing PNGs.
    crs : optional
        As above.

    Returns
    -------
    dict
        ``c2c_to_national``, ``plane_deviation``, the PNG paths and the profiles' positions (those computed).
    """
    from .compare import cloud_to_cloud, cross_profiles, plane_deviation
    from .plots import plot_plane_deviation, plot_profiles

    out_dir = Path(out_dir)
    samples = result.extra.get("samples", {})
    scan = samples.get("scan")
    nationals = [c for c in samples.get("national", []) if len(c)]
    figures: dict = {}
    if scan is None or len(scan) == 0:
        return figures
    if nationals:
        ref = np.concatenate([c.xyz for c in nationals])
        try:
            c2c = cloud_to_cloud(scan.xyz, ref)
            figures["c2c_to_national"] = {k: v for k, v in c2c.items() if k != "distances"}
        except DataError as exc:
            figures["c2c_to_national"] = {"error": str(exc)}
    if corners is not None and len(corners) >= 3:
        dev = plane_deviation(scan.xyz[_ground_like(scan)], corners, max_distance=3.0)
        figures["plane_deviation"] = {k: dev[k] for k in ("rmse", "mean", "range", "points", "plane")}
        if pictures:
            figures["figure_5"] = str(plot_plane_deviation(dev, out_dir / "plane_deviation.png", corners=corners,
                                                                crs=crs))
    if pictures:
        clouds = {"scan (registered)": scan.xyz}
        if nationals:
            clouds["national"] = np.concatenate([c.xyz for c in nationals])
        # the ALS has 10-20 points/m2: a wider band shows its surface along the line
        profiles = cross_profiles(clouds, scan.xyz[:, :2], half_width={"scan (registered)": 0.05, "national": 0.5})
        figures["figure_6_7"] = str(plot_profiles(profiles, out_dir / "cross_profiles.png",
                                                  title="cross-profiles: registered scan against the national cloud"))
        figures["profiles"] = [{k: p[k] for k in ("label", "station", "start", "end")} for p in profiles]
    return figures


def _ground_like(cloud: Cloud) -> np.ndarray:
    """The carriageway where the cloud is classified (road 11 and markings 66; else ground 2), else every
    point: the paper's plane runs through the road's marking corners, kerbs and sidewalks are off it."""
    if "classification" in cloud:
        for codes in ([11, 66], [2]):
            mask = np.isin(cloud["classification"], codes)
            if mask.any():
                return mask
    return np.ones(len(cloud), dtype=bool)


def write_report(report: dict, path) -> Path:
    """``report.json`` (or an evaluation's JSON), atomically, with the run's provenance stamped in
    (``"provenance"``: curbside's version, the command and its parameters); numpy values become plain JSON."""
    import json

    from .. import provenance
    from ..io import atomic_output

    def plain(v):
        if isinstance(v, dict):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, np.ndarray):
            return plain(v.tolist())
        if isinstance(v, (np.floating, float)):
            return float(v) if np.isfinite(v) else None
        if isinstance(v, np.integer):
            return int(v)
        if isinstance(v, Path):
            return str(v)
        return v

    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(provenance.stamp(plain(report)), indent=1), encoding="utf-8")
    return Path(path)
