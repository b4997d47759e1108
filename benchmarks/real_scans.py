"""Real scans nobody tuned on (issue 14): leave-one-sequence-out table of the learned per-point
classifier and of the paper's road split.

For each SemanticKITTI sequence of ``--data`` (00, 01, 02, 03, 05 in ../shared/data), a model is
trained on the other sequences (plus the simulated rides of ``--sim``, if given) and scored on all
points of the held-out sequence's scans: road and sidewalk IoU (curbside.evaluation.roads'
PointCounts, SemanticKITTI road = 40 road + 60 lane marking, sidewalk = 48), and per-point recall
and precision of pole (80, 81), wall (50 building + 51 fence), trunk (71) and vehicle. The paper's
split (``curbside roads --method paper``: corridor CSF ground + split_frame) is scored on the same
points. The whole table comes from one command:

    .venv/bin/python benchmarks/real_scans.py                       # rf (one stage), rf2 (two), paper
    .venv/bin/python benchmarks/real_scans.py --sim /work/data/semantic/sim --designs rf2_sim
    .venv/bin/python benchmarks/real_scans.py --designs rf2,rf2_smooth --no-paper  # smoothing off / on
    .venv/bin/python benchmarks/real_scans.py --designs rf2_smooth,rf2_rel_smooth --no-paper  # + road-relative context
    .venv/bin/python benchmarks/real_scans.py --designs rf2_noreach_smooth,rf2_reach_smooth --no-paper  # + ground connectivity

A ``_smooth`` design (rf2_smooth) is the same fitted model (one fit serves both) with its voxel
probabilities smoothed over the voxels' neighbourhood graph (curbside.semantic.smooth, as classify()
does by default) before the argmax; the smoothing's strength, height scale and classes for each
held-out sequence are those of SMOOTH_GRID with the best mean of the table's columns on the other
sequences.

A two-stage design (rf2) trains its second stage on out-of-fold first-stage probabilities of the
training sequences only (each predicted by a first stage fitted on the other training sequences):
the held-out sequence enters nothing but the scoring. Per-scan features are cached under
``--cache`` (default /work/data/sem/cache).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from curbside.evaluation.roads import PointCounts
from curbside.semantic import labels as L
from curbside.semantic.context import ContextParams
from curbside.semantic.dataset import expand_scans, labelled_scan
from curbside.semantic.features import FeatureParams
from curbside.semantic.model import ModelParams
from curbside.semantic.smooth import SmoothParams, smooth_labels
from curbside.semantic.training import fit

DATA = Path(os.environ.get("CURBSIDE_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "semantickitti"
OBJECTS = (("pole", L.POLE), ("wall", L.WALL), ("trunk", L.TRUNK), ("vehicle", L.VEHICLE))


def sequences(data: Path) -> dict[str, list[Path]]:
    """The scans of each sequence under ``data/sequences`` that has a ``velodyne`` folder.

    Parameters
    ----------
    data : Path
        A SemanticKITTI folder.

    Returns
    -------
    dict of str to list of Path
        Sequence name to its ``.bin`` scans, in order.
    """
    seqs = sorted(p for p in (data / "sequences").iterdir() if (p / "velodyne").is_dir())
    return {p.name: expand_scans([p]) for p in seqs}


def score(pred_codes_and_labels, truth) -> dict:
    """Road/sidewalk IoU (PointCounts) and object recall/precision over a sequence's scans.

    Parameters
    ----------
    pred_codes_and_labels : list of (codes, labels)
        Per scan, the predicted curbside codes and class indices of every point.
    truth : list of (raw, labels)
        Per scan, the SemanticKITTI ids and their class indices (:func:`truth_of`).

    Returns
    -------
    dict
        The table's columns (COLUMNS) and the sidewalk truth / predicted point counts.
    """
    counts = PointCounts("semantickitti")
    tp = {n: [0, 0, 0] for n, _ in OBJECTS}  # tp, truth, predicted
    for (codes, labels), (raw, truth_labels) in zip(pred_codes_and_labels, truth):
        counts.add(codes, raw)
        for name, c in OBJECTS:
            t, p = truth_labels == c, labels == c
            tp[name][0] += int((t & p).sum())
            tp[name][1] += int(t.sum())
            tp[name][2] += int(p.sum())
    res = counts.result()
    out = {"road_iou": res["road"]["iou"], "sidewalk_iou": res["sidewalk"]["iou"],
           # a sequence without sidewalk (01, a highway) scores 0 at its first false sidewalk point
           "sidewalk_truth_points": res["sidewalk"]["tp"] + res["sidewalk"]["fn"],
           "sidewalk_predicted_points": res["sidewalk"]["tp"] + res["sidewalk"]["fp"]}
    for name, (hit, t, p) in tp.items():
        out[f"{name}_recall"] = hit / t if t else float("nan")
        out[f"{name}_precision"] = hit / p if p else float("nan")
    return out


def truth_of(path: Path):
    """(SemanticKITTI ids, class indices) of every point of a scan, from its ``.label`` file.

    Parameters
    ----------
    path : Path
        The scan's ``velodyne/*.bin``.

    Returns
    -------
    raw : (n,) int64 array
    labels : (n,) uint8 array
    """
    raw = np.fromfile(path.parent.parent / "labels" / f"{path.stem}.label", dtype=np.uint32) & 0xFFFF
    return raw.astype(np.int64), L.from_semantickitti(raw)


def paper_predictions(files: list[Path]):
    """(codes, class indices) of the paper's split on each scan; objects are not its output (other).

    Parameters
    ----------
    files : list of Path
        KITTI scans.

    Returns
    -------
    list of (codes, labels)
    """
    from curbside.roads import ride
    from curbside.roads.split import split_frame

    out = []
    for f in files:
        cloud = ride.read_frame(f)
        mask = ride.ground_function("csf")(cloud)
        codes = np.asarray(split_frame(cloud, mask).classification)
        out.append((codes, np.full(len(codes), L.OTHER, dtype=np.uint8)))
    return out


def learned_predictions(model, scans, smooth: SmoothParams | None = None, probas=None):
    """(codes, class indices) per point of each scan; ``smooth``: smooth the voxel probabilities
    first; ``probas``: the model's voxel probabilities of each scan, where already computed.

    Parameters
    ----------
    model : SemanticModel
        The fitted model.
    scans : list of LabelledScan
        The scans, with their features.
    smooth : SmoothParams, optional
        The smoothing; None: each voxel's most probable class.
    probas : list of arrays, optional
        Each scan's voxel probabilities.

    Returns
    -------
    list of (codes, labels)
    """
    out = []
    height_column = model.feature_names.index("height_above_ground")
    for k, s in enumerate(scans):
        proba = model.predict_proba(s.X, s.centroids) if probas is None else probas[k]
        voxels = np.argmax(proba, axis=1).astype(np.uint8) if smooth is None else smooth_labels(s.centroids, proba, smooth)
        labels = voxels[s.point_voxel]
        out.append((L.to_curbside_codes(labels, s.X[:, height_column][s.point_voxel]), labels))
    return out


COLUMNS = ("road_iou", "sidewalk_iou") + tuple(f"{n}_{m}" for n, _ in OBJECTS for m in ("recall", "precision"))


def print_table(title: str, rows: dict[str, dict]) -> None:
    """Print one design's table (a row per sequence, then the mean) and add the mean row to ``rows``.

    Parameters
    ----------
    title : str
        The table's heading.
    rows : dict of str to dict
        Per sequence, :func:`score`'s columns; gains a ``"mean"`` row.
    """
    print(f"\n{title}")
    head = ["seq"] + [c.replace("_recall", " R").replace("_precision", " P").replace("_iou", " IoU") for c in COLUMNS]
    print(" | ".join(f"{h:>10s}" for h in head))
    for seq, r in rows.items():
        print(" | ".join([f"{seq:>10s}"] + [f"{r[c]:10.3f}" for c in COLUMNS]))
    mean = {c: float(np.nanmean([r[c] for r in rows.values()])) for c in COLUMNS}
    print(" | ".join([f"{'mean':>10s}"] + [f"{mean[c]:10.3f}" for c in COLUMNS]))
    with_walk = [k for k, r in rows.items() if r.get("sidewalk_truth_points", 1) > 0]
    without = [f"{k} ({rows[k]['sidewalk_predicted_points']:,} points called sidewalk)" for k in rows if k not in with_walk]
    if without:  # the mean row above counts them as 0 (IoU of a class the truth lacks: 0 at one false point)
        mean["sidewalk_iou_with_sidewalk"] = float(np.nanmean([rows[k]["sidewalk_iou"] for k in with_walk]))
        print(f"  sidewalk IoU over the {len(with_walk)} sequences with sidewalk in the truth: "
              f"{mean['sidewalk_iou_with_sidewalk']:.3f}; without: {', '.join(without)}")
    rows["mean"] = mean


def main(argv=None) -> int:
    """Print (and with --json write) the leave-one-sequence-out tables of the designs asked for.

    Parameters
    ----------
    argv : list of str, optional
        The command line; None: ``sys.argv``.

    Returns
    -------
    int
        Exit status.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA, help="SemanticKITTI folder with sequences/")
    ap.add_argument("--sim", type=Path, nargs="*", default=[], help="simulated ride folders (or a folder of them) added to every training set")
    ap.add_argument("--sim-frames", type=int, nargs="*", default=[0, 5], help="frame numbers taken from each simulated ride")
    ap.add_argument("--designs", default="rf,rf2", help="comma list of hgb, rf (one stage), hgb2, rf2 (two stages: auto-context); "
                                                        "a _sim suffix (rf_sim) adds the --sim frames to training, a _smooth "
                                                        "suffix (rf2_smooth, rf2_sim_smooth) smooths the labels (semantic.smooth), a _rel "
                                                        "suffix (rf2_rel_smooth) adds the road-relative context columns")
    ap.add_argument("--train-frames", type=int, nargs="*", default=[0, 5],
                    help="frames of each real sequence used for training (00's ten frames are one scene: "
                         "training on 0 and 5 of each keeps the sequences equal); all frames are scored")
    ap.add_argument("--folds", nargs="*", help="score only these held-out sequences (default: all)")
    ap.add_argument("--no-paper", action="store_true", help="skip the paper's split")
    ap.add_argument("--speed", action="store_true",
                    help="only time one HDL-64 scan end to end (read, features, model, codes) with the packaged "
                         "model, against the same features by numpy.linalg.eigh, and print the ratio")
    ap.add_argument("--cache", type=Path, default=Path("/work/data/sem/cache"))
    ap.add_argument("--json", type=Path, help="write the tables here")
    ap.add_argument("--dump", type=Path, help="write each held-out scan's voxel probabilities here "
                                              "(DUMP/DESIGN/SEQ_SCAN.npz: proba, point_voxel; for error analysis)")
    ap.add_argument("--voxel", type=float, default=FeatureParams.voxel, help="finest voxel of the features, m")
    ap.add_argument("--max-iter", type=int, default=ModelParams.max_iter)
    ap.add_argument("--samples-per-class", type=int, default=ModelParams.samples_per_class)
    ap.add_argument("--prior-power", type=float, default=ModelParams.prior_power,
                    help="class weight exponent of the training sample (ModelParams.prior_power: 0 even classes)")
    args = ap.parse_args(argv)
    if not (args.data / "sequences").is_dir():
        print(f"no SemanticKITTI sequences under {args.data}", file=sys.stderr)
        return 2
    if args.speed:
        return speed(args.data / "sequences" / "00" / "velodyne" / "000000.bin")
    seqs = sequences(args.data)
    truth = {k: [truth_of(f) for f in v] for k, v in seqs.items()}
    features = {}  # (real scans, simulated scans) by feature parameters, computed once for all designs

    def scans_of(fparams: FeatureParams):
        if fparams not in features:
            features[fparams] = ({k: [labelled_scan(f, fparams, cache_dir=args.cache) for f in v] for k, v in seqs.items()},
                                 sim_scans(args.sim, args.sim_frames, args.cache, fparams))
        return features[fparams]

    tables, cache = {}, {"first_stages": {}, "models": {}}  # fitted stages shared between folds and designs
    for design in args.designs.split(","):
        tables[design] = run_design(design, args, scans_of, truth, cache)
    if not args.no_paper:
        rows = {k: score(paper_predictions(v), truth[k]) for k, v in seqs.items()}
        print_table("paper split (corridor CSF + split_frame; objects not its output)", rows)
        tables["paper"] = rows
    if args.json:
        args.json.write_text(json.dumps(tables, indent=2))
    return 0


