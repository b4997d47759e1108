"""A whole ride: ground + split per frame, georeferencing with poses, curbs followed frame to frame.

With poses, each frame's lateral coordinate is measured from the road's course drawn from the
trajectory (:func:`~curbside.roads.track.road_track`: curves and corners kept, the rider's swerves
around parked cars left out) laid through the frame's sensor, so a curved road stays straight in
those coordinates; every frame's per-segment curb observations land on one arclength axis along
that course, across the rider's lateral position on the road; a frame's sidewalk presence and curb
offset are then fused from all frames that saw the ground at its position
(:func:`~curbside.roads.fusion.fuse_curbs`: the segments 6-12 m ahead and behind hold the densest
ground returns, while the sensor's own position is never seen by a VLP-16's lowest beam). A second
pass then puts the fused curbs back onto each frame's points (:mod:`.ride_labels`).
Products: per-frame LAZ, the classified ride (ride.laz), curb lines and sidewalk polygons with
width (GeoJSON and GeoPackage; without a CRS both in the poses' own frame), frames.csv (:mod:`.ride_products`).

This module only orchestrates: poses come from :mod:`curbside.io.poses`, frames from
:mod:`.frames`, ground masks from :mod:`.frame_ground`, the worker pool from :mod:`.pool`.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from contextlib import ExitStack, closing
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import DataError
from ..io import atomic_output, write
from ..io.las import LasStreamWriter
from ..io.poses import FramePoses, Poses, frame_id, poses_crs, read_poses
from ..io.registry import check_writable, publish, temp_prefix
from ..progress import progress
from .fusion import FrameRecord, RideResult, SplitSummary, fuse_curbs, learned_summary
from .frame_ground import ground_function
from .frames import iter_input_frames, list_frames
from .pool import in_order
from .ride_labels import relabel_frame_file, walk_bands
from .ride_products import (curb_lines, frame_rows, replace_manifest, ride_features, road_level, write_frames_csv,
                            write_geojson, write_geopackages)
from .params import RoadParams
from .split import SIDES, split_frame
from .track import RoadAxes, road_track, track_arc

# Imported from here by evaluation/roads.py and benchmarks (its home is roads/frames.py).
from .frames import read_frame  # noqa: F401

log = logging.getLogger(__name__)

# What the ground filters and the split read of a frame; a worker gets only these (times, rings,
# azimuths and instances were a third of each job's pickle).
SPLIT_COLUMNS = ("classification", "intensity", "reflectance")
# How far beyond the split's along-road extent a frame's axis is drawn from the trajectory, m.
AXIS_MARGIN = 10.0
#: How a ride's frames are labelled: the bicycle paper's geometric split, or the learned per-point
#: classifier of :mod:`curbside.semantic` (its curbs read off its labels, :func:`.fusion.learned_summary`).
METHODS = ("paper", "learned")


def _split_input(cloud: Cloud) -> Cloud:
    return Cloud(cloud.xyz, {k: cloud.columns[k] for k in SPLIT_COLUMNS if k in cloud.columns}, cloud.crs)


def _split_job(job) -> tuple[np.ndarray, SplitSummary]:
    """Ground + split of one frame (runs in a worker process when the ride uses a pool): the new
    classification and what the ride keeps of the split. ``job`` is ``(cloud, ground, params,
    axis)``; ``ground`` a mask function or a method name. The split's per-point coordinates stay in
    the worker: they were 0.3 of a VLP-16 frame's 0.35 MB result pickle."""
    cloud, ground, params, axis = job
    if isinstance(ground, str):
        ground = ground_function(ground)
    split = split_frame(cloud, ground(cloud), params.split, axis=axis, branch=params.branch)
    return split.classification, SplitSummary.of(split)


_LEARNED_MODELS: dict = {}  # a process's loaded learned models, by path (None: the packaged one)


def _learned_job(job) -> tuple[np.ndarray, SplitSummary]:
    """One frame classified by the learned model (in a worker process when the ride uses a pool):
    its class codes and the summary read off them. ``job`` is ``(cloud, model, params, axis)``;
    ``model`` a model file path or None (the packaged model)."""
    from .. import semantic  # scikit-learn and the model, only for --method learned

    cloud, model, params, axis = job
    key = None if model is None else str(model)
    if key not in _LEARNED_MODELS:  # once per process, not once per frame (a forest of some MB)
        _LEARNED_MODELS[key] = semantic.load_model(model)
    codes = semantic.classify(cloud, model=_LEARNED_MODELS[key], workers=1)
    return codes, learned_summary(cloud.xyz, codes, axis, params.split)


