"""Tracking evaluation: CLEAR MOT (MOTA, MOTP, ID switches) and IDF1 with motmetrics, HOTA with
TrackEval, on bird's-eye centre distance (a match within ``max_distance``, 2 m); the issue's
real-motion protocol (KITTI tracking labels turned into noisy detections); simulated UAV truth,
either ``visible`` (the seen boxes must be reported, the rest of each track is don't care: the seed
paper's hand labels, one cuboid per object a scan shows; the default) or ``filled`` (the boxes seen by a
point and the blinks between them of up to 10 frames must be reported).

Frames are scored per class: truth boxes of the class against reported boxes of the class.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import logging

import numpy as np

from .. import params as _params
from ..errors import DataError, InputFileError, ParameterError
from ..io.kitti_tracking import TrackingTable, camera_to_tracker, table_from_boxes

EVAL_CLASSES = ("Car", "Pedestrian")
logger = logging.getLogger(__name__)


# -- noisy detections from truth (the issue's real-motion protocol) ----------------------------------
@dataclass(frozen=True)
class NoiseProtocol:
    """Truth boxes -> detections: the issue's protocol (camera frame: x, z ground plane, y down)."""

    sigma_xz: float = field(default=0.2, metadata={"help": "position noise in x and z, m", "range": (0.0, 10.0), "strict_lower": False})
    sigma_y: float = field(default=0.05, metadata={"help": "position noise in y (vertical), m", "range": (0.0, 10.0), "strict_lower": False})
    size: float = field(default=0.03, metadata={"help": "relative size noise (1 sigma)", "range": (0.0, 1.0), "strict_lower": False})
    heading: float = field(default=0.1, metadata={"help": "heading noise, rad", "range": (0.0, 3.2), "strict_lower": False})
    miss: float = field(default=0.15, metadata={"help": "fraction of boxes missed", "range": (0.0, 1.0), "strict_lower": False})
    fp_rate: float = field(default=0.5, metadata={"help": "false positives per frame (Poisson mean)", "range": (0.0, 100.0), "strict_lower": False})
    fp_x: tuple = (-20.0, 20.0)
    fp_z: tuple = (5.0, 50.0)
    fp_car: float = field(default=0.7, metadata={"help": "share of false positives that are cars", "range": (0.0, 1.0), "strict_lower": False})
    score_true: tuple = (0.4, 1.0)
    score_false: tuple = (0.1, 0.6)

    def __post_init__(self):
        _params.validate(self)


# typical KITTI sizes (h, w, l) for false positives
_FP_SIZE = {"Car": (1.53, 1.63, 3.88), "Pedestrian": (1.76, 0.66, 0.84)}


def noisy_detections(truth: TrackingTable, seed: int, protocol: NoiseProtocol | None = None,
                     classes=EVAL_CLASSES, n_frames: int | None = None) -> TrackingTable:
    """Detections from truth boxes of ``classes``, ids removed (-1), with the protocol's noise.

    The protocol also sets the misses, the false positives and the scores.

    Parameters
    ----------
    truth : TrackingTable
        Truth boxes (KITTI tracking, camera frame).
    seed : int
        Seed of the noise, misses and false positives.
    protocol : NoiseProtocol, optional
        Noise, miss and false-positive rates; None: the defaults.
    classes : sequence of str, optional
        The classes kept.
    n_frames : int, optional
        False positives are spread over frames 0 .. ``n_frames`` - 1; None: the truth's frames.

    Returns
    -------
    TrackingTable
    """
    p = protocol or NoiseProtocol()
    rng = np.random.default_rng(seed)
    t = truth.subset(np.isin(truth.type.astype(str), classes))
    n_frames = n_frames or (int(truth.frame.max()) + 1 if len(truth) else 0)
    keep = rng.random(len(t)) >= p.miss
    t = t.subset(keep)
    v = t.values.copy()
    n = len(t)
    v[:, 10] += rng.normal(0, p.sigma_xz, n)
    v[:, 11] += rng.normal(0, p.sigma_y, n)
    v[:, 12] += rng.normal(0, p.sigma_xz, n)
    v[:, 7:10] *= 1.0 + rng.normal(0, p.size, (n, 3))
    v[:, 13] = (v[:, 13] + rng.normal(0, p.heading, n) + np.pi) % (2 * np.pi) - np.pi
    score = rng.uniform(*p.score_true, n)
    ground_y = float(np.median(v[:, 11])) if n else 1.7
    counts = rng.poisson(p.fp_rate, n_frames)
    m = int(counts.sum())
    fp_frame = np.repeat(np.arange(n_frames), counts)
    fp_type = np.where(rng.random(m) < p.fp_car, "Car", "Pedestrian").astype(object)
    hwl = np.array([_FP_SIZE[c] for c in fp_type]).reshape(-1, 3) * (1.0 + rng.normal(0, 0.08, (m, 3)))
    fp_vals = np.zeros((m, 14))
    fp_vals[:, 2] = -10.0
    fp_vals[:, 7:10] = hwl
    fp_vals[:, 10] = rng.uniform(*p.fp_x, m)
    fp_vals[:, 11] = ground_y + rng.normal(0, 0.1, m)
    fp_vals[:, 12] = rng.uniform(*p.fp_z, m)
    fp_vals[:, 13] = rng.uniform(-np.pi, np.pi, m)
    frame = np.concatenate([t.frame, fp_frame])
    order = np.argsort(frame, kind="stable")
    return TrackingTable(frame[order], -np.ones(len(frame), np.int64),
                         np.concatenate([t.type, fp_type])[order], np.vstack([v, fp_vals])[order],
                         np.concatenate([score, rng.uniform(*p.score_false, m)])[order], f"{truth.source} + noise seed {seed}",
                         n_frames)


# -- metrics ------------------------------------------------------------------------------------------
def _frame_arrays(table: TrackingTable, cls: str, n_frames: int):
    """Per frame: (ids, ground-plane centres (m, 2)) of boxes of class ``cls``."""
    t = table.subset(table.type.astype(str) == cls)
    xy = camera_to_tracker(t.values[:, 10:13], t.values[:, 7:10], t.values[:, 13])[:, :2]
    starts = np.searchsorted(t.frame, np.arange(n_frames + 1))
    return [(t.track_id[starts[f]:starts[f + 1]], xy[starts[f]:starts[f + 1]]) for f in range(n_frames)]


