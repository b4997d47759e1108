"""The simulated UAV detection data set (seed paper 003, Sec. II and IV-b), and its reader.

Many seeds of :func:`curbside.simulate.uav.simulate_uav` over :func:`curbside.simulate.scene.generate_street`;
each seed is one street and one flight, and every seed belongs to one split only (``test`` when
``seed % test_every == 0``), so test frames come from streets nothing was trained or tuned on.
Per seed the scene type is drawn from the seed:

* ``single``: no parked cars or standing pedestrians, about one moving car and one walker
  (single-target frames);
* ``multi``: the street generator's own densities (parked cars and vans, standing pedestrians,
  moving cars that speed up, slow down and U-turn, walkers that turn);

and the drone hovers (station keeping) or drifts slowly along the road. Frames are ``frame_dt``
apart from a random start time; a frame is kept only when it holds at least one car and one
pedestrian (the paper: "each frame represents a minimum of one car and one pedestrian").

Layout under the output folder::

    train/seed_NNNNN/   velodyne/ boxes/ label_2/ labels/ calib.txt poses.csv tracks.csv meta.json README.md
    test/seed_NNNNN/    (the simulator's own files, kept frames only)
    index.csv           split, seed, frame, scene, mode, points, cars, pedestrians, path of the scan

Run it as ``python -m curbside.detection.dataset --out DIR --seeds 10000:11000`` (resumable: seeds
already in index.csv are skipped). Those 1,000 seeds are the project's data set: 888 test frames
(seed % 5 == 0) when session 17 rebuilt that split, about 4,600 frames in all (1,835 from the 400 seeds
built, test and validation); 10000:10800 gives fewer than the seed paper's 4,000.
"""
from __future__ import annotations

import argparse
import csv
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import params as _params
from ..errors import DataError, InputFileError

logger = logging.getLogger(__name__)

INDEX_COLUMNS = ("split", "seed", "frame", "scene", "mode", "points", "cars", "pedestrians", "velodyne")


@dataclass(frozen=True)
class DatasetParams:
    """Simulated UAV detection data set (seed paper 003: >= 4,000 frames, 80/20 split)."""

    frames_per_seed: int = field(default=6, metadata={"help": "frames simulated per seed (street)", "range": (1, 1000)})
    frame_dt: float = field(default=1.0, metadata={"help": "time between a seed's frames, s", "range": (0.01, 60.0)})
    test_every: int = field(default=5, metadata={"help": "a seed with seed %% N == 0 is a test seed (5: 80/20)", "range": (2, 1000)})
    single_share: float = field(default=0.25, metadata={"help": "share of seeds with single-target scenes", "range": (0.0, 1.0), "strict_lower": False})
    drift_share: float = field(default=0.3, metadata={"help": "share of seeds where the drone drifts instead of hovering", "range": (0.0, 1.0), "strict_lower": False})
    street_length: float = field(default=200.0, metadata={"help": "street length, m", "range": (20.0, 2000.0)})
    max_start_time: float = field(default=30.0, metadata={"help": "the first frame's scene time is drawn from [0, this], s", "range": (0.0, 100.0), "strict_lower": False})

    def __post_init__(self):
        _params.validate(self)


def split_of(seed: int, params: DatasetParams) -> str:
    """'test' or 'train': a seed belongs to one split only.

    Parameters
    ----------
    seed : int
        The seed of the street and flight.
    params : DatasetParams
        The data set's settings.

    Returns
    -------
    str
        'test' when ``seed % params.test_every == 0``, else 'train'.
    """
    return "test" if seed % params.test_every == 0 else "train"


