"""Segmentation: known layouts in, known instances out."""
import numpy as np
import pytest

from curbside import Cloud
from curbside.errors import DataError, ParameterError
from curbside.objects.segment import SegmentParams, segment_objects

from . import shapes as S


def _owner(seg, truth_instance, k):
    """The predicted instance holding most of truth object k, and the share it holds."""
    ids, counts = np.unique(seg.instance[truth_instance == k], return_counts=True)
    counts = np.where(ids == 0, 0, counts)
    return ids[np.argmax(counts)], counts.max() / (truth_instance == k).sum()


def _assert_two_objects(seg, truth_instance, min_share_1, min_share_2):
    """Truth objects 1 and 2 each land mostly in one predicted instance, and not the same one."""
    a, share_a = _owner(seg, truth_instance, 1)
    b, share_b = _owner(seg, truth_instance, 2)
    assert a != b and share_a > min_share_1 and share_b > min_share_2, (a, b, share_a, share_b)


def test_two_separated_boxes_are_two_instances():
    rng = np.random.default_rng(0)
    xyz, _, inst = S.scene(rng, [(S.box(rng, -3, 0, 2, 1.5, 0, 1.5, 2000), 1), (S.box(rng, 3, 0, 2, 1.5, 0, 1.5, 2000), 1)])
    for split in (False, True):
        seg = segment_objects(Cloud(xyz), SegmentParams(split=split))
        assert seg.n_objects == 2
        assert len(seg.instance) == len(xyz)
        _assert_two_objects(seg, inst, 0.8, 0.8)  # not all: the lowest 0.25 m are ground
        assert not seg.instance[inst == 0].any()  # ground is not an object
        assert seg.ground[inst == 0].mean() > 0.99


def test_touching_pole_and_pedestrian_are_split():
    rng = np.random.default_rng(3)
    xyz, _, inst = S.scene(rng, [(S.pole(rng, 0, 0, n=600, height=6), 67), (S.pedestrian(rng, 0.32, 0.0), 68)])
    paper = segment_objects(xyz, SegmentParams(split=False))
    assert paper.n_objects == 1  # the paper's raster clustering joins them
    seg = segment_objects(xyz, SegmentParams(split=True))
    _assert_two_objects(seg, inst, 0.85, 0.7)  # the pole, the pedestrian


def test_bush_beside_tree_is_split():
    rng = np.random.default_rng(4)
    xyz, _, inst = S.scene(rng, [(S.tree(rng, 0, 0, trunk_height=2.5, crown_radius=2.0), 5), (S.bush(rng, 1.1, 0.3, radius=0.8), 4)])
    seg = segment_objects(xyz)
    _assert_two_objects(seg, inst, 0.85, 0.6)  # the tree, the bush


def test_long_wall_does_not_swallow_a_tree_in_front():
    rng = np.random.default_rng(5)
    wall = S.wall(rng, -9, 9, 2.0, 3.0, 8000)
    tree = S.tree(rng, 0, 0.5, n=4000, trunk_height=2.5, crown_radius=1.8)  # crown reaches through the wall plane
    xyz, _, inst = S.scene(rng, [(wall, 70), (tree, 5)])
    paper = segment_objects(xyz, SegmentParams(split=False))
    assert paper.n_objects == 1
    seg = segment_objects(xyz)
    _assert_two_objects(seg, inst, 0.85, 0.7)  # the wall, the tree


def test_scene_without_objects_and_tiny_objects():
    rng = np.random.default_rng(1)
    g = S.ground(rng)
    seg = segment_objects(g)
    assert seg.n_objects == 0 and not seg.instance.any() and seg.ground.mean() > 0.99
    # Three stray points 1 m up: fewer than min_points, dropped (instance 0) but still in the output.
    stray = np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.1], [5.0, 5.0, 1.5]])
    seg = segment_objects(np.vstack([g, stray]))
    assert seg.n_objects == 0 and len(seg.instance) == len(g) + 3
    seg = segment_objects(np.vstack([g, stray]), SegmentParams(min_points=1))
    assert seg.n_objects == 2


def test_empty_and_bad_input():
    seg = segment_objects(np.zeros((0, 3)))
    assert seg.n_objects == 0 and len(seg.instance) == 0
    xyz = np.random.default_rng(0).normal(size=(100, 3))
    xyz[5, 2] = np.nan
    with pytest.raises(DataError, match="NaN"):
        segment_objects(xyz)
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        segment_objects(np.zeros((10, 2)))
    with pytest.raises(ParameterError, match="cell_size"):
        SegmentParams(cell_size=0)


def test_sloped_ground_is_removed():
    rng = np.random.default_rng(2)
    g = S.ground(rng, n=30_000)
    g[:, 2] += 0.08 * g[:, 0]  # an 8 % slope: 1.6 m over the patch
    p = S.pole(rng, 5, 0, n=400, height=4)
    p[:, 2] += 0.08 * 5
    seg = segment_objects(np.vstack([g, p]))
    assert seg.ground[: len(g)].mean() > 0.99
    assert seg.n_objects == 1
    assert abs(seg.height_above_ground[len(g):].max() - 4.0) < 0.2


def test_given_ground_mask_is_used():
    rng = np.random.default_rng(6)
    xyz, cls, inst = S.scene(rng, [(S.pole(rng, 0, 0), 67)])
    seg = segment_objects(xyz, ground_mask=cls == 2)
    assert seg.n_objects == 1 and seg.ground[cls == 2].all()
    with pytest.raises(DataError, match="ground_mask"):
        segment_objects(xyz, ground_mask=np.ones(3, bool))


def test_curbside_ground_filter_can_replace_the_built_in_one():
    pytest.importorskip("curbside.ground")
    rng = np.random.default_rng(7)
    xyz, cls, inst = S.scene(rng, [(S.pole(rng, 0, 0), 67), (S.box(rng, 5, 5, 2, 2, 0, 1.5, 2000), 1)])
    seg = segment_objects(xyz, SegmentParams(ground_method="histogram"))
    assert seg.n_objects == 2 and seg.ground[cls == 2].mean() > 0.95