def _frame_count(truth: TrackingTable, hyp: TrackingTable, n_frames: int | None) -> int:
    """``n_frames``, or (None) one past the last frame either table holds."""
    return n_frames or int(max(truth.frame.max() if len(truth) else -1, hyp.frame.max() if len(hyp) else -1)) + 1


def _distances(a, b) -> np.ndarray:
    return np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])


def accumulate(truth: TrackingTable, hyp: TrackingTable, cls: str, max_distance: float = 2.0, n_frames: int | None = None):
    """A motmetrics accumulator of one sequence and class (distances beyond ``max_distance`` cannot match).

    Parameters
    ----------
    truth, hyp : TrackingTable
        Truth and tracker output.
    cls : str
        The class scored.
    max_distance : float, optional
        Largest ground-plane centre distance of a match, m.
    n_frames : int, optional
        Frames scored; None: up to the last frame either table holds.

    Returns
    -------
    motmetrics.MOTAccumulator
    """
    import motmetrics as mm

    n = _frame_count(truth, hyp, n_frames)
    acc = mm.MOTAccumulator(auto_id=True)
    for (gid, gxy), (hid, hxy) in zip(_frame_arrays(truth, cls, n), _frame_arrays(hyp, cls, n)):
        d = _distances(gxy, hxy)
        d[d > max_distance] = np.nan
        acc.update(gid.tolist(), hid.tolist(), d)
    return acc


def hota_sequence(truth: TrackingTable, hyp: TrackingTable, cls: str, max_distance: float = 2.0, n_frames: int | None = None) -> dict:
    """TrackEval's HOTA of one sequence and class, similarity ``max(0, 1 - d / max_distance)``.

    Parameters
    ----------
    truth, hyp, cls, n_frames
        As in :func:`accumulate`.
    max_distance : float, optional
        Centre distance (m) at which the similarity reaches 0.

    Returns
    -------
    dict
        TrackEval's HOTA results for the sequence.
    """
    from trackeval.metrics import HOTA

    n = _frame_count(truth, hyp, n_frames)
    gt, tr = _frame_arrays(truth, cls, n), _frame_arrays(hyp, cls, n)
    gmap = {v: k for k, v in enumerate(np.unique(np.concatenate([g[0] for g in gt] + [np.empty(0, np.int64)])))}
    tmap = {v: k for k, v in enumerate(np.unique(np.concatenate([h[0] for h in tr] + [np.empty(0, np.int64)])))}
    data = {
        "num_gt_dets": sum(len(g[0]) for g in gt), "num_tracker_dets": sum(len(h[0]) for h in tr),
        "num_gt_ids": len(gmap), "num_tracker_ids": len(tmap),
        "gt_ids": [np.array([gmap[i] for i in g[0]], dtype=int) for g in gt],
        "tracker_ids": [np.array([tmap[i] for i in h[0]], dtype=int) for h in tr],
        "similarity_scores": [np.clip(1.0 - _distances(g[1], h[1]) / max_distance, 0.0, 1.0) for g, h in zip(gt, tr)],
    }
    return HOTA().eval_sequence(data)


def score_sequences(pairs, cls: str, max_distance: float = 2.0) -> dict:
    """CLEAR MOT, IDF1 and HOTA of a class over sequences.

    Parameters
    ----------
    pairs : iterable of tuple
        (truth, hypothesis, number of frames) per sequence, the boxes as KITTI tracking tables.
    cls : str
        The class scored ("Car", "Pedestrian").
    max_distance : float
        Centre distance beyond which a truth and a hypothesis box never match, m.

    Returns
    -------
    dict
        MOTA, MOTP, ID switches, IDF1, FP, FN, GT and HOTA (None without TrackEval) over the sequences
        holding the class in the truth or the hypothesis (a sequence without truth of the class still
        counts its reported boxes of it as false positives); ``{"sequences": 0}`` where no truth holds it.
    """
    import motmetrics as mm

    try:
        from trackeval.metrics import HOTA
    except ImportError:  # HOTA is left out (None) where TrackEval is not installed
        HOTA = None
        logger.warning("TrackEval is not installed (pip install trackeval): HOTA is not computed")
    accs, hotas = [], []
    pairs = list(pairs)
    if not any(np.any(truth.type.astype(str) == cls) for truth, _, _ in pairs):
        return {"sequences": 0}
    for truth, hyp, n in pairs:
        # a sequence without truth of the class still counts the boxes reported as that class: false positives
        if not np.any(truth.type.astype(str) == cls) and not np.any(hyp.type.astype(str) == cls):
            continue
        accs.append(accumulate(truth, hyp, cls, max_distance, n))
        if HOTA is not None:
            hotas.append(hota_sequence(truth, hyp, cls, max_distance, n))
    if not accs:
        return {"sequences": 0}
    mh = mm.metrics.create()
    names = [f"s{k}" for k in range(len(accs))]
    summary = mh.compute_many(accs, names=names, generate_overall=True,
                              metrics=["mota", "motp", "num_switches", "idf1", "num_false_positives", "num_misses", "num_objects",
                                       "num_unique_objects", "num_matches"])
    row = summary.loc["OVERALL"]
    # the mean distance over all matches: motmetrics' overall MOTP is NaN once a sequence has none
    per = summary.drop(index="OVERALL")
    matched = per["num_matches"].to_numpy() > 0
    motp = float(np.sum(per["motp"].to_numpy()[matched] * per["num_matches"].to_numpy()[matched]) / per["num_matches"].sum()) \
        if matched.any() else float("nan")
    hota = HOTA().combine_sequences(dict(zip(names, hotas))) if HOTA is not None else {}
    return {"sequences": len(accs), "MOTA": float(row["mota"]), "MOTP_m": motp, "IDSW": int(row["num_switches"]),
            "IDF1": float(row["idf1"]), "FP": int(row["num_false_positives"]), "FN": int(row["num_misses"]),
            "GT": int(row["num_objects"]), "GT_tracks": int(row["num_unique_objects"]),
            **{k: (float(np.mean(hota[k])) if hota else None) for k in ("HOTA", "DetA", "AssA")}}


