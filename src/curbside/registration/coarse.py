"""Correspondence-free coarse matching of marking corners (local frame) to GNSS control points.

Which corner each control point lies on is unknown. The phone's frame is gravity aligned, so the
local -> national map is a turn about Z and a translation. Two control points and two corners
whose plan distances agree fix it; RANSAC draws control-point pairs (seeded), tries every corner
pair of the same length (within the drift tolerance), and keeps the hypothesis that puts most
control points on a corner. The consensus is refitted on its inliers. Pairs are one-to-one and
optimal (:func:`_assign`), and :func:`refine_assignment` settles them together with the rigid fit.

On a repeating pattern (dashes every 12 m, two lines alike) hypotheses elsewhere may put as many
control points on corners. Where the scan's plan footprint is given (:class:`Footprint`), ties
are broken by how many control points the hypothesis puts inside the area the scan saw (they
were measured on markings the phone walked past); only a tie on both is refused as ambiguous.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import DataError
from .icp import apply_transform, rigid_fit

logger = logging.getLogger(__name__)


@dataclass
class Footprint:
    """Plan occupancy of a scan in its local frame: cells of ``cell`` m holding any point, grown by
    one cell (drift and the edge of the view)."""

    origin: np.ndarray
    cell: float
    occupied: np.ndarray

    @classmethod
    def from_points(cls, xy: np.ndarray, cell: float = 0.5) -> "Footprint":
        """The footprint of plan points ``xy``: cells of ``cell`` m holding a point, grown by one cell."""
        xy = np.asarray(xy, dtype=np.float64)[:, :2]
        origin = xy.min(axis=0) - cell
        ij = np.floor((xy - origin) / cell).astype(np.int64)
        grid = np.zeros(tuple(ij.max(axis=0) + 2), dtype=bool)
        grid[ij[:, 0], ij[:, 1]] = True
        grown = grid.copy()
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                grown |= np.roll(np.roll(grid, di, axis=0), dj, axis=1)
        return cls(origin, float(cell), grown)

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """Whether each plan position (K, 2), in the scan's frame, lies in the footprint."""
        ij = np.floor((np.asarray(xy)[:, :2] - self.origin) / self.cell).astype(np.int64)
        ok = np.all((ij >= 0) & (ij < self.occupied.shape), axis=1)
        out = np.zeros(len(ij), dtype=bool)
        out[ok] = self.occupied[ij[ok, 0], ij[ok, 1]]
        return out


def _pull_back(gcp_xy, th, t) -> np.ndarray:
    """Control points (centred national plan) mapped into the scan's frame by hypothesis (th, t)."""
    c, s = np.cos(th), np.sin(th)
    return (gcp_xy - t) @ np.array([[c, -s], [s, c]])


@dataclass
class CoarseMatch:
    """Coarse fit: ``transform`` (4x4 local -> national), ``pairs`` (K,2) rows (control index,
    corner index), plan residuals (m) of the pairs and the hypotheses tried."""

    transform: np.ndarray
    pairs: np.ndarray
    residual_xy: np.ndarray
    hypotheses: int


def _yaw_from_pairs(a0, a1, b0, b1):
    """Turn angle and translation (2D) mapping segment a0->a1 onto b0->b1; vectorised over rows."""
    va, vb = a1 - a0, b1 - b0
    th = np.arctan2(vb[..., 1], vb[..., 0]) - np.arctan2(va[..., 1], va[..., 0])
    c, s = np.cos(th), np.sin(th)
    ma, mb = 0.5 * (a0 + a1), 0.5 * (b0 + b1)
    t = mb - np.stack([c * ma[..., 0] - s * ma[..., 1], s * ma[..., 0] + c * ma[..., 1]], axis=-1)
    return th, t


def _score(th, t, corner_tree, gcp_xy, tol_xy):
    """For each hypothesis: inlier count and summed clipped residual of control points vs nearest corner.

    The control points are pulled back into the scan's frame (a rigid map keeps distances) and
    looked up in a KD-tree of the corners: the dense (hypotheses x control points x corners)
    distance table this replaced was 85 % of the coarse fit (seed 901: 8.3 of 9.5 CPU-s)."""
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    dx = gcp_xy[None, :, 0] - t[:, None, 0]
    dy = gcp_xy[None, :, 1] - t[:, None, 1]
    local = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)
    d, _ = corner_tree.query(local.reshape(-1, 2), distance_upper_bound=tol_xy)
    d = np.minimum(d, tol_xy).reshape(len(th), -1)
    return (d < tol_xy).sum(axis=1), d.sum(axis=1)


