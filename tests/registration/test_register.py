"""register_scan on a small synthetic walk with known drift: the drift is undone, residuals and
leave-one-out residuals are reported, bad control points are refused in one line."""
import dataclasses

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.errors import CRSError, DataError
from curbside.registration import ControlPoints, Registration, RegistrationParams, coarse_match, register_scan

from . import synthetic as S

FAST = RegistrationParams(fit_points=40_000, drift_iterations=5)


@pytest.fixture(scope="module")
def walk():
    cloud, true = S.walk(points_per_frame=120)
    corners = S.dash_corners()
    gcp_idx = np.arange(0, len(corners), 3)
    rng = np.random.default_rng(1)
    gnss = S.to_national(corners[gcp_idx]) + rng.normal(0, 0.005, (len(gcp_idx), 3))
    control = ControlPoints([f"g{i}" for i in range(len(gcp_idx))], gnss, "EPSG:7415")
    observed = S.observed_corners(cloud, true, corners)
    return cloud, true, control, observed


@pytest.fixture(scope="module")
def registered(walk):
    cloud, _, control, observed = walk
    return register_scan(cloud, control, FAST, corners=observed)


def _rmse(e):
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))


def test_drift_is_corrected_far_below_a_rigid_fit(walk, registered):
    cloud, true, _, _ = walk
    truth = S.to_national(true)
    fitted = _rmse(registered.apply(cloud.xyz, cloud["gps_time"]) - truth)
    rigid = _rmse(cloud.xyz @ registered.rigid_transform[:3, :3].T + registered.rigid_transform[:3, 3] - truth)
    assert rigid > 0.1       # the 0.3 m vertical drift a rigid transform cannot absorb
    assert fitted < 0.02


def test_residuals_and_leave_one_out(registered, walk):
    control = walk[2]
    assert registered.residuals.shape == (len(control), 3)
    s = registered.summary()
    assert s["matched"] == len(control)
    assert s["loo_rmse_3d_m"] >= s["rmse_3d_m"] * 0.9   # held-out points are predicted, not fitted
    assert s["loo_rmse_3d_m"] < 0.04 < s["rigid_loo_rmse_3d_m"]
    assert registered.crs.to_epsg() == 7415


def test_the_fit_reports_where_its_plan_has_no_evidence(walk):
    # colour gone after 70 s (no paint ramps pair there) and no control point after 82 s: the end of
    # the walk rests on the smoothness prior alone, and the fit says so
    cloud, true, control, observed = walk
    cloud = cloud.copy()
    t = cloud["gps_time"]
    rgb = cloud["rgb"].copy()
    rgb[t > 70] = rgb[t > 70].mean(axis=0).astype(rgb.dtype)
    cloud["rgb"] = rgb
    reg = register_scan(cloud, control, FAST, corners=observed)
    last_control = max(reg.stats["corner_times"])
    spans = reg.stats["drift_fit"]["plan_unsupported_s"]
    assert last_control < 100 and len(spans) == 1
    a, b = spans[0]
    assert last_control + 5 <= a <= last_control + 10 and b == pytest.approx(float(t.max()), abs=1.0)
    # there the plan is held to the rigid fit (unsupported_prior_xy), not carried level from the last
    # supported time: its correction is smaller than without that prior
    import dataclasses

    hold = register_scan(cloud, control, dataclasses.replace(FAST, unsupported_prior_xy=0.02), corners=observed)
    knots = reg.drift.times
    held, carried = hold.drift.coeffs[:, :2], reg.drift.coeffs[:, :2]
    late = knots > a + 10
    assert np.abs(held[late]).max() < 0.8 * np.abs(carried[late]).max()


def test_json_round_trip_maps_points_the_same(registered, walk):
    cloud = walk[0]
    back = Registration.from_json(registered.to_json())
    xyz, t = cloud.xyz[:1000], cloud["gps_time"][:1000]
    assert np.allclose(back.apply(xyz, t), registered.apply(xyz, t), atol=1e-9)
    assert back.crs.equals(registered.crs)


