"""The plan drift's smoothness chosen per scan, by leave-one-time-out on the scan's own control points.

A fixed ``smoothness_xy`` was tuned on three simulated walks (seeds 1, 2, 21) and gained much less
on walks it had not seen (41 % against 17 %): how stiff the plan drift must be depends on how many
control points a walk has, at how many distinct times, and how much plan evidence its overlap
holds. Each scan's control points tell that without any truth: the fit is re-solved without all
the control points seen at one time (those of one pass; a dash's corners share their time and
would vouch for each other), and the plan error at the left-out points is scored, for each
candidate smoothness. The candidate with the smallest error wins.

The re-solves reuse the final Gauss-Newton system (overlap pairs and robust weights of the last
step, linearised at the fit): only the regulariser changes, so every candidate and every left-out
group costs one dense solve, no new pairing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SmoothnessChoice:
    """The candidates tried (m), their leave-one-time-out plan RMS (m) and the one chosen."""

    candidates: tuple
    scores: tuple
    chosen: float
    groups: int

    def to_json(self) -> dict:
        """JSON-ready: candidates, scores, chosen value and how many time groups were left out."""
        return {"candidates_m": list(self.candidates), "loo_time_plan_rms_m": list(self.scores),
                "chosen_m": self.chosen, "time_groups": self.groups}


def time_groups(corner_t: np.ndarray, gap: float) -> list[np.ndarray]:
    """Indices of the control points split where their times lie more than ``gap`` s apart."""
    t = np.asarray(corner_t, dtype=np.float64)
    order = np.argsort(t, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(t[order]) > gap) + 1)


def data_system(evidence, regulariser: np.ndarray, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The final step's normal equations without their regulariser: (A^T A, A^T b) of the data rows."""
    c = coeffs.ravel()
    return evidence.normal - regulariser, evidence.rhs + regulariser @ c


def group_plan_errors(normal: np.ndarray, rhs: np.ndarray, control_rows: list, whiten: np.ndarray,
                      groups: list[np.ndarray]) -> np.ndarray:
    """Plan error (m) of every control point predicted by a re-solve without its time group.

    Parameters
    ----------
    normal, rhs : (P, P), (P,) arrays
        The regularised normal equations of the full fit (an increment about its solution).
    control_rows : list of ((3, P), (3,)) arrays
        Each control point's whitened rows A_k and right-hand side b_k (residual = A_k x - b_k).
    whiten : (K, 3, 3) array
        Each control point's whitening matrix (:func:`curbside.registration.drift.corner_frames`).
    groups : list of arrays of int
        The control points left out together.

    Returns
    -------
    (K,) array
        Plan error norms, m.
    """
    out = np.full(len(control_rows), np.nan)
    for g in groups:
        N, r = normal.copy(), rhs.copy()
        for k in g:
            Ak, bk = control_rows[k]
            N -= Ak.T @ Ak
            r -= Ak.T @ bk
        x = np.linalg.solve(N, r)
        for k in g:
            Ak, bk = control_rows[k]
            metres = np.linalg.solve(whiten[k], Ak @ x - bk)
            out[k] = float(np.hypot(metres[0], metres[1]))
    return out


def choose_smoothness_xy(evidence, coeffs: np.ndarray, whiten: np.ndarray, corner_t: np.ndarray, gap: float,
                         candidates, regulariser) -> SmoothnessChoice | None:
    """The plan smoothness among ``candidates`` whose leave-one-time-out plan RMS is smallest.

    Parameters
    ----------
    evidence : DriftEvidence
        The final system of the fit (normal, rhs and control rows, its regulariser included).
    coeffs : (K, 4) array
        The fitted drift coefficients (the linearisation point).
    whiten : (K, 3, 3) array
        The control points' whitening matrices.
    corner_t : (K,) array
        Times of the control points' corners, s.
    gap : float
        Control points further apart in time than this fall in different groups, s.
    candidates : sequence of float
        Plan smoothness values to try, m; the first is the one ``evidence`` was built with.
    regulariser : callable
        ``regulariser(smoothness_xy)`` -> R^T R (P, P) of the smoothness rows and priors.

    Returns
    -------
    SmoothnessChoice or None
        None where fewer than three time groups hold control points (a left-out group then leaves
        too little to predict it from).
    """
    groups = time_groups(corner_t, gap)
    if len(groups) < 3 or evidence.plan is not None:
        return None
    normal_d, rhs_d = data_system(evidence, regulariser(candidates[0]), coeffs)
    c = coeffs.ravel()
    scores = []
    for s in candidates:
        R = regulariser(s)
        err = group_plan_errors(normal_d + R, rhs_d - R @ c, evidence.control_rows, whiten, groups)
        scores.append(float(np.sqrt(np.mean(err ** 2))))
    best = int(np.argmin(scores))
    return SmoothnessChoice(tuple(float(s) for s in candidates), tuple(scores), float(candidates[best]), len(groups))
