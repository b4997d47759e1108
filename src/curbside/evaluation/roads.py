"""Road / sidewalk evaluation in the layout of the bicycle paper's Tables 1 and 2 (Bhatia et al. 2025).

Per side (left = near, right = far): frame counts of sidewalk presence (TP/FP/FN/TN with the
positive class *sidewalk present*, plus the same table read the paper's way, positive = road only),
per-point precision / recall / IoU of road and sidewalk, and the curb offset error.

Truth road is road surface plus the markings painted on it (codes 11 and 66): a split of the
ground cannot tell paint from asphalt, and the markings stage does. SemanticKITTI truth uses its
own codes: road 40 + lane marking 60, sidewalk 48; parking 44 is its own class (strict), and a
second reading counts it as road.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from .. import classes
from ..errors import DataError, InputFileError
from ..io import atomic_output

SIDES = ("left", "right")
TRUTH_SETS = {
    "curbside": {"road": (classes.ROAD, classes.ROAD_MARKING), "sidewalk": (classes.SIDEWALK,)},
    "semantickitti": {"road": (40, 60), "sidewalk": (48,)},
    "semantickitti_parking_as_road": {"road": (40, 44, 60), "sidewalk": (48,)},
}
PRED_SETS = {"road": (classes.ROAD,), "sidewalk": (classes.SIDEWALK,)}


# ---------------------------------------------------------------------------------------------
# per frame


def presence_table(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Confusion counts of sidewalk presence (positive = sidewalk) and the paper's reading (positive = road only)."""
    pred = np.asarray(pred, bool)
    truth = np.asarray(truth, bool)
    tp = int(np.sum(pred & truth))
    fp = int(np.sum(pred & ~truth))
    fn = int(np.sum(~pred & truth))
    tn = int(np.sum(~pred & ~truth))
    out = {"tp": tp, "fp": fp, "fn": fn, "tn": tn, "frames": int(pred.size),
           "precision": _ratio(tp, tp + fp), "recall": _ratio(tp, tp + fn),
           "accuracy": _ratio(tp + tn, pred.size)}
    # The paper's Tables 1-2 count "road" (no sidewalk) frames as positives.
    out["paper_convention"] = {"tp": tn, "fn": fp, "fp": fn, "tn": tp,
                               "precision": _ratio(tn, tn + fn), "recall": _ratio(tn, tn + fp)}
    return out


def _ratio(a, b) -> float:
    return float(a) / float(b) if b else float("nan")


