"""The road parameters (curbside.roads.params): one declaration per stage part drives the Python call,
the CLI options and validation; the module imports without numba."""
from __future__ import annotations

import argparse
import dataclasses
import pickle
import subprocess
import sys

import pytest

from curbside.errors import ParameterError, RunBudgetError
from curbside.params import set_memory_limit
from curbside.roads import params as road_params
from curbside.roads.params import BranchParams, FusionParams, RoadParams, SplitParams


def test_angles_carry_their_unit_and_the_parts_do_not_overlap():
    names = [[f.name for f in dataclasses.fields(cls)] for cls in (SplitParams, BranchParams, FusionParams)]
    assert "angle_threshold_deg" in names[0] and "branch_step_deg" in names[1]
    assert not any(n in ("angle_threshold", "branch_step") for part in names for n in part)
    flat = [n for part in names for n in part]
    assert len(flat) == len(set(flat)) == 27


def test_cli_options_come_from_the_declarations():
    parser = argparse.ArgumentParser()
    road_params.add_arguments(parser)
    args = parser.parse_args(["--angle-threshold-deg", "20", "--branch-step-deg", "0", "--curb-smoothing", "2.5"])
    p = road_params.from_args(args)
    assert p.split.angle_threshold_deg == 20.0 and p.branch.branch_step_deg == 0.0 and p.fusion.curb_smoothing == 2.5
    assert p.split.strip_width == SplitParams().strip_width  # the others at their declared defaults
    assert "--angle-threshold-deg" in parser.format_help() and "--branch-step-deg" in parser.format_help()


def test_a_bad_value_names_its_option():
    parser = argparse.ArgumentParser()
    road_params.add_arguments(parser)
    with pytest.raises(ParameterError, match="^--strip-width "):
        road_params.from_args(parser.parse_args(["--strip-width", "-1"]))


def test_a_branch_step_too_fine_is_refused_and_zero_is_off():
    with pytest.raises(ParameterError, match="branch_step_deg = 0.01 .* 0 \\(off\\) or >= 2"):
        BranchParams(branch_step_deg=0.01)
    assert BranchParams(branch_step_deg=0.0).branch_step_deg == 0.0


def test_a_strip_grid_past_the_memory_limit_is_refused_when_made():
    set_memory_limit("1M")
    try:
        with pytest.raises(RunBudgetError, match="--strip-width"):
            SplitParams(strip_width=0.01, segment_length=0.1)
    finally:
        set_memory_limit(None)


def test_the_composite_holds_its_parts_and_pickles():
    p = RoadParams(split=SplitParams(max_along=30.0), fusion=FusionParams(curb_smoothing=0.0))
    assert p.split.max_along == 30.0 and p.fusion.curb_smoothing == 0.0 and p.branch == BranchParams()
    with pytest.raises(AttributeError):
        p.max_along  # no flat reads: each field lives in one part
    assert pickle.loads(pickle.dumps(p)) == p
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.split.min_step = 1.0  # type: ignore[misc]


def test_the_parameters_import_without_numba():
    code = "import sys, curbside.roads.params, curbside.cli.roads; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
