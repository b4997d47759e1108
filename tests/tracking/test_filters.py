"""Batched filters: compiled kernels equal the numpy reference, covariances stay SPD, headings wrap,
the 13-D model turns its acceleration with the velocity, the CTRA model drives along its heading, and
the filters converge."""
import numpy as np
import pytest

from curbside.errors import ParameterError
from curbside.tracking.filters import FilterParams, ca_turn_model, ctra_model, ctra_path, make_filter, wrap


def _states(f, n=6, seed=0):
    rng = np.random.default_rng(seed)
    x, P = f.initiate(rng.normal(0, 1, (n, 7)) + [0, 0, 0, 0, 4, 2, 1.5])
    x[:, 7:] = rng.normal(0, 2, (n, f.dim_x - 7))
    x[0, 3] = np.pi - 0.01  # a heading at the wrap
    return x, P, rng


@pytest.mark.parametrize("name, accel_time, motion", [("ukf", 0.0, "ca"), ("ekf", 0.0, "ca"), ("kf", 0.0, "ca"), ("ukf", 1.5, "ca"),
                                                     ("ukf", 1.5, "ctra")])
def test_kernels_match_numpy(name, accel_time, motion):
    params = FilterParams(accel_time=accel_time, motion=motion)
    fast, ref = make_filter(name, params), make_filter(name, params, numba=False)
    x, P, rng = _states(fast)
    z = x[:, :7] + rng.normal(0, 0.2, (len(x), 7))
    z[1, 3] += np.pi  # a detection facing backwards is flipped
    xa, Pa = fast.predict(x, P, 0.1)
    xb, Pb = ref.predict(x, P, 0.1)
    np.testing.assert_allclose(xa, xb, atol=1e-9)
    np.testing.assert_allclose(Pa, Pb, atol=1e-9)
    ua, Ua = fast.update(xa, Pa, z)
    ub, Ub = ref.update(xb, Pb, z)
    np.testing.assert_allclose(ua, ub, atol=1e-9)
    np.testing.assert_allclose(Ua, Ub, atol=1e-9)