def coarse_match(corners, control_xyz, tolerance_xy: float = 0.15, tolerance_z: float = 1.0, iterations: int = 2000,
                 min_baseline: float = 1.0, seed: int = 0, footprint: Footprint | None = None) -> CoarseMatch:
    """RANSAC over control-point pairs and corner pairs of equal plan length.

    Parameters
    ----------
    corners : (M, 3) array
        Marking corners in the local frame.
    control_xyz : (N, 3) array
        Control points in the national CRS.
    tolerance_xy : float
        Plan distance within which a control point counts as lying on a corner, m (covers drift).
    tolerance_z : float
        Height disagreement allowed around the median offset, m (vertical drift reaches 0.4 m).
    iterations : int
        Control-point pairs drawn at most (all pairs when there are fewer).
    min_baseline : float
        Control-point pairs closer than this are not drawn (their turn angle is ill defined), m.
    seed, footprint : int, Footprint or None
        Seed of the draw; the scan's plan footprint, which breaks ties (:func:`_refuse_ambiguous`).

    Returns
    -------
    CoarseMatch
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 3)
    gcp = np.asarray(control_xyz, dtype=np.float64).reshape(-1, 3)
    if len(corners) < 2:
        raise DataError(f"{len(corners)} marking corner(s) found; the coarse fit needs at least 2 (no markings found?)")
    centre = gcp.mean(axis=0)  # work near the origin: national coordinates are 1e5 m
    g = gcp - centre
    dg = np.linalg.norm(g[:, None, :2] - g[None, :, :2], axis=2)
    gi, gj = np.nonzero(np.triu(dg >= min_baseline, 1))
    if len(gi) == 0:
        raise DataError(f"the control points lie within {min_baseline} m of each other; the coarse fit needs a longer baseline")
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(gi))[:iterations]
    cxy = corners[:, :2]
    corner_tree = cKDTree(cxy)
    dc = np.linalg.norm(cxy[:, None] - cxy[None], axis=2)
    ca, cb = np.nonzero(dc > 0)
    dc_pairs = dc[ca, cb]
    sort = np.argsort(dc_pairs)
    ca, cb, dc_pairs = ca[sort], cb[sort], dc_pairs[sort]
    best = (-1, np.inf, None)
    contenders = []  # (inliers, cost, angle, shift) of each GCP pair's best hypothesis
    tried = 0
    for k in order:
        i, j = gi[k], gj[k]
        lo, hi = np.searchsorted(dc_pairs, [dg[i, j] - tolerance_xy, dg[i, j] + tolerance_xy])
        if hi <= lo:
            continue
        a, b = ca[lo:hi], cb[lo:hi]
        th, t = _yaw_from_pairs(cxy[a], cxy[b], g[i, :2][None], g[j, :2][None])
        n_in, cost = _score(th, t, corner_tree, g[:, :2], tolerance_xy)
        tried += len(a)
        m = int(np.lexsort((cost, -n_in))[0])
        if n_in[m] > best[0] or (n_in[m] == best[0] and cost[m] < best[1]):
            best = (int(n_in[m]), float(cost[m]), (th[m], t[m]))
        top = n_in >= max(best[0], 2)
        contenders += [(int(n_in[q]), float(cost[q]), th[q], t[q]) for q in np.flatnonzero(top)]
        if best[0] == len(g) and len(contenders) > 50:
            break
    if best[2] is None or best[0] < 2:
        raise DataError(_no_match_message(len(gcp), len(gi), len(corners), tolerance_xy))
    th, t = best[2]
    th, t = _refuse_ambiguous(best, contenders, g[:, :2], tolerance_xy, len(g), footprint)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    T[:2, 3] = t
    pairs = _assign(apply_transform(T, corners), g, tolerance_xy, tolerance_z)
    if len(pairs) >= 2:
        T = rigid_fit(corners[pairs[:, 1]], g[pairs[:, 0]], yaw_only=True)
        pairs = _assign(apply_transform(T, corners), g, tolerance_xy, tolerance_z)
    T[:3, 3] += centre
    moved = apply_transform(T, corners)
    res = np.linalg.norm(moved[pairs[:, 1], :2] - gcp[pairs[:, 0], :2], axis=1) if len(pairs) else np.zeros(0)
    logger.info("coarse fit: %d of %d control points on a corner (%d hypotheses)", len(pairs), len(gcp), tried)
    return CoarseMatch(T, pairs, res, tried)


def _no_match_message(n_gcp: int, n_pairs: int, n_corners: int, tol: float) -> str:
    """Why the coarse fit found nothing, with what to check: a correspondence-free match needs two
    control points (at least ``min_baseline`` apart) on two corners the markings stage accepted."""
    return (f"none of the {n_pairs} pairs of the {n_gcp} control points matches a pair of the {n_corners} marking "
            f"corners found (plan distance within {tol} m): the control points lie on markings the markings stage did "
            "not accept (worn or faint paint), or are in another CRS or on another site; check with `curbside "
            "markings SCAN OUT.geojson` that the markings under at least 3 control points, two of them 1 m or more "
            "apart, are accepted, or give their CRS with --crs")


def _assign(moved, gcp, tol_xy, tol_z) -> np.ndarray:
    """One-to-one (plan) control point <-> corner pairs within ``tol_xy``; Z within ``tol_z`` of the
    median offset (set by the inliers: the coarse Z offset is free).

    The pairs minimise the summed plan distance clipped at ``tol_xy`` (an optimal assignment,
    scipy's ``linear_sum_assignment``): where the fit is a few centimetres off across a 0.15 m
    dash, mutual nearest neighbours hand two of its corners' control points the neighbouring
    corners and leave the other two unpaired; the optimum keeps the four on their own."""
    from scipy.optimize import linear_sum_assignment

    if len(moved) == 0 or len(gcp) == 0:
        return np.zeros((0, 2), int)
    d = np.linalg.norm(gcp[:, None, :2] - moved[None, :, :2], axis=2)
    gi, ci = linear_sum_assignment(np.minimum(d, tol_xy))
    ok = d[gi, ci] < tol_xy
    pairs = np.column_stack([gi[ok], ci[ok]])
    if len(pairs):
        dz = gcp[pairs[:, 0], 2] - moved[pairs[:, 1], 2]
        pairs = pairs[np.abs(dz - np.median(dz)) < tol_z]
    return pairs.astype(int)


def _refuse_ambiguous(best, contenders, gcp_xy, tol, n_gcp, footprint=None):
    """The hypothesis (th, t) to keep; raise when another puts as many control points on corners
    somewhere else (a repeating marking pattern matched by too few points) and, where a
    ``footprint`` is given, as many inside the scanned area."""
    n_best, cost_best, (th, t) = best
    top = [(cost, th2, t2) for n_in, cost, th2, t2 in contenders if n_in >= n_best] or [(cost_best, th, t)]
    inside = ([int(footprint.inside(_pull_back(gcp_xy, th2, t2)).sum()) for _, th2, t2 in top] if footprint is not None
              else [0] * len(top))
    if footprint is not None:
        # most control points inside the footprint, then the smallest clipped residual
        k = min(range(len(top)), key=lambda q: (-inside[q], top[q][0]))
        th, t = top[k][1], top[k][2]
    most = max(inside)
    local_keep = _pull_back(gcp_xy, th, t)
    for q, (_, th2, t2) in enumerate(top):
        if inside[q] < most:
            continue
        if np.abs(_pull_back(gcp_xy, th2, t2) - local_keep).max() > 4 * tol:
            where = f" and {most} inside the scanned area" if footprint is not None else ""
            raise DataError(f"the {n_gcp} control points fit the marking corners in more than one place ({n_best} on "
                            f"corners{where} either way): the pattern repeats; give more control points, spread over "
                            "the site, so registration can tell the places apart")
    return th, t


def refine_assignment(corners, control_xyz, starts, tolerance_xy: float, tolerance_z: float, iterations: int = 20):
    """Alternate mutual-nearest assignment and a rigid (yaw + shift) fit to a fixed point.

    A single assignment under a coarse (or corner-to-point ICP) transform a few centimetres off
    gives a control point the neighbouring corner of its dash (0.15 m away), and the corner it
    lies on then goes to nobody; the biased fit stays biased. Each start (4x4, local -> national)
    is iterated until the pairs no longer change; the fixed point with most pairs, then the
    smallest plan RMS, is kept.

    Parameters
    ----------
    corners, control_xyz : (M, 3), (K, 3) arrays
        As in :func:`coarse_match` (local corners, national control points).
    starts : iterable of (4, 4) arrays
        Initial local -> national transforms, each iterated on its own.
    tolerance_xy, tolerance_z : float
        Largest plan and height distance (m) at which a corner and a control point pair up.
    iterations : int, optional
        Most assignment + fit rounds per start.

    Returns
    -------
    (4x4 transform, pairs (K, 2) rows (control index, corner index), plan RMS of the pairs (m))
        Raises DataError where no start keeps 2 pairs.
    """
    corners = np.asarray(corners, dtype=np.float64)
    gcp = np.asarray(control_xyz, dtype=np.float64)
    centre = gcp.mean(axis=0)
    best = None
    for T in starts:
        pairs = np.zeros((0, 2), int)
        for _ in range(iterations):
            new = _assign(apply_transform(T, corners) - centre, gcp - centre, tolerance_xy, tolerance_z)
            if len(new) < 2:
                break
            T = rigid_fit(corners[new[:, 1]], gcp[new[:, 0]], yaw_only=True)
            if np.array_equal(new, pairs):
                break
            pairs = new
        if len(pairs) < 2:
            continue
        e = apply_transform(T, corners[pairs[:, 1]])[:, :2] - gcp[pairs[:, 0], :2]
        rms = float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))
        if best is None or (len(pairs), -rms) > (len(best[1]), -best[2]):
            best = (T, pairs, rms)
    if best is None:
        raise DataError("fewer than 2 control points lie on a marking corner after the coarse fit: registration needs "
                        "at least 3 usable control points")
    return best
