"""Object classification and segmentation metrics, and the paper's experiment (Song et al., seed 001).

The paper trains on 800 and tests on 200 of 1,000 labelled objects (286 walls, 109 poles,
43 pedestrians, 416 trees, 146 bushes) and reports accuracy per class and overall for its BPNN
(91.5 %), a decision tree (89 %) and an SVM (67.5 %). :func:`paper_experiment` repeats that on any
object set, and adds curbside's best model on the extended features.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import classes as C

PAPER_ACCURACY = {"bpnn": 0.915, "decision_tree": 0.89, "svm": 0.675}


def class_name(code: int) -> str:
    """A curbside class code's name; "other" for unclassified (1), the class objects the paper does not name get."""
    return "other" if int(code) == C.UNCLASSIFIED else C.name_of(int(code))


def confusion_matrix(y_true, y_pred, classes) -> np.ndarray:
    """Rows truth, columns prediction, in the order of ``classes``; labels outside ``classes`` are ignored."""
    index = {int(c): k for k, c in enumerate(classes)}
    cm = np.zeros((len(classes), len(classes)), dtype=np.int64)
    for t, p in zip(np.asarray(y_true).tolist(), np.asarray(y_pred).tolist()):
        if int(t) in index and int(p) in index:
            cm[index[int(t)], index[int(p)]] += 1
    return cm


def accuracy_table(y_true, y_pred, classes) -> dict:
    """Per-class accuracy (the paper's: share of a class's objects recognised correctly) and overall."""
    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    per_class = {}
    for c in classes:
        m = y_true == c
        per_class[class_name(c)] = float((y_pred[m] == c).mean()) if m.any() else float("nan")
    return {"overall": float((y_true == y_pred).mean()) if len(y_true) else float("nan"), "per_class": per_class,
            "n_test": int(len(y_true))}


def point_scores(truth, predicted, classes) -> dict:
    """Per-class per-point recall and precision (and the point counts behind them)."""
    truth, predicted = np.asarray(truth), np.asarray(predicted)
    out = {}
    for c in classes:
        t = truth == c
        p = predicted == c
        tp = int((t & p).sum())
        out[class_name(c)] = {
            "recall": tp / int(t.sum()) if t.any() else float("nan"),
            "precision": tp / int(p.sum()) if p.any() else float("nan"),
            "truth_points": int(t.sum()), "predicted_points": int(p.sum()),
        }
    return out


def segmentation_quality(pred_instance, true_instance, min_points: int = 10, min_share: float = 0.1) -> dict:
    """Over- and under-segmentation against instance truth.

    A truth object (>= ``min_points`` points) is over-segmented when more than one predicted object
    holds at least ``min_share`` of its points; a predicted object is under-segmented when it holds
    at least ``min_share`` of its own points from each of two or more truth objects. A truth object
    is ``matched`` when one predicted object holds most of its points and is mostly that object.

    Parameters
    ----------
    pred_instance, true_instance : array of int (N,)
        Predicted and truth object ids per point; 0 (or below) is no object.
    min_points : int
        Truth objects with fewer points are left out.
    min_share : float
        Share of an object's points that counts as a part of it.

    Returns
    -------
    dict
        Counts (``truth_objects``, ``predicted_objects``, ``matched``, ``over_segmented``,
        ``under_segmented_predictions``, ``truth_in_under_segmented``, ``missed``) and the rates
        ``matched_rate`` and ``over_rate`` (of truth objects) and ``under_rate`` (of predictions),
        NaN where there is nothing to divide by.
    """
    pred = np.asarray(pred_instance).astype(np.int64)
    true = np.asarray(true_instance).astype(np.int64)
    t_ids, t_counts = np.unique(true[true > 0], return_counts=True)
    t_ids = t_ids[t_counts >= min_points]
    m = np.isin(true, t_ids) & (pred > 0)
    pair, count = np.unique(true[m] * (pred.max() + 1) + pred[m], return_counts=True)
    pt, pp = pair // (pred.max() + 1), pair % (pred.max() + 1)
    t_size = dict(zip(*np.unique(true[np.isin(true, t_ids)], return_counts=True)))
    p_ids, p_counts = np.unique(pred[pred > 0], return_counts=True)
    p_size = dict(zip(p_ids, p_counts))
    share_t = count / np.array([t_size[t] for t in pt]) if len(pt) else np.zeros(0)
    share_p = count / np.array([p_size[p] for p in pp]) if len(pp) else np.zeros(0)
    over = {t for t in t_ids if np.sum((pt == t) & (share_t >= min_share)) > 1}
    under_pred = {p for p in p_ids if np.sum((pp == p) & (share_p >= min_share)) > 1}
    matched = {t for t, s_t, s_p in zip(pt, share_t, share_p) if s_t > 0.5 and s_p > 0.5}
    missed = {t for t in t_ids if not np.any((pt == t) & (share_t >= min_share))}
    n = len(t_ids)
    return {
        "truth_objects": n, "predicted_objects": int(len(p_ids)),
        "matched": len(matched), "over_segmented": len(over), "under_segmented_predictions": len(under_pred),
        "truth_in_under_segmented": int(len({t for t, p, s in zip(pt, pp, share_p) if p in under_pred and s >= min_share})),
        "missed": len(missed),
        "matched_rate": len(matched) / n if n else float("nan"),
        "over_rate": len(over) / n if n else float("nan"),
        "under_rate": len(under_pred) / len(p_ids) if len(p_ids) else float("nan"),
    }