def read_frames_csv(path) -> dict[tuple[int, str], dict]:
    """Rows of a frames.csv (curbside roads) or frame_truth.csv (simulator) keyed by (frame, side).

    Raises :class:`~curbside.errors.InputFileError` when the file is missing or lacks the columns
    frame, side and sidewalk.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such file (expected frames.csv of curbside roads or frame_truth.csv)")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or not {"frame", "side", "sidewalk"} <= set(rows[0]):
        raise InputFileError(f"{path}: needs columns frame, side, sidewalk (and curb_offset)")
    out = {}
    for r in rows:
        out[(int(float(r["frame"])), r["side"].strip())] = r
    return out


def _truthy(v) -> bool:
    return str(v).strip().lower() in ("1", "true", "yes", "t")


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def frame_metrics(pred_rows: dict, truth_rows: dict) -> dict:
    """Per side: presence table over the frames both files list, curb offset errors, status counts."""
    out = {}
    for side in SIDES:
        keys = sorted(k for k in truth_rows if k[1] == side and k in pred_rows)
        if not keys:
            raise DataError(f"no {side} frames in common between prediction and truth; are they the same ride?")
        p = np.array([_truthy(pred_rows[k]["sidewalk"]) for k in keys])
        t = np.array([_truthy(truth_rows[k]["sidewalk"]) for k in keys])
        table = presence_table(p, t)
        po = np.array([_num(pred_rows[k].get("curb_offset")) for k in keys])
        to = np.array([_num(truth_rows[k].get("curb_offset")) for k in keys])
        both = p & t & np.isfinite(po) & np.isfinite(to)
        err = np.abs(po[both] - to[both])
        table["curb_offset_error"] = {
            "frames": int(both.sum()),
            "median": float(np.median(err)) if err.size else float("nan"),
            "p95": float(np.percentile(err, 95)) if err.size else float("nan"),
        }
        statuses = [pred_rows[k].get("status", "ok") for k in keys]
        table["status"] = {s: statuses.count(s) for s in sorted(set(statuses))}
        if "paper_sidewalk" in pred_rows[keys[0]]:
            table["paper_rule"] = {k2: v for k2, v in presence_table(
                np.array([_truthy(pred_rows[k]["paper_sidewalk"]) for k in keys]), t).items() if k2 != "paper_convention"}
        if "transition" in truth_rows[keys[0]]:
            by = {}
            for kind in sorted({truth_rows[k]["transition"] for k in keys}):
                sel = np.array([truth_rows[k]["transition"] == kind for k in keys])
                by[kind] = {"frames": int(sel.sum()), "correct": int(np.sum(p[sel] == t[sel]))}
            table["by_transition"] = by
        out[side] = table
    return out


def _curb_errors(pred_rows: dict, truth_rows: dict) -> dict[str, np.ndarray]:
    """Per side, |predicted - true| curb offset of the frames where both say sidewalk."""
    out = {}
    for side in SIDES:
        keys = sorted(k for k in truth_rows if k[1] == side and k in pred_rows)
        p = np.array([_truthy(pred_rows[k]["sidewalk"]) for k in keys], bool)
        t = np.array([_truthy(truth_rows[k]["sidewalk"]) for k in keys], bool)
        po = np.array([_num(pred_rows[k].get("curb_offset")) for k in keys])
        to = np.array([_num(truth_rows[k].get("curb_offset")) for k in keys])
        both = p & t & np.isfinite(po) & np.isfinite(to)
        out[side] = np.abs(po[both] - to[both])
    return out


# ---------------------------------------------------------------------------------------------
# per point


class PointCounts:
    """Accumulates per-class intersections and unions over frames."""

    def __init__(self, truth_set: str = "curbside"):
        self.truth_set = TRUTH_SETS[truth_set]
        self.counts = {c: {"tp": 0, "fp": 0, "fn": 0} for c in PRED_SETS}

    def add(self, pred_codes: np.ndarray, truth_codes: np.ndarray, where: np.ndarray | None = None) -> None:
        """Count one cloud's points (those in ``where``, all when None) into the road and sidewalk tallies."""
        if len(pred_codes) != len(truth_codes):
            raise DataError(f"prediction has {len(pred_codes)} points, truth {len(truth_codes)}: they are not the same cloud")
        if where is not None:
            pred_codes, truth_codes = pred_codes[where], truth_codes[where]
        for c, codes in PRED_SETS.items():
            p = np.isin(pred_codes, codes)
            t = np.isin(truth_codes, self.truth_set[c])
            self.counts[c]["tp"] += int(np.sum(p & t))
            self.counts[c]["fp"] += int(np.sum(p & ~t))
            self.counts[c]["fn"] += int(np.sum(~p & t))

    def result(self) -> dict:
        """Per class: tp, fp, fn and the precision, recall and IoU of them (NaN where undefined)."""
        out = {}
        for c, k in self.counts.items():
            out[c] = {**k, "precision": _ratio(k["tp"], k["tp"] + k["fp"]), "recall": _ratio(k["tp"], k["tp"] + k["fn"]),
                      "iou": _ratio(k["tp"], k["tp"] + k["fp"] + k["fn"])}
        return out


def read_truth_labels(path, n_points: int | None = None, label_set: str = "auto") -> tuple[np.ndarray, str]:
    """Truth codes of a cloud: a .label file (low 16 bits) or a cloud file's classification; and the label set."""
    path = Path(path)
    if path.suffix.lower() == ".label":
        raw = np.fromfile(path, dtype=np.uint32)
        codes = (raw & 0xFFFF).astype(np.int64)
    else:
        from ..roads.frames import read_frame

        cloud = read_frame(path)
        codes = cloud.get("classification")
        if codes is None:
            raise DataError(f"{path}: truth cloud has no classification column")
        codes = np.asarray(codes, np.int64)
    if n_points is not None and len(codes) != n_points:
        raise DataError(f"{path}: {len(codes)} truth labels for {n_points} predicted points; not the same cloud")
    if label_set == "auto":
        has_kitti = np.isin(codes, (40, 48)).any()
        has_ours = np.isin(codes, (classes.ROAD, classes.SIDEWALK)).any()
        label_set = "semantickitti" if has_kitti and not has_ours else "curbside"
    return codes, label_set


# ---------------------------------------------------------------------------------------------
# whole evaluations