def quick_mota(truth: TrackingTable, hyp: TrackingTable, cls: str, max_distance: float = 2.0, n_frames: int | None = None):
    """(misses, false positives, ID switches, truth boxes) by the CLEAR MOT rules (Bernardin & Stiefelhagen 2008).

    No per-frame bookkeeping: the same counts as motmetrics (tests check it), fast enough to tune the tracker on.

    Parameters
    ----------
    truth, hyp, cls, max_distance, n_frames
        As :func:`accumulate`.

    Returns
    -------
    tuple of int
    """
    from scipy.optimize import linear_sum_assignment

    n = _frame_count(truth, hyp, n_frames)
    last: dict[int, int] = {}  # truth id -> hypothesis id it was last matched to
    fn = fp = sw = gt_total = 0
    for (gid, gxy), (hid, hxy) in zip(_frame_arrays(truth, cls, n), _frame_arrays(hyp, cls, n)):
        gt_total += len(gid)
        d = _distances(gxy, hxy)
        ok = d <= max_distance
        matched_g, matched_h = set(), set()
        pos = {int(h): j for j, h in enumerate(hid)}
        for i, g in enumerate(gid):  # keep last frame's pairs that are still close
            j = pos.get(last.get(int(g), -10**9))
            if j is not None and ok[i, j] and j not in matched_h:
                matched_g.add(i)
                matched_h.add(j)
        free_g = [i for i in range(len(gid)) if i not in matched_g]
        free_h = [j for j in range(len(hid)) if j not in matched_h]
        if free_g and free_h:
            sub = d[np.ix_(free_g, free_h)]
            r, c = linear_sum_assignment(np.where(sub <= max_distance, sub, 1e9))
            for a, b in zip(r, c):
                if sub[a, b] <= max_distance:
                    i, j = free_g[a], free_h[b]
                    g, h = int(gid[i]), int(hid[j])
                    if g in last and last[g] != h:
                        sw += 1
                    matched_g.add(i)
                    matched_h.add(j)
                    last[g] = h
        fn += len(gid) - len(matched_g)
        fp += len(hid) - len(matched_h)
    return fn, fp, sw, gt_total


# -- tables of tracker output ---------------------------------------------------------------------------
def records_table(records, source: str = "") -> TrackingTable:
    """Tracker records as a KITTI tracking table (camera frame)."""
    if not records:
        return table_from_boxes(np.empty(0), np.empty(0), np.empty(0, dtype=object), np.empty((0, 7)), np.empty(0), source)
    return table_from_boxes([r.frame for r in records], [r.track_id for r in records], [r.cls for r in records],
                            np.array([r.box for r in records]), [r.score for r in records], source)


def _read_tracks_csv(folder):
    """(frame, track id, class, sensor-frame box (n, 7), points inside) per row of a UAV ``tracks.csv``."""
    import csv

    path = Path(folder) / "tracks.csv"
    if not path.is_file():
        raise InputFileError(f"{folder}: no tracks.csv; give a `curbside simulate uav` output folder")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    try:
        boxes = np.array([[float(r[k]) for k in ("sensor_x", "sensor_y", "sensor_z", "sensor_yaw", "length", "width", "height")]
                          for r in rows]).reshape(-1, 7)
        frame = np.array([int(r["frame"]) for r in rows], dtype=np.int64)
        ids = np.array([int(r["track_id"]) for r in rows], dtype=np.int64)
        points = np.array([int(r["points"]) for r in rows], dtype=np.int64)
    except (KeyError, ValueError) as exc:
        raise DataError(f"{path}: not a UAV tracks.csv ({exc})") from None
    return frame, ids, np.array([r["class"] for r in rows], dtype=object), boxes, points


def _sorted_table(frame, ids, types, boxes, source) -> TrackingTable:
    order = np.lexsort((ids, frame))
    return table_from_boxes(frame[order], ids[order], types[order], boxes[order], None, source)


def read_uav_truth(folder, fill_gaps: int = 0) -> TrackingTable:
    """Truth tracks of a ``curbside simulate uav`` folder (tracks.csv, sensor-frame boxes) as a KITTI
    tracking table in the camera axes of its calib.txt (the simulator's fixed axis swap).

    A box is labelled only in frames where the scan hit it, and the rosette's sparse far field
    makes far and small objects blink. ``fill_gaps`` > 0 fills a track's gaps of up to that many
    frames by linear interpolation (the object is there, unseen): the truth a tracker that coasts
    through blinks is scored against. Longer gaps split the track's truth. (The ``filled`` truth;
    :func:`read_uav_visible_truth` gives the ``visible`` one.)"""
    frame, ids, types, boxes, _ = _read_tracks_csv(folder)
    if fill_gaps > 0 and len(frame):
        frame, ids, types, boxes = _fill_gaps(frame, ids, types, boxes, fill_gaps)
    return _sorted_table(frame, ids, types, boxes, str(Path(folder) / "tracks.csv"))


def read_uav_visible_truth(folder, min_points: int = 1, poses=None) -> tuple[TrackingTable, TrackingTable]:
    """The ``visible`` truth of a UAV flight: (required boxes, don't-care boxes).

    Required: the boxes seen in their frame by at least ``min_points`` points, as an annotator who
    draws a cuboid around each object in each scan labels them (seed paper 003, section III-a).
    Don't care: the object where it is there but not (or barely) seen: its boxes with fewer points,
    and every frame between its first and last sighting, interpolated (in the world frame of
    ``poses`` where given: the hovering drone yaws, so sensor-frame positions are not linear in
    time). A tracker is neither rewarded nor punished there (:func:`drop_dont_care`), as the KITTI
    tracking devkit treats its occluded and truncated boxes and TrackEval its MOT distractors.

    Parameters
    ----------
    folder : path
        A ``curbside simulate uav`` output folder.
    min_points : int, optional
        Fewest points inside a required box.
    poses : Poses, optional
        The flight's poses (:func:`curbside.tracking.products.read_poses`); None: interpolate in the sensor frame.

    Returns
    -------
    tuple of TrackingTable
        (required, don't care), same ids.
    """
    frame, ids, types, boxes, points = _read_tracks_csv(folder)
    source = str(Path(folder) / "tracks.csv")
    if not len(frame):
        return _sorted_table(frame, ids, types, boxes, source), _sorted_table(frame, ids, types, boxes, source)
    origin = poses.position[0] if poses is not None else None
    world = poses.to_world(frame, boxes, origin) if poses is not None else boxes
    f2, i2, t2, b2 = _fill_gaps(frame, ids, types, world, max_gap=10**9)
    added = slice(len(frame), None)  # _fill_gaps appends the interpolated rows after the given ones
    gap_boxes = poses.to_sensor(f2[added], b2[added], origin) if poses is not None else b2[added]
    sparse = points < min_points
    required = _sorted_table(frame[~sparse], ids[~sparse], types[~sparse], boxes[~sparse], source)
    dont_care = _sorted_table(np.concatenate([frame[sparse], f2[added]]), np.concatenate([ids[sparse], i2[added]]),
                              np.concatenate([types[sparse], t2[added]]), np.vstack([boxes[sparse], gap_boxes]),
                              source + " (don't care)")
    return required, dont_care


