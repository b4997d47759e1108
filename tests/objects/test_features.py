"""Features: known shapes give known values; the vectorised code equals a per-object loop."""
import numpy as np
import pytest

from curbside.errors import DataError
from curbside.objects.features import EXTENDED_FEATURES, PAPER_FEATURES, object_features

from . import shapes as S


def _one(xyz, **kw):
    f = object_features(xyz, np.ones(len(xyz), np.int32), 1, 0.2, **kw)
    return dict(zip(f.names, f.values[0])), f


def test_vertical_cylinder_is_pole_like():
    rng = np.random.default_rng(0)
    v, f = _one(S.pole(rng, 3, 4, n=800, height=6.0, radius=0.06))
    assert v["linearity"] > 0.95
    assert v["principal_verticality"] > 0.99
    assert v["height"] == pytest.approx(6.0, abs=0.05)
    assert v["eigenvalue_1"] == pytest.approx(6.0**2 / 12, rel=0.1)  # uniform on [0, 6]: variance h^2/12
    assert v["length"] < 0.2 and v["width"] < 0.2


def test_vertical_plane_is_wall_like():
    rng = np.random.default_rng(1)
    v, f = _one(S.wall(rng, 0, 10, 5.0, 3.0, 5000, thickness=0.02))
    assert v["flatness"] > 0.95 and v["linearity"] > 0.8  # a long plane: flat, and long
    assert v["normal_verticality"] > 0.99  # the normal is horizontal
    assert v["principal_verticality"] < 0.1
    assert v["length"] == pytest.approx(10, abs=0.05)
    assert v["elongation"] < 0.05
    assert f.box[0, 6] % np.pi == pytest.approx(0, abs=0.01) or f.box[0, 6] % np.pi == pytest.approx(np.pi, abs=0.01)


def test_box_volume_density_and_rotation_invariance():
    rng = np.random.default_rng(2)
    pts = S.box(rng, 0, 0, 4.0, 2.0, 0.0, 1.5, 6000, yaw=0.0)
    v0, f0 = _one(pts)
    assert v0["volume"] == pytest.approx(4.0 * 2.0 * 1.5, rel=0.03)
    cells = np.unique(np.floor((pts[:, :2] - pts[:, :2].min(axis=0)) / 0.2).astype(int), axis=0)
    assert v0["density"] == pytest.approx(len(pts) / len(cells))
    yaw = 0.7
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    v1, f1 = _one(pts @ R.T + [121000.0, 487000.0, 3.0])
    for name in ("length", "width", "height", "eigenvalue_1", "eigenvalue_2", "eigenvalue_3", "linearity", "planarity"):
        assert v1[name] == pytest.approx(v0[name], rel=1e-3, abs=1e-6), name
    assert f1.box[0, :2] == pytest.approx([121000.0, 487000.0], abs=0.05)
    assert np.tan(f1.box[0, 6]) == pytest.approx(np.tan(yaw), abs=0.02)


def test_vectorised_equals_per_object_loop():
    rng = np.random.default_rng(3)
    parts = [S.pole(rng, 0, 0), S.bush(rng, 5, 5), S.tree(rng, -5, 5), S.pedestrian(rng, 5, -5), rng.normal(size=(1, 3))]
    xyz = np.vstack(parts)
    inst = np.concatenate([np.full(len(p), k + 1) for k, p in enumerate(parts)])
    perm = rng.permutation(len(xyz))  # order must not matter
    f = object_features(xyz[perm], inst[perm], 5, 0.2)
    assert list(f.ids) == [1, 2, 3, 4, 5]
    for k, p in enumerate(parts):
        cov = np.cov(p.T, bias=True) if len(p) > 1 else np.zeros((3, 3))
        eig = np.sort(np.linalg.eigvalsh(cov))[::-1]
        assert f.matrix(("eigenvalue_1", "eigenvalue_2", "eigenvalue_3"))[k] == pytest.approx(eig, abs=1e-9)
        assert f.point_count[k] == len(p)
        assert f.centroid[k] == pytest.approx(p.mean(axis=0))
        z = p[:, 2]
        if len(p) > 1:
            assert f.matrix(("z50",))[k, 0] == pytest.approx((np.sort(z)[int(0.5 * (len(z) - 1) + 0.5)] - z.min()) / np.ptp(z))
    assert np.isfinite(f.values).all()  # a one-point object has finite features


def test_feature_sets_and_heights_above_ground():
    rng = np.random.default_rng(4)
    pts = S.pole(rng, 0, 0, n=300, height=4.0)
    pts[:, 2] += 2.0  # a sign plate hanging 2 m above the ground
    v, f = _one(pts, height_above_ground=pts[:, 2])
    assert v["bottom_above_ground"] == pytest.approx(2.0, abs=0.05)
    assert v["top_above_ground"] == pytest.approx(6.0, abs=0.05)
    assert f.names == EXTENDED_FEATURES and set(PAPER_FEATURES) <= set(EXTENDED_FEATURES)
    assert f.matrix("paper").shape == (1, 5)


def test_no_objects_and_bad_input():
    f = object_features(np.zeros((5, 3)), np.zeros(5, np.int32), 0)
    assert len(f) == 0 and f.values.shape == (0, len(EXTENDED_FEATURES))
    with pytest.raises(DataError):
        object_features(np.zeros((5, 3)), np.zeros(4, np.int32))
    xyz = np.zeros((5, 3))
    xyz[0, 0] = np.nan
    with pytest.raises(DataError, match="NaN"):
        object_features(xyz, np.ones(5, np.int32))


def test_thin_vertical_core_of_a_sign_pole_and_of_a_tree():
    rng = np.random.default_rng(5)
    shaft = S.pole(rng, 0, 0, n=400, height=3.0, radius=0.05)
    plate = S.box(rng, 0.3, 0.0, 0.6, 0.02, 2.4, 3.0, 300)  # a sign beside the shaft's top
    v, _ = _one(np.vstack([shaft, plate]))
    assert v["core_share"] >= 400 / 700 - 1e-9  # the shaft, and nothing of a crown
    assert v["core_height"] == pytest.approx(1.0, abs=0.02)  # the shaft spans the whole height
    t, _ = _one(S.tree(rng, 0, 0, n=4000))
    assert t["core_share"] < 0.25  # a crown spreads its points over metres


def test_core_of_a_point_column_by_hand():
    xyz = np.array([[0.05, 0.05, z] for z in np.linspace(0, 2, 11)] + [[1.05, 0.05, 2.0], [1.05, 0.15, 2.0]])
    v, _ = _one(xyz)
    assert v["core_share"] == pytest.approx(11 / 13)
    assert v["core_height"] == pytest.approx(1.0)


def test_core_width_tells_a_thin_shaft_from_a_trunk():
    rng = np.random.default_rng(6)
    thin, _ = _one(S.cylinder(rng, 0, 0, 0.05, 0.0, 3.0, 600))
    thick, _ = _one(S.cylinder(rng, 0, 0, 0.2, 0.0, 3.0, 600))
    assert thin["core_width"] == pytest.approx(0.05, abs=0.01)  # points on a circle of radius r: RMS radius r
    assert thick["core_width"] > 2.5 * thin["core_width"]