def test_saved_sidecar_is_stamped_and_reads_back(registered, walk, tmp_path):
    import json

    cloud = walk[0]
    path = registered.save(tmp_path / "reg.json")
    doc = json.loads(path.read_text())
    assert doc["provenance"]["software"] == "curbside" and doc["provenance"]["version"]
    back = Registration.from_json(doc)
    xyz, t = cloud.xyz[:500], cloud["gps_time"][:500]
    assert np.allclose(back.apply(xyz, t), registered.apply(xyz, t), atol=1e-9)


def test_coarse_match_finds_the_corners_without_correspondences():
    corners = S.dash_corners()
    rng = np.random.default_rng(3)
    pick = rng.permutation(len(corners))[:8]
    gcp = np.vstack([S.to_national(corners[pick]), S.to_national([[10.0, 30.0, 0.0]])])  # + one point on no corner
    observed = S.apply_drift(corners, np.full(len(corners), 40.0))
    match = coarse_match(observed, gcp, seed=1)
    found = dict(zip(match.pairs[:, 0], match.pairs[:, 1]))
    assert len(found) == 8 and all(found[k] == pick[k] for k in range(8))


def test_fewer_than_three_control_points(walk):
    cloud, _, control, observed = walk
    with pytest.raises(DataError, match="at least 3 usable control points"):
        register_scan(cloud, control.subset([0, 1]), FAST, corners=observed)


def test_control_points_elsewhere_or_in_another_crs(walk):
    cloud, _, control, observed = walk
    centre = control.xyz.mean(axis=0)
    elsewhere = ControlPoints(control.ids, centre + 1.7 * (control.xyz - centre), "EPSG:7415")  # another layout
    with pytest.raises(DataError, match="control points"):
        register_scan(cloud, elsewhere, FAST, corners=observed)
    utm = ControlPoints(control.ids, control.xyz + [480000, 5260000, 0], "EPSG:7415")
    with pytest.raises(CRSError, match="as declared"):
        register_scan(cloud, utm, FAST, corners=observed)


def test_control_points_on_markings_not_found_are_refused_with_the_check_to_make():
    # seed 44's case: two control points on one dash end (0.15 m apart, too short a baseline to
    # turn by) lie on found corners, the others on a line (6 m off) the markings stage did not accept
    corners = S.dash_corners()
    found = corners[:8]
    gcp = np.vstack([S.to_national(corners[1:3]), S.to_national([[2.0, -6.0, 0.0], [11.3, -6.2, 0.0], [20.7, -5.9, 0.0]])])
    with pytest.raises(DataError, match=r"none of the \d+ pairs of the 5 control points .* 8 marking corners.*"
                                        r"markings stage did not accept.*curbside markings"):
        coarse_match(S.apply_drift(found, np.full(len(found), 40.0)), gcp, seed=1)


def test_no_markings(walk):
    cloud, _, control, _ = walk
    with pytest.raises(DataError, match="no markings"):
        register_scan(cloud, control, FAST, corners=np.zeros((0, 3)))


def test_without_gps_time_one_rigid_transform(walk):
    cloud, _, control, observed = walk
    plain = cloud.copy()
    del plain.columns["gps_time"]
    reg = register_scan(plain, control, FAST, corners=observed)
    assert reg.drift is None
    assert np.allclose(reg.apply(plain.xyz[:10]), plain.xyz[:10] @ reg.transform[:3, :3].T + reg.transform[:3, 3])