def drop_dont_care(truth: TrackingTable, dont_care: TrackingTable, hyp: TrackingTable, max_distance: float = 2.0,
                   n_frames: int | None = None) -> TrackingTable:
    """``hyp`` without its boxes that cover a don't-care box.

    Per frame and class, the reported boxes are assigned (Hungarian, bird's-eye centre distance,
    at most ``max_distance``) to the truth and don't-care boxes together; those given a don't-care
    box are removed, and the rest is scored against ``truth`` alone: TrackEval's preprocessing of
    MOT Challenge distractors, the KITTI devkit's ignored boxes.

    Parameters
    ----------
    truth, dont_care, hyp : TrackingTable
        Required truth, don't-care boxes, tracker output.
    max_distance : float, optional
        Largest centre distance of a match, m.
    n_frames : int, optional
        Frames looked at; None: up to the last frame any table holds.

    Returns
    -------
    TrackingTable
    """
    from scipy.optimize import linear_sum_assignment

    if not len(dont_care) or not len(hyp):
        return hyp
    n = n_frames or int(max(t.frame.max() for t in (truth, dont_care, hyp) if len(t))) + 1
    hyp_xy = hyp.boxes()[:, :2]
    hyp_cls = hyp.type.astype(str)
    hyp_starts = np.searchsorted(hyp.frame, np.arange(n + 1))
    drop = np.zeros(len(hyp), bool)
    for cls in np.unique(dont_care.type.astype(str)):
        required, ignored = _frame_arrays(truth, cls, n), _frame_arrays(dont_care, cls, n)
        for f in range(n):
            rows = np.flatnonzero(hyp_cls[hyp_starts[f]:hyp_starts[f + 1]] == cls) + hyp_starts[f]
            if not len(rows) or not len(ignored[f][0]):
                continue
            xy = np.vstack([required[f][1], ignored[f][1]])
            d = _distances(xy, hyp_xy[rows])
            r, c = linear_sum_assignment(np.where(d <= max_distance, d, 1e9))
            hit_ignored = (d[r, c] <= max_distance) & (r >= len(required[f][0]))
            drop[rows[c[hit_ignored]]] = True
    return hyp.subset(~drop)


def _fill_gaps(frame, ids, types, boxes, max_gap):
    """Add linearly interpolated boxes in each track's gaps of at most ``max_gap`` frames."""
    add_f, add_i, add_t, add_b = [frame], [ids], [types], [boxes]
    for tid in np.unique(ids):
        k = np.flatnonzero(ids == tid)
        k = k[np.argsort(frame[k])]
        for a, b in zip(k[:-1], k[1:]):
            gap = frame[b] - frame[a]
            if 1 < gap <= max_gap + 1:
                w = (np.arange(frame[a] + 1, frame[b]) - frame[a])[:, None] / gap
                box = boxes[a] + w * (boxes[b] - boxes[a])
                d_yaw = (boxes[b, 3] - boxes[a, 3] + np.pi) % (2 * np.pi) - np.pi
                box[:, 3] = (boxes[a, 3] + w[:, 0] * d_yaw + np.pi) % (2 * np.pi) - np.pi
                add_f.append(np.arange(frame[a] + 1, frame[b]))
                add_i.append(np.full(gap - 1, tid))
                add_t.append(np.full(gap - 1, types[a], dtype=object))
                add_b.append(box)
    return np.concatenate(add_f), np.concatenate(add_i), np.concatenate(add_t), np.vstack(add_b)


# -- tuning on KITTI sequences (coordinate descent), leave-one-sequence-out ---------------------------
TUNING_GRID = {
    "gate_car": (1.0, 1.5, 2.0, 3.0, 4.0),
    "gate_pedestrian": (0.6, 0.8, 1.0, 1.5, 2.0),
    "min_hits": (1, 2, 3, 4),
    "max_age_tentative": (0, 1, 2),
    "max_age": (2, 3, 5, 8),
    "output_coast": (0, 1, 2, 3, 5),
    "birth_score": (0.3, 0.45, 0.55, 0.65),
    "f_jerk": (0.5, 2.0, 8.0, 32.0),
    "f_init_velocity": (3.0, 8.0, 15.0),
    "interpolate": (False, True),
}


# the simulated flights' blinking boxes (see read_uav_truth) call for longer coasting than KITTI
UAV_TUNING_GRID = {**TUNING_GRID, "max_age_tentative": (1, 2, 4, 8, 16, 24, 32, 48), "max_age": (3, 5, 8, 12, 16, 30, 60, 100),
                   "output_coast": (0, 2, 5, 8, 12), "gate_growth": (0.0, 0.25, 0.5, 1.0, 2.0, 4.0),
                   "max_gap_fill": (5, 10, 20, 30, 1000), "f_accel_time": (0.0, 0.25, 0.5, 1.0, 2.0, 4.0),
                   "hold_gate": (0.0, 0.5, 1.0, 1.5, 2.0), "stitch_gap": (0, 10, 30, 60, 100, 150, 200),
                   "high_score": (0.0, 0.4, 0.5, 0.6),
                   "confirm_score": (0.5, 0.6, 0.65, 0.7, 0.75, 0.8, 1.5), "birth_score": (0.1, 0.15, 0.2, 0.3, 0.45, 0.55, 0.65),
                   "min_hits": (0, 1, 2, 3, 4), "confirm_hits": (1, 2, 3), "birth_score_pedestrian": (-1.0, 0.3, 0.45, 0.65),
                   "straight_gap": (0.0, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 6.0),
                   "stitch_growth": (-1.0, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0),
                   "gate_pedestrian": (0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5), "f_jerk": (0.5, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0),
                   "stitch_tentative": (0, 1, 2, 4), "still_gap": (0.0, 0.25, 0.5, 0.75, 1.0),
                   "gap_clearance": (0.0, 2.0, 3.0, 5.0), "stitch_back": (False, True),
                   "straight_gap_pedestrian": (-1.0, 0.0, 1.0, 2.0, 3.0),
                   "hold_gate_pedestrian": (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0),
                   "stitch_growth_pedestrian": (-1.0, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0),
                   "stitch_size": (0.0, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)}

