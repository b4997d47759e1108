"""Mean-field smoothing of voxel probabilities on known layouts: a road with a raised sidewalk."""
import numpy as np
import pytest

from curbside.errors import ParameterError
from curbside.semantic import labels as L
from curbside.semantic.smooth import SmoothParams, smooth_labels, smooth_proba


def _street():
    """Voxels every 0.2 m: road at z = 0 for y < 4 m, a sidewalk 0.15 m higher (a kerb) beyond.
    The classifier is 70 % sure of each voxel's truth, except: isolated road voxels (every fifth
    along both axes, away from the kerb) it calls sidewalk as surely, the sidewalk's first row
    beside the kerb it calls road by a little (0.45 against 0.40), and one pole voxel on the road."""
    x, y = np.meshgrid(np.arange(0, 8, 0.2), np.arange(0, 8, 0.2), indexing="ij")
    x, y = x.ravel(), y.ravel()
    truth = np.where(y < 4.0, L.ROAD, L.SIDEWALK).astype(np.uint8)
    z = np.where(truth == L.SIDEWALK, 0.15, 0.0)
    xyz = np.column_stack([x, y, z])
    called = truth.copy()
    i, j = np.rint(x / 0.2).astype(int), np.rint(y / 0.2).astype(int)
    flipped = np.flatnonzero((i % 5 == 2) & (j % 5 == 1) & (y < 3.0))
    called[flipped] = L.SIDEWALK
    pole = int(np.flatnonzero((i == 20) & (j == 10))[0])
    called[pole] = L.POLE
    proba = np.full((len(xyz), L.N_CLASSES), 0.3 / (L.N_CLASSES - 1))
    proba[np.arange(len(xyz)), called] = 0.7
    kerb_row = np.flatnonzero(j == 20)
    proba[kerb_row] = 0.15 / (L.N_CLASSES - 2)
    proba[kerb_row, L.ROAD], proba[kerb_row, L.SIDEWALK] = 0.45, 0.40
    return xyz, proba, truth, flipped, pole, kerb_row


def test_smoothing_fills_a_road_and_keeps_the_kerb():
    xyz, proba, truth, flipped, pole, kerb_row = _street()
    raw = np.argmax(proba, axis=1)
    assert len(flipped) > 10 and (raw[flipped] == L.SIDEWALK).all() and (raw[kerb_row] == L.ROAD).all()
    labels = smooth_labels(xyz, proba, SmoothParams(weight=4.0, iterations=10, ground_only=True))
    assert (labels[flipped] == L.ROAD).all()  # the road's stray sidewalk voxels are road again
    sidewalk = truth == L.SIDEWALK
    assert (labels[sidewalk] == L.SIDEWALK).all()  # the kerb's row joins its own surface, not the road below
    assert labels[pole] == L.POLE  # ground_only: an object keeps its label
    ground = np.arange(len(xyz)) != pole
    assert (labels[ground] == truth[ground]).all()


def test_without_the_height_term_the_kerb_row_stays_road():
    """With a height scale far above the kerb's 0.15 m, the road's voxels pull the kerb's row as
    hard as the sidewalk's: the height term is what puts it on its own surface."""
    xyz, proba, truth, _, _, kerb_row = _street()
    sharp = smooth_proba(xyz, proba, SmoothParams(weight=4.0, iterations=10))
    blurred = smooth_proba(xyz, proba, SmoothParams(weight=4.0, iterations=10, height_scale=5.0))
    assert (np.argmax(sharp[kerb_row], axis=1) == L.SIDEWALK).all()
    assert (np.argmax(blurred[kerb_row], axis=1) == L.ROAD).mean() > 0.5  # 26 of its 40 voxels
    np.testing.assert_allclose(sharp.sum(axis=1), 1.0)


def test_off_and_tiny_inputs_change_nothing():
    xyz, proba, _, _, _, _ = _street()
    np.testing.assert_array_equal(smooth_proba(xyz, proba, SmoothParams(weight=0.0)), proba)
    np.testing.assert_array_equal(smooth_labels(xyz, proba, SmoothParams(iterations=0)), np.argmax(proba, axis=1))
    one = smooth_labels(xyz[:1], proba[:1])
    assert one.tolist() == [int(np.argmax(proba[0]))]


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="height_scale"):
        SmoothParams(height_scale=0.0)
    with pytest.raises(ParameterError, match="knn"):
        SmoothParams(knn=0)


