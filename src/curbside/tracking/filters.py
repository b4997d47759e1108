"""Batched Kalman filters for box tracking: a linear constant-velocity KF (AB3DMOT's model), an
EKF and an unscented KF with the seed paper's 13-D constant-acceleration state.

Every filter works on all tracks at once: states ``x`` of shape (n, d) and covariances ``P`` of
shape (n, d, d), as plain numpy arrays, not one Python object per track. The state starts with the
measured box, in the tracker's frame (z up, right-handed; :mod:`curbside.tracking.iou`):

    13-D (UKF, EKF; seed paper 003):  x y z theta l w h  vx vy vz  ax ay az
    10-D (KF; AB3DMOT, Weng et al. 2020): x y z theta l w h  vx vy vz

Motion model of the 13-D filters: the seed paper's constant acceleration for the position,
``p(n) = p(n-1) + v dt + a dt^2 / 2``, ``v(n) = v(n-1) + a dt``, with the ground-plane acceleration
turning with the velocity at the turn rate it implies, ``omega = (vx ay - vy ax) / (|v|^2 + v0^2)``
(a turn at constant speed keeps its centripetal acceleration pointing at the centre, and a speed
change keeps its acceleration along the path). That rotation is the nonlinear part that the EKF
linearises and the UKF carries through its sigma points (van der Merwe's scaled set). With
``accel_time`` > 0 the acceleration also fades by ``exp(-dt / accel_time)`` per step (Singer 1970;
the process noise stays the white-jerk one), so a track that coasts for seconds is extrapolated at
its last velocity rather than with an acceleration held for ever. With ``motion="ctra"`` the UKF and EKF use instead the constant turn rate and acceleration model
of vehicle tracking (Schubert, Richter and Wanielik 2008), in which the box heading drives the
velocity, on an 11-D state

    11-D (UKF, EKF, ``motion="ctra"``): x y z theta l w h  v omega a  vz

(speed ``v`` along the heading, turn rate ``omega``, acceleration ``a`` along the path): the position
moves by the exact integral of ``(v + a t) (cos, sin)(theta + omega t)`` over the step, the heading by
``omega dt``. Its sines and cosines of the uncertain heading and turn are where sigma points and a
Jacobian differ. The KF keeps its linear constant-velocity model in either case. Headings are
wrapped to [-pi, pi) everywhere; covariances are symmetrised after every step, updated in Joseph
form, and repaired to positive definite if rounding ever breaks that.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import params as _params

THETA = 3
N_MEAS = 7
STATE_13 = ("x", "y", "z", "theta", "l", "w", "h", "vx", "vy", "vz", "ax", "ay", "az")
STATE_10 = STATE_13[:10]
STATE_CTRA = ("x", "y", "z", "theta", "l", "w", "h", "v", "omega", "a", "vz")
MOTIONS = ("ca", "ctra")


def wrap(angle):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class FilterParams:
    """Noise of the box filters (measurement, process, initial uncertainty) and the UKF's sigma-point spread."""

    sigma_position: float = field(default=0.2, metadata={"help": "measurement noise of the ground-plane centre, m", "range": (0, 10.0)})
    sigma_height: float = field(default=0.1, metadata={"help": "measurement noise of the vertical centre, m", "range": (0, 10.0)})
    sigma_heading: float = field(default=0.1, metadata={"help": "measurement noise of the heading, rad", "range": (0, 3.2)})
    sigma_size: float = field(default=0.1, metadata={"help": "measurement noise of length, width and height, m", "range": (0, 5.0)})
    jerk: float = field(default=4.0, metadata={"help": "13-D filters: white-noise jerk density in the ground plane, m^2/s^5", "range": (0, 1e4)})
    accel: float = field(default=4.0, metadata={"help": "CV KF: white-noise acceleration density in the ground plane, m^2/s^3", "range": (0, 1e4)})
    vertical: float = field(default=0.1, metadata={"help": "process noise density of the vertical motion (jerk or acceleration)", "range": (0, 1e4)})
    heading_rate: float = field(default=0.5, metadata={"help": "heading random walk, rad^2/s", "range": (0, 100.0)})
    size_drift: float = field(default=0.01, metadata={"help": "size random walk, m^2/s", "range": (0, 10.0)})
    init_velocity: float = field(default=8.0, metadata={"help": "initial velocity uncertainty (1 sigma), m/s", "range": (0, 100.0)})
    init_acceleration: float = field(default=3.0, metadata={"help": "initial acceleration uncertainty (1 sigma), m/s^2", "range": (0, 100.0)})
    accel_time: float = field(default=0.0, metadata={"help": "13-D filters: the acceleration fades with this time constant (Singer's "
                                                            "manoeuvre model; a long coast does not extrapolate it for ever), s; 0: "
                                                            "constant, the paper's model", "range": (0.0, 1e4), "strict_lower": False})
    motion: str = field(default="ca", metadata={"help": "UKF and EKF motion model: ca (the paper's 13-D constant acceleration) or "
                                                        "ctra (11-D constant turn rate and acceleration, the heading drives the "
                                                        "velocity)", "choices": MOTIONS})
    yaw_accel: float = field(default=1.0, metadata={"help": "ctra: white-noise turn-rate acceleration density, rad^2/s^3", "range": (0, 1e4)})
    init_turn_rate: float = field(default=1.0, metadata={"help": "ctra: initial turn-rate uncertainty (1 sigma), rad/s", "range": (0, 100.0)})
    turn_speed: float = field(default=1.0, metadata={"help": "v0 in the turn rate (vx ay - vy ax) / (|v|^2 + v0^2): keeps it finite at rest, m/s", "range": (0, 50.0)})
    ukf_alpha: float = field(default=1.0, metadata={"help": "UKF sigma-point spread alpha (van der Merwe)", "range": (0, 2.0)})
    ukf_beta: float = field(default=2.0, metadata={"help": "UKF beta (2 is optimal for Gaussians)", "range": (0.0, 10.0), "strict_lower": False})
    ukf_kappa: float = field(default=0.0, metadata={"help": "UKF kappa", "range": (-12.0, 10.0)})

    def __post_init__(self):
        _params.validate(self)
        if self.motion not in MOTIONS:
            from ..errors import ParameterError

            raise ParameterError(f"FilterParams.motion = {self.motion!r}; use ca or ctra")


