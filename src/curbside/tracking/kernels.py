"""numba kernels of the filters' hot loops (UKF prediction, the Kalman update), one track per
loop pass over small dense matrices: numpy's batched calls cost more in call overhead than in
arithmetic at 13 x 13. The numpy versions in :mod:`curbside.tracking.filters` define the same
maths (tests check that both agree). Compiled on first call, cached on disk; this module is
imported only when a filter first runs, so ``import curbside.tracking`` stays light.
"""
from __future__ import annotations

import numba
import numpy as np

njit = numba.njit(cache=True)


@njit
def wrap1(a):  # pragma: no cover - compiled
    """One angle wrapped to [-pi, pi)."""
    # branches first: the angles here are rarely more than one turn off, and fmod is slow
    if -np.pi <= a < np.pi:
        return a
    if np.pi <= a < 3 * np.pi:
        return a - 2 * np.pi
    if -3 * np.pi <= a < -np.pi:
        return a + 2 * np.pi
    return (a + np.pi) % (2 * np.pi) - np.pi


@njit
def cholesky_lower(A, L, floor):  # pragma: no cover - compiled
    """Write the lower Cholesky factor of ``A`` into ``L``, each pivot raised to at least ``floor``."""
    # Cholesky with a floor on the pivots: a covariance that rounding made indefinite is repaired
    d = A.shape[0]
    for i in range(d):
        for j in range(d):
            L[i, j] = 0.0
    for j in range(d):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s < floor:
            s = floor
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, d):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]


@njit
def model(s, out, dt, v0, fade):  # pragma: no cover - compiled
    """:func:`curbside.tracking.filters.ca_turn_model` for one 13-D state ``s``, written into ``out``.

    Parameters
    ----------
    s : np.ndarray
        The state (13,).
    out : np.ndarray
        (13,) array that receives the state ``dt`` later.
    dt : float
        Time step, s.
    v0 : float
        The turn-rate regulariser (FilterParams.turn_speed), m/s.
    fade : float
        The factor the acceleration keeps over the step.

    Returns
    -------
    None
        The result is in ``out``.
    """
    # filters.ca_turn_model for one state
    for i in range(13):
        out[i] = s[i]
    for a in range(3):
        out[a] = s[a] + s[7 + a] * dt + 0.5 * s[10 + a] * dt * dt
        out[7 + a] = s[7 + a] + s[10 + a] * dt
    vx, vy, ax, ay = s[7], s[8], s[10], s[11]
    omega = (vx * ay - vy * ax) / (vx * vx + vy * vy + v0 * v0)
    c, sn = np.cos(omega * dt), np.sin(omega * dt)
    out[10] = fade * (c * ax - sn * ay)
    out[11] = fade * (sn * ax + c * ay)
    out[12] *= fade
    out[3] = wrap1(s[3])


@njit
def sinc1(phi):  # pragma: no cover - compiled
    """sin(phi) / phi, 1 at 0."""
    if abs(phi) < 1e-8:
        return 1.0 - phi * phi / 6
    return np.sin(phi) / phi


@njit
def model_ctra(s, out, dt, fade):  # pragma: no cover - compiled
    """:func:`curbside.tracking.filters.ctra_model` for one 11-D state ``s``, written into ``out``
    (the path integrals as :func:`curbside.tracking.filters.ctra_path`).

    Parameters
    ----------
    s : np.ndarray
        The state (11,): x y z theta l w h v omega a vz.
    out : np.ndarray
        (11,) array that receives the state ``dt`` later.
    dt : float
        Time step, s.
    fade : float
        The factor the acceleration keeps over the step.

    Returns
    -------
    None
        The result is in ``out``.
    """
    for i in range(11):
        out[i] = s[i]
    theta, v, omega, a = s[3], s[7], s[8], s[9]
    phi = omega * dt
    half = sinc1(0.5 * phi)
    s1 = sinc1(phi)
    c1 = np.sin(0.5 * phi) * half
    s2 = s1 - 0.5 * half * half
    if abs(phi) < 1e-2:
        c2 = -phi / 6 + phi**3 / 120 - phi**5 / 5040 + c1
    else:
        c2 = (np.sin(phi) - phi) / (phi * phi) + c1
    along = v * dt * s1 + a * dt * dt * s2
    across = v * dt * c1 + a * dt * dt * c2
    c, sn = np.cos(theta), np.sin(theta)
    out[0] = s[0] + c * along - sn * across
    out[1] = s[1] + sn * along + c * across
    out[2] = s[2] + s[10] * dt
    out[3] = wrap1(theta + phi)
    out[7] = v + a * dt
    out[9] = a * fade


