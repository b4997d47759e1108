"""extract_markings on synthetic painted roads: corners, pattern, shadows, false patches."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.errors import DataError
from curbside.markings import MarkingParams, extract_markings

from .scenes import painted_cloud, rect, road

HEADING = np.radians(12.0)


def _dash_scene(centres_along, heading=HEADING, length=27.0, extra=(), **kw):
    xy, z, u, v = road(length=length, heading=heading)
    origin = np.array([100.0, 50.0])
    dashes = [rect(origin + s * u, heading, 3.0, 0.15) for s in centres_along]
    return painted_cloud(xy, z, dashes + [origin + p[0] * u + p[1] * v for p in extra], **kw), dashes, u, v


def _match(result, truth_poly, status="accepted"):
    c = truth_poly.mean(axis=0)
    hits = [m for m in result.markings if m.status == status and np.hypot(*(m.centroid[:2] - c)) < 0.5]
    assert hits, f"no {status} marking at {c}: {[(m.kind, m.status, m.reason) for m in result.markings]}"
    return hits[0]


def test_two_dashes_of_a_line_are_accepted_with_centimetre_corners():
    cloud, dashes, _, _ = _dash_scene([6.0, 18.0], length=24.0)
    result = extract_markings(cloud)
    assert result.source == "rgb"
    for truth in dashes:
        m = _match(result, truth)
        assert m.kind == "dash"
        assert m.corners.shape == (4, 3) and m.centroid.shape == (3,)
        err = np.linalg.norm(m.corners[:, :2] - truth, axis=1)  # same corner order as the truth
        assert err.max() < 0.025, err
        assert abs(m.length - 3.0) < 0.03 and abs(m.width - 0.15) < 0.015
        assert abs(m.heading - HEADING) < np.radians(0.5)
        # heights come from the road under the marking (z = 2 + 0.01 along)
        assert np.all(np.abs(m.corners[:, 2] - 2.0 - 0.01 * ((m.corners[:, :2] - [100, 50]) @ [np.cos(HEADING), np.sin(HEADING)])) < 0.01)


def test_shadow_across_a_dash_does_not_lose_it():
    xy, z, u, v = road(length=24.0, heading=HEADING)
    o = np.array([100.0, 50.0])
    dashes = [rect(o + 6 * u, HEADING, 3.0, 0.15), rect(o + 18 * u, HEADING, 3.0, 0.15)]
    shadow = rect(o + 5.0 * u, HEADING + 0.7, 3.0, 2.0)  # a hard shadow over half the first dash
    result = extract_markings(painted_cloud(xy, z, dashes, shadow=shadow, shadow_factor=0.35))
    m = _match(result, dashes[0])
    assert m.kind == "dash"
    assert np.linalg.norm(m.corners[:, :2] - dashes[0], axis=1).max() < 0.04


def test_false_patches_are_rejected_and_a_missing_dash_is_predicted():
    xy, z, u, v = road(length=27.0, width=3.0, heading=HEADING)
    o = np.array([100.0, 50.0])
    dashes = [rect(o + s * u, HEADING, 3.0, 0.15) for s in (1.6, 25.6)]  # the dash at 13.6 is not painted
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    blob = o + 8.0 * u + 0.8 * v + np.column_stack([0.4 * np.cos(ang), 0.25 * np.sin(ang)])
    strip = rect(o + 18.0 * u - 0.8 * v, HEADING, 2.0, 0.35)
    gap_dash = rect(o + 7.6 * u, HEADING, 3.0, 0.15)  # dash-shaped, but in the gap of the line
    result = extract_markings(painted_cloud(xy, z, dashes + [blob, strip, gap_dash]))
    for truth in dashes:
        assert _match(result, truth).kind == "dash"
    for fake in (blob, strip, gap_dash):
        assert _match(result, fake, "rejected").reason
    missing = _match(result, rect(o + 13.6 * u, HEADING, 3.0, 0.15), "missing")
    assert missing.kind == "dash" and abs(missing.length - 3.0) < 1e-9


def test_solid_line_is_accepted_as_solid_pieces():
    xy, z, u, v = road(length=14.0, heading=HEADING)
    o = np.array([100.0, 50.0])
    line = rect(o + 7.0 * u + 0.5 * v, HEADING, 12.0, 0.15)
    result = extract_markings(painted_cloud(xy, z, [line]))
    solids = [m for m in result.accepted if m.kind == "solid"]
    assert len(solids) >= 2
    assert sum(m.length for m in solids) == pytest.approx(12.0, abs=0.1)
    assert all(abs(m.width - 0.15) < 0.02 for m in solids)


def test_intensity_path_finds_the_same_dashes():
    cloud, dashes, _, _ = _dash_scene([6.0, 18.0], length=24.0, intensity=True)
    result = extract_markings(cloud)
    assert result.source == "intensity"
    for truth in dashes:
        m = _match(result, truth)
        assert m.source == "intensity" and m.kind == "dash"
        assert np.linalg.norm(m.corners[:, :2] - truth, axis=1).max() < 0.03


def test_a_cloud_without_colour_or_intensity_is_a_clear_error():
    cloud = Cloud(np.random.default_rng(0).uniform(0, 5, (1000, 3)))
    with pytest.raises(DataError, match=r"no rgb or intensity column: marking extraction needs colour \(RGB\) or LiDAR intensity"):
        extract_markings(cloud)
    with pytest.raises(DataError, match="no rgb column"):
        extract_markings(Cloud(cloud.xyz, {"intensity": np.ones(1000, np.uint16)}), MarkingParams(source="rgb"))


def test_a_dash_cut_by_a_narrow_shadow_is_joined_again():
    xy, z, u, v = road(length=24.0, heading=HEADING)
    o = np.array([100.0, 50.0])
    dashes = [rect(o + 6 * u, HEADING, 3.0, 0.15), rect(o + 18 * u, HEADING, 3.0, 0.15)]
    pole_shadow = rect(o + 6.6 * u, HEADING + np.pi / 2, 3.0, 0.15)  # a pole's shadow across the first dash
    result = extract_markings(painted_cloud(xy, z, dashes, shadow=pole_shadow, shadow_factor=0.15))
    m = _match(result, dashes[0])
    assert m.kind == "dash" and abs(m.length - 3.0) < 0.05


def test_real_ahn_tile_intensity_noise_is_not_taken_for_markings():
    """The AHN sample (about 0.28 m between points) does not resolve 0.15 m lines; its intensity
    blotches must come out rejected, not as dashes."""
    import curbside
    from ..conftest import shared_file

    cloud = curbside.read(shared_file("ahn/ahn_2386_9702.laz"))
    result = extract_markings(cloud)
    assert result.source == "intensity"
    assert result.stats["resolution"] > 0.2  # the pixel follows the point spacing
    assert not [m for m in result.accepted if m.kind == "dash"]


def test_a_clean_dash_outline_simplifies_to_four_corners():
    cloud, dashes, _, _ = _dash_scene([6.0, 18.0], length=24.0)
    m = _match(extract_markings(cloud), dashes[0])
    assert m.dp_vertices == 4 and m.painted_corners.all()


def test_a_worn_dash_where_the_pattern_needs_one_is_confirmed():
    xy, z, u, v = road(length=27.0, heading=HEADING)
    o = np.array([100.0, 50.0])
    dashes = [rect(o + s * u, HEADING, 3.0, 0.15) for s in (1.6, 13.6, 25.6)]
    cloud = painted_cloud(xy, z, dashes)
    # wear: paint comes off the middle dash in 5 cm blotches (as the simulator wears it)
    rng = np.random.default_rng(4)
    from .scenes import ASPHALT, inside

    worn = inside(cloud.xyz[:, :2], dashes[1])
    cells = np.floor(cloud.xyz[worn, :2] / 0.05).astype(np.int64)
    _, cell_id = np.unique(cells, axis=0, return_inverse=True)
    gone = rng.uniform(size=cell_id.max() + 1) < 0.6
    rgb = cloud["rgb"].copy()
    rgb[np.flatnonzero(worn)[gone[cell_id.ravel()]]] = ASPHALT
    cloud["rgb"] = rgb
    result = extract_markings(cloud)
    m = _match(result, dashes[1])
    assert m.kind == "dash"
    assert not [x for x in result.markings if x.status == "missing"]