def test_national_ground_anchors_the_heights(walk):
    cloud, true, control, observed = walk
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-1, 25, 3000), rng.uniform(-1, 7, 3000)
    ground = np.column_stack([x, y, S._height(x, y)])
    als = Cloud(S.to_national(ground), {"classification": np.full(len(x), 2, np.uint8)}, crs="EPSG:7415")
    reg = register_scan(cloud, control, FAST, corners=observed, national=als)
    e = reg.apply(cloud.xyz, cloud["gps_time"]) - S.to_national(true)
    assert np.sqrt(np.mean(e[:, 2] ** 2)) < 0.01
    assert reg.stats["drift_fit"]["national_ground_points"] > 1000
    far = Cloud(als.xyz + [500.0, 0, 0], crs="EPSG:7415")
    with pytest.raises(DataError, match="does not overlap"):
        register_scan(cloud, control, FAST, corners=observed, national=far)


def test_too_few_control_points_on_a_repeating_pattern_are_ambiguous():
    corners = S.dash_corners()
    line = corners[np.abs(corners[:, 1] - 1.5) < 0.1]            # one dashed line: every 6 m the same
    gcp = S.to_national(line[[4, 5]])                              # two corners of one dash
    gcp = np.vstack([gcp, S.to_national(line[[6]])])
    with pytest.raises(DataError, match="more than one place"):
        coarse_match(line, gcp)


def test_the_scans_footprint_tells_a_repeating_pattern_apart():
    from curbside.registration.coarse import Footprint

    corners = S.dash_corners()
    line = corners[np.abs(corners[:, 1] - 1.5) < 0.1]            # dashes at x = 0, 9, 18
    gcp = S.to_national(line[[4, 5, 8]])     # x = 9, 12, 18: also x = 0, 3, 9 (shifted) and 21, 18, 12 (turned)
    with pytest.raises(DataError, match="more than one place"):
        coarse_match(line, gcp)
    # the scan saw x in [6, 19.5] only: the other two hypotheses put a point outside it
    xy = np.stack(np.meshgrid(np.arange(6.0, 19.5, 0.2), np.arange(0.0, 3.0, 0.2)), axis=-1).reshape(-1, 2)
    match = coarse_match(line, gcp, footprint=Footprint.from_points(xy))
    # the right place (collinear points on a 0.15 m dash may land on either long edge: both are on it)
    assert sorted(line[match.pairs[:, 1], 0].tolist()) == [9.0, 12.0, 18.0]
    # a footprint over the whole line leaves the tie: still refused
    whole = np.stack(np.meshgrid(np.arange(-1.0, 24.0, 0.2), np.arange(0.0, 3.0, 0.2)), axis=-1).reshape(-1, 2)
    with pytest.raises(DataError, match="inside the scanned area either way"):
        coarse_match(line, gcp, footprint=Footprint.from_points(whole))


def test_pairs_and_rigid_fit_are_settled_together():
    from curbside.registration.coarse import _assign, refine_assignment

    corners = S.dash_corners()
    line = corners[np.abs(corners[:, 1] - 1.5) < 0.1]               # 0.15 m wide dashes: neighbours 0.15 m apart
    gcp = S.to_national(line) + np.random.default_rng(4).normal(0, 0.003, (len(line), 3))
    truth = np.eye(4)
    c, s = np.cos(S.NATIONAL_YAW), np.sin(S.NATIONAL_YAW)
    truth[:2, :2] = [[c, -s], [s, c]]
    truth[:3, 3] = S.NATIONAL_OFFSET
    # a start turned by 0.57 degrees about the line's middle: the dash ends 10 m out are 0.1 m off
    a = 0.010
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    mid = np.eye(4)
    mid[:2, 3] = -line[:, :2].mean(axis=0)
    start = truth @ np.linalg.inv(mid) @ turn @ mid
    centre = gcp.mean(axis=0)
    once = _assign(np.c_[line, np.ones(len(line))] @ start.T[:, :3] - centre, gcp - centre, 0.15, 1.0)
    assert len(once) < len(line) or np.any(once[:, 0] != once[:, 1])    # one assignment gets some wrong
    T, pairs, rms = refine_assignment(line, gcp, [start], 0.15, 1.0)
    assert len(pairs) == len(line) and np.all(pairs[:, 0] == pairs[:, 1])
    assert rms < 0.01 and np.allclose(T[:3, 3], truth[:3, 3], atol=0.02)


