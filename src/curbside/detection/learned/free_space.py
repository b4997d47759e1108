"""Free-space fit of refined car boxes: move a car's footprint off the ground hits around it.

Seen from a UAV, a car far off nadir is hit on one or two scan lines: its points fix the box along
those lines, not across them, and the refinement head guesses the rest (session 18, validation: with
the true centre 71 % of the cars refined below IoU 0.7 would pass). The ground around the car is
the other half of the evidence: the car hides the ground under its own footprint, so a ground hit
inside a box says that box is in the wrong place. On validation seeds (seed % 20 == 1, 248 frames)
the cars refined below IoU 0.7 held 3.8 ground hits a box 0.1 m inside their edges, the truth boxes
1.1.

:func:`fit_cars` slides each car's footprint (size and heading as refined) over a grid of offsets
within ``car_fit`` of the refined centre. An offset costs one per ground hit more than ``inset``
inside the footprint and one per object point of the car left outside it (more than
``object_margin``, 0.1 m); the new centre is the Gaussian-weighted (``spread``) mean of the cheapest
offsets around the refined centre: a box already among the cheapest moves a little toward the middle
of the cheap offsets around it, one on ground hits to the free space's edge nearest it. On those
frames the mean beat the nearest cheapest offset (car R40 74.13 against 73.89, AP11 72.12 against
72.03; the refined boxes: 71.45 / 71.77). Turning the footprint as well (+-15 degrees) gained
nothing on those frames and is not done. Every setting is a ``car_fit*`` field of
:class:`~curbside.detection.refine_params.RefineInferenceParams`.

Session 20, the same 248 frames (car AP11 / R40 / recall at IoU 0.7 72.12 / 74.13 / 0.775 as shipped):
the hand-set fields are at a local optimum (AP11 / R40: slack 1 71.97 / 73.80; object margin 0.05
71.98 / 73.86, 0.2 71.96 / 73.79; object reach 0.3 72.09 / 74.09, 0.8 72.04 / 74.03; ground_below 0.1
or 0.35 the same as 0.2). Not kept: a point low on the car (0.3-0.65 m over the ground map, a side
face) costing when inside the footprint (72.04 / 74.06); a ground hit costing when its ray from the
sensor passes through the footprint up to 0.7-0.9 m over the box's bottom, not only where it lands
(72.15 / 75.81 / 0.777: two more cars, crossing the 0.775 recall slot of R40; on the 699 frames of
seed % 20 in {6, 11, 16} 71.14 / 70.88 / 0.744 -> 71.15 / 70.87 / 0.746).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..refine_params import RefineInferenceParams


def _box_frame(xy: np.ndarray, box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(box[6]), np.sin(box[6])
    d = xy - box[:2]
    return d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c


def offset_costs(ground_uv: tuple[np.ndarray, np.ndarray], object_uv: tuple[np.ndarray, np.ndarray],
                 half: tuple[float, float], offsets: np.ndarray, inset: float, margin: float) -> np.ndarray:
    """Cost of each footprint offset: ground hits inside it and object points outside it.

    Parameters
    ----------
    ground_uv, object_uv : tuple of numpy.ndarray
        (u, v) coordinates of the ground hits and of the car's object points in the box's frame
        (u along its heading), m.
    half : tuple of float
        The footprint's half length and half width, m.
    offsets : numpy.ndarray
        (K,) the offsets tried along each axis, m (the grid is offsets x offsets).
    inset : float
        A ground hit counts when it lies more than this inside the footprint's edges, m.
    margin : float
        An object point counts when it lies more than this outside the footprint's edges, m.

    Returns
    -------
    numpy.ndarray
        (K, K) cost of the footprint moved by (offsets[i], offsets[j]) along (u, v).
    """
    def inside(u, v, grow):
        # containment splits by axis: counts = U^T V over the points
        uu = (np.abs(u[:, None] - offsets[None]) <= half[0] + grow).astype(np.float64)
        vv = (np.abs(v[:, None] - offsets[None]) <= half[1] + grow).astype(np.float64)
        return uu.T @ vv

    return inside(*ground_uv, -inset) + (len(object_uv[0]) - inside(*object_uv, margin))


def fit_cars(boxes: np.ndarray, labels: np.ndarray, points: np.ndarray, ground: np.ndarray,
             params: RefineInferenceParams) -> np.ndarray:
    """The car boxes of ``boxes`` moved off the ground hits around them (module docstring).

    Parameters
    ----------
    boxes : numpy.ndarray
        (R, 7) refined boxes, x y z length width height yaw, sensor frame.
    labels : numpy.ndarray
        (R,) class index (0 car: moved; others kept).
    points : numpy.ndarray
        (N, >= 3) the frame's points, sensor frame.
    ground : numpy.ndarray
        (N,) the ground height under each point.
    params : RefineInferenceParams
        Its ``car_fit*`` fields: ``car_fit`` the largest offset tried along each box axis, m (0 returns
        ``boxes`` unchanged), ``car_fit_inset``, ``car_fit_spread`` (the Gaussian's sigma around the
        refined centre), the grid's step, the cost slack and the height and margin limits.

    Returns
    -------
    numpy.ndarray
        (R, 7) a copy of ``boxes`` with the car centres moved (size, height and heading kept).
    """
    from scipy.spatial import cKDTree

    p = params
    out = np.array(boxes, dtype=np.float64, copy=True)
    cars = np.flatnonzero(np.asarray(labels) == 0)
    if p.car_fit <= 0 or len(cars) == 0 or len(points) == 0:
        return out
    height = points[:, 2] - ground
    use = height > p.car_fit_ground_bottom
    pts, is_obj = points[use, :3], height[use] > p.car_fit_ground_top
    # one unbalanced tree over both kinds (the cheaper build; the same neighbours)
    tree = cKDTree(pts[:, :2], balanced_tree=False, compact_nodes=False)
    offsets = np.arange(-p.car_fit, p.car_fit + p.car_fit_step / 2, p.car_fit_step)
    du, dv = np.meshgrid(offsets, offsets, indexing="ij")
    dist = du ** 2 + dv ** 2
    for k in cars:
        box = out[k]
        radius = np.hypot(box[3], box[4]) / 2 + p.car_fit + p.car_fit_object_reach
        idx = np.asarray(tree.query_ball_point(box[:2], radius), dtype=np.int64)
        near, obj = pts[idx], is_obj[idx]
        bottom, top = box[2] - box[5] / 2, box[2] + box[5] / 2
        g = near[~obj & (near[:, 2] < bottom + p.car_fit_ground_below)]
        # the car's points: over its bottom by as much as an object point over the ground map
        o = near[obj & (near[:, 2] > bottom + p.car_fit_ground_top) & (near[:, 2] < top + p.car_fit_ground_top)]
        gu, gv = _box_frame(g[:, :2], box)
        ou, ov = _box_frame(o[:, :2], box)
        grow = p.car_fit_object_reach
        mine = (np.abs(ou) <= box[3] / 2 + grow) & (np.abs(ov) <= box[4] / 2 + grow)
        cost = offset_costs((gu, gv), (ou[mine], ov[mine]), (box[3] / 2, box[4] / 2), offsets, p.car_fit_inset,
                            p.car_fit_object_margin)
        # the costs are counts (exact in float64): the 0.5 only keeps the comparison off the integers
        best = cost <= cost.min() + p.car_fit_slack + 0.5
        weight = np.exp(-dist[best] / (2 * p.car_fit_spread ** 2))
        if weight.sum() <= 0:  # far off the refined centre only: the nearest cheapest offset
            weight = (dist[best] == dist[best].min()).astype(np.float64)
        u, v = (weight * du[best]).sum() / weight.sum(), (weight * dv[best]).sum() / weight.sum()
        c, s = np.cos(box[6]), np.sin(box[6])
        out[k, 0] += u * c - v * s
        out[k, 1] += u * s + v * c
    return out
