import numpy as np
import pytest

from curbside.errors import DataError, ParameterError
from curbside.harmonise.voxel import VoxelGrid, first_per_voxel, group_by_voxel, voxel_downsample


def test_keys_are_shared_exactly_where_voxels_are():
    grid = VoxelGrid(0.025, (121000.0, 487000.0, 0.0))
    a = np.array([[121000.001, 487000.001, 0.001], [121000.024, 487000.024, 0.024], [121000.026, 487000.0, 0.0]])
    k = grid.keys(a)
    assert k[0] == k[1] and k[0] != k[2]
    # the centre of a point's voxel lies within half a voxel of it
    assert np.all(np.abs(grid.centres(k) - a) <= 0.0125 + 1e-9)


def test_negative_indices_and_far_points():
    grid = VoxelGrid(0.1, (0.0, 0.0, 0.0))
    p = np.array([[-0.05, -0.15, -1.0], [0.05, 0.15, 1.0]])
    assert np.allclose(grid.centres(grid.keys(p)), [[-0.05, -0.15, -0.95], [0.05, 0.15, 1.05]])
    with pytest.raises(DataError, match="voxel grid"):
        grid.keys(np.array([[1e6, 0.0, 0.0]]))
    with pytest.raises(ParameterError):
        VoxelGrid(0.0, (0.0, 0.0, 0.0))


def test_downsample_gives_voxel_centroids():
    rng = np.random.default_rng(0)
    # 8 points in each of 27 voxels of 1 m
    centres = np.stack(np.meshgrid(*[np.arange(3) + 0.5] * 3), -1).reshape(-1, 3)
    pts = np.repeat(centres, 8, axis=0) + rng.uniform(-0.4, 0.4, (27 * 8, 3))
    out = voxel_downsample(pts, 1.0, VoxelGrid(1.0, (0.0, 0.0, 0.0)))
    assert len(out) == 27
    expected = pts.reshape(27, 8, 3).mean(axis=1)
    order = np.lexsort(out.T[::-1])
    assert np.allclose(out[order], expected[np.lexsort(expected.T[::-1])])


def test_grouping_first_seen_order_and_first_point():
    keys = np.array([5, 3, 5, 7, 3, 3])
    group, uniq = group_by_voxel(keys)
    assert uniq.tolist() == [5, 3, 7] and group.tolist() == [0, 1, 0, 2, 1, 1]
    assert first_per_voxel(keys).tolist() == [True, True, False, True, False, False]


def test_key_index_finds_each_key_and_refuses_the_others():
    from curbside.harmonise.voxel import KeyIndex

    rng = np.random.default_rng(5)
    keys = np.unique(rng.integers(-2**62, 2**62, 5000))
    query = np.concatenate([keys[rng.integers(0, len(keys), 3000)], rng.integers(-2**62, 2**62, 3000),
                            np.repeat(keys[:3], 4), [keys[0] + 1] * 3])  # runs of one key, and absent ones
    pos = np.minimum(np.searchsorted(keys, query), len(keys) - 1)
    want = np.where(keys[pos] == query, pos, -1)
    assert np.array_equal(KeyIndex(keys).lookup(query), want)
    assert (want >= 0).sum() >= 3000 and (want == -1).sum() >= 3  # both kinds were asked
    assert np.array_equal(KeyIndex(np.zeros(0, np.int64)).lookup(query[:5]), np.full(5, -1))