def _sites_scan():
    """A bare 32 m x 6 m scan (no time: one rigid fit) and the corners the markings stage found on
    it: six dash ends (two corners 0.15 m apart each) whose plan distances all differ."""
    x, y = np.meshgrid(np.arange(-1.0, 31.0, 0.1), np.arange(-3.0, 3.0, 0.1))
    cloud = Cloud(np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]))
    sites = [(2.0, -1.5), (7.3, -1.5), (15.1, -1.5), (23.8, -1.5), (4.4, 1.5), (18.6, 1.5)]
    corners = np.array([(sx, sy + dy, 0.0) for sx, sy in sites for dy in (-0.075, 0.075)])
    return cloud, corners


def _ends(*xy):
    return np.array([(x, y + dy, 0.0) for x, y in xy for dy in (-0.075, 0.075)])


def test_a_few_control_points_matched_in_the_wrong_place_are_refused():
    # dev walk 921's case: of 11 control points, two dash ends' (4) lie 5.3 m along the line from two
    # dash ends the scan shows, the other 7 on worn paint the markings stage did not accept; the right
    # place pairs two (one dash end: no baseline to turn by), the wrong one four: refused, not
    # registered 5.3 m off
    cloud, corners = _sites_scan()
    worn = [(26.0, -1.425, 0.0), (11.0, 1.575, 0.0), (28.5, 1.5, 0.0), (13.9, -1.5, 0.0), (1.0, 1.5, 0.0),
            (17.0, -1.425, 0.0), (9.0, 1.425, 0.0)]
    true_local = np.vstack([_ends((7.3, -1.5), (20.4, -1.5)), worn])
    control = ControlPoints([f"g{i}" for i in range(11)], S.to_national(true_local), "EPSG:7415")
    with pytest.raises(DataError, match=r"^only 4 of 11 control points match a marking corner or post foot of the "
                                        r"scan \(--min-matched-share 0\.5\): the match is likely in the wrong place; "
                                        r"check --crs and the control file"):
        register_scan(cloud, control, FAST, corners=corners)
    reg = register_scan(cloud, control, dataclasses.replace(FAST, min_matched_share=0.3), corners=corners)
    assert np.linalg.norm(reg.transform[:2, 3] - S.to_national([[5.3, 0.0, 0.0]])[0, :2]) < 0.01  # what it held back
    assert reg.stats["control_inside_scan"] == 10             # (-4.3, 1.5) falls off the scan
    with pytest.raises(DataError, match=r"only 10 of 11 control points lie inside the scanned area under that match "
                                        r"\(--min-inside-share 0\.95\): the match is likely in the wrong place"):
        register_scan(cloud, control, dataclasses.replace(FAST, min_matched_share=0.3, min_inside_share=0.95),
                      corners=corners)


def test_a_match_in_the_right_place_with_many_control_points_on_worn_paint_is_kept():
    # 7 of 12 on found corners (dev walks 912, 919, 922 matched 0.58 of theirs), 5 on worn paint
    cloud, corners = _sites_scan()
    true_local = np.vstack([_ends((2.0, -1.5), (7.3, -1.5), (15.1, -1.5)), [(4.4, 1.425, 0.0)],
                            _ends((11.0, 1.5), (26.0, -1.5)), [(28.5, 1.5, 0.0)]])
    control = ControlPoints([f"g{i}" for i in range(12)], S.to_national(true_local), "EPSG:7415")
    reg = register_scan(cloud, control, FAST, corners=corners)
    assert reg.summary()["matched"] == 7 and reg.stats["control_inside_scan"] == 12
    assert np.abs(reg.apply(true_local[:7]) - control.xyz[:7]).max() < 1e-6
