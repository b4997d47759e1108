"""Leave-one-time-out choice of the plan smoothness and Huber-weighted control points: the re-solve
without a time group equals a least-squares fit made without its rows, groups follow the times, the
choice is the candidate with the smallest score, and a Huber weight bounds an outlier's pull."""
import numpy as np
import pytest

from curbside.errors import ParameterError
from curbside.registration import RegistrationParams
from curbside.registration.drift import DriftEvidence, _huber_rows
from curbside.registration.smoothing import choose_smoothness_xy, data_system, group_plan_errors, time_groups


def test_time_groups_split_where_the_times_lie_apart():
    groups = time_groups(np.array([30.0, 112.0, 30.2, 111.0, 145.0, 31.0]), gap=5.0)
    assert [sorted(g.tolist()) for g in groups] == [[0, 2, 5], [1, 3], [4]]


def _problem(rng, P=6, K=5):
    """A small linear least-squares problem: data rows D, control rows (A_k, b_k) per point."""
    D = rng.normal(size=(20, P))
    d = rng.normal(size=20)
    rows = [(rng.normal(size=(3, P)), rng.normal(size=3)) for _ in range(K)]
    return D, d, rows


def test_group_re_solve_equals_a_fit_without_the_group():
    rng = np.random.default_rng(0)
    D, d, rows = _problem(rng)
    R = np.eye(D.shape[1]) * 0.5
    normal = D.T @ D + R + sum(A.T @ A for A, _ in rows)
    rhs = D.T @ d + sum(A.T @ b for A, b in rows)
    whiten = np.tile(np.eye(3) / 0.02, (len(rows), 1, 1))
    groups = [np.array([0, 3]), np.array([1]), np.array([2, 4])]
    got = group_plan_errors(normal, rhs, rows, whiten, groups)
    for g in groups:
        keep = [k for k in range(len(rows)) if k not in g]
        M = np.vstack([D] + [rows[k][0] for k in keep] + [np.sqrt(0.5) * np.eye(D.shape[1])])
        v = np.concatenate([d] + [rows[k][1] for k in keep] + [np.zeros(D.shape[1])])
        x = np.linalg.lstsq(M, v, rcond=None)[0]
        for k in g:
            r = (rows[k][0] @ x - rows[k][1]) * 0.02        # whitened -> metres
            assert got[k] == pytest.approx(np.hypot(r[0], r[1]), rel=1e-9)


def test_choice_is_the_candidate_with_the_smallest_score_and_needs_three_groups():
    rng = np.random.default_rng(1)
    D, d, rows = _problem(rng, P=8, K=6)
    P = D.shape[1]
    coeffs = rng.normal(size=(P // 4, 4)) * 0.01

    def regulariser(s):
        return np.eye(P) / s ** 2

    def evidence_for(s):
        normal = D.T @ D + sum(A.T @ A for A, _ in rows) + regulariser(s)
        rhs = D.T @ d + sum(A.T @ b for A, b in rows) - regulariser(s) @ coeffs.ravel()
        return DriftEvidence(normal, rhs, rows)

    whiten = np.tile(np.eye(3) / 0.02, (len(rows), 1, 1))
    times = np.array([0.0, 1.0, 40.0, 41.0, 90.0, 91.0])
    candidates = (0.5, 0.05, 5.0)
    choice = choose_smoothness_xy(evidence_for(0.5), coeffs, whiten, times, 5.0, candidates, regulariser)
    assert choice.groups == 3 and choice.candidates == candidates
    assert choice.chosen == candidates[int(np.argmin(choice.scores))]
    # the score of a candidate does not depend on the smoothness the evidence was built with
    normal_d, rhs_d = data_system(evidence_for(5.0), regulariser(5.0), coeffs)
    R = regulariser(0.05)
    direct = group_plan_errors(normal_d + R, rhs_d - R @ coeffs.ravel(), rows, whiten, time_groups(times, 5.0))
    assert np.sqrt(np.mean(direct ** 2)) == pytest.approx(choice.scores[1], rel=1e-9)
    assert choose_smoothness_xy(evidence_for(0.5), coeffs, whiten, np.array([0.0, 1, 2, 3, 40, 41]), 5.0,
                                candidates, regulariser) is None


def test_huber_rows_bound_an_outlier_and_leave_an_inlier():
    A, b = np.ones((3, 4)), np.array([0.5, 0.5, 0.1])
    assert _huber_rows(A, b, 2.0)[1] is b
    A2, b2 = _huber_rows(A, np.array([6.0, 8.0, 1.0]), 2.0)       # plan residual 10 sigma
    w = 2.0 / 10.0
    assert np.allclose(A2, A * np.sqrt(w)) and np.allclose(b2, np.array([6.0, 8.0, 1.0]) * np.sqrt(w))
    # its pull (A^T b) grows like sqrt(k r): 5x the residual, not 25x the normal-equation weight
    assert float(np.hypot(*b2[:2])) == pytest.approx(np.sqrt(2.0 * 10.0))


def test_smoothness_choices_parse_and_bad_values_are_refused():
    assert RegistrationParams(smoothness_xy_choices="0.0001, 0.001").smoothness_xy_values() == (1e-4, 1e-3)
    assert RegistrationParams(smoothness_xy_choices="").smoothness_xy_values() == ()
    for bad in ("a", "0", "-1e-4", "0.001,x"):
        with pytest.raises(ParameterError, match="smoothness_xy_choices"):
            RegistrationParams(smoothness_xy_choices=bad)
