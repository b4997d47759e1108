"""The pattern check's thresholds are MarkingParams fields: they reach the code that judges with
them, the command line offers them, and a value out of range is refused by name."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.errors import ParameterError
from curbside.markings import MarkingParams
from curbside.markings.arc import shows_whole_dash
from curbside.markings.neighbours import _refine, road_heading

THRESHOLDS = ("fused_min_area", "fused_min_stub", "fused_end_reach", "worn_end_slack", "neighbour_wide_ratio",
              "min_painted", "core_width", "whole_min_paint", "whole_min_bin",
              "neighbour_min_seen", "neighbour_max_bare", "road_heading_reach", "refine_shift", "refine_shift_step",
              "refine_turn_deg", "refine_turn_step_deg")


def test_whole_dash_shares_come_from_the_params():
    # 45 % white, weakest stretch 30 %: short of the default half, enough at 0.4
    assert not shows_whole_dash(0.45, 0.30, MarkingParams(accept_worn=False))
    assert shows_whole_dash(0.45, 0.30, MarkingParams(accept_worn=False, whole_min_paint=0.4))
    assert not shows_whole_dash(0.60, 0.30, MarkingParams(accept_worn=False, whole_min_bin=0.35))


def test_road_heading_reach_bounds_the_solid_line_used():
    solid = [(np.array([0.0, 5.0]), 0.2, 20.0)]  # a 20 m edge line 5 m across from the place
    assert road_heading(np.array([0.0, 0.0]), solid, MarkingParams().road_heading_reach) == pytest.approx(0.2)
    assert road_heading(np.array([0.0, 0.0]), solid, MarkingParams(road_heading_reach=4.0).road_heading_reach) is None


def test_refine_searches_the_declared_shifts_and_turns():
    tried = []

    def fits(c, h):
        tried.append((float(c[1]), float(np.degrees(h))))
        return None

    _refine((np.zeros(2), 0.0, 0.5), fits, MarkingParams())
    shifts = sorted(round(a, 6) for a, b in tried if abs(b) < 1e-9)  # across offsets of the unturned poses
    turns = sorted({round(b, 6) for _, b in tried})
    assert shifts == pytest.approx([-0.06, -0.04, -0.02, 0.0, 0.02, 0.04, 0.06])
    assert turns == pytest.approx([-1.0, -0.5, 0.0, 0.5, 1.0])
    tried.clear()
    _refine((np.zeros(2), 0.0, 0.5), fits, MarkingParams(refine_shift=0.0, refine_turn_deg=0.0))
    assert tried == [(0.0, 0.0)]


def test_thresholds_are_options_and_checked(capsys):
    from curbside.cli.main import main

    try:
        main(["markings", "--help"])
    except SystemExit:
        pass
    out = capsys.readouterr().out
    for name in THRESHOLDS:
        assert "--" + name.replace("_", "-") in out
    with pytest.raises(ParameterError, match="neighbour_max_bare"):
        MarkingParams(neighbour_max_bare=1.5)
    with pytest.raises(ParameterError, match="refine_shift_step"):
        MarkingParams(refine_shift_step=0.0)