# The smoothing settings a _smooth design chooses from, for each held-out sequence on the others.
SMOOTH_GRID = {f"weight {w:g}, height scale {h:g} m, {'ground classes' if g else 'all classes'}":
               SmoothParams(weight=w, height_scale=h, ground_only=g)
               for g in (True, False) for w in (2.0, 4.0, 8.0) for h in (0.01, 0.02, 0.04)}


# The road-relative context columns of a _rel design (ContextParams.relative_windows): 2.5-16.5 m.
RELATIVE_WINDOWS = (5, 9, 17, 33)
# The object segments' grid cell of a _seg design (ContextParams.segment_cell), m.
SEGMENT_CELL = 0.5


#: Flags a design name may carry after its method (rf2_sim_reach_smooth): what each adds.
DESIGN_FLAGS = {"sim": "the --sim frames in training", "rel": "the road-relative context columns",
                "reach": "the ground-connectivity feature columns (FeatureParams.reach)",
                "noreach": "no ground-connectivity columns",
                "track": "the height above the driving strip's ground profile (FeatureParams.track)",
                "tilt": "the height above a plane fitted to the local ground round the sensor (FeatureParams.tilt)", "seg": "the object-segment context columns (ContextParams.segment_cell)",
                "noseg": "no object-segment context columns",
                "smooth": "smoothed labels (semantic.smooth)"}