# The presets' own tunings, `curbside evaluate tracking --uav ... --tune-on FLIGHTS --tune-from NAME`:
# {name: (start, grid)}, the start a flat configuration (filter fields prefixed f_), the grid a
# subset of UAV_TUNING_GRID's values (a key "a+b" tries the pairs of values together), searched in its
# order (coordinate descent, :func:`tune`, two passes).
# "uav" starts from session 17's preset (fc61cfe / c4d7e60); "uav-pointrcnn" from session 17's (a9cf994);
# session 17's stitching had no backward hypothesis (stitch_back False, its declared default).
_UAV_S17 = {"gate_car": 4.0, "gate_pedestrian": 2.0, "min_hits": 2, "confirm_score": 0.6, "max_age_tentative": 8, "max_age": 100,
            "output_coast": 0, "birth_score": 0.3, "interpolate": True, "gate_growth": 0.25, "max_gap_fill": 20, "hold_gate": 1.0,
            "stitch_gap": 150, "stitch_growth": 0.5, "straight_gap": 3.0, "high_score": 0.4,
            "f_jerk": 16.0, "f_init_velocity": 15.0, "f_accel_time": 0.25}
_UAV_POINTRCNN_S17 = {"gate_car": 4.0, "gate_pedestrian": 0.8, "min_hits": 0, "confirm_score": 0.75, "confirm_hits": 2,
                      "max_age_tentative": 24, "max_age": 12, "output_coast": 0, "birth_score": 0.3, "interpolate": False,
                      "gate_growth": 2.0, "max_gap_fill": 20, "hold_gate": 0.0, "stitch_gap": 100, "high_score": 0.4,
                      "f_jerk": 8.0, "f_init_velocity": 15.0, "f_accel_time": 0.0}
UAV_TUNINGS = {
    "uav": (_UAV_S17, {"stitch_back": (False, True), "stitch_tentative": (0, 1, 2),
                       # a still fill is guarded by gap_clearance (alone each does little or harm: tuned together)
                       "still_gap+gap_clearance": ((0.0, 0.0), (0.25, 3.0), (0.5, 2.0), (0.5, 3.0), (0.5, 5.0), (0.75, 3.0),
                                                   (1.0, 3.0)),
                       "stitch_growth": (0.25, 0.5, 0.75), "straight_gap": (2.0, 3.0, 4.0),
                       "straight_gap_pedestrian": (-1.0, 0.0, 1.0, 2.0), "hold_gate": (0.5, 1.0, 1.5),
                       "gate_pedestrian": (1.5, 2.0, 2.5)}),
    # session 20's retune with its three options, not shipped (it lost on the held-out flights: see
    # tracking.tracker.PRESETS): the pedestrians' own stitching growth and hold gate come before the
    # shared ones, which then set the cars' alone; the start's -1 means the shared value
    "uav-s20": (_UAV_S17, {"stitch_back": (False, True), "stitch_tentative": (0, 1, 2), "stitch_size": (0.0, 1.5, 2.0, 3.0),
                           "still_gap+gap_clearance": ((0.0, 0.0), (0.25, 3.0), (0.5, 2.0), (0.5, 3.0), (0.5, 5.0),
                                                       (0.75, 3.0), (1.0, 3.0)),
                           "stitch_growth_pedestrian": (-1.0, 0.25, 0.75, 1.0), "stitch_growth": (0.25, 0.5, 0.75),
                           "straight_gap": (2.0, 3.0, 4.0), "straight_gap_pedestrian": (-1.0, 0.0, 1.0, 2.0),
                           "hold_gate_pedestrian": (-1.0, 0.5, 1.5, 2.0), "hold_gate": (0.5, 1.0, 1.5),
                           "gate_pedestrian": (1.5, 2.0, 2.5)}),
    "uav-pointrcnn": (_UAV_POINTRCNN_S17, {
        "stitch_back": (False, True), "stitch_tentative": (0, 1, 2, 4), "confirm_score": (0.65, 0.7, 0.75, 0.8), "confirm_hits": (1, 2, 3),
        "birth_score": (0.2, 0.3, 0.45), "birth_score_pedestrian": (-1.0, 0.45, 0.65), "max_age_tentative": (16, 24, 32),
        "max_age": (8, 12, 16, 30), "gate_pedestrian": (0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25), "gate_car": (3.0, 4.0),
        "gate_growth": (1.0, 2.0, 4.0), "stitch_gap": (60, 100, 150), "interpolate": (False, True),
        "still_gap+gap_clearance": ((0.0, 0.0), (0.5, 3.0)), "max_gap_fill": (5, 10, 20), "f_jerk": (2.0, 4.0, 8.0, 16.0)}),
}


# where the KITTI tuning starts: the tracker's defaults before any tuning (the declared defaults
# are now the result of tuning on all four sequences, so a re-run starts from the same place)
TUNING_START = {"gate_car": 2.0, "gate_pedestrian": 1.0, "min_hits": 3, "max_age_tentative": 1, "max_age": 3,
                "output_coast": 2, "birth_score": 0.5, "f_jerk": 4.0, "f_init_velocity": 8.0, "interpolate": False}


def split_params(config: dict):
    """(TrackerParams, FilterParams) from a flat dict (filter fields prefixed ``f_``)."""
    from ..tracking.filters import FilterParams
    from ..tracking.tracker import TrackerParams

    tp = {k: v for k, v in config.items() if not k.startswith("f_")}
    if "output_coast" in tp and "max_age" in tp:
        tp["output_coast"] = min(tp["output_coast"], tp["max_age"])
    fp = {k[2:]: v for k, v in config.items() if k.startswith("f_")}
    return TrackerParams(**tp), FilterParams(**fp)