@njit
def heading_mean(Y, wm):  # pragma: no cover - compiled
    """The weighted mean heading (column 3) of the sigma points ``Y`` with weights ``wm``: the circular
    mean where they spread wide, else the mean of their offsets from the centre point (equal to the
    circular mean to O(spread^3), and cheaper)."""
    m = Y.shape[0]
    wide = False
    for k in range(m):
        if abs(wrap1(Y[k, 3] - Y[0, 3])) > 0.5:
            wide = True
    if wide:
        sn = 0.0
        cs = 0.0
        for k in range(m):
            sn += wm[k] * np.sin(Y[k, 3])
            cs += wm[k] * np.cos(Y[k, 3])
        return np.arctan2(sn, cs)
    off = 0.0
    for k in range(m):
        off += wm[k] * wrap1(Y[k, 3] - Y[0, 3])
    return wrap1(Y[0, 3] + off)


@njit
def ukf_predict(x, P, Q, wm, wc, scale, dt, v0, fade, ctra):  # pragma: no cover - compiled
    """Unscented prediction of every track ``dt`` s ahead through :func:`model`.

    Sigma points from a floored Cholesky factor of ``scale * P``; the heading's mean is the circular
    mean where the sigma points spread wide, else the mean of their offsets from the centre point.
    The model is :func:`model` (13-D) or, with ``ctra``, :func:`model_ctra` (11-D).

    Parameters
    ----------
    x : np.ndarray
        (n, d) states.
    P : np.ndarray
        (n, d, d) covariances.
    Q : np.ndarray
        (d, d) process noise for the step.
    wm, wc : np.ndarray
        (2 d + 1,) weights of the sigma points for the mean and for the covariance.
    scale : float
        The sigma points' spread: they sit at the columns of the square root of ``scale * P``.
    dt, v0, fade
        As in :func:`model`.
    ctra : bool
        The 11-D CTRA model instead of the 13-D one.

    Returns
    -------
    tuple of np.ndarray
        The predicted states (n, d) and covariances (n, d, d).
    """
    n, d = x.shape
    m = 2 * d + 1
    xo = np.empty_like(x)
    Po = np.empty_like(P)
    A = np.empty((d, d))
    L = np.empty((d, d))
    sig = np.empty((m, d))
    Y = np.empty((m, d))
    for t in range(n):
        for i in range(d):
            for j in range(d):
                A[i, j] = 0.5 * scale * (P[t, i, j] + P[t, j, i])
        cholesky_lower(A, L, 1e-12)
        for i in range(d):
            sig[0, i] = x[t, i]
        for k in range(d):
            for i in range(d):
                sig[1 + k, i] = x[t, i] + L[i, k]
                sig[1 + d + k, i] = x[t, i] - L[i, k]
        for k in range(m):
            sig[k, 3] = wrap1(sig[k, 3])
            if ctra:
                model_ctra(sig[k], Y[k], dt, fade)
            else:
                model(sig[k], Y[k], dt, v0, fade)
        for i in range(d):
            xo[t, i] = 0.0
        for k in range(m):
            for i in range(d):
                xo[t, i] += wm[k] * Y[k, i]
        xo[t, 3] = heading_mean(Y, wm)
        for k in range(m):
            for i in range(d):
                Y[k, i] -= xo[t, i]
            Y[k, 3] = wrap1(Y[k, 3])
        for i in range(d):
            for j in range(i, d):
                s = Q[i, j]
                for k in range(m):
                    s += wc[k] * Y[k, i] * Y[k, j]
                Po[t, i, j] = s
                Po[t, j, i] = s
    return xo, Po