def test_the_kernel_is_the_mean_field_update():
    """The compiled iterations equal the update written in numpy: q <- softmax(log p + weight * W q)."""
    rng = np.random.default_rng(3)
    xyz = rng.uniform(0, 5, (300, 3)) * [1, 1, 0.02]
    proba = rng.dirichlet(np.ones(L.N_CLASSES), 300)
    params = SmoothParams(weight=3.0, iterations=4, height_scale=0.05)
    from curbside.semantic.smooth import neighbour_weights

    idx, w = neighbour_weights(xyz, params)
    w = w / w.sum(axis=1, keepdims=True)
    q = proba
    for _ in range(params.iterations):
        logits = np.log(proba) + params.weight * np.einsum("mk,mkc->mc", w, q[idx])
        q = np.exp(logits - logits.max(axis=1, keepdims=True))
        q /= q.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(smooth_proba(xyz, proba, params), q, atol=1e-12)


def test_threads_give_the_serial_kernels_result_bit_for_bit():
    """Each iteration's rows split over threads (in_row_chunks) sum in the serial kernel's order."""
    from curbside.semantic._kernels import mean_field, mean_field_threads

    rng = np.random.default_rng(4)
    m, k = 25000, 12  # over twice PARALLEL_MIN_POINTS: two threads each take a chunk
    idx = rng.integers(0, m, (m, k)).astype(np.int64)
    w = rng.random((m, k)) * (rng.random((m, k)) > 0.1)
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-9)
    proba = rng.dirichlet(np.ones(L.N_CLASSES), m)
    unary = np.log(proba)
    serial = mean_field(idx, w, unary, proba, 4.0, 5)
    for threads in (1, 2, 3):
        assert np.array_equal(mean_field_threads(idx, w, unary, proba, 4.0, 5, threads), serial)
    xyz = rng.uniform(0, 30, (m, 3)) * [1, 1, 0.01]
    assert np.array_equal(smooth_proba(xyz, proba[:, :], SmoothParams(), 2), smooth_proba(xyz, proba, SmoothParams(), 1))


def test_all_classes_mends_a_wall_and_keeps_its_rows_apart():
    """With every class smoothed (the default), a stray vegetation voxel in a wall (a vertical
    plane of voxels every 0.2 m) becomes wall, pulled by the voxels beside it at its height."""
    y, z = np.meshgrid(np.arange(0, 4, 0.2), np.arange(0, 3, 0.2), indexing="ij")
    xyz = np.column_stack([np.full(y.size, 5.0), y.ravel(), z.ravel()])
    called = np.full(len(xyz), L.WALL)
    stray = int(np.flatnonzero((np.abs(xyz[:, 1] - 2.0) < 0.01) & (np.abs(xyz[:, 2] - 1.4) < 0.01))[0])
    called[stray] = L.VEGETATION
    proba = np.full((len(xyz), L.N_CLASSES), 0.3 / (L.N_CLASSES - 1))
    proba[np.arange(len(xyz)), called] = 0.7
    assert not SmoothParams().ground_only
    labels = smooth_labels(xyz, proba)
    assert (labels == L.WALL).all()
    assert smooth_labels(xyz, proba, SmoothParams(ground_only=True))[stray] == L.VEGETATION


def test_the_features_neighbour_graph_gives_the_same_smoothing():
    """compute_features(neighbours=k) hands over its finest search's k nearest other voxels, and
    smoothing on them equals smoothing with its own search."""
    from scipy.spatial import cKDTree

    from curbside.semantic.features import FeatureParams, compute_features

    rng = np.random.default_rng(3)
    xyz = np.column_stack([rng.uniform(-10, 10, 3000), rng.uniform(-10, 10, 3000), rng.uniform(-1.7, -1.5, 3000)])
    plain = compute_features(xyz, None, FeatureParams())
    feats = compute_features(xyz, None, FeatureParams(), neighbours=12)
    np.testing.assert_array_equal(feats.X, plain.X)
    assert plain.neighbours is None and feats.neighbours.shape == (len(feats.centroids), 12)
    _, idx = cKDTree(feats.centroids).query(feats.centroids, k=13)
    np.testing.assert_array_equal(feats.neighbours, idx[:, 1:])
    proba = rng.dirichlet(np.ones(L.N_CLASSES), len(feats.centroids))
    params = SmoothParams()
    np.testing.assert_allclose(smooth_proba(feats.centroids, proba, params, neighbours=feats.neighbours),
                               smooth_proba(feats.centroids, proba, params), rtol=0, atol=1e-12)