def _design(design: str, args) -> tuple[ModelParams, bool, bool, ContextParams, FeatureParams]:
    """(model parameters, with simulated frames, smoothed, context parameters, feature parameters)
    of a design name: a method (rf, rf2, hgb, hgb2) and DESIGN_FLAGS joined by _, e.g.
    rf2_sim_smooth, rf2_rel_smooth or rf2_reach_smooth."""
    method, *flags = design.split("_")
    unknown = [f for f in flags if f not in DESIGN_FLAGS]
    if unknown or method.removesuffix("2") not in ("rf", "hgb"):
        raise SystemExit(f"design {design!r}: give a method rf, rf2, hgb or hgb2 and flags of {', '.join(DESIGN_FLAGS)}")
    stages = 2 if method.endswith("2") else 1
    params = ModelParams(method=method.removesuffix("2"), max_iter=args.max_iter,
                         samples_per_class=args.samples_per_class, stages=stages,
                         prior_power=getattr(args, "prior_power", ModelParams.prior_power))
    context = ContextParams(relative_windows=RELATIVE_WINDOWS if "rel" in flags else ())
    if "seg" in flags or "noseg" in flags:
        context = dataclasses.replace(context, segment_cell=SEGMENT_CELL if "seg" in flags else 0.0)
    fparams = FeatureParams(voxel=args.voxel)
    if "reach" in flags or "noreach" in flags:
        fparams = dataclasses.replace(fparams, reach="reach" in flags)
    if "track" in flags:
        fparams = dataclasses.replace(fparams, track=True)
    if "tilt" in flags:
        fparams = dataclasses.replace(fparams, tilt=True)
    return params, "sim" in flags, "smooth" in flags, context, fparams