@pytest.mark.parametrize("name, motion", [("ukf", "ca"), ("ekf", "ca"), ("kf", "ca"), ("ukf", "ctra"), ("ekf", "ctra")])
def test_covariance_spd_and_heading_wrapped(name, motion):
    f = make_filter(name, FilterParams(motion=motion))
    x, P, rng = _states(f)
    for k in range(60):
        x, P = f.predict(x, P, 0.1)
        z = x[:, :7] + rng.normal(0, 0.2, (len(x), 7))
        z[:, 3] = wrap(z[:, 3] + 0.05)  # headings keep turning through +-pi
        x, P = f.update(x, P, z)
        assert np.all((x[:, 3] >= -np.pi) & (x[:, 3] < np.pi))
    np.testing.assert_allclose(P, np.swapaxes(P, 1, 2), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_model_keeps_a_turn_on_its_circle():
    # 2 m/s on a 10 m circle: centripetal acceleration 0.4 m/s^2 towards the centre (0, 10)
    s = np.zeros(13)
    s[7], s[11] = 2.0, 0.4
    pts = [s[:2].copy()]
    for _ in range(int(np.pi * 10 / 2 / 0.01)):  # half a turn in 1 cm steps
        s = ca_turn_model(s, 0.01, 0.0)
        pts.append(s[:2].copy())
    radius = np.hypot(np.array(pts)[:, 0], np.array(pts)[:, 1] - 10.0)
    assert np.abs(radius - 10.0).max() < 0.1
    assert s[1] == pytest.approx(20.0, abs=0.2)


@pytest.mark.parametrize("name, motion", [("ukf", "ca"), ("ekf", "ca"), ("kf", "ca"), ("ukf", "ctra"), ("ekf", "ctra")])
def test_constant_velocity_target_converges(name, motion):
    f = make_filter(name, FilterParams(motion=motion))
    rng = np.random.default_rng(1)
    v = np.array([5.0, -2.0])
    truth = np.array([0.0, 0.0, 0.8, np.arctan2(v[1], v[0]), 4.0, 1.8, 1.5])  # heading along the path (CTRA's premise)
    x, P = f.initiate(truth[None] + rng.normal(0, 0.1, 7))
    for k in range(1, 80):
        box = truth.copy()
        box[:2] += v * 0.1 * k
        x, P = f.predict(x, P, 0.1)
        x, P = f.update(x, P, box[None] + rng.normal(0, 0.05, 7) * [4, 4, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(f.velocity(x)[0, :2], v, atol=0.5)  # the CTRA state holds a speed: vx, vy from it
    np.testing.assert_allclose(x[0, :2], box[:2], atol=0.3)


def test_ctra_turns_along_its_heading():
    # 1.4 m/s at 1.4 / 6 rad/s from the origin heading +x: a 6 m circle about (0, 6), heading tangent to it
    s = np.zeros(11)
    s[7], s[8] = 1.4, 1.4 / 6
    for _ in range(135):  # 13.5 s: more than half a turn, in steps of 0.1 s
        s = ctra_model(s, 0.1)
        assert np.hypot(s[0], s[1] - 6.0) == pytest.approx(6.0, abs=1e-9)
    assert s[3] == pytest.approx(wrap(13.5 * 1.4 / 6), abs=1e-12)
    assert np.arctan2(s[1] - 6.0, s[0]) == pytest.approx(wrap(s[3] - np.pi / 2), abs=1e-9)
    # speeding up along a straight path: x = v t + a t^2 / 2 whatever tiny turn the probes of an EKF add
    s = np.zeros(11)
    s[3], s[7], s[9] = np.pi / 2, 2.0, 1.0
    for omega in (0.0, 1e-9, -1e-7):
        s[8] = omega
        assert ctra_model(s, 2.0)[:2] == pytest.approx([0.0, 2 * 2 + 0.5 * 4], abs=1e-6)
    # the path integrals, stable towards no turn, against the closed forms at a large one
    phi = 2.0
    closed = (np.sin(phi) / phi, (1 - np.cos(phi)) / phi, (np.cos(phi) + phi * np.sin(phi) - 1) / phi**2,
              (np.sin(phi) - phi * np.cos(phi)) / phi**2)
    assert ctra_path(phi) == pytest.approx(closed, rel=1e-12)
    assert ctra_path(1e-12) == pytest.approx((1.0, 0.5e-12, 0.5, 1e-12 / 3), rel=1e-9)


def test_bad_parameters():
    with pytest.raises(ParameterError, match="motion"):
        FilterParams(motion="ctrv")
    with pytest.raises(ParameterError, match="unknown filter"):
        make_filter("pf")
    with pytest.raises(ParameterError, match="sigma_position"):
        FilterParams(sigma_position=-1.0)


@pytest.mark.parametrize("name", ["ukf", "ekf"])
def test_acceleration_fades_while_coasting(name):
    # little process noise: an uncertain lateral acceleration would (rightly, in the turn model) slow the UKF's mean
    f = make_filter(name, FilterParams(accel_time=1.0, jerk=1e-4, vertical=1e-4))
    x, P = f.initiate(np.array([[0.0, 0, 0.8, 0, 4, 1.8, 1.5]]))
    x[0, 7], x[0, 10] = 5.0, 2.0  # 5 m/s along x, speeding up at 2 m/s^2
    P *= 1e-4  # a settled track: its mean follows the model itself
    for _ in range(30):  # three seconds without a detection
        x, P = f.predict(x, P, 0.1)
    assert x[0, 10] == pytest.approx(2.0 * np.exp(-3.0), rel=0.05)
    # v = 5 + 2 (1 - e^-3) for a fading acceleration, not 5 + 2 * 3
    assert x[0, 7] == pytest.approx(5.0 + 2.0 * (1 - np.exp(-3.0)), abs=0.15)