def seed_setup(seed: int, params: DatasetParams):
    """(scene type, StreetParams, UAVParams) drawn from the seed alone.

    Parameters
    ----------
    seed : int
        The seed of the street and flight.
    params : DatasetParams
        The data set's settings.

    Returns
    -------
    tuple
        ('single' or 'multi', StreetParams, UAVParams: hover or drift, start time).
    """
    from ..simulate.scene import StreetParams
    from ..simulate.uav import UAVParams

    rng = np.random.default_rng([seed, 3003])
    scene_type = "single" if rng.uniform() < params.single_share else "multi"
    if scene_type == "single":
        # about one moving car and one walker on the 200 m street, nothing parked or standing
        per_100m = 100.0 / params.street_length
        street = StreetParams(parked_per_100m=0.0, pedestrians_per_100m=0.0,
                              moving_cars_per_100m=1.3 * per_100m, walkers_per_100m=1.3 * per_100m)
    else:
        street = StreetParams()
    drift = rng.uniform() < params.drift_share
    uav = UAVParams(frame_rate_hz=1.0 / params.frame_dt, start_time=float(rng.uniform(0, params.max_start_time)),
                    mode="drift" if drift else "hover", drift_speed=float(rng.uniform(0.5, 3.0)) if drift else 0.5)
    return scene_type, street, uav


def simulate_seed(seed: int, params: DatasetParams):
    """Simulate one seed: (scene type, UAVFlight holding only the frames with a car and a pedestrian).

    Parameters
    ----------
    seed : int
        The seed of the street and flight.
    params : DatasetParams
        The data set's settings.

    Returns
    -------
    tuple
        (scene type, UAVFlight of the kept frames; possibly none).
    """
    from ..simulate.scene import generate_street
    from ..simulate.uav import UAVFlight, simulate_uav

    scene_type, street, uav = seed_setup(seed, params)
    scene = generate_street(seed, params.street_length, street, duration=uav.start_time + params.frames_per_seed * params.frame_dt + 60.0)
    flight = simulate_uav(scene, seed, uav, frames=params.frames_per_seed)
    kept = [f for f in flight.frames if {"Car", "Pedestrian"} <= {b["class"] for b in f.boxes}]
    return scene_type, UAVFlight(kept, flight.params, flight.seed, flight.origin, flight.scene_json)


def index_rows(split: str, seed: int, scene_type: str, flight, seed_dir: Path, root: Path) -> list[list]:
    """The ``index.csv`` rows (``INDEX_COLUMNS``) of one seed's frames.

    Parameters
    ----------
    split : str
        "train" or "test".
    seed : int
        The seed of the street and flight.
    scene_type : str
        The seed's scene type ("single", "multi", ...).
    flight
        The simulated UAVFlight; gives the frames (clouds and truth boxes) and the flight mode.
    seed_dir : pathlib.Path
        Folder the seed's frames were written to.
    root : pathlib.Path
        The data set folder; the velodyne paths are relative to it.

    Returns
    -------
    list of list
        One row per frame: split, seed, frame, scene, mode, points, cars, pedestrians, velodyne path.
    """
    rows = []
    for f in flight.frames:
        classes = [b["class"] for b in f.boxes]
        rows.append([split, seed, f.index, scene_type, flight.params.mode, len(f.cloud), classes.count("Car"),
                     classes.count("Pedestrian"), str((seed_dir / "velodyne" / f"{f.index:06d}.bin").relative_to(root))])
    return rows


def done_seeds(root: Path) -> set[int]:
    """Seeds already listed in ``root/index.csv``.

    Parameters
    ----------
    root : pathlib.Path
        The data set folder.

    Returns
    -------
    set of int
        The seeds (empty without an index).
    """
    path = root / "index.csv"
    if not path.is_file():
        return set()
    with open(path, newline="") as fh:
        return {int(r["seed"]) for r in csv.DictReader(fh)}


def build_dataset(out, seeds, params: DatasetParams | None = None) -> int:
    """Simulate ``seeds`` into ``out`` (train/ and test/ by seed, index.csv appended per seed); returns frames written.

    Seeds already in index.csv are skipped, so an interrupted run resumes where it stopped. A seed
    whose frames all lack a car or a pedestrian is recorded with no rows in ``skipped.txt``.

    Parameters
    ----------
    out : str or pathlib.Path
        The data set folder (made if missing).
    seeds : iterable of int
        The seeds to simulate.
    params : DatasetParams, optional
        The data set's settings; the defaults where None.

    Returns
    -------
    int
        Frames written by this call.
    """
    from ..progress import progress

    p = params or DatasetParams()
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    skip = done_seeds(root) | _skipped(root)
    index = root / "index.csv"
    new_file = not index.is_file()
    written = 0
    with open(index, "a", newline="") as fh:
        writer = csv.writer(fh)
        if new_file:
            writer.writerow(INDEX_COLUMNS)
        for seed in progress([s for s in seeds if s not in skip], description="uav data set"):
            t0 = time.perf_counter()
            split = split_of(seed, p)
            scene_type, flight = simulate_seed(seed, p)
            if not flight.frames:
                with open(root / "skipped.txt", "a") as sk:
                    sk.write(f"{seed}\n")
                continue
            seed_dir = root / split / f"seed_{seed:05d}"
            flight.write(seed_dir)
            writer.writerows(index_rows(split, seed, scene_type, flight, seed_dir, root))
            fh.flush()
            written += len(flight.frames)
            logger.info("seed %d (%s, %s): %d frames in %.1f s", seed, split, scene_type, len(flight.frames), time.perf_counter() - t0)
    return written


