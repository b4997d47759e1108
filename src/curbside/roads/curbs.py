"""Curb regularisation: the segments' curb offsets of one side made one kerb along the road.

Each segment of a split finds its own curb; a robust curve d(s) through them (:func:`fit_curb_curve`)
moves a lone segment off the line onto it, while a run of segments that agree
(:func:`consistent_curb_runs`) is a real change of the road's edge and keeps its curbs. Functions of
arrays per segment (NaN = no curb), used by :mod:`curbside.roads.split`.
"""
from __future__ import annotations

import numpy as np

# Neighbouring segments' curbs closer than this are one kerb (read between them), farther apart a
# change of the road's edge; also how far a segment's curb may lie off the fitted curb line, m.
CURB_TOLERANCE = 0.4


def own_curbs(raw: np.ndarray, line: np.ndarray, present: np.ndarray, tolerance: float = CURB_TOLERANCE) -> np.ndarray:
    """Per segment, the curb a ride's fusion takes: the segment's own where a neighbouring segment's
    own agrees with it (within ``tolerance``), else the frame's regularised line. The line's fit
    smooths over a narrowing the frame sees in only two or three segments ahead, where the fusion
    over many frames needs the segments' own curbs; a lone outlier keeps the line's.

    Parameters
    ----------
    raw : array (S,)
        The segments' own curb offsets (NaN = none).
    line : array (S,)
        The frame's regularised curb line.
    present : array (S,) of bool
        Segments with a sidewalk.
    tolerance : float
        How far neighbouring own curbs may differ and agree, m.

    Returns
    -------
    array (S,)
    """
    with np.errstate(invalid="ignore"):
        prev = np.abs(raw - np.r_[np.nan, raw[:-1]]) <= tolerance
        nxt = np.abs(raw - np.r_[raw[1:], np.nan]) <= tolerance
    return np.where(np.isfinite(raw) & present & (prev | nxt), raw, line)


def smooth_presence(present: np.ndarray) -> np.ndarray:
    """Flip a lone known segment that disagrees with both known neighbours; fill unknowns from the nearest known.

    Parameters
    ----------
    present : (n,) float array
        Per segment 1, 0 or NaN (unknown).

    Returns
    -------
    (n,) bool array
    """
    known = np.flatnonzero(np.isfinite(present))
    out = np.zeros(present.shape, bool)
    if known.size == 0:
        return out
    kv = present[known] > 0.5
    if kv.size >= 3:
        flip = (kv[1:-1] != kv[:-2]) & (kv[1:-1] != kv[2:])
        kv[1:-1] = np.where(flip, ~kv[1:-1], kv[1:-1])
    idx = np.arange(present.size)
    right = np.clip(np.searchsorted(known, idx), 0, known.size - 1)
    left = np.clip(right - 1, 0, known.size - 1)
    pick = np.where(np.abs(known[left] - idx) < np.abs(known[right] - idx), left, right)
    out[:] = kv[pick]
    return out


def consistent_curb_runs(curb: np.ndarray, min_run: int = 3, tolerance: float = CURB_TOLERANCE) -> np.ndarray:
    """Segments whose own curb agrees (within ``tolerance``) with its neighbours' over a run of at least
    ``min_run`` consecutive segments.

    Such a run is a real change of the road's edge (a junction's side road, a widening, a parking
    bay), not a noisy segment: the fitted curb line must not move it. At a junction a straight axis
    runs down one road ahead and into another behind, and the fit follows whichever holds the segments
    nearest the sensor. A kerb that drifts steadily across the axis (a road skewed to it, a taper)
    is a run too: each curb continues the step of the two before it.

    Parameters
    ----------
    curb : (n,) float array
        Per segment its curb offset, m (NaN: none).
    min_run : int, optional
        Fewest consecutive segments of a run.
    tolerance : float, optional
        Largest disagreement with a neighbour, m.

    Returns
    -------
    (n,) bool array
    """
    out = np.zeros(curb.size, bool)
    g = 0
    while g < curb.size:
        if not np.isfinite(curb[g]):
            g += 1
            continue
        end = g + 1
        while end < curb.size and np.isfinite(curb[end]):
            step = abs(curb[end] - curb[end - 1]) < tolerance
            # A drift's three curbs: the two before this one, or (its first step) this one's two neighbours.
            lo = end - 2 if end - g >= 2 else end - 1
            hi = lo + 2
            drift = hi < curb.size and np.isfinite(curb[hi]) and abs(curb[hi] - 2.0 * curb[lo + 1] + curb[lo]) < 0.5 * tolerance
            if not (step or drift):
                break
            end += 1
        if end - g >= min_run:
            out[g:end] = True
        g = end
    return out