@njit
def kalman_gain(Pt, Ls, K):  # pragma: no cover - compiled
    """Write the gain ``K = P H^T S^-1`` (H = [I 0]) of one track into ``K`` (d, q), from its covariance
    ``Pt`` (d, d) and the lower Cholesky factor ``Ls`` (q, q) of S: S K^T = H P solved row by row."""
    d, q = K.shape
    b = np.empty(q)
    for r in range(d):
        for i in range(q):
            s = Pt[r, i]
            for k in range(i):
                s -= Ls[i, k] * b[k]
            b[i] = s / Ls[i, i]
        for i in range(q - 1, -1, -1):
            s = b[i]
            for k in range(i + 1, q):
                s -= Ls[k, i] * b[k]
            b[i] = s / Ls[i, i]
        for i in range(q):
            K[r, i] = b[i]


@njit
def kalman_update(x, P, z, R):  # pragma: no cover - compiled
    """Kalman update of every track with its measured box, in place; measurement model H = [I 0].

    The heading innovation is wrapped and flipped by pi where the box points backwards; the gain
    comes from a Cholesky solve and the covariance is updated in Joseph form.

    Parameters
    ----------
    x : np.ndarray
        (n, d) states, updated in place.
    P : np.ndarray
        (n, d, d) covariances, updated in place.
    z : np.ndarray
        (n, q) measured boxes, one per track (q = 7).
    R : np.ndarray
        (q, q) measurement noise.

    Returns
    -------
    tuple of np.ndarray
        ``x`` and ``P``, updated.
    """
    # linear measurement H = [I_7 0]; Joseph form; heading innovation wrapped, flipped by pi if backwards
    n, d = x.shape
    q = z.shape[1]
    S = np.empty((q, q))
    Ls = np.empty((q, q))
    K = np.empty((d, q))
    A = np.empty((d, d))
    T = np.empty((d, d))
    y = np.empty(q)
    for t in range(n):
        for i in range(q):
            y[i] = z[t, i] - x[t, i]
        y[3] = wrap1(y[3])
        if abs(y[3]) > np.pi / 2:
            y[3] = wrap1(y[3] + np.pi)
        for i in range(q):
            for j in range(q):
                S[i, j] = P[t, i, j] + R[i, j]
        cholesky_lower(S, Ls, 1e-15)
        kalman_gain(P[t], Ls, K)
        for i in range(d):
            s = 0.0
            for k in range(q):
                s += K[i, k] * y[k]
            x[t, i] += s
        x[t, 3] = wrap1(x[t, 3])
        # Joseph form with H = [I 0]: A = I - K H, P' = A P A^T + K R K^T, written out so that only
        # the first q columns of A differ from I
        for i in range(d):  # T = A P = P - K P[:q, :]
            for j in range(d):
                s = P[t, i, j]
                for k in range(q):
                    s -= K[i, k] * P[t, k, j]
                T[i, j] = s
        for i in range(d):  # KR = K R
            for a in range(q):
                s = 0.0
                for b2 in range(q):
                    s += K[i, b2] * R[b2, a]
                A[i, a] = s
        for i in range(d):  # P' = T A^T + K R K^T = T - T[:, :q] K^T + (K R) K^T
            for j in range(i, d):
                s = T[i, j]
                for k in range(q):
                    s += (A[i, k] - T[i, k]) * K[j, k]
                P[t, i, j] = s
                P[t, j, i] = s
    return x, P


def kernel(name: str):
    """The compiled kernel ``name`` (ukf_predict, kalman_update)."""
    return {"ukf_predict": ukf_predict, "kalman_update": kalman_update}[name]