class SequenceSet:
    """KITTI tracking sequences with their noisy detections per seed, and a cache of tracker counts."""

    def __init__(self, truths: dict, seeds, protocol: NoiseProtocol | None = None, sources: dict | None = None,
                 n_frames: dict | None = None, detections: dict | None = None, poses: dict | None = None,
                 dont_care: dict | None = None):
        # ``sources``: per sequence, the boxes detections are made from (default: the truth itself);
        # ``dont_care``: per sequence, boxes where reports are neither right nor wrong (drop_dont_care);
        # ``detections``: per sequence, given detections (a detector's) instead of noisy ones, one "seed";
        # ``poses``: per sequence, poses to track in the world frame (as `curbside track` and the scoring do)
        self.truths = truths
        self.poses = poses or {}
        self.dont_care = dont_care or {}
        self.n_frames = n_frames or {s: int(t.frame.max()) + 1 for s, t in truths.items()}
        sources = sources or truths
        if detections is not None:
            seeds = (None,)
            self.dets = {(s, None): detections[s] for s in truths}
        else:
            self.dets = {(s, seed): noisy_detections(sources[s], seed, protocol, n_frames=self.n_frames[s])
                         for s in truths for seed in seeds}
        self.seeds = list(seeds)
        self._cache: dict = {}

    def counts(self, config: dict, seq: str) -> dict:
        """{class: (fn, fp, idsw, gt)} summed over the seeds, for the tracker with ``config``."""
        from ..tracking.products import track_table
        from ..tracking.tracker import track_frames

        key = (tuple(sorted(config.items())), seq)
        if key not in self._cache:
            tp, fp = split_params(config)
            total = {c: np.zeros(4, np.int64) for c in EVAL_CLASSES}
            for seed in self.seeds:
                if self.poses.get(seq) is not None:
                    hyp = records_table(track_table(self.dets[(seq, seed)], tp, fp, self.poses[seq])[0])
                else:
                    hyp = records_table(track_frames(self.dets[(seq, seed)].frames(), tp, fp))
                if self.dont_care.get(seq) is not None:
                    hyp = drop_dont_care(self.truths[seq], self.dont_care[seq], hyp, 2.0, self.n_frames[seq])
                for c in EVAL_CLASSES:
                    total[c] += quick_mota(self.truths[seq], hyp, c, 2.0, self.n_frames[seq])
            self._cache[key] = total
        return self._cache[key]

    def objective(self, config: dict, seqs) -> float:
        """Mean over classes of MOTA over ``seqs`` (classes without truth there left out)."""
        motas = []
        for c in EVAL_CLASSES:
            tot = sum(self.counts(config, s)[c] for s in seqs)
            if tot[3] > 0:
                motas.append(1.0 - (tot[0] + tot[1] + tot[2]) / tot[3])
        return float(np.mean(motas))


def tune(data: SequenceSet, seqs, start: dict, grid: dict | None = None, passes: int = 2, log=None) -> tuple[dict, float]:
    """Coordinate descent over ``grid`` from ``start``, maximising :meth:`SequenceSet.objective` on ``seqs``.

    Parameters
    ----------
    data : SequenceSet
        Truth and noisy detections to tune on.
    seqs : sequence of str
        The sequences scored.
    start : dict
        The configuration the descent starts from.
    grid : dict, optional
        {parameter: values tried}; None: TUNING_GRID. A key ``"a+b"`` couples parameters: its values are
        tuples, tried together (one guards the other, so neither moves alone).
    passes : int, optional
        Most sweeps over the grid (stops early after one that improves nothing).
    log : callable, optional
        Called with a line after each parameter.

    Returns
    -------
    tuple
        (the best configuration, its objective).
    """
    grid = grid or TUNING_GRID
    best = dict(start)
    best_score = data.objective(best, seqs)
    for _ in range(passes):
        improved = False
        for name, values in grid.items():
            names = name.split("+")  # "a+b": coupled parameters, each value a tuple tried together
            for v in values:
                trial = {**best, **dict(zip(names, v if len(names) > 1 else (v,)))}
                if trial == best:
                    continue
                score = data.objective(trial, seqs)
                if score > best_score + 1e-9:
                    best, best_score, improved = trial, score, True
            if log:
                log(f"tuned on {','.join(seqs)}: {name} = {'+'.join(str(best.get(n, 'default')) for n in names)} "
                    f"(objective {best_score:.4f})")
        if not improved:
            break
    return best, best_score


def default_config(grid: dict | None = None) -> dict:
    """The declared defaults of the tuned parameters."""
    import dataclasses

    from ..tracking.filters import FilterParams
    from ..tracking.tracker import TrackerParams

    defaults = {f.name: f.default for f in dataclasses.fields(TrackerParams)}
    defaults.update({"f_" + f.name: f.default for f in dataclasses.fields(FilterParams)})
    return {k: defaults[k] for key in (grid or TUNING_GRID) for k in key.split("+")}


def read_kitti_sequences(label_dir, names=None) -> dict:
    """{sequence: TrackingTable} of the ``SSSS.txt`` files in a KITTI ``label_02`` folder."""
    from ..io.kitti_tracking import read_tracking

    folder = Path(label_dir)
    files = sorted(folder.glob("*.txt"))
    if names:
        files = [f for f in files if f.stem in names]
    if not files:
        raise InputFileError(f"{folder}: no KITTI tracking label files (SSSS.txt)")
    return {f.stem: read_tracking(f) for f in files}


def _score_runs(truths, dets, run, seqs, seeds):
    """{class: score_sequences dict} of ``run(detections) -> records`` over sequences x seeds, and its frames/s."""
    import time

    pairs, frames, seconds = [], 0, 0.0
    for s in seqs:
        n = int(truths[s].frame.max()) + 1
        for seed in seeds:
            t0 = time.perf_counter()
            recs = run(s, dets[(s, seed)])
            seconds += time.perf_counter() - t0
            frames += n
            pairs.append((truths[s], records_table(recs), n))
    return pairs, frames / max(seconds, 1e-9)