def _classified(cloud: Cloud, classification: np.ndarray) -> Cloud:
    """A copy of ``cloud`` with the split's classification (as :meth:`curbside.roads.split.FrameSplit.apply`)."""
    out = cloud.copy()
    out["classification"] = classification
    out.meta["classes_by"] = "curbside"  # the written file names the classes as curbside does
    return out


def process_frames(frames: Iterable[tuple[str, Cloud]], ground: Callable[[Cloud], np.ndarray] | str,
                   params: RoadParams = RoadParams(), poses: Poses | None = None, n_frames: int | None = None,
                   on_frame: Callable[[FrameRecord, Cloud], None] | None = None,
                   names: list[str] | None = None, workers: int = 1, crs=None, method: str = "paper",
                   model=None) -> RideResult:
    """Ground + split per frame; with ``poses`` the axis is the trajectory and curbs are fused over frames.

    ``frames`` may be a generator (a folder read lazily, a pcap): each frame is handed to
    ``on_frame(record, classified_cloud)`` and then dropped, so a ride never sits in memory; the
    ride keeps of each frame's split only its :class:`~curbside.roads.fusion.SplitSummary`.

    Parameters
    ----------
    frames : iterable of (name, Cloud)
        The ride's frames in order, in their sensor frames.
    ground : callable or str
        A mask function cloud -> bool (N,), or a method name for :func:`ground_function`; with
        ``workers`` > 1 a picklable one (any of :func:`ground_function`'s, or a name).
    params : RoadParams
        The split's and junction search's parameters (and the fusion's, with poses).
    poses : Poses, optional
        Matched to frames by frame id (``names`` known up front), else by count, else by time
        (:class:`~curbside.io.poses.FramePoses`).
    n_frames : int, optional
        How many frames ``frames`` holds, where known (progress, matching by count).
    on_frame : callable, optional
        Called with each frame's record and classified cloud, in order.
    names : list of str, optional
        The frames' names up front (their ids match poses before any frame is split).
    workers : int
        Frames split in a process pool with a few in flight, in order (:func:`.pool.in_order`).
    crs : pyproj.CRS, optional
        The CRS of the poses, carried by the result.
    method : str
        ``paper`` (ground + split) or ``learned`` (the per-point classifier; ``ground`` unused).
    model : path, optional
        With ``learned``: the model file (default: the packaged one).

    Returns
    -------
    RideResult
        The frames' records and, with poses, the fused curbs.
    """
    frame_poses = FramePoses(poses, names, n_frames) if poses is not None else None
    track = road_track(poses.matrices)[0] if poses is not None else None
    axes = RoadAxes(poses.matrices, track) if poses is not None else None
    if method not in METHODS:
        raise DataError(f"unknown ride method {method!r}; use one of {', '.join(METHODS)}")
    if workers > 1 and not isinstance(ground, str) and method == "paper":
        raise DataError("a process pool needs the ground method by name (csf, smrf, column), not a function")
    ground = ground_function(ground) if isinstance(ground, str) else ground  # a picklable filter for the jobs
    job, how = (_split_job, ground) if method == "paper" else (_learned_job, model)

    def jobs():
        """((name, index, cloud, pose), split job) per frame, read lazily."""
        for i, (name, cloud) in enumerate(progress(frames, total=n_frames, description="roads")):
            cloud.check_finite(f"frame {name}")  # counted over the whole frame, not the ground filter's corridor
            pose = frame_poses.pose(i, name, cloud) if frame_poses is not None else None
            axis = axes.axis(pose, params.split.max_along + AXIS_MARGIN) if pose is not None else None
            yield (name, i, cloud, pose), (_split_input(cloud) if workers > 1 else cloud, how, params, axis)

    records: list[FrameRecord] = []
    with closing(in_order(job, jobs(), workers)) as done:
        for (name, i, cloud, pose), (classification, summary) in done:
            # Of the split the ride keeps the per-segment curb observations, not the per-point arrays.
            rec = FrameRecord(name, frame_id(name, i), summary, pose, road_level=road_level(cloud, classification))
            if on_frame is not None:
                on_frame(rec, _classified(cloud, classification))
            records.append(rec)
    return _ride_result(records, poses, track, params, crs)


