"""The curb line through the segments' curbs: a kerb drifting steadily across the axis is followed
segment by segment, not pulled onto the fitted line."""
import numpy as np

from curbside.roads.curbs import consistent_curb_runs, curve_along, fit_curb_curve, side_road_curbs

CENTERS = -48.0 + 4.0 * np.arange(25)


def test_steep_steady_drift_is_a_consistent_run():
    # 0.5 m per segment exceeds the step tolerance, but each curb continues the step before it.
    assert consistent_curb_runs(3.0 + 0.5 * np.arange(6)).all()
    assert not consistent_curb_runs(np.array([3.0, 3.5, 1.0, 6.0, 2.0])).any()


def test_skewed_kerb_keeps_its_segment_curbs():
    # A kerb drifting 0.12 m per metre (some 7 degrees) across the axis, 0.48 m per segment: each
    # segment's curb is right, and the curb line the split keeps is theirs, not the fitted line's.
    curb = 3.0 + 0.12 * CENTERS
    curb[(np.abs(CENTERS) > 20) | (curb < 0.5)] = np.nan
    present = np.isfinite(curb)
    fitted = np.polyval(fit_curb_curve(CENTERS, curb, present), CENTERS)
    bad = (~np.isfinite(curb) | (np.abs(curb - fitted) > 0.4)) & ~consistent_curb_runs(curb)
    assert not (bad & present).any()


def test_side_road_curb_outside_the_line_moves_in_to_the_tolerance_only():
    # Line at 3 m. A mouth's flare found at 4 m stops at 3.4 m (line + tolerance); a curb found inside
    # the line (2 m) and a segment without one take the line; one outside within the tolerance (3.3 m)
    # keeps its own; segments not to replace keep theirs.
    line = np.full(6, 3.0)
    own = np.array([4.0, 3.1, np.nan, 2.0, 3.2, 3.3])
    replace = np.array([True, False, True, True, False, True])
    out = side_road_curbs(own, line, replace)
    assert np.allclose(out, [3.4, 3.1, 3.0, 3.0, 3.2, 3.3])
    assert np.isnan(own[2]) and own[0] == 4.0  # its input is left as it was


def test_side_road_curbs_follow_a_sloped_line():
    # The tolerance band is measured from the line at each segment, so a drifting line moves with it.
    line = 2.0 + 0.1 * np.arange(5)
    own = line + np.array([1.0, 0.2, -1.0, 5.0, 0.0])
    out = side_road_curbs(own, line, np.ones(5, bool), tolerance=0.5)
    assert np.allclose(out, line + np.array([0.5, 0.2, 0.0, 0.5, 0.0]))


def _junction_curbs(behind_corner: float) -> np.ndarray:
    # The kerb at 4.4 m ahead (s = 4 to 20, confirmed by five segments in a row); at and behind the sensor
    # a side road's mouth: lone corners at 11.2 m (s = 0), 11.9 m (s = -4), and at s = -8 one that a
    # millimetre of rounding moves (SemanticKITTI 00/000000: 5.0 m raw, 16.6 m rounded).
    curb = np.full(CENTERS.size, np.nan)
    curb[CENTERS == 0] = 11.16
    curb[CENTERS == -4] = 11.9
    curb[CENTERS == -8] = behind_corner
    ahead = (CENTERS >= 4) & (CENTERS <= 20)
    curb[ahead] = [4.35, 4.45, 4.40, 4.30, 4.40]
    return curb


def test_junction_mouth_corners_do_not_outvote_the_kerb_near_the_sensor():
    # Of the five segments nearest the sensor three are the mouth's corners; the fit still follows
    # the kerb the run ahead confirms (within the curb tolerance: a corner 0.6 m out may bend it), not the
    # mouth's 11 m, whichever side of the kerb the third corner falls.
    for corner in (5.0, 16.62, np.nan):
        curb = _junction_curbs(corner)
        present = np.isfinite(curb) | (np.abs(CENTERS) <= 20)
        at_sensor = np.polyval(fit_curb_curve(CENTERS, curb, present), 0.0)
        assert abs(at_sensor - 4.4) < 0.4, (corner, at_sensor)


def test_without_a_confirmed_run_the_nearest_segments_vote():
    # No three segments agree: the core is the median of the nearest ones, as before.
    curb = np.full(CENTERS.size, np.nan)
    curb[(CENTERS >= -8) & (CENTERS <= 8)] = [3.0, 6.0, 3.1, 6.5, 3.2]
    present = np.isfinite(curb)
    assert abs(np.polyval(fit_curb_curve(CENTERS, curb, present), 0.0) - 3.1) < 0.2


def test_curve_is_held_beyond_the_segments_that_support_it():
    # A bend fitted through the kerb at s = 4 to 32 says nothing behind the sensor: there the line
    # keeps its value at s = 4 instead of bending on; inside the span it is the curve itself.
    curve = np.array([0.001, -0.03, 4.5])
    curb = np.where((CENTERS >= 4) & (CENTERS <= 32), np.polyval(curve, CENTERS), np.nan)
    present = np.abs(CENTERS) <= 40
    out = curve_along(curve, CENTERS, curb, present)
    inside = np.isfinite(curb)
    assert np.allclose(out[inside], curb[inside])
    assert np.allclose(out[CENTERS < 4], np.polyval(curve, 4.0))
    assert np.allclose(out[CENTERS > 32], np.polyval(curve, 32.0))