def _skipped(root: Path) -> set[int]:
    path = root / "skipped.txt"
    return {int(t) for t in path.read_text().split()} if path.is_file() else set()


# -- reading ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class FrameRecord:
    """One frame of the data set: its split, seed and the path of its scan."""

    split: str
    seed: int
    frame: int
    scene: str
    velodyne: Path

    @property
    def boxes_path(self) -> Path:
        """The frame's truth boxes file: ``boxes/<frame>.txt`` beside its ``velodyne/`` folder.

        Returns
        -------
        pathlib.Path
            The boxes file.
        """
        return self.velodyne.parent.parent / "boxes" / f"{self.velodyne.stem}.txt"


def load_index(root, split: str | None = None) -> list[FrameRecord]:
    """Frames listed in ``root/index.csv``, optionally of one split ('train' or 'test').

    Parameters
    ----------
    root : str or pathlib.Path
        The data set folder (no index.csv is a one-line InputFileError naming the build command).
    split : str, optional
        'train' or 'test'; every frame where None.

    Returns
    -------
    list of FrameRecord
        The frames, in the index's order.
    """
    root = Path(root)
    path = root / "index.csv"
    if not path.is_file():
        raise InputFileError(f"{path}: no such file; build the data set with python -m curbside.detection.dataset --out {root}")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = [FrameRecord(r["split"], int(r["seed"]), int(r["frame"]), r["scene"], root / r["velodyne"]) for r in rows
           if split is None or r["split"] == split]
    if split is not None and split not in ("train", "test"):
        raise DataError(f"split {split!r}: use 'train' or 'test'")
    return out


def load_frame(record: FrameRecord) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(points (N, 4) x y z reflectance, boxes (M, 7), labels) of one frame, sensor frame.

    Parameters
    ----------
    record : FrameRecord
        The frame.

    Returns
    -------
    tuple
        (points (N, 4) float64, truth boxes (M, 7), labels (M,) list of str).
    """
    from ..io.kitti import read_bin
    from .boxes import read_seed_boxes

    cloud = read_bin(record.velodyne, labels=False)
    points = np.column_stack([cloud.xyz, cloud["reflectance"].astype(np.float64)])
    boxes, labels, _ = read_seed_boxes(record.boxes_path)
    return points, boxes, labels


def parse_seeds(text: str) -> list[int]:
    """'10000:10800' (half-open range) or '1,2,5' -> list of seeds.

    Parameters
    ----------
    text : str
        'LO:HI' or comma-separated seeds.

    Returns
    -------
    list of int
        The seeds.
    """
    if ":" in text:
        lo, hi = (int(t) for t in text.split(":"))
        return list(range(lo, hi))
    return [int(t) for t in text.split(",") if t.strip()]


def main(argv=None) -> int:
    """Build the data set from the command line (``python -m curbside.detection.dataset``); returns 0.

    Parameters
    ----------
    argv : list of str, optional
        The arguments; ``sys.argv[1:]`` where None.

    Returns
    -------
    int
        0.
    """
    parser = argparse.ArgumentParser(prog="python -m curbside.detection.dataset", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="output folder (train/, test/, index.csv)")
    parser.add_argument("--seeds", required=True, type=parse_seeds, help="seeds, 'LO:HI' or 'a,b,c'")
    _params.add_arguments(parser, DatasetParams)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    n = build_dataset(args.out, args.seeds, _params.from_args(DatasetParams, args))
    logger.info("wrote %d frames to %s", n, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
