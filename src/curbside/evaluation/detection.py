"""KITTI-style average precision for 3D boxes (seed paper 003, Table I).

Per class and IoU threshold: detections of all frames are ranked by score; in its frame each one
takes the unmatched truth box of its class with the highest 3D IoU (exact, rotated) at or above
the threshold (a true positive), else it is a false positive. Truth boxes flagged ``ignore``
(outside the scored region, or with fewer points than a difficulty level asks) are KITTI's
DontCare: a detection on one of them counts neither way, and missing one costs nothing; so do
detections whose centre lies outside the region. Precision is interpolated as KITTI does (the
highest precision at any recall >= r) and averaged over 11 recall points (0, 0.1, ..., 1: the
paper's "11 recall positions") or 40 (1/40, ..., 1: KITTI's R40 since 2019).

Thresholds: car 0.7 and pedestrian 0.55 (the paper), and KITTI's 0.5 for pedestrians; the mAP is
the mean of the car and pedestrian APs at the paper's thresholds.

Which truth boxes count: the simulator labels a box when at least one of its hits is in the scan; a
box with no point inside it (2 % of the validation pedestrians, whose hits all lie just outside it)
is DontCare under the default ``min_points`` 1, as nuScenes drops boxes without a LiDAR point and
Waymo labels none. KITTI's devkit has no point rule (its levels go by image height, occlusion and
truncation; its annotators drew no box for an object they could not see). ``min_points`` 6 is
Waymo's LEVEL_1; 95 % of the simulated pedestrians have at most 5 points, so such a figure goes
beside the default one, never instead of it.

Matching is greedy by score (PASCAL VOC). A port of the KITTI devkit's matching (per score threshold,
each truth box takes the unassigned detection of highest overlap) gave the same APs on validation
frames where the recall positions agree; the devkit samples its last threshold at the highest recall
reached and files it under the next 1/40 recall slot, which can add one 11-point slot (about 6 AP11)
when the highest recall lies just below a tenth; the curves here count a slot only when reached.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..detection.boxes import as_boxes, intersection_bev, iou_3d, iou_bev, points_in_boxes
from ..errors import DataError
from .detection_params import DetectionEvalParams  # noqa: F401 (re-exported; the CLI imports the light module)

#: (class, IoU threshold) pairs scored; the first of each class is the paper's
THRESHOLDS = (("Car", 0.7), ("Pedestrian", 0.55), ("Pedestrian", 0.5))


@dataclass
class FrameResult:
    """Truth and detections of one frame (sensor frame boxes)."""

    gt_boxes: np.ndarray
    gt_labels: np.ndarray
    det_boxes: np.ndarray
    det_labels: np.ndarray
    det_scores: np.ndarray
    gt_points: np.ndarray | None = None  # points inside each truth box, when the scan is at hand

    def __post_init__(self):
        self.gt_boxes = as_boxes(self.gt_boxes, "truth boxes")
        self.det_boxes = as_boxes(self.det_boxes, "detected boxes")
        self.gt_labels = np.asarray(self.gt_labels, dtype=str).reshape(-1)
        self.det_labels = np.asarray(self.det_labels, dtype=str).reshape(-1)
        self.det_scores = np.asarray(self.det_scores, dtype=np.float64).reshape(-1)
        if len(self.gt_labels) != len(self.gt_boxes):
            raise DataError(f"{len(self.gt_boxes)} truth boxes but {len(self.gt_labels)} labels")
        if not (len(self.det_boxes) == len(self.det_labels) == len(self.det_scores)):
            raise DataError(f"{len(self.det_boxes)} detections, {len(self.det_labels)} labels, {len(self.det_scores)} scores")
        if not np.all(np.isfinite(self.det_scores)):
            raise DataError("detection scores must be finite numbers")


def count_points(points, boxes) -> np.ndarray:
    """Points of a scan inside each box (closed box).

    Parameters
    ----------
    points : array_like
        (N, >= 3) the scan's points; x y z are read.
    boxes : array_like
        (M, 7) boxes, x y z length width height yaw.

    Returns
    -------
    numpy.ndarray
        (M,) int64 number of points inside each box.
    """
    b = as_boxes(boxes)
    if len(b) == 0:
        return np.zeros(0, dtype=np.int64)
    return points_in_boxes(np.asarray(points)[:, :3], b).sum(axis=0)


def _in_region(boxes: np.ndarray, max_range: float) -> np.ndarray:
    if max_range <= 0:
        return np.ones(len(boxes), dtype=bool)
    return np.hypot(boxes[:, 0], boxes[:, 1]) <= max_range


def match_frame(frame: FrameResult, cls: str, threshold: float, params: DetectionEvalParams):
    """(scores, is_tp, n_truth) of one frame and class; ignored detections are left out.

    Detections are matched greedily by score to the unmatched truth box of highest 3D IoU at or above
    ``threshold``; truth beyond ``params.max_range`` or with fewer than ``params.min_points`` points is
    DontCare: a detection on it is neither a hit nor a false alarm, and it is not counted in ``n_truth``.

    Parameters
    ----------
    frame : FrameResult
        One frame's truth and detections.
    cls : str
        The class scored ("Car" or "Pedestrian").
    threshold : float
        3D IoU a detection must reach with a truth box to be a hit.
    params : DetectionEvalParams
        Which boxes are scored (max_range, min_points).

    Returns
    -------
    scores : numpy.ndarray
        Scores of the kept detections of ``cls``, highest first.
    is_tp : numpy.ndarray
        Bool per kept detection: it matched a truth box.
    n_truth : int
        Truth boxes of ``cls`` that count (not DontCare).
    """
    g = frame.gt_labels == cls
    d = frame.det_labels == cls
    gt, det, scores = frame.gt_boxes[g], frame.det_boxes[d], frame.det_scores[d]
    ignore = ~_in_region(gt, params.max_range)
    if frame.gt_points is not None and params.min_points > 0:
        ignore |= np.asarray(frame.gt_points)[g] < params.min_points
    order = np.argsort(-scores, kind="stable")
    det, scores = det[order], scores[order]
    iou = iou_3d(det, gt) if len(det) and len(gt) else np.zeros((len(det), len(gt)))
    taken = np.zeros(len(gt), dtype=bool)
    keep = _in_region(det, params.max_range)
    is_tp = np.zeros(len(det), dtype=bool)
    for i in range(len(det)):
        cand = np.where(~taken & ~ignore & (iou[i] >= threshold), iou[i], -1.0)
        j = int(np.argmax(cand)) if len(gt) else -1
        if j >= 0 and cand[j] >= 0:
            taken[j] = True
            is_tp[i] = True
            keep[i] = True
        elif len(gt) and np.any(ignore & (iou[i] >= threshold)):
            keep[i] = False  # on a DontCare box: neither a hit nor a false alarm
    return scores[keep], is_tp[keep], int((~ignore).sum())


def precision_recall(scores, is_tp, n_truth: int) -> tuple[np.ndarray, np.ndarray]:
    """Precision and recall after each detection, ranked by score.

    Parameters
    ----------
    scores : array_like
        (D,) detection scores.
    is_tp : array_like
        (D,) bool, the detection matched a truth box.
    n_truth : int
        Truth boxes that count (recall's denominator; 0 is taken as 1).

    Returns
    -------
    precision, recall : numpy.ndarray
        (D,) each after the detections down to that rank.
    """
    order = np.argsort(-np.asarray(scores), kind="stable")
    tp = np.cumsum(np.asarray(is_tp)[order])
    fp = np.cumsum(~np.asarray(is_tp)[order])
    recall = tp / max(n_truth, 1)
    precision = tp / np.maximum(tp + fp, 1)
    return precision, recall


def interpolated_ap(precision, recall, points: int) -> float:
    """KITTI's AP: mean over ``points`` recall positions of the best precision at recall >= r (11: 0..1, 40: 1/40..1).

    Parameters
    ----------
    precision, recall : array_like
        The curve of :func:`precision_recall`.
    points : int
        11 or 40 recall positions (anything else is a DataError).

    Returns
    -------
    float
        AP in percent (0 for no detections).
    """
    if points == 11:
        positions = np.linspace(0.0, 1.0, 11)
    elif points == 40:
        positions = np.linspace(1.0 / 40, 1.0, 40)
    else:
        raise DataError(f"AP over {points} recall points: use 11 or 40")
    precision, recall = np.asarray(precision), np.asarray(recall)
    if precision.size == 0:
        return 0.0
    best_after = np.maximum.accumulate(precision[::-1])[::-1]
    idx = np.searchsorted(recall, positions, side="left")
    vals = np.where(idx < len(recall), best_after[np.minimum(idx, len(recall) - 1)], 0.0)
    return float(100.0 * vals.mean())


def average_precision(frames: list[FrameResult], cls: str, threshold: float,
                      params: DetectionEvalParams | None = None) -> dict:
    """AP (11 and 40 recall points, percent) of one class at one 3D IoU threshold over many frames.

    Parameters
    ----------
    frames : list of FrameResult
        The frames scored (detections ranked over all of them together).
    cls : str
        The class scored ("Car" or "Pedestrian").
    threshold : float
        3D IoU of a hit.
    params : DetectionEvalParams, optional
        Which boxes are scored; the defaults where None.

    Returns
    -------
    dict
        class, iou, truth (boxes that count), detections, tp, ap11, ap40, max_recall, and curve (the
        interpolated precision at 41 recall steps, for plots).
    """
    p = params or DetectionEvalParams()
    scores, tps, n_truth = [], [], 0
    for f in frames:
        s, t, n = match_frame(f, cls, threshold, p)
        scores.append(s)
        tps.append(t)
        n_truth += n
    scores = np.concatenate(scores) if scores else np.zeros(0)
    tps = np.concatenate(tps) if tps else np.zeros(0, dtype=bool)
    precision, recall = precision_recall(scores, tps, n_truth)
    out = {"class": cls, "iou": threshold, "truth": n_truth, "detections": int(len(scores)), "tp": int(tps.sum()),
           "ap11": interpolated_ap(precision, recall, 11), "ap40": interpolated_ap(precision, recall, 40),
           "max_recall": float(recall[-1]) if len(recall) else 0.0}
    # the curve at 41 recall steps, for plots (the full curve runs to one point per detection)
    steps = np.linspace(0.0, 1.0, 41)
    best_after = np.maximum.accumulate(precision[::-1])[::-1] if len(precision) else np.zeros(0)
    idx = np.searchsorted(recall, steps, side="left")
    out["curve"] = {"recall": steps.tolist(),
                    "precision": np.where(idx < len(recall), best_after[np.minimum(idx, max(len(recall) - 1, 0))]
                                          if len(recall) else 0.0, 0.0).tolist()}
    return out


def detection_table(frames: list[FrameResult], params: DetectionEvalParams | None = None) -> dict:
    """The paper's Table I row: AP car @0.7, pedestrian @0.55 (and @0.5), mAP; 11-point and R40.

    Parameters
    ----------
    frames : list of FrameResult
        The frames scored (none is a DataError).
    params : DetectionEvalParams, optional
        Which boxes are scored; the defaults where None.

    Returns
    -------
    dict
        frames (count), rows (:func:`average_precision` of car @0.7, pedestrian @0.55, pedestrian @0.5),
        map_ap11 and map_ap40 (mean of the first two rows).
    """
    if not frames:
        raise DataError("no frames to evaluate")
    rows = [average_precision(frames, cls, thr, params) for cls, thr in THRESHOLDS]
    out = {"frames": len(frames), "rows": rows}
    for key in ("ap11", "ap40"):
        out[f"map_{key}"] = float(np.mean([rows[0][key], rows[1][key]]))
    return out


# -- diagnostics: why truth boxes are missed (not part of the metric) ---------------------------
#: what became of a truth box: matched, found with too low an IoU, found as the other class, or missed
OUTCOMES = ("hit", "low_iou", "wrong_class", "missed")


def truth_outcomes(frame: FrameResult, cls: str, threshold: float, params: DetectionEvalParams | None = None,
                   overlap: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(outcome index into ``OUTCOMES``, IoU with the best same-class box) per scored truth box of ``cls``.

    A diagnostic beside :func:`match_frame`, not the metric: each truth box is judged on its own (no
    one-to-one matching): a hit when a box of its class reaches ``threshold``; low_iou when one overlaps it
    in bird's-eye view by more than ``overlap`` IoU; wrong_class when only a box of another class covers half
    of the smaller of the two footprints.

    Parameters
    ----------
    frame : FrameResult
        One frame's truth and detections.
    cls : str
        The class judged ("Car" or "Pedestrian").
    threshold : float
        3D IoU a same-class box must reach for a hit.
    params : DetectionEvalParams, optional
        Which truth boxes are scored (max_range, min_points); the defaults where None.
    overlap : float
        BEV IoU above which a same-class box counts as low_iou rather than a miss.

    Returns
    -------
    tuple of numpy.ndarray
        (outcome index per scored truth box, best same-class 3D IoU per scored truth box).
    """
    p = params or DetectionEvalParams()
    g = frame.gt_labels == cls
    gt = frame.gt_boxes[g]
    scored = _in_region(gt, p.max_range)
    if frame.gt_points is not None and p.min_points > 0:
        scored &= np.asarray(frame.gt_points)[g] >= p.min_points
    gt = gt[scored]
    same = frame.det_labels == cls
    best3d = np.zeros(len(gt))
    near_same = near_other = np.zeros(len(gt), dtype=bool)
    if len(gt) and same.any():
        best3d = iou_3d(gt, frame.det_boxes[same]).max(axis=1)
        near_same = iou_bev(gt, frame.det_boxes[same]).max(axis=1) > overlap
    if len(gt) and (~same).any():
        # a box of the other class is far smaller or larger: half of the smaller footprint covered counts
        other = frame.det_boxes[~same]
        smaller = np.minimum((gt[:, 3] * gt[:, 4])[:, None], (other[:, 3] * other[:, 4])[None, :])
        near_other = (intersection_bev(gt, other) / smaller).max(axis=1) > 0.5
    outcome = np.select([best3d >= threshold, near_same, near_other], [0, 1, 2], default=3)
    return outcome, best3d


def outcome_table(frames: list[FrameResult], params: DetectionEvalParams | None = None) -> dict:
    """Counts of :data:`OUTCOMES` per class at the paper's thresholds, over many frames.

    Parameters
    ----------
    frames : list of FrameResult
        The frames judged.
    params : DetectionEvalParams, optional
        Which truth boxes are scored; the defaults where None.

    Returns
    -------
    dict
        Class name -> {outcome name: count} (car at 0.7, pedestrian at 0.55).
    """
    out = {}
    for cls, thr in THRESHOLDS[:2]:
        counts = np.zeros(len(OUTCOMES), dtype=np.int64)
        for f in frames:
            counts += np.bincount(truth_outcomes(f, cls, thr, params)[0], minlength=len(OUTCOMES))
        out[cls] = dict(zip(OUTCOMES, counts.tolist()))
    return out


# -- running detectors over labelled frames -------------------------------------------------
def parse_seed_filter(text: str) -> tuple[int, tuple[int, ...]]:
    """``"5:1"`` -> (5, (1,)), ``"5:2,3"`` -> (5, (2, 3)): the seeds with seed % 5 in the given remainders.

    Parameters
    ----------
    text : str
        "MOD:REM[,REM...]" with MOD >= 1 and each 0 <= REM < MOD (else a one-line DataError).

    Returns
    -------
    tuple
        (MOD, tuple of the remainders).
    """
    mod, _, rems = str(text).partition(":")
    try:
        m = int(mod)
        r = tuple(int(v) for v in rems.split(",") if v.strip())
    except ValueError:
        m, r = 0, ()
    if m < 1 or not r or any(not 0 <= v < m for v in r):
        raise DataError(f"seed filter {text!r}: give MOD:REM[,REM...], e.g. 5:1 for the seeds with seed % 5 == 1")
    return m, r


def labelled_frames(source, split: str = "test", limit: int | None = None, seeds: str | None = None):
    """(name, points (N, 4), truth boxes, truth labels) of a data set split (a folder with index.csv,
    :mod:`curbside.detection.dataset`) or of one simulator output folder (velodyne/ + boxes/).

    Parameters
    ----------
    source : str or pathlib.Path
        The data set folder or the simulator output folder.
    split : str
        The data set split read ("test" or "train"); not used for a simulator folder.
    limit : int, optional
        Read at most this many frames.
    seeds : str, optional
        "MOD:REM[,REM...]", data sets only: keeps the seeds with seed % MOD in REM (a validation split).

    Returns
    -------
    iterator of tuple
        (name, points (N, 4), boxes (M, 7), labels (M,)) per frame.
    """

    from ..detection.boxes import read_seed_boxes
    from ..detection.dataset import load_frame, load_index
    from ..detection.frames import find_frames, read_points
    from ..errors import InputFileError

    root = Path(source)
    if (root / "index.csv").is_file():
        records = load_index(root, split)
        if seeds is not None:
            mod, rems = parse_seed_filter(seeds)
            records = [r for r in records if r.seed % mod in rems]
        records = records[:limit]
        if not records:
            raise DataError(f"{root}: no {split} frames in index.csv" + (f" with seeds {seeds}" if seeds else ""))
        for rec in records:
            points, boxes, labels = load_frame(rec)
            yield f"{rec.split}/seed_{rec.seed:05d}/{rec.frame:06d}", points, boxes, labels
        return
    if seeds is not None:
        raise DataError(f"{root}: --seeds needs a data set folder with index.csv")
    for f in find_frames(root)[:limit]:
        truth = f.velodyne.parent.parent / "boxes" / f"{f.stem}.txt"
        if not truth.is_file():
            raise InputFileError(f"{truth}: no truth boxes for {f.velodyne}; a folder to score needs boxes/ "
                                 "(as 'curbside simulate uav' writes it)")
        boxes, labels, _ = read_seed_boxes(truth)
        yield f.stem, read_points(f.velodyne), boxes, labels


def run_detector(detector, frames, augment_seed: int | None = None) -> tuple[list[FrameResult], dict]:
    """Run ``detector`` over ``frames`` (from :func:`labelled_frames`): the FrameResults and timing.

    ``augment_seed``: score on the paper's augmentation of each test frame (one draw per frame from
    that seed), which says how a detector copes with scaled, shifted and turned scenes.

    Parameters
    ----------
    detector : Detector
        Anything with ``predict(points) -> Detections``.
    frames : iterable of tuple
        (name, points (N, 4), boxes (M, 7), labels (M,)) per frame.
    augment_seed : int, optional
        Augment each frame (points and truth together) with ``default_rng([augment_seed, k])`` for frame k.

    Returns
    -------
    results : list of FrameResult
        Truth, detections and the truth boxes' point counts per frame.
    timing : dict
        frames, wall_ms_per_frame and cpu_ms_per_frame (process time of ``predict`` alone).
    """
    import time

    from ..detection.augment import augment_frame

    results, cpu, wall = [], 0.0, 0.0
    for k, (_, points, boxes, labels) in enumerate(frames):
        if augment_seed is not None:
            points, boxes, _ = augment_frame(points, boxes, np.random.default_rng([augment_seed, k]))
        w0, c0 = time.perf_counter(), time.process_time()
        dets = detector.predict(points)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        results.append(FrameResult(boxes, labels, dets.boxes, dets.labels, dets.scores, count_points(points, boxes)))
    n = max(len(results), 1)
    return results, {"frames": len(results), "wall_ms_per_frame": 1000 * wall / n, "cpu_ms_per_frame": 1000 * cpu / n}


def plot_pr_curves(entries: list[dict], path) -> Path:
    """Interpolated precision-recall curves, one panel per (class, IoU), one line per detector entry.

    Parameters
    ----------
    entries : list of dict
        Report entries of ``curbside evaluate detection`` (label, augmented_test and the rows of
        :func:`detection_table`).
    path : str or pathlib.Path
        The PNG written.

    Returns
    -------
    pathlib.Path
        ``path``.
    """

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.registry import atomic_output

    fig, axes = plt.subplots(1, len(THRESHOLDS), figsize=(4.2 * len(THRESHOLDS), 3.8), sharey=True)
    for ax, (k, (cls, thr)) in zip(np.atleast_1d(axes), enumerate(THRESHOLDS)):
        for e in entries:
            row = e["rows"][k]
            name = e["label"] + (" (augmented test)" if e.get("augmented_test") else "")
            ax.plot(row["curve"]["recall"], row["curve"]["precision"], label=f"{name}: {row['ap11']:.1f}")
        ax.set_title(f"{cls}, 3D IoU {thr:g}")
        ax.set_xlabel("recall")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize=7, title="AP11", title_fontsize=7)
    np.atleast_1d(axes)[0].set_ylabel("precision (interpolated)")
    fig.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