def side_road_curbs(curb: np.ndarray, fitted: np.ndarray, replace: np.ndarray,
                     tolerance: float = CURB_TOLERANCE) -> np.ndarray:
    """A side road's curbs: the ``replace`` segments take the fitted line, except that one whose own
    curb lies outside the line keeps it up to ``tolerance`` beyond the line (the line moves it in to
    the edge of its tolerance, not onto the line).

    A side road's mouth flares where it meets the main road, so the segment next to the junction
    finds its curb outside a line through the segments farther along; and the line itself, fitted
    through few segments, moves by a metre there with whether a segment near the sensor found its
    curb (a few points less, SemanticKITTI). Cutting the mouth to the line lost its road; keeping the
    own curb outright kept road too far out where a segment found its curb beyond the sidewalk.

    Parameters
    ----------
    curb : array (S,)
        The segments' own curbs (NaN = none).
    fitted : array (S,)
        The fitted line at each segment.
    replace : array (S,) of bool
        The segments off the line.
    tolerance : float
        How far outside the line an own curb is kept, m.

    Returns
    -------
    array (S,)
    """
    out = curb.copy()
    with np.errstate(invalid="ignore"):
        outside = replace & np.isfinite(curb) & (curb > fitted)
    out[replace] = fitted[replace]
    out[outside] = np.minimum(curb[outside], fitted[outside] + tolerance)
    return out


def curve_along(curve: np.ndarray, centers: np.ndarray, curb: np.ndarray, present: np.ndarray) -> np.ndarray:
    """The fitted curb line at each segment, held at its end value beyond the segments that support it
    (own curbs within the fit's last tolerance).

    Where no segment saw the kerb (behind a junction's mouth) the line says nothing: a slope or a
    bend extrapolated there swings by metres with which segments the fit kept (SemanticKITTI
    00/000000's left behind the sensor: 6.6 m raw, 1.6 m with its coordinates rounded to 1 mm).

    Parameters
    ----------
    curve : array
        Polynomial coefficients of d(s) (:func:`fit_curb_curve`).
    centers, curb, present : arrays (S,)
        As :func:`fit_curb_curve` takes them: the segments' centres along the road (m), their own
        curbs (NaN = none) and whether each has a sidewalk.

    Returns
    -------
    array (S,)
    """
    fitted = np.polyval(curve, centers)
    with np.errstate(invalid="ignore"):
        support = np.isfinite(curb) & present & (np.abs(curb - fitted) < 0.3 + 0.02 * np.abs(centers))
    if not support.any():
        return fitted
    return np.polyval(curve, np.clip(centers, centers[support].min(), centers[support].max()))


def fit_curb_curve(centers: np.ndarray, curb: np.ndarray, present: np.ndarray, follows_road: bool = False,
                    confirmed_core: bool = True):
    """Robust polynomial d(s) through the segments' curb offsets.

    Grown from the segments nearest the sensor (densest data): a line through those, then every
    segment near that line, then a quadratic where the data span enough of the road to bend.

    The core's median is over those of the nearest segments whose curb a run of neighbours confirms
    (:func:`consistent_curb_runs`), where there are any: at a junction the segments next to the
    sensor see the side road's mouth, each its own corner of it, and a median over them is a vote
    that one segment's scan (a millimetre of rounding, a few points less) decides. A kerb runs along
    the road, so it is seen by consecutive segments that agree; a mouth's corners are not.
    ``confirmed_core`` False (a side road's split) keeps the plain median: a side road's lines,
    fitted through few segments beside a flaring mouth (:func:`side_road_curbs`), were not what
    moved here, and confirming their cores moved them (SemanticKITTI 00/000000 road IoU 0.906 to 0.900).

    Parameters
    ----------
    centers : array (S,)
        The segments' centres along the road, m.
    curb : array (S,)
        Their own curbs (NaN = none).
    present : array (S,) of bool
        Segments with a sidewalk.
    follows_road : bool
        The axis is the trajectory (curvilinear coordinates): tighter bands, no bend.
    confirmed_core : bool
        The core's median over the curbs a run of neighbours confirms.

    Returns
    -------
    array or None
        Polynomial coefficients (``np.polyval``), None without curbs near the sensor.
    """
    ok = np.isfinite(curb) & present
    if ok.sum() == 0:
        return None
    x, y = centers[ok], curb[ok]
    confirmed = consistent_curb_runs(np.where(present, curb, np.nan))[ok] if confirmed_core else np.zeros(x.size, bool)
    order = np.argsort(np.abs(x))
    core = order[: max(3, min(5, x.size))]
    med = np.median(y[core[confirmed[core]]] if confirmed[core].any() else y[core])
    core = core[np.abs(y[core] - med) < 0.4]
    if core.size == 0:
        return None
    coef = np.polyfit(x[core], y[core], 1) if core.size >= 3 and np.ptp(x[core]) > 5 else np.array([med])
    keep = np.zeros(x.size, bool)
    for _ in range(3):
        r = np.abs(y - np.polyval(coef, x))
        # A bend lets the curb drift from a straight axis far from the sensor; along the trajectory
        # (curvilinear coordinates) it stays put, and a far outlier must not bend the fit.
        new = r < (0.15 + 0.005 * np.abs(x) if follows_road else 0.3 + 0.02 * np.abs(x))
        if new.sum() == 0 or (new == keep).all():
            break
        keep = new
        deg = 2 if keep.sum() >= 5 and np.ptp(x[keep]) > 20 and not follows_road else (1 if keep.sum() >= 3 and np.ptp(x[keep]) > 5 else 0)
        coef = np.polyfit(x[keep], y[keep], deg)
    return coef
