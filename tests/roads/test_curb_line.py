"""The curb line through the segments' curbs: a kerb drifting steadily across the axis is followed
segment by segment, not pulled onto the fitted line."""
import numpy as np

from curbside.roads.split import _consistent_curb_runs, _fit_curb_curve

CENTERS = -48.0 + 4.0 * np.arange(25)


def test_steep_steady_drift_is_a_consistent_run():
    # 0.5 m per segment exceeds the step tolerance, but each curb continues the step before it.
    assert _consistent_curb_runs(3.0 + 0.5 * np.arange(6)).all()
    assert not _consistent_curb_runs(np.array([3.0, 3.5, 1.0, 6.0, 2.0])).any()


def test_skewed_kerb_keeps_its_segment_curbs():
    # A kerb drifting 0.12 m per metre (some 7 degrees) across the axis, 0.48 m per segment: each
    # segment's curb is right, and the curb line the split keeps is theirs, not the fitted line's.
    curb = 3.0 + 0.12 * CENTERS
    curb[(np.abs(CENTERS) > 20) | (curb < 0.5)] = np.nan
    present = np.isfinite(curb)
    fitted = np.polyval(_fit_curb_curve(CENTERS, curb, present), CENTERS)
    bad = (~np.isfinite(curb) | (np.abs(curb - fitted) > 0.4)) & ~_consistent_curb_runs(curb)
    assert not (bad & present).any()