def kitti_protocol(label_dir, tune_seeds=(0, 1), eval_seeds=(10, 11, 12), passes: int = 2, log=None) -> dict:
    """The issue's real-motion protocol on the KITTI labels.

    Noisy detections from the KITTI labels; the tracker tuned leave-one-sequence-out (tune on the
    others, score the held-out one, for each) and tuned on all; the AB3DMOT-style baseline (its
    published settings, not tuned; IoU and centre-distance association) on the same detections.

    Tuning uses noise seeds ``tune_seeds``; every figure is measured on ``eval_seeds``.

    Parameters
    ----------
    label_dir : str or Path
        KITTI tracking ``label_02`` folder.
    tune_seeds, eval_seeds : sequence of int
        Noise seeds of the tuning and of the scored detections.
    passes : int, optional
        Sweeps of the coordinate descent (:func:`tune`).
    log : callable, optional
        Progress lines.

    Returns
    -------
    dict
        Seeds, sequences, the tuned configurations and the scores per class: ``loso`` (per held-out
        sequence and overall), ``tuned_on_all``, ``ab3dmot`` and ``ab3dmot_distance``.
    """
    from ..tracking.baseline import run_ab3dmot
    from ..tracking.tracker import track_frames

    truths = read_kitti_sequences(label_dir)
    seqs = sorted(truths)
    tuning = SequenceSet(truths, tune_seeds)
    evaluation = {(s, seed): noisy_detections(truths[s], seed) for s in seqs for seed in eval_seeds}
    start = dict(TUNING_START)
    configs = {}
    for held in seqs:
        configs[held], _ = tune(tuning, [s for s in seqs if s != held], start, passes=passes, log=log)
    configs["all"], _ = tune(tuning, seqs, start, passes=passes, log=log)

    def ours(config):
        tp, fp = split_params(config)
        return lambda s, d: track_frames(d.frames(), tp, fp)

    result = {"tune_seeds": list(tune_seeds), "eval_seeds": list(eval_seeds), "sequences": seqs,
              "configs": {k: v for k, v in configs.items()}, "loso": {}, "tuned_on_all": {}, "ab3dmot": {}, "ab3dmot_distance": {}}
    loso_pairs = []
    for held in seqs:
        pairs, _ = _score_runs(truths, evaluation, ours(configs[held]), [held], eval_seeds)
        loso_pairs += pairs
        result["loso"][held] = {c: score_sequences(pairs, c) for c in EVAL_CLASSES}
    result["loso"]["overall"] = {c: score_sequences(loso_pairs, c) for c in EVAL_CLASSES}
    pairs, fps = _score_runs(truths, evaluation, ours(configs["all"]), seqs, eval_seeds)
    result["tuned_on_all"] = {c: score_sequences(pairs, c) for c in EVAL_CLASSES}
    result["tuned_on_all"]["frames_per_s"] = fps
    pairs, fps = _score_runs(truths, evaluation, lambda s, d: run_ab3dmot(d.frames()), seqs, eval_seeds)
    result["ab3dmot"] = {c: score_sequences(pairs, c) for c in EVAL_CLASSES}
    result["ab3dmot"]["frames_per_s"] = fps
    pairs, fps = _score_runs(truths, evaluation, lambda s, d: run_ab3dmot(d.frames(), cost="distance"), seqs, eval_seeds)
    result["ab3dmot_distance"] = {c: score_sequences(pairs, c) for c in EVAL_CLASSES}
    result["ab3dmot_distance"]["frames_per_s"] = fps
    return result


def within_radius(table: TrackingTable, radius: float | None) -> TrackingTable:
    """Boxes whose ground-plane centre lies within ``radius`` of the sensor (all when None)."""
    if radius is None:
        return table
    return table.subset(np.hypot(table.values[:, 10], table.values[:, 12]) <= radius)


UAV_NOISE = NoiseProtocol(fp_x=(-50.0, 50.0), fp_z=(-50.0, 50.0))


UAV_TRUTHS = ("filled", "visible")


def _uav_sets(folders, fill_gaps: int, truth: str = "visible", min_points: int = 1):
    """(seen truth, scored truth, frame counts, don't-care boxes or None) per folder.

    ``truth``: ``filled`` (:func:`read_uav_truth` with ``fill_gaps``) or ``visible``
    (:func:`read_uav_visible_truth` with ``min_points``)."""
    import json

    if truth not in UAV_TRUTHS:
        raise ParameterError(f"UAV truth {truth!r}; use one of {', '.join(UAV_TRUTHS)}")
    seen = {str(f): read_uav_truth(f) for f in folders}
    if truth == "filled":
        scored, dont_care = {str(f): read_uav_truth(f, fill_gaps) for f in folders}, None
    else:
        poses = _flight_poses(folders)
        pairs = {str(f): read_uav_visible_truth(f, min_points, poses[str(f)]) for f in folders}
        scored, dont_care = {f: p[0] for f, p in pairs.items()}, {f: p[1] for f, p in pairs.items()}
    n_frames = {}
    for f in folders:
        meta = Path(f) / "meta.json"
        n_frames[str(f)] = int(json.loads(meta.read_text())["frames"]) if meta.is_file() else int(seen[str(f)].frame.max()) + 1
    return seen, scored, n_frames, dont_care


def _flight_poses(folders) -> dict:
    """{folder: its poses.csv (the simulator's, beside label_2) or None}."""
    from ..tracking.products import find_poses, read_poses

    found = {str(f): find_poses(Path(f) / "label_2") for f in folders}
    return {f: read_poses(p) if p else None for f, p in found.items()}


def detector_detections(folders, detector: str, work_dir) -> dict:
    """{folder: TrackingTable} of ``detector`` (``curbside detect``'s models) run on every frame of each
    flight; its per-frame files go to ``work_dir``/<flight name>/label_2 (as ``curbside detect`` writes them)."""
    from ..detection.frames import detect_frames
    from ..detection.registry import get_detector
    from ..io.kitti_tracking import read_detection_folder

    model = get_detector(detector, None)
    out = {}
    for f in folders:
        target = Path(work_dir) / Path(f).name
        detect_frames(f, target, model)
        out[str(f)] = read_detection_folder(target)
    return out