def run_design(design, args, scans_of, truth, cache) -> dict:
    """Per held-out sequence scores of one design (its table printed). A _smooth design scores the
    model of its design without the suffix (one fit serves both) with each SMOOTH_GRID setting, and
    takes for each held-out sequence the setting with the best mean of the table's columns over
    the other held-out sequences (with --folds naming fewer than 3: SmoothParams' defaults).
    ``scans_of(feature parameters)`` gives (real scans by sequence, simulated scans).

    Parameters
    ----------
    design : str
        A design name (:func:`_design`).
    args : argparse.Namespace
        The command line.
    scans_of : callable
        FeatureParams -> (real scans by sequence, simulated scans).
    truth : dict
        Per sequence, :func:`truth_of` of each scan.
    cache : dict
        Fitted first stages and models, shared between designs.

    Returns
    -------
    dict
        Per held-out sequence, :func:`score`'s columns, and the mean row.
    """
    params, with_sim, smooth, context, fparams = _design(design, args)
    scans, sim = scans_of(fparams)
    extra = sim if with_sim else []
    # first stages are kept by their training scans' names: one memo per feature set
    first_stages = cache["first_stages"].setdefault(fparams, {})
    grid = (SMOOTH_GRID if len(args.folds or scans) >= 3 else {"defaults": SmoothParams()}) if smooth else {"": None}
    by_setting, fit_s = {name: {} for name in grid}, []
    for held in (args.folds or scans):
        key = (params, with_sim, context, fparams, held)
        if key not in cache["models"]:
            train = [s for k, v in scans.items() if k != held for s in v if int(s.name) in args.train_frames] + extra
            t = time.perf_counter()
            cache["models"][key] = (fit(train, params, fparams, first_stages=first_stages, context_params=context),
                                    time.perf_counter() - t)
        model, seconds = cache["models"][key]
        fit_s.append(seconds)
        probas = [model.predict_proba(s.X, s.centroids) for s in scans[held]]
        if getattr(args, "dump", None) is not None:
            _dump(args.dump / design, held, scans[held], probas)
        for name, sp in grid.items():
            by_setting[name][held] = score(learned_predictions(model, scans[held], sp, probas), truth[held])
        # each fold's row as it lands (a run cut short leaves its finished folds in the log)
        first = next((n for n, sp in grid.items() if sp == SmoothParams()), next(iter(grid)))
        print(f"  {design} fold {held} done (fit {seconds:.0f} s; {first or 'unsmoothed'}): "
              + ", ".join(f"{c} {by_setting[first][held][c]:.3f}" for c in COLUMNS), flush=True)
    rows, chosen = choose_per_fold(by_setting)
    stages = params.stages
    print_table(f"learned {params.method}, {stages} stage{'s' if stages > 1 else ''}"
                + (f" + road-relative context ({RELATIVE_WINDOWS} cells)" if context.relative_windows else "")
                + (" + ground-connectivity features (reach)" if fparams.reach else "")
                + (" + height above the driving strip's profile (track)" if fparams.track else "")
                + (" + height above the tilted local ground plane (tilt)" if fparams.tilt else "")
                + (f" + object-segment context ({context.segment_cell:g} m cells)" if context.segment_cell else "")
                + f" ({len(extra)} simulated frames in "
                f"training; fit {np.mean(fit_s):.0f} s a fold)"
                + (f"; labels smoothed (semantic.smooth), setting per held-out sequence chosen on the others: {chosen}"
                   if smooth else ""), rows)
    shipped = [name for name, sp in grid.items() if sp == SmoothParams()]
    if smooth and len(grid) > 1 and shipped:  # what classify() runs by default, the same on every fold
        print_table(f"learned {params.method}, {stages} stages, labels smoothed with classify()'s default ({shipped[0]}) "
                    "on every held-out sequence", by_setting[shipped[0]])
    return rows