def evaluate_ride(pred_dir, truth_dir, max_frames: int | None = None, _keep: bool = False) -> dict:
    """PRED = output folder of ``curbside roads``, TRUTH = simulator ride folder (labels/, frame_truth.csv).

    Parameters
    ----------
    pred_dir : str or Path
        Holds frames.csv and one ``<frame>.laz`` per truth label.
    truth_dir : str or Path
        Holds frame_truth.csv and labels/ (velodyne/ too for the in-range figures).
    max_frames : int, optional
        Stop after this many frames' points.
    _keep : bool
        Also return the raw counts and curb errors (for pooling several rides).

    Returns
    -------
    dict
        ``frames`` (per side presence tables and curb offset error), ``points`` (per-point road and
        sidewalk precision / recall / IoU), ``point_frames``, ``truth_mapping``, and, where the
        sensor-frame scans are there, ``points_in_range`` with its ``range`` note.
    """
    from .. import read

    pred_dir, truth_dir = Path(pred_dir), Path(truth_dir)
    frames = frame_metrics(read_frames_csv(pred_dir / "frames.csv"), read_frames_csv(truth_dir / "frame_truth.csv"))
    counts = PointCounts("curbside")
    near = PointCounts("curbside")
    n = 0
    label_dir = truth_dir / "labels"
    if not label_dir.is_dir():
        raise InputFileError(f"{label_dir}: no labels/ folder in the truth ride")
    for label in sorted(label_dir.glob("*.label")):
        pred = pred_dir / f"{label.stem}.laz"
        if not pred.is_file():
            continue
        codes, _ = read_truth_labels(label)
        cloud = read(pred)
        pred_codes = np.asarray(cloud["classification"])
        counts.add(pred_codes, codes)
        sensor = _sensor_xy(truth_dir, label.stem, cloud)
        if sensor is not None:
            near.add(pred_codes, codes, in_claimed_range(sensor, pred_codes, codes))
        n += 1
        if max_frames and n >= max_frames:
            break
    if n == 0:
        raise DataError(f"no predicted frame in {pred_dir} matches a label in {label_dir}")
    out = {"frames": frames, "points": counts.result(), "point_frames": n, "truth_mapping": truth_mapping("curbside")}
    if _keep:  # raw material for pooling several rides (evaluate_rides), not part of a report
        out["_counts"], out["_near"] = counts, near
        out["_curb_errors"] = _curb_errors(read_frames_csv(pred_dir / "frames.csv"), read_frames_csv(truth_dir / "frame_truth.csv"))
    if near.counts["road"]["tp"] + near.counts["road"]["fn"] > 0:
        out["points_in_range"] = near.result()
        out["range"] = RANGE_NOTE
    return out


def evaluate_rides(pairs) -> dict:
    """Several (PRED, TRUTH) ride pairs pooled into one report: frame counts and point counts are
    summed over the rides (curb offset errors pooled frame by frame); ``per_ride`` keeps each one."""
    per_ride, pooled_frames, errors = [], {}, {s: [] for s in SIDES}
    counts, near = PointCounts("curbside"), PointCounts("curbside")
    n_points = 0
    for pred_dir, truth_dir in pairs:
        report = evaluate_ride(pred_dir, truth_dir, _keep=True)
        per_ride.append({"pred": str(pred_dir), "truth": str(truth_dir),
                         **{k: report[k] for k in ("frames", "points", "points_in_range") if k in report}})
        for side in SIDES:
            t = report["frames"][side]
            acc = pooled_frames.setdefault(side, {"tp": 0, "fp": 0, "fn": 0, "tn": 0})
            for k in acc:
                acc[k] += t[k]
            errors[side].append(report["_curb_errors"][side])
        for mine, theirs in ((counts, report["_counts"]), (near, report["_near"])):
            for c in mine.counts:
                for k in mine.counts[c]:
                    mine.counts[c][k] += theirs.counts[c][k]
        n_points += report["point_frames"]
    frames = {}
    for side, acc in pooled_frames.items():
        tp, fp, fn, tn = acc["tp"], acc["fp"], acc["fn"], acc["tn"]
        table = presence_table(np.r_[np.ones(tp + fp, bool), np.zeros(fn + tn, bool)],
                               np.r_[np.ones(tp, bool), np.zeros(fp, bool), np.ones(fn, bool), np.zeros(tn, bool)])
        err = np.concatenate(errors[side]) if errors[side] else np.empty(0)
        table["curb_offset_error"] = {"frames": int(err.size),
                                      "median": float(np.median(err)) if err.size else float("nan"),
                                      "p95": float(np.percentile(err, 95)) if err.size else float("nan")}
        frames[side] = table
    out = {"frames": frames, "points": counts.result(), "point_frames": n_points, "rides": len(per_ride),
           "per_ride": per_ride, "truth_mapping": truth_mapping("curbside")}
    if near.counts["road"]["tp"] + near.counts["road"]["fn"] > 0:
        out["points_in_range"] = near.result()
        out["range"] = RANGE_NOTE
    return out


# The split claims the ground near the sensor: per-point figures are also given for ground points
# (truth or prediction in the ground family) within these bounds of the sensor, in its own frame.
MAX_LATERAL = 15.0
MAX_LONGITUDINAL = 20.0
RANGE_NOTE = (f"ground points (truth in 2, 11, 64, 65, 66 or predicted 2, 11, 64, 65) with |y| <= {MAX_LATERAL:g} m and "
              f"|x| <= {MAX_LONGITUDINAL:g} m in the sensor frame; 'points' is every point of every frame")


