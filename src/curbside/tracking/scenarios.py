"""The seed paper's two single-target scenarios (section IV-d, Figs. 4 and 5) and the position
RMSE of a filter on them.

- a pedestrian at a fixed walking speed (1.4 m/s) that walks straight, turns left on a 6 m radius
  through 120 degrees, walks straight, turns right through 90 degrees and walks on (Fig. 4: the
  paper's EKF "continued to follow a linear line" in the turn);
- a car at 10 mph along x; after x = 75 m its speed keeps swinging by -5 and +5 mph (a sine of
  5 mph amplitude and 4 s period) until x = 150 m (Fig. 5).

The paper gives no period for the car's swings; ``car_speed_steps`` reads "-5 mph and +5 mph" as
steps instead (5 and 15 mph in turn, 2 s each), to see whether the order of the filters hangs on
that reading.

Detections are the truth with the issue's noise (position 0.2 m in the ground plane, 0.05 m
vertical, 3 % size, 0.1 rad heading) every 0.1 s; every filter sees the same detections. The
comparison is paired: per noise seed the same detections go to every filter, and
:func:`scenario_table` reports the mean UKF - EKF difference with its standard error. With
``tune_seeds`` each filter's process noise (the 13-D filters' jerk, the KF's acceleration) is
picked per scenario from the same grid on those seeds, so no filter is compared at another's
tuning.

With ``motion="ctra"`` the UKF and the EKF both run the constant turn rate and acceleration model
(:mod:`curbside.tracking.filters`), where the heading drives the velocity, and both tune its two
noises (jerk and turn-rate acceleration) on one grid; the KF stays AB3DMOT's constant velocity.
"""
from __future__ import annotations

import numpy as np

from .filters import FilterParams, make_filter, wrap

MPH = 0.44704
DT = 0.1


def pedestrian_turn(dt: float = DT) -> np.ndarray:
    """(T, 7) truth boxes of the turning pedestrian (x y z theta l w h)."""
    speed = 1.4
    legs = [(0.0, 8.0), (1.0 / 6.0, np.radians(120) / (speed / 6.0)), (0.0, 6.0), (-1.0 / 5.0, np.radians(90) / (speed / 5.0)), (0.0, 8.0)]
    heading, pos, rows = 0.0, np.zeros(2), []
    for curvature, duration in legs:
        for _ in range(int(round(duration / dt))):
            rows.append([pos[0], pos[1], 0.875, heading])
            heading += curvature * speed * dt
            pos = pos + speed * dt * np.array([np.cos(heading - curvature * speed * dt / 2), np.sin(heading - curvature * speed * dt / 2)])
    rows = np.array(rows)
    return np.column_stack([rows, np.tile([0.8, 0.65, 1.75], (len(rows), 1))])


def _car_drive(speed_after, dt: float = DT) -> np.ndarray:
    """(T, 7) truth boxes of a car along x at 10 mph to x = 75 m, then at ``speed_after(seconds since
    x = 75 m)`` m/s, until x = 150 m."""
    x, t, rows, t75 = 0.0, 0.0, [], None
    while x < 150.0:
        if x >= 75.0 and t75 is None:
            t75 = t
        v = 10 * MPH if t75 is None else speed_after(t - t75)
        rows.append([x, 0.0, 0.75, 0.0])
        x += v * dt
        t += dt
    rows = np.array(rows)
    return np.column_stack([rows, np.tile([4.2, 1.8, 1.5], (len(rows), 1))])


def car_speed_changes(dt: float = DT) -> np.ndarray:
    """(T, 7) truth boxes of the car at 10 mph with +-5 mph swings after x = 75 m."""
    return _car_drive(lambda since: 10 * MPH + 5 * MPH * np.sin(2 * np.pi * since / 4.0), dt)