def _tune_on_flights(folders, start: dict, seeds, detections, truth_args, log, grid=None) -> dict:
    """The configuration tuned (:func:`tune`, ``grid`` or UAV_TUNING_GRID) from ``start`` on the flights ``folders``,
    with noisy truth of noise ``seeds`` or the given ``detections``; ``truth_args``: (fill_gaps, truth, min_points)."""
    seen, truths, n_frames, dont_care = _uav_sets(folders, *truth_args)
    data = SequenceSet(truths, seeds, UAV_NOISE, sources=seen, n_frames=n_frames, detections=detections,
                       poses=_flight_poses(folders), dont_care=dont_care)
    return tune(data, sorted(truths), start, grid=grid or UAV_TUNING_GRID, log=log)[0]


def uav_tuning(name: str) -> tuple[dict, dict]:
    """(start configuration, grid) of the preset tuning ``name`` (UAV_TUNINGS), the start completed with
    the declared defaults of the grid's other parameters.

    Parameters
    ----------
    name : str
        A key of UAV_TUNINGS.

    Returns
    -------
    tuple of dict
    """
    if name not in UAV_TUNINGS:
        raise ParameterError(f"unknown tuning {name!r}; use one of {', '.join(UAV_TUNINGS)}")
    start, grid = UAV_TUNINGS[name]
    return {**default_config(grid), **start}, grid


def _uav_settings(folders, seeds, config: dict, truth: str, fill_gaps: int, min_points: int, radius, detections) -> dict:
    """The settings :func:`uav_protocol` reports beside its scores (its parameters of the same names)."""
    return {"folders": [str(f) for f in folders], "seeds": list(seeds) if detections is None else None, "config": config,
            "truth": truth, "fill_gaps": fill_gaps if truth == "filled" else None,
            "min_points": min_points if truth == "visible" else None, "radius_m": radius,
            "detections": "noisy truth" if detections is None else "detector"}


def uav_protocol(folders, config: dict | None = None, seeds=(0, 1, 2), filters=("ukf", "ekf", "kf"),
                 fill_gaps: int = 10, radius: float | None = None, tune_folders=(), tune_seeds=(0,), log=None,
                 detections: dict | None = None, tune_detections: dict | None = None, truth: str = "visible",
                 min_points: int = 1, tune_grid: dict | None = None) -> dict:
    """Simulated UAV frames scored per filter against their truth tracks.

    The labelled truth boxes (tracks.csv) -> noisy detections (the issue's noise, false positives spread
    over the whole +-50 m view) -> tracker, per filter; CLEAR MOT/IDF1/HOTA per class against the boxes
    seen by at least ``min_points`` points, the unseen frames inside each track being don't care
    (``truth="visible"``, :func:`read_uav_visible_truth`: what the seed paper labels, a cuboid around
    each object in each scan), or with ``truth="filled"`` against the truth tracks with their blinks of
    up to ``fill_gaps`` frames filled (:func:`read_uav_truth`).

    Parameters
    ----------
    folders : sequence of paths
        ``curbside simulate uav`` output folders scored.
    config : dict, optional
        Tracker configuration; None: :func:`default_config`.
    seeds : sequence of int, optional
        Noise seeds of the detections.
    filters : sequence of str, optional
        The filters run.
    fill_gaps : int, optional
        With ``filled``: truth blinks up to this many frames are filled.
    radius : float, optional
        Score only boxes (truth and reported) within that ground distance of the sensor (tracking
        still sees every detection); None: all.
    tune_folders : sequence of paths, optional
        Also tune the tracker on these flights (seeds ``tune_seeds``) and score the UKF on ``folders``
        with that configuration (``tuned_on_uav``).
    tune_seeds : sequence of int, optional
        Noise seeds of the tuning detections.
    log : callable, optional
        Progress lines.
    detections : dict, optional
        {folder: TrackingTable}, e.g. from :func:`detector_detections`: track these instead of noisy
        truth (one run per folder, no noise seeds).
    tune_detections : dict, optional
        The same for ``tune_folders``, so the tuning sees that detector too.
    truth : str, optional
        ``visible`` (the default) or ``filled`` (tuning and scoring alike).
    min_points : int, optional
        With ``visible``: fewest points in a required truth box.
    tune_grid : dict, optional
        {parameter: values} the tuning searches; None: UAV_TUNING_GRID.

    Returns
    -------
    dict
        The settings and, per filter, the scores per class; ``tuned_on_uav`` where tuned.
    """
    from ..tracking.products import track_table

    seen, truths, n_frames, dont_care = _uav_sets(folders, fill_gaps, truth, min_points)
    poses = _flight_poses(folders)
    base = config or default_config()
    out = _uav_settings(folders, seeds, base, truth, fill_gaps, min_points, radius, detections)

    def score(cfg):
        tp, fp = split_params(cfg)
        pairs = []
        for f, truth_f in truths.items():
            for seed in (seeds if detections is None else (None,)):
                dets = noisy_detections(seen[f], seed, UAV_NOISE, n_frames=n_frames[f]) if detections is None else detections[f]
                # the drone wanders and yaws: tracked in the world frame its poses give, as `curbside track` does
                hyp = records_table(track_table(dets, tp, fp, poses[f])[0])
                if dont_care is not None:
                    hyp = drop_dont_care(truth_f, dont_care[f], hyp, 2.0, n_frames[f])
                pairs.append((within_radius(truth_f, radius), within_radius(hyp, radius), n_frames[f]))
        return {c: score_sequences(pairs, c) for c in EVAL_CLASSES}

    for name in filters:
        out[name] = score({**base, "filter": name})
    if tune_folders:
        tuned = _tune_on_flights(tune_folders, base, tune_seeds, tune_detections, (fill_gaps, truth, min_points), log, tune_grid)
        out["tuned_on_uav"] = {"folders": [str(f) for f in tune_folders], "config": tuned,
                               "tune_seeds": list(tune_seeds) if tune_detections is None else None,
                               "ukf": score({**tuned, "filter": "ukf"})}
    return out


def _plain(value):
    """JSON-able copy: numpy scalars and arrays as Python numbers and lists, NaN/inf as null."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_results(results: dict, path) -> Path:
    """Write an evaluation's results as JSON with the run's provenance (``"provenance"``: curbside's
    version, the command and its parameters), atomically; returns the path."""
    from .. import provenance

    return provenance.write_sidecar(_plain(results), path)