def in_claimed_range(sensor_xy: np.ndarray, pred_codes: np.ndarray, truth_codes: np.ndarray) -> np.ndarray:
    """Points in the range the split claims (:data:`RANGE_NOTE`): ground in truth or prediction, within
    :data:`MAX_LATERAL` across and :data:`MAX_LONGITUDINAL` along of the sensor."""
    ground = np.isin(truth_codes, (classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.CURB, classes.ROAD_MARKING)) | np.isin(
        pred_codes, (classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.CURB))
    return ground & (np.abs(sensor_xy[:, 1]) <= MAX_LATERAL) & (np.abs(sensor_xy[:, 0]) <= MAX_LONGITUDINAL)


def _sensor_xy(truth_dir: Path, stem: str, pred_cloud) -> np.ndarray | None:
    """Sensor-frame x, y of a frame's points: the truth ride's scan (predictions may be georeferenced)."""
    scan = truth_dir / "velodyne" / f"{stem}.bin"
    if scan.is_file():
        raw = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)
        if len(raw) == len(pred_cloud):
            return raw[:, :2].astype(np.float64)
    return None


def truth_mapping(label_set: str) -> dict:
    """Which truth codes count as road and sidewalk (stated in every report)."""
    t = TRUTH_SETS[label_set]
    return {"label_set": label_set, "road": list(t["road"]), "sidewalk": list(t["sidewalk"]),
            "predicted_road": list(PRED_SETS["road"]), "predicted_sidewalk": list(PRED_SETS["sidewalk"])}


def evaluate_cloud(pred_path, truth_path, label_set: str = "auto") -> dict:
    """Per-point road and sidewalk figures of one classified cloud against its truth labels.

    ``label_set`` "auto" reads SemanticKITTI codes when the truth has them and no curbside road or
    sidewalk; a SemanticKITTI truth also gets the reading with parking counted as road.
    """
    from .. import read

    cloud = read(pred_path)
    codes, used = read_truth_labels(truth_path, len(cloud), label_set)
    counts = PointCounts(used)
    pred_codes = np.asarray(cloud["classification"])
    counts.add(pred_codes, codes)
    out = {"points": counts.result(), "label_set": used, "truth_mapping": truth_mapping(used)}
    if used == "semantickitti":
        loose = PointCounts("semantickitti_parking_as_road")
        loose.add(pred_codes, codes)
        out["points_parking_as_road"] = loose.result()
        out["truth_mapping_parking_as_road"] = truth_mapping("semantickitti_parking_as_road")
    return out


def write_report(report: dict, out_prefix) -> list[Path]:
    """JSON of the figures and, where frames were scored, a PNG of the confusion matrices."""
    out_prefix = Path(out_prefix)
    paths = []
    js = out_prefix.with_suffix(".json")
    with atomic_output(js) as tmp:
        Path(tmp).write_text(json.dumps(report, indent=2, default=float))
    paths.append(js)
    if "frames" in report:
        from ..roads.plots import confusion_plot

        png = out_prefix.with_suffix(".png")
        confusion_plot(report["frames"], png)
        paths.append(png)
    return paths


def summary_lines(report: dict) -> list[str]:
    """The report's figures as short text lines: per ride, per side, then per class and point set."""
    lines = []
    if "per_ride" in report:
        for r in report["per_ride"]:
            f = r["frames"]
            pts = r.get("points_in_range", {})
            lines.append(f"ride {r['truth']}: left P {f['left']['precision']:.3f} R {f['left']['recall']:.3f}, right P "
                         f"{f['right']['precision']:.3f} R {f['right']['recall']:.3f}; in range road IoU "
                         f"{pts.get('road', {}).get('iou', float('nan')):.3f} sidewalk IoU {pts.get('sidewalk', {}).get('iou', float('nan')):.3f}")
        lines.append(f"pooled over {report['rides']} rides:")
    for side, t in report.get("frames", {}).items():
        e = t["curb_offset_error"]
        lines.append(f"{side}: frames TP {t['tp']} FP {t['fp']} FN {t['fn']} TN {t['tn']}  precision {t['precision']:.3f} "
                     f"recall {t['recall']:.3f}  curb offset error median {e['median']:.3f} m, p95 {e['p95']:.3f} m")
    for key, label in (("points", "all points"), ("points_in_range", "in range"), ("points_parking_as_road", "parking as road")):
        for c, m in report.get(key, {}).items():
            lines.append(f"{c}: {label}: precision {m['precision']:.3f} recall {m['recall']:.3f} IoU {m['iou']:.3f}")
    if "range" in report:
        lines.append(f"range: {report['range']}")
    return lines
