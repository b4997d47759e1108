"""A kerb running obliquely across its segment: its line along the segment, and the curb read
toward a neighbour whose curb steps farther off than the tolerance where the kerb heads there."""
import numpy as np

from curbside.roads import strips

W = 0.25  # strip width, m
N_STRIP = 40


def _cells(ad, h):
    strip = np.minimum((ad / W).astype(np.int64), N_STRIP - 1)
    order = np.argsort(strip, kind="stable")
    starts = np.searchsorted(strip[order], np.arange(N_STRIP + 1))
    return starts, order, h[order]


def _oblique_segment(kerb0, kerb1, seed=0):
    """Points on one 4 m segment: road (h 0) inside a kerb running from kerb0 (frac -0.5) to kerb1
    (frac 0.5), sidewalk 0.12 m up behind it."""
    rng = np.random.default_rng(seed)
    frac = rng.uniform(-0.5, 0.5, 4000)
    ad = rng.uniform(0.0, 8.0, 4000)
    kerb = kerb0 + (kerb1 - kerb0) * (frac + 0.5)
    h = np.where(ad >= kerb, 0.12, 0.0) + rng.normal(0.0, 0.005, 4000)
    return ad, h, frac


def test_curb_lines_fits_an_oblique_kerb():
    ad, h, frac = _oblique_segment(4.4, 3.4)
    starts, order, sorted_h = _cells(ad, h)
    line = strips.curb_lines(starts, order, sorted_h, ad, frac, np.array([0]), N_STRIP, np.array([0.06]),
                             np.array([3.9]), W, 1.0, 4, 0.15)
    assert abs(line[0, 0] - 3.9) < 0.1
    assert abs(line[0, 1] - (-1.0)) < 0.15


def test_curb_lines_none_without_a_kerb():
    rng = np.random.default_rng(1)
    ad = rng.uniform(0.0, 8.0, 3000)
    frac = rng.uniform(-0.5, 0.5, 3000)
    h = rng.normal(0.0, 0.005, 3000)  # flat: no points above the mid-level
    starts, order, sorted_h = _cells(ad, h)
    line = strips.curb_lines(starts, order, sorted_h, ad, frac, np.array([0]), N_STRIP, np.array([0.06]),
                             np.array([3.9]), W, 1.0, 4, 0.15)
    assert np.isnan(line).all()


def test_curb_read_toward_a_stepped_neighbour_only_where_the_kerb_heads_there():
    curb = np.array([4.0, 4.0, 3.05])  # one side, three segments: the last steps 0.95 m in
    present = np.ones(3, bool)
    # No line (or a flat one): the step is a change of the edge, the segment keeps its own curb.
    assert strips.curb_at(curb, present, 1, 3, 0.5, 0.4, np.nan, 0.4) == 4.0
    assert strips.curb_at(curb, present, 1, 3, 0.5, 0.4, -0.1, 0.4) == 4.0
    # The segment's own kerb drifts 0.7 m inward along it: read toward the neighbour.
    assert abs(strips.curb_at(curb, present, 1, 3, 0.5, 0.4, -0.7, 0.4) - 3.525) < 1e-9
    # Drifting outward, away from it: not.
    assert strips.curb_at(curb, present, 1, 3, 0.5, 0.4, 0.7, 0.4) == 4.0
    # A step far beyond the drift (a mouth): not.
    assert strips.curb_at(np.array([4.0, 4.0, 1.0]), present, 1, 3, 0.5, 0.4, -0.7, 0.4) == 4.0
    # Backward (frac < 0): the kerb heading outward toward a wider previous segment.
    back = np.array([4.95, 4.0, 4.0])
    assert abs(strips.curb_at(back, present, 1, 3, -0.5, 0.4, -0.7, 0.4) - 4.475) < 1e-9