def _ride_result(records: list[FrameRecord], poses: Poses | None, track, params, crs) -> RideResult:
    """The ride's result: with poses, each frame's station and the curbs fused over the frames."""
    if poses is None:
        return RideResult(records, crs=crs)
    if not records:
        return RideResult(records, crs=crs, trajectory=poses.matrices, track=track)
    # Stations along the road's course, not the rider's path: a swerve adds no length.
    course, lateral = road_track(np.array([r.pose for r in records]))
    arc = track_arc(course)
    records = [replace(r, arc=float(a)) for r, a in zip(records, arc)]
    fused = fuse_curbs(records, arc, params, lateral=lateral)
    return RideResult(records, fused, arc, crs, poses.matrices, track, lateral)


def first_pass_path(out_dir: Path, name: str) -> Path:
    """Where a frame of a ride with poses waits between the two passes: a temporary name of this
    process (``.NAME.pPID_firstpass.tmp.laz``), which a later run removes if this one is killed.

    Parameters
    ----------
    out_dir : Path
        The ride's output folder.
    name : str
        The frame's name.

    Returns
    -------
    Path
    """
    return Path(out_dir) / f"{temp_prefix(name)}firstpass.tmp.laz"


def relabel_frames(result: RideResult, out_dir: Path, params: RoadParams,
                   on_frame: Callable[[FrameRecord, Cloud], None] | None = None, workers: int = 1) -> int:
    """Second pass over a ride's first-pass frames (:func:`first_pass_path`, world coordinates).

    Each frame's other ground behind the fused curb becomes sidewalk
    (:func:`curbside.roads.ride_labels.relabel_frame_file`), the frame is renamed to
    ``out_dir/<frame>.laz`` and handed to ``on_frame``, in ride order. A few frames in memory at a
    time; with ``workers`` > 1 they are read, relabelled and written in a process pool (the LAZ
    decoding and encoding are most of the pass).

    Parameters
    ----------
    result : RideResult
        The first pass's result, with fused curbs.
    out_dir : Path
        The OUT folder holding the first-pass frames.
    params : RoadParams
        Its split part: the along-road reach, the intensity and height rules of the relabelling.
    on_frame : callable, optional
        Called with each frame's record and relabelled cloud, in ride order.
    workers : int
        Processes for the pass.

    Returns
    -------
    int
        The number of points relabelled.
    """
    bands = walk_bands(result)
    axes = RoadAxes(*result.course())
    laterals = result.lateral if result.lateral is not None else np.zeros(len(result.frames))
    jobs = ((rec, (first_pass_path(out_dir, rec.name), rec.pose, axes.axis(rec.pose, params.split.max_along + AXIS_MARGIN),
                   rec.arc, result.arc, bands, params.split, result.lateral, lateral))
            for rec, lateral in zip(progress(result.frames, total=len(result.frames), description="curbs onto frames"),
                                    laterals))
    changed = 0
    with closing(in_order(relabel_frame_file, jobs, workers)) as done:
        for rec, (n, cloud) in done:
            changed += n
            publish(first_pass_path(out_dir, rec.name), out_dir / f"{rec.name}.laz")
            if on_frame is not None:
                on_frame(rec, cloud)
    log.info("%d points behind the ride's curbs relabelled sidewalk", changed)
    return changed