def stratified_split(y, n_test: int, seed: int = 0):
    """Train / test indices with the class mix kept (the paper: 800 / 200)."""
    from sklearn.model_selection import train_test_split

    idx = np.arange(len(y))
    train, test = train_test_split(idx, test_size=n_test, stratify=y, random_state=seed)
    return np.sort(train), np.sort(test)


def paper_experiment(dataset, seed: int = 0, n_test: int = 200, methods=None, bpnn_iterations: int = 10_000) -> dict:
    """Train BPNN, DT and SVM on the paper's 5 features and curbside's best model on the extended set.

    Parameters
    ----------
    dataset : ObjectDataset
        The labelled objects; ``n_test`` of them, stratified by class, are held out.
    seed : int
        Seed of the split and of the models.
    n_test : int
        Objects in the test set.
    methods : sequence of (method, feature set), optional
        The models to train; default BPNN, decision tree and SVM on "paper" and gradient boosting on
        "extended".
    bpnn_iterations : int
        Training iterations of the BPNN.

    Returns
    -------
    dict
        ``classes``, ``n_train``, ``n_test``, ``class_mix``, ``paper_accuracy`` and ``results``: per
        model (its method, suffixed by the feature set when that is not "paper") the accuracy table,
        the feature set and the confusion matrix on the test set.
    """
    from ..objects.classify import PAPER_CLASSES, ObjectClassifier

    methods = methods or (("bpnn", "paper"), ("decision_tree", "paper"), ("svm", "paper"),
                          ("gradient_boosting", "extended"))
    train, test = stratified_split(dataset.y, n_test, seed)
    results = {}
    for method, fset in methods:
        model = ObjectClassifier(method=method, feature_set=fset, random_state=seed,
                                 max_iter=bpnn_iterations if method == "bpnn" else None)
        model.fit(dataset.matrix(fset)[train], dataset.y[train])
        pred = model.predict(dataset.matrix(fset)[test])
        key = method if fset == "paper" else f"{method}_{fset}"
        results[key] = {**accuracy_table(dataset.y[test], pred, PAPER_CLASSES), "features": fset,
                        "confusion": confusion_matrix(dataset.y[test], pred, PAPER_CLASSES).tolist()}
    return {"classes": [class_name(c) for c in PAPER_CLASSES], "n_train": int(len(train)), "n_test": int(len(test)),
            "class_mix": {class_name(k): v for k, v in sorted(dataset.class_counts().items())},
            "paper_accuracy": PAPER_ACCURACY, "results": results}


def format_table(experiment: dict) -> list[str]:
    """The paper's comparison as text rows: accuracy per class and overall, per method."""
    methods = list(experiment["results"])
    classes = experiment["classes"]
    lines = ["class".ljust(12) + "".join(m[:24].rjust(26) for m in methods)]
    for c in classes:
        lines.append(c.ljust(12) + "".join(f"{100 * experiment['results'][m]['per_class'][c]:25.1f}%" for m in methods))
    lines.append("overall".ljust(12) + "".join(f"{100 * experiment['results'][m]['overall']:25.1f}%" for m in methods))
    paper = experiment.get("paper_accuracy", {})
    lines.append("paper".ljust(12) + "".join(
        (f"{100 * paper[m]:25.1f}%" if m in paper else " " * 26) for m in methods))
    return lines


