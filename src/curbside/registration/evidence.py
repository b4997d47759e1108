"""Where in time the plan drift has no evidence of its own, so the report can say so.

A smartphone walk's passes overlap only at their margins: a pass that shares no marking with another
pass (on simulated walks 41-45, two to four of eight or nine passes: their strips hold no paint at
all) and holds no control point gets its plan position only from the smoothness prior, which
interpolates between its neighbours in time. On those walks such passes carried most of the plan
error (2-5 cm against about 1 cm where a control point or shared paint lay). No fit recovers it;
a control point there does. :func:`unsupported_spans` finds those stretches from the fit's own
evidence, without truth.
"""
from __future__ import annotations

import numpy as np


def unsupported_spans(t_min: float, t_max: float, plan_times, control_times, reach: float = 5.0,
                      min_span: float = 10.0, min_rows: int = 20) -> list[tuple[float, float]]:
    """Stretches of the walk, at least ``min_span`` s long, with no plan evidence within ``reach`` s.

    Plan evidence is a control point's time, or ``min_rows`` overlap rows with a plan component in
    one second.

    Parameters
    ----------
    t_min, t_max : float
        The walk's first and last time, s.
    plan_times : (P,) array
        Times of the points of the overlap rows that have a plan component, s.
    control_times : (K,) array
        Times of the matched control points' corners, s.
    reach : float, optional
        How far in time a piece of evidence holds the plan, s.
    min_span : float, optional
        Shortest stretch reported, s.
    min_rows : int, optional
        Overlap plan rows per second that count as evidence.

    Returns
    -------
    list of (start, end)
        In time order, s.
    """
    edges = np.arange(np.floor(t_min), np.ceil(t_max) + 1.0)
    if len(edges) < 2:
        return []
    rows = np.histogram(np.asarray(plan_times, dtype=np.float64), edges)[0]
    seconds = edges[:-1]
    evidence = seconds[rows >= min_rows]
    evidence = np.sort(np.concatenate([evidence + 0.5, np.asarray(control_times, dtype=np.float64)]))
    centre = seconds + 0.5
    if len(evidence) == 0:
        held = np.zeros(len(centre), dtype=bool)
    else:
        k = np.clip(np.searchsorted(evidence, centre), 1, len(evidence)) - 1
        nearest = np.minimum(np.abs(centre - evidence[k]), np.abs(evidence[np.minimum(k + 1, len(evidence) - 1)] - centre))
        held = nearest <= reach
    out = []
    start = None
    for c, h in zip(seconds, held):
        if not h and start is None:
            start = c
        if h and start is not None:
            out.append((float(start), float(c)))
            start = None
    if start is not None:
        out.append((float(start), float(min(seconds[-1] + 1.0, t_max))))
    return [(a, b) for a, b in out if b - a >= min_span]
