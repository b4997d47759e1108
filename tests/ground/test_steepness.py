"""SMRF's slope from the measured terrain steepness (``slope_steepness``): the measure reads a plane's
slope back, a steeper tile gets a steeper slope, and the slope it gives repeats as a plain setting."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from curbside.errors import ParameterError
from curbside.ground import SMRFParams, classify_ground
from curbside.ground.smrf import simple_morphological_filter, terrain_steepness, with_measured_slope

from .scenes import plane_with_boxes


@pytest.mark.parametrize("slope", [0.05, 0.2, 0.4])
def test_the_steepness_of_an_inclined_plane_with_boxes_is_its_slope(slope):
    xyz, _ = plane_with_boxes(slope=slope, size=60.0)
    assert terrain_steepness(xyz) == pytest.approx(slope, abs=0.02)


def test_a_steeper_tile_gets_a_steeper_slope_and_the_run_states_it():
    params = SMRFParams(slope_steepness=0.5, refine_neighbours=12)
    runs = {s: simple_morphological_filter(plane_with_boxes(slope=s, size=60.0)[0], params) for s in (0.05, 0.3)}
    for s, run in runs.items():
        assert run.info["steepness"] == pytest.approx(s, abs=0.02)
        assert run.params.slope == float(f"{0.5 * run.info['steepness']:.4g}") and run.params.slope_steepness == 0
    assert runs[0.3].params.slope > 5 * runs[0.05].params.slope


def test_the_slope_run_repeats_as_a_plain_setting_and_labels_the_boxes_as_objects():
    xyz, truth = plane_with_boxes(slope=0.1, size=60.0)
    measured = classify_ground(xyz, "smrf", SMRFParams(slope_steepness=0.7, refine_neighbours=12))
    again = classify_ground(xyz, "smrf", measured.params)
    assert np.array_equal(measured.mask, again.mask)
    assert np.count_nonzero(measured.mask != truth) / len(truth) < 0.02


def test_with_measured_slope_floors_the_slope_and_turns_the_segment_test_off_when_it_is_not_steeper():
    params = SMRFParams(slope_steepness=0.5, terrain_slope=0.4)
    assert with_measured_slope(params, 0.0).slope == params.min_measured_slope == 0.005  # a flat synthetic plane
    assert with_measured_slope(dataclasses.replace(params, min_measured_slope=0.02), 0.0).slope == 0.02
    assert with_measured_slope(params, 0.1) == dataclasses.replace(params, slope=0.05, slope_steepness=0.0)
    steep = with_measured_slope(params, 1.0)  # slope 0.5, not below the terrain slope 0.4
    assert (steep.slope, steep.terrain_slope) == (0.5, 0.0)
    assert with_measured_slope(SMRFParams(slope=0.2), 0.3) == SMRFParams(slope=0.2)  # factor 0: unchanged


def test_a_tiled_call_with_the_measured_slope_is_refused():
    xyz, _ = plane_with_boxes()
    with pytest.raises(ParameterError, match="slope_steepness measures the whole cloud"):
        simple_morphological_filter(xyz, SMRFParams(slope_steepness=0.5), origin=(0.0, 0.0))


def test_the_steepness_is_measured_at_the_steepness_slope_and_the_run_records_it():
    """The slope of the DTM run that measures the steepness is a setting (steepness_slope, the paper's 0.15):
    the run measures with the one given, and its settings carry it and the slope floor."""
    xyz, _ = plane_with_boxes(slope=0.2, size=60.0)
    low, high = (terrain_steepness(xyz, SMRFParams(steepness_slope=s)) for s in (0.05, 0.3))
    assert low != high and low == pytest.approx(0.2, abs=0.02) and high == pytest.approx(0.2, abs=0.02)
    run = classify_ground(xyz, "smrf", SMRFParams(slope_steepness=0.5, steepness_slope=0.3))
    assert run.info["steepness"] == high
    assert run.params.steepness_slope == 0.3 and run.params.min_measured_slope == 0.005