def car_speed_steps(dt: float = DT) -> np.ndarray:
    """(T, 7) truth boxes of the car at 10 mph that, after x = 75 m, drives 5 and 15 mph in turn, 2 s each."""
    return _car_drive(lambda since: 5 * MPH if int((since + 1e-9) // 2.0) % 2 == 0 else 15 * MPH, dt)


def noisy(truth, seed: int) -> np.ndarray:
    """Detections of ``truth``: the issue's noise (0.2 m, 0.05 m vertical, 3 % size, 0.1 rad)."""
    rng = np.random.default_rng(seed)
    z = truth.copy()
    z[:, :2] += rng.normal(0, 0.2, (len(z), 2))
    z[:, 2] += rng.normal(0, 0.05, len(z))
    z[:, 3] = wrap(z[:, 3] + rng.normal(0, 0.1, len(z)))
    z[:, 4:7] *= 1 + rng.normal(0, 0.03, (len(z), 3))
    return z


def filter_track(name: str, detections, params: FilterParams | None = None, dt: float = DT) -> np.ndarray:
    """(T, 7) filtered boxes of one target: initiate on the first detection, predict + update on each next.

    Parameters
    ----------
    name : str
        The filter (``ukf``, ``ekf`` or ``kf``).
    detections : np.ndarray
        (T, 7) detected boxes, one per step.
    params : FilterParams, optional
        Filter settings; None: the defaults.
    dt : float, optional
        Time step, s.

    Returns
    -------
    np.ndarray
        (T, 7) the filter's box after each step's update (the first row: the first detection).
    """
    f = make_filter(name, params)
    x, P = f.initiate(detections[:1])
    out = [x[0, :7].copy()]
    for z in detections[1:]:
        x, P = f.predict(x, P, dt)
        x, P = f.update(x, P, z[None])
        out.append(x[0, :7].copy())
    return np.array(out)


def _squared_errors(name: str, truth, seeds, params: FilterParams | None, skip: int) -> list:
    """Per noise seed, the squared ground-plane position errors of filter ``name`` after the first ``skip`` frames."""
    out = []
    for seed in seeds:
        est = filter_track(name, noisy(truth, seed), params)
        out.append(np.sum((est[skip:, :2] - truth[skip:, :2]) ** 2, axis=1))
    return out


def seed_rmse(name: str, truth, seeds, params: FilterParams | None = None, skip: int = 10) -> np.ndarray:
    """Ground-plane position RMSE of filter ``name`` per noise seed.

    Parameters
    ----------
    name : str
        The filter (``ukf``, ``ekf`` or ``kf``).
    truth : np.ndarray
        (T, 7) truth boxes; the detections are :func:`noisy` copies.
    seeds : iterable of int
        Noise seeds, one RMSE each.
    params : FilterParams, optional
        Filter settings; None: the defaults.
    skip : int, optional
        The first frames, where every filter is still converging from rest, left out.

    Returns
    -------
    np.ndarray
        One RMSE (m) per seed.
    """
    return np.array([np.sqrt(np.mean(e)) for e in _squared_errors(name, truth, seeds, params, skip)])


def position_rmse(name: str, truth, seeds, params: FilterParams | None = None, skip: int = 10) -> float:
    """Ground-plane position RMSE of filter ``name`` over noise ``seeds`` (the first ``skip`` frames left out).

    Parameters
    ----------
    name, truth, params, skip
        As :func:`seed_rmse`.
    seeds : iterable of int
        Noise seeds; their squared errors are pooled.

    Returns
    -------
    float
        The RMSE, m.
    """
    return float(np.sqrt(np.mean(np.concatenate(_squared_errors(name, truth, seeds, params, skip)))))


SCENARIOS = {"pedestrian_turn": pedestrian_turn, "car_speed_changes": car_speed_changes, "car_speed_steps": car_speed_steps}
# Both grids reach well past session 16's picks (jerk 0.25 and 16, yaw_accel 0.1 sat at the old ends).
# With ctra the walker's jerk still goes to the lowest value: its speed is exactly constant, so the
# RMSE falls as the speed noise goes to 0 (tuning seed 100, measured on seeds 0-19, UKF: 0.101 m at
# 0.01, 0.092 at 0.001, 0.085 at 1e-4, 0.080 at 1e-6): that end is the model's limit, not an
# unfinished search. The car picks lie inside the grids.
# jerk (13-D filters) or acceleration (KF) density
NOISE_GRID = (1e-6, 1e-5, 0.0001, 0.0003, 0.001, 0.003, 0.01, 0.03, 0.06, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
# with motion ctra: the turn-rate acceleration density, rad^2/s^3
YAW_GRID = (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)


def tuned_params(name: str, truth, seeds, base: FilterParams | None = None, grid=NOISE_GRID) -> FilterParams:
    """``base`` with the process noise of filter ``name`` that gives the lowest position RMSE on ``seeds``.

    The noise tuned is the jerk for the 13-D filters and the acceleration for the KF; one grid for every filter.

    Parameters
    ----------
    name : str
        The filter (``ukf``, ``ekf`` or ``kf``).
    truth : np.ndarray
        (T, 7) truth boxes.
    seeds : iterable of int
        Noise seeds the RMSE is measured on (tuning seeds: report on others).
    base : FilterParams, optional
        The other settings; None: the defaults.
    grid : sequence of float, optional
        The process noise values tried.

    Returns
    -------
    FilterParams
        ``base`` with the best value.
    """
    import dataclasses

    base = base or FilterParams()
    key = "accel" if name == "kf" else "jerk"
    trials = [dataclasses.replace(base, **{key: q}) for q in grid]
    if name != "kf" and base.motion == "ctra":  # its second noise, the turn's, on one grid for the UKF and the EKF
        trials = [dataclasses.replace(t, yaw_accel=q) for t in trials for q in YAW_GRID]
    return min(trials, key=lambda p: position_rmse(name, truth, seeds, p))


def scenario_table(seeds=range(20), params: FilterParams | None = None, tune_seeds=None, motion: str | None = None) -> dict:
    """{scenario: row} with the position RMSE (m) of ukf, ekf and kf and of the raw detections over
    ``seeds``, the paired UKF - EKF difference (mean and standard error over the seeds) and, with
    ``tune_seeds``, the process noise each filter was tuned to there.

    Parameters
    ----------
    seeds : iterable of int
        Noise seeds the RMSE is measured on.
    params : FilterParams, optional
        Filter settings; None: the defaults.
    tune_seeds : iterable of int, optional
        Tune each filter's process noise per scenario on these seeds first (one grid for all).
    motion : str, optional
        The UKF's and EKF's motion model (``ca`` or ``ctra``) on top of ``params``; the KF keeps its own.

    Returns
    -------
    dict
        One row per scenario.
    """
    import dataclasses

    base = params or FilterParams()
    if motion is not None:
        base = dataclasses.replace(base, motion=motion)
    table = {}
    for name, make in SCENARIOS.items():
        truth = make()
        row, per_seed, noise = {}, {}, {}
        for f in ("ukf", "ekf", "kf"):
            p = tuned_params(f, truth, list(tune_seeds), base) if tune_seeds is not None else base
            noise[f] = p.accel if f == "kf" else ({"jerk": p.jerk, "yaw_accel": p.yaw_accel} if p.motion == "ctra" else p.jerk)
            errors = _squared_errors(f, truth, seeds, p, 10)  # once: per seed and pooled
            per_seed[f] = np.array([np.sqrt(np.mean(e)) for e in errors])
            row[f] = float(np.sqrt(np.mean(np.concatenate(errors))))
        raw = [np.sum((noisy(truth, s)[10:, :2] - truth[10:, :2]) ** 2, axis=1) for s in seeds]
        row["detections"] = float(np.sqrt(np.mean(np.concatenate(raw))))
        diff = per_seed["ukf"] - per_seed["ekf"]
        row["ukf_minus_ekf"] = float(diff.mean())
        row["ukf_minus_ekf_se"] = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
        if tune_seeds is not None:
            row["process_noise"] = noise
        table[name] = row
    return table