def _dump(folder: Path, held: str, scans, probas) -> None:
    """Write each held-out scan's voxel probabilities (float16) and point-to-voxel map."""
    folder.mkdir(parents=True, exist_ok=True)
    for s, p in zip(scans, probas):
        np.savez_compressed(folder / f"{held}_{s.name}.npz", proba=p.astype(np.float16), point_voxel=s.point_voxel)


def _table_mean(rows: dict, folds) -> float:
    """Mean over the table's columns (road and sidewalk IoU, object recall and precision) of their means over ``folds``."""
    return float(np.nanmean([np.nanmean([rows[k][c] for k in folds]) for c in COLUMNS]))


def choose_per_fold(by_setting: dict) -> tuple[dict, dict]:
    """(rows, chosen setting per fold): each held-out sequence scored with the setting whose mean of
    the table's columns over the other folds is best (the only setting, where there is one).

    Parameters
    ----------
    by_setting : dict
        Setting name -> held-out sequence -> :func:`score`'s columns.

    Returns
    -------
    rows : dict
        Held-out sequence -> its scores under the chosen setting.
    chosen : dict
        Held-out sequence -> the setting's name.
    """
    names = list(by_setting)
    folds = list(by_setting[names[0]])
    rows, chosen = {}, {}
    for held in folds:
        others = [k for k in folds if k != held]
        best = names[0] if len(names) == 1 else max(names, key=lambda n: _table_mean(by_setting[n], others))
        rows[held], chosen[held] = by_setting[best][held], best
    return rows, chosen


def _numpy_eigen_features(points, knn, workers=2, idx=None):
    """The peer: the same eigenvalue features with numpy (gathered neighbours, einsum, eigh)."""
    from scipy.spatial import cKDTree

    if idx is None:
        _, idx = cKDTree(points).query(points, k=knn, workers=workers)
    idx = idx[:, :knn]
    nb = points[idx]
    centred = nb - nb.mean(axis=1, keepdims=True)
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", centred, centred) / knn)
    w = np.clip(w, 0, None)
    l1 = w[:, 2] + 1e-12
    z = points[:, 2]
    return np.stack([(w[:, 2] - w[:, 1]) / l1, (w[:, 1] - w[:, 0]) / l1, w[:, 0] / l1, 1 - np.abs(v[:, 2, 0]),
                     np.abs(v[:, 2, 2]), np.log(w.sum(1) + 1e-9), z - nb[:, :, 2].min(1), nb[:, :, 2].max(1) - z], 1)


