"""Ground-filter errors in the ISPRS convention (Sithole and Vosselman 2004, "Experimental
comparison of filter algorithms for bare-Earth extraction from airborne laser scanning point
clouds", ISPRS Journal 59, 85-101):

* type I  = ground points rejected as object / ground points,
* type II = object points accepted as ground / object points,
* total   = misclassified points / all points,

all in percent, with the cross-matrix counts (a = ground kept, b = ground rejected,
c = object accepted, d = object rejected) and Cohen's kappa.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..classes import GROUND
from ..errors import DataError


def ground_errors(predicted, truth) -> dict:
    """Type I, type II and total error (percent) of a predicted ground mask against the truth.

    Both are boolean masks (True = ground) of equal length, or class arrays where 2 = ground.
    """
    pred = _as_mask(predicted, "predicted")
    true = _as_mask(truth, "truth")
    if pred.shape != true.shape:
        raise DataError(f"predicted has {pred.size} labels, truth has {true.size}: they must describe the same points")
    if pred.size == 0:
        raise DataError("no points to evaluate")
    a = int(np.count_nonzero(true & pred))
    b = int(np.count_nonzero(true & ~pred))
    c = int(np.count_nonzero(~true & pred))
    d = int(np.count_nonzero(~true & ~pred))
    n = a + b + c + d
    n_ground = a + b
    n_object = c + d
    observed = (a + d) / n
    expected = ((a + b) * (a + c) + (c + d) * (b + d)) / (n * n)
    kappa = (observed - expected) / (1 - expected) if expected < 1 else 1.0
    return {
        "points": n,
        "ground_points": n_ground,
        "object_points": n_object,
        "ground_kept": a,
        "ground_rejected": b,
        "object_accepted": c,
        "object_rejected": d,
        "type_i_error": 100.0 * b / n_ground if n_ground else 0.0,
        "type_ii_error": 100.0 * c / n_object if n_object else 0.0,
        "total_error": 100.0 * (b + c) / n,
        "kappa": 100.0 * kappa,
    }


def _as_mask(values, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype == bool:
        return arr.ravel()
    if not np.issubdtype(arr.dtype, np.number):
        raise DataError(f"{name}: expected a boolean mask or class codes, got dtype {arr.dtype}")
    return arr.ravel() == GROUND


def write_json(errors: dict, path) -> Path:
    """Write ``errors`` (as :func:`ground_errors` returns them) to ``path`` as indented JSON, atomically; returns the path."""
    from ..io import atomic_output

    path = Path(path)
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(errors, indent=2) + "\n")
    return path


def plot_errors(rows: dict[str, dict], path, title: str = "ground filter errors (ISPRS convention)") -> Path:
    """Bar chart of type I, type II and total error per named result (e.g. per sample)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..report.furniture import save_figure

    names = list(rows)
    kinds = [("type_i_error", "type I"), ("type_ii_error", "type II"), ("total_error", "total")]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(4.0, 1.4 * len(names) + 2), 3.6))
    for k, (key, label) in enumerate(kinds):
        values = [rows[name][key] for name in names]
        bars = ax.bar(x + (k - 1) * 0.27, values, width=0.27, label=label)
        ax.bar_label(bars, fmt="%.1f", fontsize=7)
    ax.set_xticks(x, names)
    ax.set_ylabel("error, %")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)