def _symmetrise(P):
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def make_spd(P, floor: float = 1e-9):
    """Symmetric positive definite: eigenvalues below ``floor`` raised to it (only where needed)."""
    P = _symmetrise(P)
    try:
        np.linalg.cholesky(P)
        return P
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(P)
        return np.einsum("nij,nj,nkj->nik", v, np.maximum(w, floor), v)


def _cholesky(P):
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return np.linalg.cholesky(make_spd(P, 1e-9))


def _ca_block(q, dt):
    """Discrete white-noise-jerk covariance of (position, velocity, acceleration) on one axis."""
    return q * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2], [dt**3 / 6, dt**2 / 2, dt]])


def _cv_block(q, dt):
    """Discrete white-noise-acceleration covariance of (position, velocity) on one axis."""
    return q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])


class BoxFilter:
    """Common part: measurement model (the first seven state entries, linear), initiation, update."""

    dim_x = 13
    name = "base"

    def __init__(self, params: FilterParams | None = None, numba: bool = True):
        self.params = params or FilterParams()
        self.numba = numba  # compiled kernels (:mod:`curbside.tracking.kernels`); False: the numpy reference
        p = self.params
        self.ctra = self.dim_x == 13 and p.motion == "ctra"  # the KF keeps its linear model
        if self.ctra:
            self.dim_x = len(STATE_CTRA)
        self.R = np.diag([p.sigma_position**2, p.sigma_position**2, p.sigma_height**2, p.sigma_heading**2,
                          p.sigma_size**2, p.sigma_size**2, p.sigma_size**2])
        init = list(np.diag(self.R))
        if self.ctra:
            init += [p.init_velocity**2, p.init_turn_rate**2, p.init_acceleration**2, p.init_velocity**2 / 25]
        else:
            init += [p.init_velocity**2] * 2 + [p.init_velocity**2 / 25]
            if self.dim_x == 13:
                init += [p.init_acceleration**2] * 2 + [p.init_acceleration**2 / 25]
        self.P0 = np.diag(init)
        self._q_cache: dict[float, np.ndarray] = {}

    def initiate(self, z) -> tuple[np.ndarray, np.ndarray]:
        """States and covariances of new tracks from measured boxes ``z`` (n, 7): at rest, uncertain motion."""
        z = np.asarray(z, dtype=np.float64).reshape(-1, N_MEAS)
        x = np.zeros((len(z), self.dim_x))
        x[:, :N_MEAS] = z
        x[:, THETA] = wrap(x[:, THETA])
        return x, np.broadcast_to(self.P0, (len(z), self.dim_x, self.dim_x)).copy()

    def Q(self, dt: float) -> np.ndarray:
        """The process noise covariance for a step of ``dt`` s (cached per step length)."""
        key = round(float(dt), 9)
        if key not in self._q_cache:
            self._q_cache[key] = self._process_noise(float(dt))
        return self._q_cache[key]

    def _process_noise(self, dt: float) -> np.ndarray:
        p, d = self.params, self.dim_x
        if self.ctra:
            return _ctra_process_noise(p, dt)
        Q = np.zeros((d, d))
        for axis, q in ((0, p.jerk if d == 13 else p.accel), (1, p.jerk if d == 13 else p.accel), (2, p.vertical)):
            idx = [axis, 7 + axis] + ([10 + axis] if d == 13 else [])
            Q[np.ix_(idx, idx)] = (_ca_block if d == 13 else _cv_block)(q, dt)
        Q[THETA, THETA] = p.heading_rate * dt
        Q[4:7, 4:7] = np.eye(3) * p.size_drift * dt
        return Q

    def update(self, x, P, z) -> tuple[np.ndarray, np.ndarray]:
        """Correct states ``x`` (n, d), ``P`` (n, d, d) with measured boxes ``z`` (n, 7), row by row;
        see :meth:`update_numpy` for the maths (the compiled kernel does the same)."""
        if self.numba:
            from .kernels import kernel

            z = np.ascontiguousarray(z, dtype=np.float64).reshape(-1, N_MEAS)
            return kernel("kalman_update")(np.array(x, dtype=np.float64), np.array(P, dtype=np.float64), z, self.R)
        return self.update_numpy(x, P, z)

    def update_numpy(self, x, P, z) -> tuple[np.ndarray, np.ndarray]:
        """Correct states ``x`` (n, d), ``P`` (n, d, d) with measured boxes ``z`` (n, 7), row by row.

        The measurement is linear (the box is the state's first seven entries), so the update is the
        Kalman one for all three filters: for the UKF it is what sigma points redrawn from the
        prediction give exactly. The measured heading is flipped by pi where it points backwards
        (a box's front and back are ambiguous to a detector), and the innovation is wrapped.
        """
        z = np.asarray(z, dtype=np.float64).reshape(-1, N_MEAS).copy()
        y = z - x[:, :N_MEAS]
        y[:, THETA] = wrap(y[:, THETA])
        flip = np.abs(y[:, THETA]) > np.pi / 2
        y[flip, THETA] = wrap(y[flip, THETA] + np.pi)
        PHt = P[:, :, :N_MEAS]
        S = PHt[:, :N_MEAS, :] + self.R
        K = np.linalg.solve(S, np.swapaxes(PHt, 1, 2))  # S^-1 H P = K^T (S symmetric)
        K = np.swapaxes(K, 1, 2)
        x = x + np.einsum("nij,nj->ni", K, y)
        x[:, THETA] = wrap(x[:, THETA])
        A = np.broadcast_to(np.eye(self.dim_x), P.shape).copy()
        A[:, :, :N_MEAS] -= K
        P = A @ P @ np.swapaxes(A, 1, 2) + K @ self.R @ np.swapaxes(K, 1, 2)  # Joseph form
        return x, _symmetrise(P)

    def predict(self, x, P, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """States and covariances ``dt`` s ahead; each filter subclass implements it."""
        raise NotImplementedError

    @staticmethod
    def boxes(x) -> np.ndarray:
        """(n, 7) boxes of the states."""
        return x[:, :N_MEAS]

    def velocity(self, x) -> np.ndarray:
        """(n, 3) velocities (vx vy vz) of the states, whatever the state holds."""
        if self.ctra:
            return np.column_stack([x[:, 7] * np.cos(x[:, THETA]), x[:, 7] * np.sin(x[:, THETA]), x[:, 10]])
        return x[:, 7:10]

    def motion(self, s, dt: float) -> np.ndarray:
        """The nonlinear motion model of the 13-D or 11-D filters on states ``s`` (..., d)."""
        fade = accel_fade(dt, self.params.accel_time)
        if self.ctra:
            return ctra_model(s, dt, fade)
        return ca_turn_model(s, dt, self.params.turn_speed, fade)


def accel_fade(dt: float, accel_time: float) -> float:
    """Factor the acceleration keeps over ``dt`` (1 for the constant-acceleration model, ``accel_time`` = 0)."""
    return float(np.exp(-dt / accel_time)) if accel_time > 0 else 1.0


def ca_turn_model(s, dt: float, turn_speed: float, fade: float = 1.0) -> np.ndarray:
    """The 13-D motion model on states ``s`` (..., 13); see the module docstring.

    Parameters
    ----------
    s : np.ndarray
        States ``x y z theta l w h vx vy vz ax ay az``, any leading shape.
    dt : float
        Time step, s.
    turn_speed : float
        v0 in the turn rate ``omega = (vx ay - vy ax) / (|v|^2 + v0^2)``, m/s: keeps the rate finite at rest.
    fade : float, optional
        The factor the acceleration keeps over the step (:func:`accel_fade`); 1: none lost.

    Returns
    -------
    np.ndarray
        The states ``dt`` later, heading wrapped to [-pi, pi).
    """
    out = s.copy()
    v, a = s[..., 7:10], s[..., 10:13]
    out[..., 0:3] = s[..., 0:3] + v * dt + 0.5 * a * dt * dt
    out[..., 7:10] = v + a * dt
    vx, vy, ax, ay = s[..., 7], s[..., 8], s[..., 10], s[..., 11]
    omega = (vx * ay - vy * ax) / (vx * vx + vy * vy + turn_speed * turn_speed)
    c, sn = np.cos(omega * dt), np.sin(omega * dt)
    out[..., 10] = c * ax - sn * ay
    out[..., 11] = sn * ax + c * ay
    out[..., 10:13] *= fade
    out[..., THETA] = wrap(s[..., THETA])
    return out


def _ctra_process_noise(p: FilterParams, dt: float) -> np.ndarray:
    """Process noise of the 11-D CTRA state for a step of ``dt`` s: white jerk along the path on (v, a),
    white turn-rate acceleration on (theta, omega), white vertical acceleration on (z, vz), the
    heading's and sizes' random walks, and the jerk's share of the position on both ground axes."""
    Q = np.zeros((11, 11))
    for idx, q in (([7, 9], p.jerk), ([THETA, 8], p.yaw_accel), ([2, 10], p.vertical)):
        Q[np.ix_(idx, idx)] = _cv_block(q, dt)
    Q[0, 0] = Q[1, 1] = p.jerk * dt**5 / 20
    Q[THETA, THETA] += p.heading_rate * dt
    Q[4:7, 4:7] = np.eye(3) * p.size_drift * dt
    return Q


def _sinc(phi):
    """sin(phi) / phi, 1 at 0."""
    return np.sinc(phi / np.pi)


def ctra_path(phi):
    """The normalised path integrals of the CTRA step, stable as the turn ``phi = omega dt`` goes to 0.

    Over a step of length dt, ``integral (v + a t) exp(i (theta + omega t)) dt`` is
    ``exp(i theta) (v dt (s1 + i c1) + a dt^2 (s2 + i c2))``; this returns ``(s1, c1, s2, c2)``, written
    with half-angle sines so that no difference of nearly equal numbers is formed (the closed form
    ``(sin(theta + omega dt) - sin theta) / omega`` loses every digit at small omega, which the EKF's
    differences would see).

    Parameters
    ----------
    phi : array_like
        The turn over the step, ``omega * dt`` (rad).

    Returns
    -------
    tuple of numpy.ndarray
        ``(s1, c1, s2, c2)``, each shaped as ``phi``.
    """
    phi = np.asarray(phi, dtype=np.float64)
    half = _sinc(0.5 * phi)
    s1 = _sinc(phi)
    c1 = np.sin(0.5 * phi) * half  # (1 - cos phi) / phi
    s2 = s1 - 0.5 * half * half  # (cos phi + phi sin phi - 1) / phi^2
    small = np.abs(phi) < 1e-2
    safe = np.where(small, 1.0, phi)
    # (sin phi - phi) / phi^2: its series where the difference would cancel
    odd = np.where(small, -phi / 6 + phi**3 / 120 - phi**5 / 5040, (np.sin(safe) - safe) / (safe * safe))
    return s1, c1, s2, odd + c1  # c2 = (sin phi - phi cos phi) / phi^2


def ctra_model(s, dt: float, fade: float = 1.0) -> np.ndarray:
    """The CTRA motion model on 11-D states ``s`` (..., 11) ``x y z theta l w h v omega a vz``.

    Parameters
    ----------
    s : np.ndarray
        States, any leading shape.
    dt : float
        Time step, s.
    fade : float, optional
        The factor the acceleration keeps over the step (:func:`accel_fade`); 1: none lost.

    Returns
    -------
    np.ndarray
        The states ``dt`` later, heading wrapped to [-pi, pi).
    """
    out = s.copy()
    theta, v, omega, a = s[..., THETA], s[..., 7], s[..., 8], s[..., 9]
    s1, c1, s2, c2 = ctra_path(omega * dt)
    along = v * dt * s1 + a * dt * dt * s2
    across = v * dt * c1 + a * dt * dt * c2
    c, sn = np.cos(theta), np.sin(theta)
    out[..., 0] = s[..., 0] + c * along - sn * across
    out[..., 1] = s[..., 1] + sn * along + c * across
    out[..., 2] = s[..., 2] + s[..., 10] * dt
    out[..., THETA] = wrap(theta + omega * dt)
    out[..., 7] = v + a * dt
    out[..., 9] = a * fade
    return out


class KF(BoxFilter):
    """Linear constant-velocity Kalman filter on the 10-D state (AB3DMOT's model)."""

    dim_x = 10
    name = "kf"

    def __init__(self, params: FilterParams | None = None, numba: bool = True):
        super().__init__(params, numba)
        self._F_cache: dict[float, np.ndarray] = {}

    def F(self, dt: float) -> np.ndarray:
        """The constant-velocity transition matrix for a step of ``dt`` s (cached per step length)."""
        key = round(float(dt), 9)
        if key not in self._F_cache:
            F = np.eye(10)
            F[0, 7] = F[1, 8] = F[2, 9] = dt
            self._F_cache[key] = F
        return self._F_cache[key]

    def predict(self, x, P, dt: float):
        """Propagate states and covariances by ``dt`` seconds."""
        F = self.F(dt)
        x = x @ F.T
        x[:, THETA] = wrap(x[:, THETA])
        return x, _symmetrise(F @ P @ F.T + self.Q(dt))


class EKF(BoxFilter):
    """Extended Kalman filter on the 13-D constant-acceleration state (or the 11-D CTRA one).

    The Jacobian of the motion model is taken by central differences on all tracks at once (the
    model is a closed form, and the differences keep one definition of it for all three filters;
    they are exact to O(h^2), far below the noise)."""

    name = "ekf"
    _h = 1e-6

    def predict(self, x, P, dt: float):
        """Propagate states and covariances by ``dt`` seconds."""
        n, d = x.shape
        step = np.eye(d) * self._h
        probes = np.concatenate([x[:, None, :] + step, x[:, None, :] - step], axis=1)  # (n, 2d, d)
        f = self.motion(probes, dt)
        diff = f[:, :d] - f[:, d:]
        diff[..., THETA] = wrap(diff[..., THETA])
        F = np.swapaxes(diff, 1, 2) / (2 * self._h)  # (n, d, d): column j = df/dx_j
        x_new = self.motion(x, dt)
        return x_new, _symmetrise(F @ P @ np.swapaxes(F, 1, 2) + self.Q(dt))


class UKF(BoxFilter):
    """Unscented Kalman filter on the 13-D constant-acceleration state (seed paper 003; or the 11-D CTRA one), van der
    Merwe's scaled sigma points, circular mean for the heading."""

    name = "ukf"

    def __init__(self, params: FilterParams | None = None, numba: bool = True):
        super().__init__(params, numba)
        p, d = self.params, self.dim_x
        self.lam = p.ukf_alpha**2 * (d + p.ukf_kappa) - d
        wm = np.full(2 * d + 1, 0.5 / (d + self.lam))
        wc = wm.copy()
        wm[0] = self.lam / (d + self.lam)
        wc[0] = wm[0] + 1 - p.ukf_alpha**2 + p.ukf_beta
        self.wm, self.wc = wm, wc

    def sigma_points(self, x, P) -> np.ndarray:
        """(n, 2d + 1, d) scaled sigma points."""
        L = _cholesky(_symmetrise((self.dim_x + self.lam) * P))  # lower: columns are the offsets
        offsets = np.swapaxes(L, 1, 2)
        pts = np.concatenate([x[:, None, :], x[:, None, :] + offsets, x[:, None, :] - offsets], axis=1)
        pts[..., THETA] = wrap(pts[..., THETA])
        return pts

    def predict(self, x, P, dt: float):
        """Propagate states and covariances by ``dt`` seconds through the sigma points (see
        :meth:`predict_numpy`; the compiled kernel does the same)."""
        if self.numba:
            from .kernels import kernel

            if not len(x):
                return x.copy(), P.copy()
            return kernel("ukf_predict")(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(P, np.float64), self.Q(dt),
                                         self.wm, self.wc, self.dim_x + self.lam, float(dt), self.params.turn_speed,
                                         accel_fade(dt, self.params.accel_time), self.ctra)
        return self.predict_numpy(x, P, dt)

    def predict_numpy(self, x, P, dt: float):
        """Propagate states and covariances by ``dt`` seconds through the sigma points."""
        Y = self.motion(self.sigma_points(x, P), dt)
        mean = np.einsum("k,nkd->nd", self.wm, Y)
        # the heading's mean is circular: the weighted mean of unit vectors
        mean[:, THETA] = np.arctan2(self.wm @ np.sin(Y[..., THETA]).T, self.wm @ np.cos(Y[..., THETA]).T)
        r = Y - mean[:, None, :]
        r[..., THETA] = wrap(r[..., THETA])
        P_new = np.einsum("k,nki,nkj->nij", self.wc, r, r) + self.Q(dt)
        return mean, make_spd(P_new)


FILTERS = {"ukf": UKF, "ekf": EKF, "kf": KF}


def make_filter(name: str, params: FilterParams | None = None, numba: bool = True) -> BoxFilter:
    """The filter called ``name`` (ukf, ekf or kf); ``numba=False`` runs the numpy reference."""
    from ..errors import ParameterError

    if name not in FILTERS:
        raise ParameterError(f"unknown filter {name!r}; use one of {', '.join(FILTERS)}")
    return FILTERS[name](params, numba)