def speed(path: Path, repeats: int = 5) -> int:
    """Median seconds (wall and CPU, all threads) of classify() on one scan, with curbside's kernel and
    with the numpy peer, and the median CPU seconds of each stage.

    Parameters
    ----------
    path : Path
        A KITTI scan.
    repeats : int, optional
        Runs per timing.

    Returns
    -------
    int
        Exit status (0).
    """
    from curbside.io.kitti import read_bin
    from curbside.semantic import _intensity, classify, features, load_model
    from curbside.semantic.context import stage_two_inputs
    from curbside.semantic.model import estimator_proba

    model = load_model()
    classify(read_bin(path, labels=False), model)  # compile / warm the caches

    def timed(fn) -> tuple[float, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        assert len(fn())
        return time.perf_counter() - wall, time.process_time() - cpu

    def run():
        return classify(read_bin(path, labels=False), model)

    ours = np.median([timed(run) for _ in range(repeats)], axis=0)
    kernel = features.eigen_features
    features.eigen_features = _numpy_eigen_features
    try:
        peer = np.median([timed(run) for _ in range(repeats)], axis=0)
    finally:
        features.eigen_features = kernel
    from curbside.semantic.smooth import SmoothParams, smooth_labels

    cloud = read_bin(path, labels=False)
    graph = SmoothParams().knn  # classify() takes the smoothing's graph from the features' search
    feats = features.compute_features(cloud.xyz, _intensity(cloud), model.feature_params, 2, graph)
    p1 = estimator_proba(model.estimator, feats.X, "rf", 2)
    X2 = stage_two_inputs(feats.X, feats.centroids, p1, model.context_params)
    p2 = estimator_proba(model.context_estimator, X2, "rf", 2)
    stages = {"features": lambda: features.compute_features(cloud.xyz, _intensity(cloud), model.feature_params, 2, graph).X,
              "stage 1": lambda: estimator_proba(model.estimator, feats.X, "rf", 2),
              "context": lambda: stage_two_inputs(feats.X, feats.centroids, p1, model.context_params),
              "stage 2": lambda: estimator_proba(model.context_estimator, X2, "rf", 2),
              "smoothing": lambda: smooth_labels(feats.centroids, p2, SmoothParams(), 2, feats.neighbours)}
    cpu = {name: float(np.median([timed(fn)[1] for _ in range(repeats)])) for name, fn in stages.items()}
    load = os.getloadavg()[0]
    print(f"{path}: {len(cloud):,} points, classify end to end (read, features, model, codes), "
          f"median of {repeats}, {os.cpu_count()} cores, load average {load:.1f}")
    print(f"  curbside (numba closed-form eigen features): {ours[0]:.3f} s (cpu {ours[1]:.3f} s)")
    print(f"  peer (same features by numpy.linalg.eigh):    {peer[0]:.3f} s (cpu {peer[1]:.3f} s)")
    print(f"  ratio {peer[0] / ours[0]:.2f}x")
    print("  cpu by stage: " + ", ".join(f"{name} {sec:.3f} s" for name, sec in cpu.items()))
    return 0


def sim_scans(folders, frames, cache, fparams):
    """Labelled scans of the simulated rides' frames ``frames``.

    Parameters
    ----------
    folders : list of Path
        Ride folders, or folders of them.
    frames : list of int
        Frame numbers taken from each ride.
    cache : Path
        The feature cache.
    fparams : FeatureParams
        The features.

    Returns
    -------
    list of LabelledScan
    """
    files = []
    for folder in folders:
        rides = [folder] if (folder / "velodyne").is_dir() else sorted(p for p in folder.iterdir() if (p / "velodyne").is_dir())
        for ride_dir in rides:
            files += [f for f in expand_scans([ride_dir]) if int(f.stem) in frames]
    return [labelled_scan(f, fparams, cache_dir=cache) for f in files]


if __name__ == "__main__":
    sys.exit(main())
