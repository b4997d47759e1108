"""IMU drift mitigation (seed paper 002, sections 4.2 and 5, done rather than discussed).

The phone's frame drifts in time: a point seen at time t lies at ``Rz(yaw(t)) p + d(t)`` instead of
``p``; passes over the same spot disagree by up to +-0.4 m. The correction

    corrected(p, t) = Rz(-yaw(t)) (p - d(t)),   d = (dx, dy, dz)

is a piecewise-linear function of time on uniform knots (``knot_spacing`` seconds), fitted by
Gauss-Newton to three kinds of evidence at once:

* control points: each matched marking corner, corrected, must land on its GNSS point (mapped to
  the local frame by the coarse fit), weighted by the GNSS sigma;
* overlap between passes: points seen at least ``min_dt`` seconds apart that lie together must lie
  on one surface (point-to-plane, normal from the neighbours seen at the same time), paired in
  plan so passes decimetres apart in height keep their partners; iteratively reweighted with
  Huber's loss on a scale from the residuals' MAD (``loss="huber"``, the default), so moving
  objects and mismatches have bounded pull but a pass that is still far off is drawn in, not
  dropped (``loss="tukey"``: the earlier Tukey weights with a cut-off shrinking from 0.6 to
  0.04 m, which discarded such a pass once the cut-off fell below its offset);
* smoothness: the second difference of each function across knots (first difference, weakly,
  so a stretch no evidence covers is held level rather than extrapolated).

Constant corrections are the rigid transform itself, so the coarse fit only needs to be close.

Plan drift (dx, dy, dyaw) is fitted on the same knots by default, held stiff (``smoothness_xy``): its
overlap evidence is the paint edges (lightness lifted into relief) and kerbs, where points on a slope
pair with slopes of another pass; the caller's subsample draws half its points where paint meets
road, since a uniform one left almost none there (seed 2: 25 plan pairs of 33,000). Optionally
(``plan_per_span``) the plan lives on coarse knots instead (:class:`PlanBasis`): each span holds
enough control points, a corner's plan is predicted as the mean over the passes that saw it, and
the overlap then fits heights only; with too few control points the plan stays rigid.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)

COMPONENTS = ("dx", "dy", "dz", "dyaw")


@dataclass
class DriftModel:
    """Piecewise-linear drift on uniform knots ``t0 + k * step``: ``coeffs`` (K, 4) = dx, dy, dz (m),
    dyaw (rad). Outside the knots the end values hold."""

    t0: float
    step: float
    coeffs: np.ndarray

    @classmethod
    def zero(cls, t_min: float, t_max: float, step: float) -> "DriftModel":
        """No drift, on knots every ``step`` s covering ``t_min`` .. ``t_max`` (at least 2 knots)."""
        n = max(2, int(np.ceil((t_max - t_min) / step)) + 1)
        return cls(float(t_min), float(step), np.zeros((n, 4)))

    @property
    def times(self) -> np.ndarray:
        """The knots' times, s."""
        return self.t0 + self.step * np.arange(len(self.coeffs))

    def basis(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(knot index k (N,), weight of knot k+1 (N,)); value = (1-f) c[k] + f c[k+1]."""
        u = (np.asarray(t, dtype=np.float64) - self.t0) / self.step
        k = np.clip(np.floor(u).astype(np.int64), 0, len(self.coeffs) - 2)
        return k, np.clip(u - k, 0.0, 1.0)

    def at(self, t) -> np.ndarray:
        """(N, 4) drift at times ``t``."""
        k, f = self.basis(t)
        return (1 - f)[:, None] * self.coeffs[k] + f[:, None] * self.coeffs[k + 1]

    def correct(self, xyz, t) -> np.ndarray:
        """Drifted local coordinates -> corrected local coordinates.

        NumPy, serial: the fit corrects its subsample and single corners many times, where the
        parallel kernel's thread start-up (and, on a loaded machine, its waits) cost more than the
        arithmetic; :func:`apply_corrected` is for whole scans.
        """
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        t = np.broadcast_to(np.asarray(t, dtype=np.float64), (len(xyz),))
        d = self.at(t)
        q = xyz - d[:, :3]
        c, s = np.cos(d[:, 3]), np.sin(d[:, 3])
        return np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1], q[:, 2]])

    def to_json(self) -> dict:
        """The model as a JSON-ready dict: its formula, t0, step and one list per component."""
        return {"model": "corrected = Rz(-dyaw(t)) (p - [dx, dy, dz](t)); piecewise linear in t on knots t0 + k*step",
                "t0": self.t0, "step": self.step, **{c: self.coeffs[:, i].tolist() for i, c in enumerate(COMPONENTS)}}

    @classmethod
    def from_json(cls, obj: dict) -> "DriftModel":
        """The model a :meth:`to_json` dict describes."""
        return cls(float(obj["t0"]), float(obj["step"]), np.column_stack([np.asarray(obj[c], float) for c in COMPONENTS]))


# -- the per-point kernel (numba: one pass over the points, in parallel) -----------------------
def _apply_kernel(xyz, t, t0, step, coeffs, M, out):  # pragma: no cover - compiled by numba
    n = xyz.shape[0]
    last = coeffs.shape[0] - 2
    for i in _prange(n):
        u = (t[i] - t0) / step
        k = int(np.floor(u))
        if k < 0:
            k = 0
        elif k > last:
            k = last
        f = u - k
        if f < 0.0:
            f = 0.0
        elif f > 1.0:
            f = 1.0
        g = 1.0 - f
        qx = xyz[i, 0] - (g * coeffs[k, 0] + f * coeffs[k + 1, 0])
        qy = xyz[i, 1] - (g * coeffs[k, 1] + f * coeffs[k + 1, 1])
        qz = xyz[i, 2] - (g * coeffs[k, 2] + f * coeffs[k + 1, 2])
        yaw = g * coeffs[k, 3] + f * coeffs[k + 1, 3]
        # (a series for small headings instead of cos/sin was measured not to help: 51.6 against
        # 52.8 M points per CPU second, the kernel is bound by memory, not arithmetic)
        c, s = np.cos(yaw), np.sin(yaw)
        px, py = c * qx + s * qy, -s * qx + c * qy
        out[i, 0] = M[0, 0] * px + M[0, 1] * py + M[0, 2] * qz + M[0, 3]
        out[i, 1] = M[1, 0] * px + M[1, 1] * py + M[1, 2] * qz + M[1, 3]
        out[i, 2] = M[2, 0] * px + M[2, 1] * py + M[2, 2] * qz + M[2, 3]


_prange = range  # numba swaps in prange when it compiles the kernel
_KERNEL = None


def _kernel():
    """The kernel compiled at first use (``cache=True``: later processes load it from disk), so
    importing this module does not import numba."""
    global _KERNEL, _prange
    if _KERNEL is None:
        from numba import njit, prange

        _prange = prange
        _KERNEL = njit(parallel=True, cache=True)(_apply_kernel)
    return _KERNEL


def apply_corrected(M: np.ndarray, drift: DriftModel, xyz, t, out=None) -> np.ndarray:
    """``M @ corrected(xyz, t)`` for every row (numba, parallel): drift removed, then the 4x4 ``M``.

    Parameters
    ----------
    M : (4, 4) array
        Transform applied after the drift correction.
    drift : DriftModel
        The drift to remove.
    xyz : (N, 3) array
        Drifted local coordinates.
    t : (N,) array or float
        Each point's time (one value for all); a length other than N raises DataError.
    out : (N, 3) array, optional
        Where to write the result; None: a new array.

    Returns
    -------
    (N, 3) array
    """
    xyz = np.require(np.asarray(xyz, dtype=np.float64).reshape(-1, 3), requirements=("C", "W"))
    t = np.asarray(t, dtype=np.float64)
    t = np.full(len(xyz), float(t)) if t.ndim == 0 else np.require(t.reshape(-1), requirements=("C", "W"))
    if len(t) != len(xyz):
        from ..errors import DataError

        raise DataError(f"{len(t)} gps_time values for {len(xyz)} points")
    out = np.empty_like(xyz) if out is None else out
    _kernel()(xyz, t, float(drift.t0), float(drift.step), np.ascontiguousarray(drift.coeffs, dtype=np.float64),
              np.ascontiguousarray(M, dtype=np.float64), out)
    return out


def corrected_corners(M: np.ndarray, drift: DriftModel, corners, corner_t, plan_t=None, plan_w=None) -> np.ndarray:
    """``M @ corrected`` of marking corners, the height and the plan taken at their own times.

    The height at ``corner_t`` (the pass that gave it), the plan position as the ``plan_w``-weighted
    mean over the passes ``plan_t`` (K, G) that saw the corner, since the raster the corner came from
    merges every pass (weights 0 pad; None: plan at ``corner_t`` too).

    Parameters
    ----------
    M, drift
        As :func:`apply_corrected`.
    corners : (K, 3) array
        Corners, local frame (drifted).
    corner_t : (K,) array
        The time of the pass that gave each corner's height.
    plan_t, plan_w : (K, G) arrays, optional
        Times and weights of the passes that saw each corner.

    Returns
    -------
    (K, 3) array
    """
    out = _transform(M, drift.correct(corners, corner_t))      # few points: NumPy, not the parallel kernel
    if plan_t is None or len(corners) == 0:
        return out
    plan = np.zeros((len(corners), 2))
    for g in range(plan_t.shape[1]):
        plan += plan_w[:, g:g + 1] * _transform(M, drift.correct(corners, plan_t[:, g]))[:, :2]
    out[:, :2] = plan
    return out


def _transform(M: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    return xyz @ M[:3, :3].T + M[:3, 3]


# -- fitting ------------------------------------------------------------------------------------
@dataclass
class DriftEvidence:
    """The linear system of the last Gauss-Newton step, kept for leave-one-out refits."""

    normal: np.ndarray                       # A^T A of every row
    rhs: np.ndarray                          # A^T b of every row
    control_rows: list = field(default_factory=list)  # per control point: (A_k dense (3, P), b_k (3,))
    plan: "PlanBasis | None" = None          # the coarse plan basis the step is solved in, if any
    plan_times: np.ndarray | None = None     # times of the points of the overlap rows with a plan component

    def solve(self, normal: np.ndarray | None = None, rhs: np.ndarray | None = None) -> np.ndarray:
        """Increment of every coefficient (P,) from ``normal``, ``rhs`` (default: this step's), in
        the plan basis where one is set."""
        normal = self.normal if normal is None else normal
        rhs = self.rhs if rhs is None else rhs
        if self.plan is None:
            return np.linalg.solve(normal, rhs)
        return self.plan.solve(normal, rhs)[0]


@dataclass
class PlanBasis:
    """Plan drift (dx, dy, dyaw) restricted to a piecewise-linear function on coarse knots, each
    span holding enough control points; the height keeps every fine knot.

    The fine coefficients are ``S @ g``; ``prior`` (per reduced unknown, 1 sigma) holds the plan
    values about the rigid fit, ``state`` is g at the current linearisation point.
    """

    S: np.ndarray
    prior: np.ndarray
    knot_times: np.ndarray
    state: np.ndarray = None

    def __post_init__(self):
        if self.state is None:
            self.state = np.zeros(self.S.shape[1])

    def solve(self, normal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """The regularised step for the normal equations ``normal`` x = ``rhs`` in the reduced unknowns.

        Returns (the fine coefficients' step ``S @ g``, the reduced step ``g``); the prior pulls ``g``
        towards 0 about the current ``state``.
        """
        W = np.diag(1.0 / self.prior ** 2)
        reduced = self.S.T @ normal @ self.S + W
        g = np.linalg.solve(reduced, self.S.T @ rhs - W @ self.state)
        return self.S @ g, g

    @classmethod
    def build(cls, model: DriftModel, corner_t: np.ndarray, per_span: int, min_span_s: float, prior_xy: float,
              prior_yaw: float) -> "PlanBasis | None":
        """The basis, or None where the control points are too few for one span (plan stays rigid).

        Spans hold ``per_span`` control points each (knots at quantiles of their times, the ends on
        the first and last) and last at least ``min_span_s`` seconds, so no plan knot rests on a
        single point; control points less than ``min_span_s`` apart in time give no plan drift.

        Parameters
        ----------
        model : DriftModel
            The fine knots the height keeps.
        corner_t : (K,) array
            Times of the matched control points' corners, s.
        per_span : int
            Control points per coarse span.
        min_span_s : float
            Shortest span, s.
        prior_xy, prior_yaw : float
            1-sigma prior of the plan drift (m) and the heading drift (rad) on the coarse knots.

        Returns
        -------
        PlanBasis or None
        """
        t = np.sort(np.asarray(corner_t, dtype=np.float64))
        spans = len(t) // per_span
        if spans < 1 or len(t) < 2 or t[-1] - t[0] < min_span_s:
            return None
        times = model.times
        # end knots on the first and last control point: beyond them the plan drift is held, not extrapolated
        knots = np.array([t[0], t[-1]])
        while spans > 1:
            candidate = np.concatenate([[t[0]], np.quantile(t, np.arange(1, spans) / spans), [t[-1]]])
            if np.diff(candidate).min() >= min_span_s:
                knots = candidate
                break
            spans -= 1
        K, C = len(times), len(knots)
        # hat functions of the coarse knots sampled at the fine knots (piecewise linear in t)
        hat = np.stack([np.interp(times, knots, np.eye(C)[c]) for c in range(C)], axis=1)  # (K, C)
        S = np.zeros((4 * K, K + 3 * C))
        S[2::4, :K] = np.eye(K)
        for slot, comp in enumerate((0, 1, 3)):
            S[comp::4, K + slot * C:K + (slot + 1) * C] = hat
        prior = np.concatenate([np.full(K, 1e3), np.full(2 * C, prior_xy), np.full(C, prior_yaw)])
        return cls(S, prior, knots)


@dataclass(frozen=True)
class PlanPrior:
    """1-sigma priors of the plan drift about the rigid fit (the overlap of a flat road says little
    in plan, and the control points are few): ``xy`` (m) and ``yaw`` (rad) on every knot, and
    ``unsupported`` (plan m, heading rad) on the knots of the stretches the fit's own evidence
    leaves without plan support (:func:`.evidence.unsupported_spans`: no control point, no plan
    overlap row near), applied after the fit and followed by ``refine_steps`` more steps; None:
    ``xy`` / ``yaw`` everywhere."""

    xy: float = 0.1
    yaw: float = 0.005
    unsupported: tuple | None = None


@dataclass(frozen=True)
class RobustLoss:
    """Robust weights of a drift fit: ``loss`` for the overlap and anchor rows (:func:`robust_weights`),
    ``huber`` with its threshold at ``huber_k`` robust scales or ``tukey`` with the shrinking
    cut-off; ``control_k``, the control points' Huber threshold in GNSS sigmas of their plan
    residual (0: least squares)."""

    loss: str = "huber"
    huber_k: float = 1.345
    control_k: float = 0.0


@dataclass
class DriftFit:
    """Result of :func:`fit_drift`: the model, the final linear system and per-iteration statistics."""

    model: DriftModel
    evidence: DriftEvidence
    iterations: list
    smoothness: "object | None" = None      # the SmoothnessChoice where one was made


def _rows_for(model: DriftModel, t, vectors, lever) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jacobian entries of ``-(n . (delta d(t) + delta yaw(t) z x p))`` per row: (cols, values) for the 8
    unknowns a row touches (2 knots x 4 components); ``vectors`` are the n (N,3), ``lever`` n . (z x p)."""
    k, f = model.basis(t)
    per = np.column_stack([vectors, lever])             # (N, 4): derivative wrt dx, dy, dz, dyaw
    cols = np.concatenate([4 * k[:, None] + np.arange(4), 4 * (k + 1)[:, None] + np.arange(4)], axis=1)
    vals = -np.concatenate([(1 - f)[:, None] * per, f[:, None] * per], axis=1)
    return cols, vals, k


def _z_cross(p: np.ndarray) -> np.ndarray:
    return np.column_stack([-p[:, 1], p[:, 0], np.zeros(len(p))])


def time_normals(xyz: np.ndarray, t: np.ndarray, k: int = 16, time_scale: float = 0.05, lift=None):
    """Normals from neighbours seen at about the same time.

    PCA in (x, y, z, time_scale * t), so a drifted second pass a few decimetres off does not tilt them.

    Parameters
    ----------
    xyz : (N, 3) array
        Points.
    t : (N,) array
        Their times, s.
    k : int, optional
        Neighbours per point.
    time_scale : float, optional
        Metres per second of the time axis in the neighbour search.
    lift : (N,) array, optional
        Averaged over the same neighbours (a colour step becomes a ramp the normals follow) and added
        to z first.

    Returns
    -------
    tuple
        (normals (N,3) pointing up, planarity (N,): smallest / middle eigenvalue, small on planes,
        lifted z (N,)).
    """
    lifted = np.column_stack([xyz, time_scale * t])
    tree = cKDTree(lifted)
    normals = np.empty_like(xyz)
    flatness = np.empty(len(xyz))
    z = xyz[:, 2].copy()
    # one neighbour query serves the lift and the normals (it was run twice)
    _, neighbours = tree.query(lifted, k=k, workers=-1)
    if lift is not None:
        z += np.asarray(lift)[neighbours].mean(axis=1)
    xyz = np.column_stack([xyz[:, :2], z])
    for start in range(0, len(xyz), 100_000):
        idx = neighbours[start:start + 100_000]
        nb = xyz[idx]
        nb = nb - nb.mean(axis=1, keepdims=True)
        vals, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
        normals[start:start + len(idx)] = vecs[:, :, 0]
        flatness[start:start + len(idx)] = vals[:, 0] / np.maximum(vals[:, 1], 1e-12)
    normals[normals[:, 2] < 0] *= -1
    return normals, flatness, z


def overlap_pairs(p: np.ndarray, t: np.ndarray, min_dt: float, radius: float, plan: bool, query=None, k: int = 10,
                  targets=None):
    """For each point of ``query``, its nearest neighbour seen ``min_dt`` s apart or more, within ``radius``.

    Parameters
    ----------
    p, t : (N, 3), (N,) arrays
        Points and their times (s), as in :func:`time_normals`.
    min_dt : float
        Least time between the two points of a pair, s.
    radius : float
        Largest distance of a pair, m.
    plan : bool
        Measure distances in plan: passes a few decimetres apart in height still pair up.
    query : array of int, optional
        Indices of the points that seek a partner; None: all.
    k : int, optional
        Neighbours searched per point.
    targets : array of int, optional
        Indices of the points that may be partners; None: all.

    Returns
    -------
    tuple of arrays
        (i, j) index arrays of the pairs; points with no partner are left out.
    """
    q = p[:, :2] if plan else p
    query = np.arange(len(p)) if query is None else np.asarray(query)
    targets = np.arange(len(p)) if targets is None else np.asarray(targets)
    if len(query) == 0 or len(targets) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    tree = cKDTree(q[targets])
    dist, idx = tree.query(q[query], k=min(k, len(targets)), distance_upper_bound=radius, workers=-1)
    dist, idx = dist.reshape(len(query), -1), idx.reshape(len(query), -1)
    valid = np.isfinite(dist)
    idx_safe = targets[np.where(valid, idx, 0)]
    valid &= np.abs(t[idx_safe] - t[query, None]) >= min_dt
    has = valid.any(axis=1)
    first = np.argmax(valid, axis=1)
    rows = np.flatnonzero(has)
    return query[rows], idx_safe[rows, first[rows]]


def robust_scale(r: np.ndarray, floor: float) -> float:
    """Robust spread of residuals ``r``: 1.4826 x their median absolute value (about zero, the value
    they should have at the solution), at least ``floor``."""
    return max(1.4826 * float(np.median(np.abs(r))), floor) if len(r) else floor


def robust_weights(r: np.ndarray, loss: str, cut: float, huber_k: float, floor: float) -> np.ndarray:
    """Square roots of the IRLS weights of residuals ``r`` (row multipliers).

    ``huber``: 1 within ``huber_k`` robust scales (:func:`robust_scale`), ``sqrt(c / |r|)`` beyond:
    every row keeps a bounded pull. ``tukey``: ``1 - (r / cut)^2`` within ``cut``, 0 beyond.

    Parameters
    ----------
    r : array
        Residuals, m.
    loss : str
        ``huber`` or ``tukey``; another raises ValueError.
    cut : float
        Tukey's cut-off, m.
    huber_k : float
        Huber's threshold in robust scales.
    floor : float
        Least robust scale, m.

    Returns
    -------
    array
        One weight per residual.
    """
    if loss == "tukey":
        return np.where(np.abs(r) < cut, 1 - (r / cut) ** 2, 0.0)
    if loss != "huber":
        raise ValueError(f"unknown robust loss {loss!r}: huber or tukey")
    c = huber_k * robust_scale(r, floor)
    a = np.abs(r)
    return np.where(a <= c, 1.0, np.sqrt(c / np.maximum(a, c)))


def fit_drift(xyz, t, corners, corner_t, targets, sigma_xy: float, sigma_z: float, knot_spacing: float,
              smoothness: float, smoothness_xy: float | None = None, iterations: int = 6, min_dt: float = 5.0, radius: float = 0.1,
              sigma_overlap: float = 0.01, lever: float = 10.0, max_pairs: int = 150_000, max_rows: int = 40_000, lift=None,
              prior: PlanPrior = PlanPrior(), max_flatness: float = 0.05, anchor=None, sigma_anchor: float = 0.05,
              seed: int = 0, plan_per_span: int | None = None, plan_min_span: float = 30.0, plan_t=None, plan_w=None,
              robust: RobustLoss = RobustLoss(), sigma_along: float | None = None, smoothness_xy_choices=None,
              refine_steps: int = 2) -> DriftFit:
    """Fit the drift correction to control points, overlap between passes and smoothness.

    Parameters
    ----------
    xyz, t : (N, 3), (N,)
        A subsample of the scan (local, drifted) and its times.
    corners, corner_t, targets : (K, 3), (K,), (K, 3)
        Matched marking corners (local, drifted), the time each was seen, and their control points
        mapped into the local frame by the coarse fit.
    sigma_xy, sigma_z : float
        GNSS errors (1 sigma) weighting the control points, m.
    knot_spacing : float
        Seconds between knots.
    smoothness, smoothness_xy : float
        Expected second difference of the height drift between knots (1 sigma), m; of the plan drift
        (and of yaw, in m at ``lever``), ``smoothness`` where None.
    iterations, min_dt, radius, sigma_overlap, lever, max_pairs, seed :
        Gauss-Newton steps; pass separation (s); pairing radius (m); overlap point-to-plane sigma (m);
        lever arm that converts yaw to metres (m); points that seek a partner per step; seed of that draw.
    max_rows : int
        Level (ground) pairs kept per step; pairs with a plan component are all kept.
    lift : (N,) array, optional
        Height added to each point for pairing and normals only (colour as relief: paint, curb and
        sidewalk edges become steps whose tilted normals hold the passes together in plan too).
    max_flatness : float
        Overlap pairs need a target neighbourhood this planar (smallest / middle eigenvalue).
    anchor : (A, 3) array, optional
        Ground points of a national (ALS) tile mapped into the local frame by the coarse fit: every
        scan point over it is drawn onto its plane (point-to-plane, normals from the tile),
        weighted by ``sigma_anchor`` (m), which fixes the height between control points too.
    prior : PlanPrior
        Priors of the plan and heading drift about the rigid fit (:class:`PlanPrior`).
    plan_per_span, plan_min_span : int or None, float
        Where given, the plan drift is piecewise linear on coarse knots, each span holding this
        many control points and lasting at least ``plan_min_span`` s (:class:`PlanBasis`); with
        fewer control points than one span the plan stays rigid (the height is fitted still).
    plan_t, plan_w : (K, G) arrays, optional
        Times of the passes that saw each corner and their weights (rows sum to 1): the plan of a
        corner is predicted as their weighted mean (:func:`corrected_corners`).
    robust : RobustLoss
        Robust weights of the overlap, anchor and control rows (:class:`RobustLoss`).
    sigma_along : float, optional
        Extra error of a corner along its marking (:func:`corner_frames`); None: isotropic weights.
    smoothness_xy_choices : sequence of float, optional
        Other plan smoothness values to try after the fit: the one with the smallest
        leave-one-time-out plan error on the control points wins (:mod:`.smoothing`), and
        ``refine_steps`` more Gauss-Newton steps are taken with it. None: ``smoothness_xy`` as given.

    Returns
    -------
    DriftFit
    """
    t = np.asarray(t, dtype=np.float64)
    model = _zero_model(t, corner_t, knot_spacing)
    basis, prior_xy, prior_yaw = _plan_basis(model, corner_t, plan_per_span, plan_min_span, prior.xy, prior.yaw)
    terms = _DriftTerms.build(corners, corner_t, targets, sigma_xy, sigma_z, (smoothness, smoothness_xy or smoothness),
                              lever, prior_xy, prior_yaw, basis is not None, plan_t, plan_w, anchor, sigma_anchor,
                              sigma_along)
    sampler = _OverlapSampler.build(xyz, t, lift, np.random.default_rng(seed), min_dt, radius, max_pairs,
                                    max_flatness, max_rows, sigma_overlap)
    _set_robust(terms, sampler, robust)
    evidence, stats = _iterate(model, terms, sampler, basis, xyz, t, iterations)
    if prior.unsupported is not None and basis is None:
        evidence = _hold_unsupported(model, terms, sampler, evidence, xyz, t, corner_t, prior.unsupported,
                                     refine_steps, stats)
    choice = None
    if smoothness_xy_choices and basis is None and len(corner_t):
        choice = _choose_smoothness(model, evidence, terms, corner_t, min_dt, smoothness_xy_choices)
        if choice is not None and choice.chosen != choice.candidates[0]:
            evidence = _refit_with(choice.chosen, model, terms, sampler, xyz, t, refine_steps, stats)
    return DriftFit(model, evidence, stats, choice)


def _hold_unsupported(model, terms: "_DriftTerms", sampler: "_OverlapSampler", evidence, xyz, t, corner_t, prior,
                      steps: int, stats: list):
    """Tighter plan priors on the knots of the unsupported stretches, then ``steps`` more steps.

    Where nothing speaks for the plan, the first-difference smoothness carries the correction of
    the nearest supported time along (level), while the drift there has wandered on; held to the
    rigid fit (the control points' mean) instead, the error stays near the drift's own size (dev
    seeds 913 and 914, whose first 30-100 s hold no control point: see :class:`.params.RegistrationParams`).
    Returns the new evidence (``model`` updated in place, statistics appended to ``stats``)."""
    from .evidence import unsupported_spans

    spans = unsupported_spans(float(t.min()), float(t.max()), evidence.plan_times, corner_t)
    if not spans:
        return evidence
    knots = model.times
    inside = np.zeros(len(knots), dtype=bool)
    for a, b in spans:
        inside |= (knots >= a) & (knots <= b)
    terms.prior_xy = np.where(inside, min(prior[0], terms.prior_xy), terms.prior_xy)
    terms.prior_yaw = np.where(inside, min(prior[1], terms.prior_yaw), terms.prior_yaw)
    evidence, more = _iterate(model, terms, sampler, None, xyz, t, steps, final_cut=True)
    stats += more
    return evidence


def _set_robust(terms: "_DriftTerms", sampler: "_OverlapSampler", robust: RobustLoss) -> None:
    """The robust weights of the overlap, anchor and control rows (:func:`fit_drift`'s ``robust``)."""
    if robust.loss not in ("huber", "tukey"):
        raise ValueError(f"unknown robust loss {robust.loss!r}: huber or tukey")
    terms.loss = sampler.loss = robust.loss
    terms.huber_k = sampler.huber_k = robust.huber_k
    terms.control_k = robust.control_k


def _zero_model(t, corner_t, knot_spacing: float) -> DriftModel:
    """A zero drift on knots spanning the subsample's and the control points' times."""
    start = min(t.min(), corner_t.min() if len(corner_t) else t.min())
    end = max(t.max(), corner_t.max() if len(corner_t) else t.max())
    return DriftModel.zero(start, end, knot_spacing)


def _plan_basis(model: DriftModel, corner_t, plan_per_span, plan_min_span: float, prior_xy: float, prior_yaw: float):
    """``(basis, prior_xy, prior_yaw)``: the coarse plan knots where ``plan_per_span`` asks for them
    (:class:`PlanBasis`), else None with the priors unchanged."""
    if not plan_per_span:
        return None, prior_xy, prior_yaw
    basis = PlanBasis.build(model, corner_t, plan_per_span, plan_min_span, prior_xy, prior_yaw)
    # the plan prior lives on the coarse knots; without enough control points: rigid plan
    return (basis, 1e3, 1e3) if basis is not None else (None, 1e-5, 1e-7)


def _refit_with(smoothness_xy: float, model: DriftModel, terms: "_DriftTerms", sampler: "_OverlapSampler", xyz, t,
                steps: int, stats: list):
    """``steps`` more Gauss-Newton steps at the last cut-off with the plan smoothness ``smoothness_xy``
    (``model`` updated in place, their statistics appended to ``stats``); returns the new evidence."""
    terms.smoothness = (terms.smoothness[0], smoothness_xy)
    evidence, more = _iterate(model, terms, sampler, None, xyz, t, steps, final_cut=True)
    stats += more
    return evidence


def _choose_smoothness(model, evidence, terms: "_DriftTerms", corner_t, gap: float, choices):
    """:func:`.smoothing.choose_smoothness_xy` on the fit's final system; the fitted value is tried first."""
    from .smoothing import choose_smoothness_xy

    smooth_z, smooth_xy = terms.smoothness
    candidates = (smooth_xy,) + tuple(float(c) for c in choices if float(c) != smooth_xy)
    K = len(model.coeffs)
    return choose_smoothness_xy(evidence, model.coeffs, terms.whiten, np.asarray(corner_t, dtype=np.float64), gap,
                                candidates, lambda s: _regulariser(K, (smooth_z, s), terms.lever, terms.prior_xy,
                                                                   terms.prior_yaw))


def _iterate(model: DriftModel, terms: "_DriftTerms", sampler: "_OverlapSampler", basis, xyz, t, iterations: int,
             final_cut: bool = False):
    """The Gauss-Newton steps (``model`` updated in place), then the evidence at the solution (for
    leave-one-out: one more assembly, no step). Returns (evidence, per-step statistics).
    ``final_cut``: every step at the last cut-off (steps that continue a converged fit)."""
    cuts = np.geomspace(0.6, 0.04, max(iterations - 2, 1)).tolist() + [0.04, 0.04]
    if final_cut:
        cuts = [0.04] * iterations
    stats = []
    for it in range(iterations):
        cut = cuts[min(it, len(cuts) - 1)]
        p = model.correct(xyz, t)
        i, j, n, r, w = sampler.rows(p, t, cut)
        delta = _gauss_newton_step(terms.evidence(model, p, t, (i, j, n, r, w), cut), basis)
        model.coeffs += delta.reshape(-1, 4)
        stats.append(_step_stats(it, cut if sampler.loss == "tukey" else None, n, r, delta))
        if sampler.loss == "huber":
            stats[-1]["huber_scale_m"] = robust_scale(r, sampler.sigma_overlap / 2)
        logger.info("drift step %d: %d pairs, overlap rms %.4f m", it + 1, len(i), stats[-1]["overlap_rms_m"] or 0)
    p = model.correct(xyz, t)
    r = sampler.residual(p, i, j, n)
    evidence = terms.evidence(model, p, t, (i, j, n, r, w), cuts[-1])
    evidence.plan = basis
    # the times the overlap speaks in plan at (both ends of every row with a plan component)
    sloped = np.abs(n[:, 2]) < 0.9
    evidence.plan_times = np.concatenate([t[i[sloped]], t[j[sloped]]])
    return evidence, stats


@dataclass
class _DriftTerms:
    """The evidence of a drift fit besides the overlap: control points, regulariser and ALS anchor."""

    corners: np.ndarray
    corner_t: np.ndarray
    targets: np.ndarray
    sigma_xy: float
    sigma_z: float
    smoothness: tuple
    lever: float
    prior_xy: float
    prior_yaw: float
    plan_basis: bool
    plan_t: np.ndarray | None
    plan_w: np.ndarray | None
    anchor: np.ndarray | None
    anchor_normals: np.ndarray | None
    anchor_tree: cKDTree | None
    sigma_anchor: float
    whiten: np.ndarray | None = None
    loss: str = "huber"
    huber_k: float = 1.345
    control_k: float = 0.0

    @classmethod
    def build(cls, corners, corner_t, targets, sigma_xy, sigma_z, smoothness, lever, prior_xy, prior_yaw,
              plan_basis, plan_t, plan_w, anchor, sigma_anchor, sigma_along=None) -> "_DriftTerms":
        """Hold the arguments of :func:`fit_drift` and index the anchor tile when it has at least 3 points.

        The anchor gets a plan KD-tree and normals.

        Parameters
        ----------
        corners, corner_t, targets, sigma_xy, sigma_z, lever : see :func:`fit_drift`
        prior_xy, prior_yaw, plan_t, plan_w, anchor, sigma_anchor : see :func:`fit_drift`
        smoothness : tuple
            (height, plan) smoothness, m.
        plan_basis : bool
            Whether the plan drift is on coarse knots (:class:`PlanBasis`).
        sigma_along : float, optional
            Extra error of a corner along its marking (:func:`corner_frames`); None: isotropic.

        Returns
        -------
        _DriftTerms
        """
        anchor_tree = anchor_normals = None
        if anchor is not None and len(anchor) >= 3:
            from .icp import estimate_normals

            anchor = np.asarray(anchor, dtype=np.float64)
            anchor_tree = cKDTree(anchor[:, :2])
            anchor_normals = estimate_normals(anchor, k=8)
        whiten = corner_frames(corners, sigma_xy, sigma_z, sigma_along)
        return cls(corners, corner_t, targets, sigma_xy, sigma_z, smoothness, lever, prior_xy, prior_yaw,
                   plan_basis, plan_t, plan_w, anchor, anchor_normals, anchor_tree, sigma_anchor, whiten)

    def evidence(self, model: DriftModel, p, t, rows, cut: float) -> DriftEvidence:
        """Normal equations at corrected points ``p`` for overlap ``rows`` = (i, j, n, r, w).

        The anchor rows are robustly weighted (Tukey's at ``cut`` where ``loss`` is tukey).

        Parameters
        ----------
        model : DriftModel
            The current drift.
        p : (N, 3) array
            The scan subsample corrected by ``model``.
        t : (N,) array
            Its times, s.
        rows : tuple
            Overlap pairs (i, j), target normals n, residuals r and weights w (:meth:`_OverlapSampler.rows`).
        cut : float
            Tukey's cut-off of this step, m.

        Returns
        -------
        DriftEvidence
        """
        i, j, n, r, w = rows
        evidence = _assemble(model, p, t, i, j, n, r, w, self.corners, self.corner_t, self.targets,
                             self.whiten, self.smoothness, self.lever, self.prior_xy,
                             self.prior_yaw, self.plan_basis, self.plan_t, self.plan_w, self.control_k)
        if self.anchor_tree is not None:
            _add_anchor(evidence, model, p, t, self.anchor, self.anchor_normals, self.anchor_tree, cut,
                        self.sigma_anchor, self.loss, self.huber_k)
        return evidence


@dataclass
class _OverlapSampler:
    """Draws the overlap pairs of each Gauss-Newton step and their point-to-plane rows."""

    lifted_offset: np.ndarray
    normals: np.ndarray
    flatness: np.ndarray
    edge: np.ndarray
    level: np.ndarray
    rng: np.random.Generator
    min_dt: float
    radius: float
    max_pairs: int
    max_flatness: float
    max_rows: int
    sigma_overlap: float
    loss: str = "huber"
    huber_k: float = 1.345
    edge_partners: bool = True      # points on slopes pair with slopes of other passes
    _pairs: tuple | None = None     # (plan search?, plan positions searched at, i, j) of every query point

    @classmethod
    def build(cls, xyz, t, lift, rng, min_dt, radius, max_pairs, max_flatness, max_rows,
              sigma_overlap) -> "_OverlapSampler":
        """Normals of the (lifted) scan and which points lie on slopes.

        Parameters
        ----------
        xyz, t, lift, min_dt, radius, max_pairs, max_flatness, max_rows, sigma_overlap :
            As in :func:`fit_drift`.
        rng : numpy.random.Generator
            Draws the level points that seek partners at each step.

        Returns
        -------
        _OverlapSampler
        """
        normals, flatness, lifted_z = time_normals(xyz, t, lift=lift)
        lifted_offset = np.zeros((len(xyz), 3))
        lifted_offset[:, 2] = lifted_z - xyz[:, 2]
        # points on a slope of the (lifted) surface carry the plan evidence: all of them seek partners
        edge = np.flatnonzero(np.abs(normals[:, 2]) < 0.9)
        level = np.flatnonzero(np.abs(normals[:, 2]) >= 0.9)
        return cls(lifted_offset, normals, flatness, edge, level, rng, min_dt, radius, max_pairs, max_flatness,
                   max_rows, sigma_overlap)

    def residual(self, p, i, j, n) -> np.ndarray:
        """Point-to-plane distance of each pair (i, j) along the target normal ``n``, on the lifted surface.

        Parameters
        ----------
        p : (N, 3) array
            Corrected points.
        i, j : arrays of int
            The pairs' point indices.
        n : (P, 3) array
            The target normals, one per pair.

        Returns
        -------
        (P,) array
            Signed distances, m.
        """
        return np.einsum("ij,ij->i", n, p[i] + self.lifted_offset[i] - p[j] - self.lifted_offset[j])

    def candidate_pairs(self, p, t, plan: bool):
        """Every edge point's and up to ``max_pairs`` level points' partners (i, j) at corrected ``p``.

        In plan the search is kept between steps while the plan has moved less than a quarter of
        ``radius`` since (the heights the steps change do not move a plan search): a few KD-tree
        searches per fit, not one per step.
        """
        cached = self._pairs
        if cached is not None and plan and cached[0] and np.abs(p[:, :2] - cached[1]).max() < self.radius / 4:
            return cached[2], cached[3]
        level = self.level if len(self.level) <= self.max_pairs else self.rng.choice(self.level, self.max_pairs,
                                                                                      replace=False)
        lifted = p + self.lifted_offset
        i, j = overlap_pairs(lifted, t, self.min_dt, self.radius, plan=plan, query=np.concatenate([self.edge, level]))
        if self.edge_partners:
            # a point on a slope (kerb face, paint ramp) seeks its partner among the slopes of other
            # passes: among all points its nearest was nearly always a level one, and the pair then
            # said nothing in plan (seed 2: 25 of 33,000 pairs had a plan component)
            ie, je = overlap_pairs(lifted, t, self.min_dt, self.radius, plan=plan, query=self.edge, targets=self.edge)
            rest = ~np.isin(i, ie)
            i, j = np.concatenate([ie, i[rest]]), np.concatenate([je, j[rest]])
        self._pairs = (plan, p[:, :2].copy(), i, j)
        return i, j

    def rows(self, p, t, cut: float):
        """Pairs at corrected points ``p`` with a nonzero robust weight: (i, j, n, r, w). With Tukey's
        loss pairs are sought in plan while ``cut`` exceeds 0.1 m, in 3D after; with Huber's always in plan."""
        normals = self.normals
        i, j = self.candidate_pairs(p, t, plan=self.loss == "huber" or cut > 0.1)
        # the target neighbourhood must be a surface (slopes of the lifted surface are ramps: kept)
        keep = (self.flatness[j] < self.max_flatness) | (np.abs(normals[j, 2]) < 0.9)
        i, j = i[keep], j[keep]
        plan = np.abs(normals[j, 2]) < 0.9
        level_rows = np.flatnonzero(~plan)
        if len(level_rows) > self.max_rows:
            # level pairs are many and alike; every pair with a plan component is kept (they are rare).
            # These are indices of pairs: the pool of level points (self.level) stays as it is (it once
            # was overwritten with them, so from the second step on only the first pair-count points
            # of the time-ordered scan sought partners: the late passes of seed 15 lost their ties)
            sel = np.sort(np.concatenate([np.flatnonzero(plan), self.rng.choice(level_rows, self.max_rows,
                                                                                replace=False)]))
            i, j = i[sel], j[sel]
        n = normals[j]
        r = self.residual(p, i, j, n)
        w = robust_weights(r, self.loss, cut, self.huber_k, self.sigma_overlap / 2) / self.sigma_overlap
        used = w > 0
        return i[used], j[used], n[used], r[used], w[used]


def _gauss_newton_step(evidence: DriftEvidence, basis: PlanBasis | None) -> np.ndarray:
    """Solve one step for the fine-knot increments; with a plan basis, advance its coarse state too."""
    if basis is None:
        return np.linalg.solve(evidence.normal, evidence.rhs)
    delta, g = basis.solve(evidence.normal, evidence.rhs)
    basis.state = basis.state + g
    return delta


def _step_stats(it: int, cut: float | None, n, r, delta) -> dict:
    """What one Gauss-Newton step did: its cut-off (None: Huber), pairs, overlap rms and largest shift."""
    return {"iteration": it + 1, "cut_m": cut, "pairs": int(len(r)),
            "overlap_rms_m": float(np.sqrt(np.mean(r ** 2))) if len(r) else None,
            "plan_pairs": int(np.sum(np.abs(n[:, 2]) < 0.9)),
            "step_max_m": float(np.abs(delta.reshape(-1, 4)[:, :3]).max())}


def corner_frames(corners: np.ndarray, sigma_xy: float, sigma_z: float, sigma_along: float | None = None,
                  partner: float = 0.3) -> np.ndarray:
    """(K, 3, 3) whitened error frames of marking corners: rows along the marking, across it, up,
    each divided by its sigma.

    A corner's nearest other corner within ``partner`` m lies across the marking (a dash is 0.15 m
    wide and metres long): across it the extracted corner is good to millimetres, along it (the dash
    end, blurred where passes disagree) to centimetres (simulated seeds 1, 2, 21: up to 2 and 5 cm),
    so the along row gets ``sqrt(sigma_xy^2 + sigma_along^2)``. Without a partner, or with
    ``sigma_along`` None, the frame is x, y, z with ``sigma_xy``, ``sigma_xy``, ``sigma_z``.

    Parameters
    ----------
    corners : (K, 3) array
        The marking corners, m.
    sigma_xy, sigma_z : float
        Their plan and height errors (1 sigma), m.
    sigma_along : float, optional
        The extra error along the marking, m (None or 0: isotropic plan error).
    partner : float, optional
        Search radius for the corner across the marking, m.

    Returns
    -------
    (K, 3, 3) array
        Each corner's whitening matrix (rows: along, across, up, divided by their sigma).
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 3)
    K = len(corners)
    out = np.zeros((K, 3, 3))
    out[:, 0, 0] = out[:, 1, 1] = 1.0 / sigma_xy
    out[:, 2, 2] = 1.0 / sigma_z
    if not sigma_along or K < 2:
        return out
    d, j = cKDTree(corners[:, :2]).query(corners[:, :2], k=2)
    for k in np.flatnonzero(d[:, 1] < partner):
        across = (corners[j[k, 1], :2] - corners[k, :2]) / max(d[k, 1], 1e-9)
        along = np.array([-across[1], across[0]])
        out[k, 0, :2] = along / np.hypot(sigma_xy, sigma_along)
        out[k, 1, :2] = across / sigma_xy
    return out


def _assemble(model, p, t, i, j, n, r, w, corners, corner_t, targets, whiten, smoothness, lever,
              prior_xy, prior_yaw, plan_basis: bool = False, plan_t=None, plan_w=None,
              control_k: float = 0.0) -> DriftEvidence:
    """Normal equations of one Gauss-Newton step (unknowns: the increments of every coefficient);
    ``whiten`` (K, 3, 3): per control point, the directions of its three rows divided by their sigmas;
    ``control_k`` > 0: a control point whose whitened plan residual exceeds it is Huber-weighted."""
    P = model.coeffs.size
    # overlap rows: n . (corr_i - corr_j), each end moving by -(delta d + delta yaw z x p); each row
    # touches 16 unknowns: A is a sparse matrix (16 entries a row) and A^T A a sparse product
    # with a plan basis the overlap speaks for the height only: the colour-lifted paint edges
    # pulled the plan off (synthetic walk, seeds 1-3), the control points carry it
    m = n * [0.0, 0.0, 1.0] if plan_basis else n
    ci, vi, _ = _rows_for(model, t[i], m, np.einsum("ij,ij->i", m, _z_cross(p[i])))
    cj, vj, _ = _rows_for(model, t[j], m, np.einsum("ij,ij->i", m, _z_cross(p[j])))
    cols = np.concatenate([ci, cj], axis=1)
    vals = np.concatenate([vi, -vj], axis=1) * w[:, None]
    normal, rhs = sparse_normal_equations(cols, vals, -w * r, P)
    # control rows, one per direction of the corner's error frame (along, across, up: whitened)
    control_rows = []
    for k in range(len(corners)):
        Ak = np.zeros((3, P))
        bk = np.zeros(3)
        for axis in range(3):
            e = whiten[k, axis][None, :]
            # the plan of a corner averages the passes that saw it; its height is the one pass's
            if axis < 2 and plan_t is not None:
                times, weights = plan_t[k][plan_w[k] > 0], plan_w[k][plan_w[k] > 0]
            else:
                times, weights = corner_t[k:k + 1], np.ones(1)
            predicted = 0.0
            for tk, wk in zip(times, weights):
                pc = model.correct(corners[k:k + 1], np.array([tk]))
                c, v, _ = _rows_for(model, np.array([tk]), e, _z_cross(pc) @ e[0])
                np.add.at(Ak[axis], c[0], wk * v[0])
                predicted += wk * float(pc[0] @ e[0])
            bk[axis] = -(predicted - float(targets[k] @ e[0]))
        if control_k > 0:
            # Huber IRLS at the current solution (residual = -bk): a corner blurred by passes that
            # disagree, or on worn paint, pulls with a bounded force
            Ak, bk = _huber_rows(Ak, bk, control_k)
        control_rows.append((Ak, bk))
        normal += Ak.T @ Ak
        rhs += Ak.T @ bk
    R = _regulariser(len(model.coeffs), smoothness, lever, prior_xy, prior_yaw)
    normal += R
    rhs -= R @ model.coeffs.ravel()
    return DriftEvidence(normal, rhs, control_rows)


def _huber_rows(Ak: np.ndarray, bk: np.ndarray, k: float):
    """A control point's whitened rows scaled by the square root of its Huber weight (plan residual)."""
    r = float(np.hypot(bk[0], bk[1]))
    if r <= k:
        return Ak, bk
    w = np.sqrt(k / r)
    return Ak * w, bk * w


def _regulariser(K: int, smoothness, lever, prior_xy, prior_yaw) -> np.ndarray:
    """R^T R of the smoothness rows (second and, weakly, first differences of each component) and
    of the priors about the rigid fit (plan and heading drift small, height free within 1 m);
    ``prior_xy`` and ``prior_yaw`` are one value or one per knot."""
    smooth_z, smooth_xy = smoothness
    scale = np.array([1.0, 1.0, 1.0, lever])
    px, py = np.broadcast_to(prior_xy, (K,)), np.broadcast_to(prior_yaw, (K,))  # per knot or one for all
    out = np.diag((np.column_stack([1 / px, 1 / px, np.ones(K), 1 / py]).ravel()) ** 2)
    for order, factor in ((2, 1.0), (1, 20.0)):
        if K <= order:
            continue
        D = np.eye(K)
        for _ in range(order):
            D = D[1:] - D[:-1]
        DtD = D.T @ D
        for comp in range(4):
            sigma = factor * (smooth_z if comp == 2 else smooth_xy)
            out[comp::4, comp::4] += DtD * (scale[comp] / sigma) ** 2
    return out


def _add_anchor(evidence, model, p, t, anchor, anchor_normals, tree, cut, sigma, loss: str = "huber",
                huber_k: float = 1.345) -> None:
    """Add point-to-plane rows of scan points onto the nearest (plan, within 0.5 m) national
    ground point: n_a . (corrected p - a) = 0, robustly weighted (:func:`robust_weights`; Tukey's
    with the step's cut-off, at least 3 ``sigma``)."""
    dist, j = tree.query(p[:, :2], distance_upper_bound=0.5, workers=-1)
    i = np.flatnonzero(np.isfinite(dist))
    if len(i) == 0:
        return
    j = j[i]
    n = anchor_normals[j]
    r = np.einsum("ij,ij->i", n, p[i] - anchor[j])
    w = robust_weights(r, loss, max(cut, 3 * sigma), huber_k, sigma) / sigma / np.sqrt(max(len(i) / 2000.0, 1.0))
    cols, vals, _ = _rows_for(model, t[i], n, np.einsum("ij,ij->i", n, _z_cross(p[i])))
    normal, rhs = sparse_normal_equations(cols, vals * w[:, None], -w * r, model.coeffs.size)
    evidence.normal += normal
    evidence.rhs += rhs


def sparse_normal_equations(cols: np.ndarray, vals: np.ndarray, b: np.ndarray, P: int):
    """(A^T A (P, P) dense, A^T b (P,)) of rows with few unknowns each.

    Row r of A holds ``vals[r]`` at columns ``cols[r]`` (repeats add up); ``b`` (R,) is the right-hand side.
    A sparse product: the former bincount over every (column, column) pair of every row was the
    largest cost of a Gauss-Newton step (16 x 16 products a row, scattered).

    Parameters
    ----------
    cols : (R, k) array of int
        The unknowns each row touches.
    vals : (R, k) array
        The row's coefficients at those columns.
    b : (R,) array
        Right-hand side.
    P : int
        Number of unknowns.

    Returns
    -------
    tuple of arrays
        A^T A (P, P), dense, and A^T b (P,).
    """
    from scipy.sparse import csr_matrix

    R, W = cols.shape
    A = csr_matrix((vals.ravel(), cols.ravel(), np.arange(0, R * W + 1, W)), shape=(R, P))
    At = A.T.tocsr()
    return np.asarray((At @ A).todense(), dtype=np.float64), At @ np.asarray(b, dtype=np.float64)