def plot_confusion(cm, classes, path, title: str = "", draws: int | None = None) -> Path:
    """The confusion matrix as counts with each truth row's share, saying what the cells add up to.

    ``cm`` may be summed over several draws (``repeated_paper_experiment``); ``draws`` says how many,
    so the picture reads "1,000 test objects = 5 draws x 200" rather than a mean that does not add up.

    Parameters
    ----------
    cm : array (C, C)
        Counts, truth rows by predicted columns.
    classes : sequence of str
        The class names of the rows and columns.
    path : str or Path
        The PNG to write (atomically).
    title : str
        First title line.
    draws : int, optional
        Draws ``cm`` is summed over.

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..report.furniture import save_figure

    cm = np.asarray(cm)
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(1.1 * len(classes) + 2, 1.0 * len(classes) + 1.8), dpi=110)
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            ax.text(j, i, f"{cm[i, j]}\n{100 * norm[i, j]:.0f}%", ha="center", va="center", fontsize=8,
                    color="white" if norm[i, j] > 0.5 else "black")
    ax.set_xticks(range(len(classes)), classes, rotation=45, ha="right")
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("truth")
    total = int(cm.sum())
    cells = f"cells: test objects, {total:,} in all"
    if draws and draws > 1:
        cells += f" (summed over {draws} draws of {total // draws:,})"
    ax.set_title(f"{title}\n{cells}; % of the truth row" if title else f"{cells}; % of the truth row", fontsize=9)
    return save_figure(fig, path, bbox_inches="tight")


def repeated_paper_experiment(dataset, seeds=(0, 1, 2, 3, 4), n_test: int = 200, bpnn_iterations: int = 10_000,
                              mix_total: int = 1000) -> dict:
    """The paper's experiment over several draws of the 1,000 objects and of the 800/200 split.

    The paper averages its accuracy over 20 scans; one 200-object test set moves the overall
    accuracy by a few points from draw to draw, so curbside reports the mean (and each draw).
    Confusion matrices are summed over the draws.

    Parameters
    ----------
    dataset : ObjectDataset
        The objects each draw's paper mix (:func:`curbside.objects.dataset.paper_mix`) is taken from.
    seeds : sequence of int
        One draw per seed: the mix, the split and the models.
    n_test : int
        Test objects per draw.
    bpnn_iterations : int
        Training iterations of the BPNN.
    mix_total : int
        Objects in each draw's mix.

    Returns
    -------
    dict
        :func:`paper_experiment`'s keys of the first draw, ``draws`` (the seeds) and ``results``: per
        model the mean ``overall`` accuracy, ``overall_per_draw``, the mean per-class accuracy, the
        summed confusion matrix, the feature set and the test objects of all draws.
    """
    from ..objects.dataset import paper_mix

    runs = [paper_experiment(paper_mix(dataset, seed=int(s), total=mix_total), seed=int(s), n_test=n_test,
                             bpnn_iterations=bpnn_iterations) for s in seeds]
    first = runs[0]
    results = {}
    for key in first["results"]:
        per = [r["results"][key] for r in runs]
        results[key] = {
            "overall": float(np.mean([p["overall"] for p in per])),
            "overall_per_draw": [p["overall"] for p in per],
            "per_class": {c: _mean_of_known([p["per_class"][c] for p in per]) for c in first["classes"]},
            "confusion": np.sum([np.asarray(p["confusion"]) for p in per], axis=0).tolist(),
            "features": per[0]["features"], "n_test": int(sum(p["n_test"] for p in per)),
        }
    return {**{k: v for k, v in first.items() if k != "results"}, "draws": [int(s) for s in seeds], "results": results}


def _mean_of_known(values) -> float:
    """Mean of the values that are not NaN (a class absent from a draw's test set); NaN if none."""
    known = [v for v in values if v == v]
    return float(np.mean(known)) if known else float("nan")