class RideOutputs(ExitStack):
    """What a ride writes while its frames pass: the per-frame LAZ (first-pass frames under
    temporary names when there are poses), the streamed ride.laz and the top view's sample.

    An :class:`~contextlib.ExitStack`: on success ride.laz is closed and published; on an error it is discarded
    and the first-pass frames are removed (an output transaction would also remove them; a library
    call has none).

    Parameters
    ----------
    out_dir : Path
        The OUT folder.
    crs : pyproj.CRS or None
        The CRS of the poses, given to georeferenced frames and ride.laz.
    sample_per_frame : int
        Points each frame gives the top view.
    seed : int
        Seed of that sample.
    second_pass : bool
        Whether frames with poses wait for the second pass (the paper's split); False (the learned
        classifier labels every point itself): each is written under its final name and kept at once.
    """

    def __init__(self, out_dir: Path, crs, sample_per_frame: int, seed: int, second_pass: bool = True):
        super().__init__()
        self.out_dir, self.crs, self.sample_per_frame = Path(out_dir), crs, sample_per_frame
        self.second_pass = second_pass
        self.rng = np.random.default_rng(seed)
        self.samples_xyz: list[np.ndarray] = []
        self.samples_cls: list[np.ndarray] = []
        self.written: set[str] = set()  # names in out_dir this run wrote (the manifest)
        self.first_pass: list[Path] = []  # frames waiting for the second pass, under temporary names
        self._ride_laz: LasStreamWriter | None = None

    def __exit__(self, *exc) -> bool:
        try:
            return super().__exit__(*exc)  # ride.laz: closed, then published (or, on an error, discarded)
        finally:
            if exc[0] is not None:
                for path in self.first_pass:
                    path.unlink(missing_ok=True)

    def frame(self, rec: FrameRecord, cloud: Cloud) -> None:
        """A frame of the first pass: georeferenced with its pose, written under its final name
        (no poses) or a temporary one until the second pass relabels it (poses).

        Parameters
        ----------
        rec : FrameRecord
            The frame's record.
        cloud : Cloud
            The frame, classified.
        """
        if rec.pose is not None:
            cloud = cloud.transformed(rec.pose[:3, :3], rec.pose[:3, 3])
            cloud.crs = self.crs
        cloud.columns.pop("semantic_label", None)
        # Which frame a point of ride.laz came from: LAS's point source field (the frame id, mod 2**16).
        cloud["point_source_id"] = np.full(len(cloud), rec.frame_id % 65536, np.uint16)
        if rec.pose is None or not self.second_pass:
            write(cloud, self.out_dir / f"{rec.name}.laz")
            self.keep(rec, cloud)
        else:
            # A run killed between the passes leaves no first-pass frame under a final name (the
            # next run removes the temporary one).
            self.first_pass.append(write(cloud, first_pass_path(self.out_dir, rec.name)))
        self.written.add(f"{rec.name}.laz")

    def keep(self, rec: FrameRecord, cloud: Cloud) -> None:
        """The ride's products from a finished frame: the streamed ride.laz and the top view's sample.

        Parameters
        ----------
        rec : FrameRecord
            The frame's record.
        cloud : Cloud
            The frame, classified (world coordinates).
        """
        if rec.pose is not None:
            if self._ride_laz is None:
                tmp = self.enter_context(atomic_output(self.out_dir / "ride.laz"))
                self._ride_laz = LasStreamWriter(tmp, cloud, crs=self.crs, offsets=np.floor(cloud.xyz.min(axis=0)),
                                                 scales=np.array([0.001, 0.001, 0.001]))
                self.callback(self._ride_laz.close)
            self._ride_laz.write(cloud)
        k = min(self.sample_per_frame, len(cloud))
        if k:
            pick = self.rng.choice(len(cloud), k, replace=False)
            self.samples_xyz.append(cloud.xyz[pick])
            self.samples_cls.append(cloud["classification"][pick])

    def sample(self) -> tuple[np.ndarray, np.ndarray]:
        """The points sampled for the top view and their classes."""
        xyz = np.concatenate(self.samples_xyz) if self.samples_xyz else np.empty((0, 3))
        cls = np.concatenate(self.samples_cls) if self.samples_cls else np.empty(0, np.uint8)
        return xyz, cls


def run_ride(input_path, out_dir, poses_path=None, params: RoadParams = RoadParams(), ground: str = "csf",
             crs=None, sample_per_frame: int = 1500, seed: int = 0, workers: int = 2, method: str = "paper",
             model=None, calib=None) -> dict:
    """``curbside roads`` on a folder or a pcap: per-frame LAZ, frames.csv; with poses the ride products too.

    A run that fails leaves no empty OUT folder behind.

    Parameters
    ----------
    input_path : path
        A folder of frames (or its velodyne/ sub-folder) or a Velodyne .pcap.
    out_dir : path
        The OUT folder (made if missing).
    poses_path : path, optional
        poses.csv, a trajectory CSV or a KITTI poses.txt (:func:`curbside.io.poses.read_poses`).
    params : RoadParams
        The split's, the junction search's and the fusion's parameters (:mod:`curbside.roads.params`).
    ground : str
        The ground filter (:func:`ground_function`).
    crs : str or pyproj.CRS, optional
        The CRS of the poses (else the simulator's scene.json beside them, :func:`~curbside.io.poses.poses_crs`).
    sample_per_frame : int
        Points a frame gives the top view.
    seed : int
        Seed of that sample.
    workers : int
        Processes splitting (and relabelling) frames.
    method : str
        ``paper``: ground + the paper's split, curbs fused and put back onto the frames (second
        pass); ``learned``: the per-point classifier of :mod:`curbside.semantic`, its curbs read off
        its labels and fused likewise (no second pass: its labels are kept).
    model : path, optional
        With ``learned``: the model file (default: the packaged one).
    calib : path, optional
        A KITTI poses.txt's calib.txt with ``Tr`` (default: the one beside the poses).

    Returns
    -------
    dict
        What was written, by product.
    """
    out_dir = Path(out_dir)
    made = not out_dir.exists()
    try:
        return _run_ride(input_path, out_dir, poses_path, params, ground, crs, sample_per_frame, seed, workers,
                         method, model, calib)
    except BaseException:
        if made and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise


def _run_ride(input_path, out_dir: Path, poses_path, params, ground, crs, sample_per_frame, seed, workers,
              method="paper", model=None, calib=None) -> dict:
    if method not in METHODS:
        raise DataError(f"unknown ride method {method!r}; use one of {', '.join(METHODS)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    if Path(input_path).is_dir():
        # Each frame is written (and, with poses, rewritten) as OUT/<frame>.laz: never over an input frame.
        for f in list_frames(input_path):
            check_writable(out_dir / f"{f.stem}.laz", inputs=[f])
    frames, count, names = iter_input_frames(input_path)
    poses = read_poses(poses_path, calib) if poses_path is not None else None
    crs = poses_crs(poses_path, crs)
    ground_function(ground)  # an unknown method fails here, before any frame is read
    second_pass = method == "paper"
    with RideOutputs(out_dir, crs, sample_per_frame, seed, second_pass) as outputs:
        result = process_frames(frames, ground, params, poses, count, outputs.frame, names,
                                workers=workers if count is None or count > 4 else 1, crs=crs, method=method,
                                model=model)
        if poses is not None and result.frames and second_pass:
            relabel_frames(result, out_dir, params, outputs.keep, workers=workers if len(result.frames) > 4 else 1)
    rows = frame_rows(result)
    write_frames_csv(rows, out_dir / "frames.csv")
    outputs.written.add("frames.csv")
    products = {"frames": len(result.frames), "frames_csv": str(out_dir / "frames.csv"), "method": method}
    statuses = [r["status"] for r in rows]
    products["status_counts"] = {s: statuses.count(s) for s in sorted(set(statuses))}
    if poses is not None and result.frames:
        products.update(_ride_products(result, out_dir, crs, outputs))
    stale = replace_manifest(out_dir, outputs.written)
    if stale:
        products["removed_from_earlier_run"] = stale
    return products


def _ride_products(result: RideResult, out_dir: Path, crs, outputs: RideOutputs) -> dict:
    """The products of a ride with poses: curbs and sidewalks (GeoJSON and GeoPackage, in the poses'
    own frame where they name no CRS), the top view and the widths plot."""
    from . import plots  # matplotlib, only for a ride with poses

    features = ride_features(result)
    curbs, walks = write_geojson(result, out_dir, crs, features)
    packages = write_geopackages(features, out_dir, crs)
    xyz, cls = outputs.sample()
    plots.top_view(xyz, cls, out_dir / "top_view.png", curb_lines(result), title="ride, top view")
    widths = {}
    for side in SIDES:
        w = np.array([r.split.sides[side].sidewalk_width for r in result.frames])
        widths[side] = np.where(result.fused[side]["sidewalk"], w, np.nan)
    offsets = {side: np.where(result.fused[side]["sidewalk"], result.fused[side]["curb_offset"], np.nan) for side in SIDES}
    plots.sidewalk_width_plot(result.arc, widths, offsets, out_dir / "sidewalk_width.png")
    outputs.written.update({"ride.laz", "curbs.geojson", "sidewalks.geojson", "top_view.png", "sidewalk_width.png"})
    outputs.written.update(p.name for p in packages)
    products = {"ride_laz": str(out_dir / "ride.laz"), "curbs": str(curbs), "sidewalks": str(walks),
                "top_view": str(out_dir / "top_view.png"), "sidewalk_width": str(out_dir / "sidewalk_width.png")}
    products.update({f"{p.stem}_gpkg": str(p) for p in packages})
    return products
