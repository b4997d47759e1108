"""The simulator's parameters: one light module (no numba, no scene code) that the CLI builds its
options from, re-exported where the models use them."""
from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from curbside.errors import ParameterError
from curbside.simulate.params import RideParams, StreetParams


def test_the_parameters_and_the_simulate_parser_import_without_numba():
    code = ("import sys, curbside.simulate.params, curbside.cli.simulate as c, argparse\n"
            "c.add_parser(argparse.ArgumentParser().add_subparsers())\n"
            "print('numba' in sys.modules, 'curbside.simulate.scene' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_models_use_the_same_declarations():
    from curbside.simulate import ride, scene

    assert scene.StreetParams is StreetParams and ride.RideParams is RideParams


def test_declarations_validate_and_stay_frozen():
    with pytest.raises(ParameterError, match="speed_min"):
        RideParams(speed_min=8.0, speed_max=4.0)
    with pytest.raises(ParameterError, match="sidewalk_sides"):
        StreetParams(sidewalk_sides="middle")
    with pytest.raises(ParameterError, match="road_width"):
        StreetParams(road_width=100.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        RideParams().speed_max = 1.0  # type: ignore[misc]
    assert RideParams(azimuth_step_deg=0.2).columns == 1800


def test_unset_street_fields_are_drawn_from_their_range():
    import numpy as np

    drawn = StreetParams(road_width=7.0).resolved(np.random.default_rng(0))
    assert drawn.road_width == 7.0
    assert drawn.curve_fraction is not None and 0.0 <= drawn.curve_fraction <= 0.6
    assert drawn == StreetParams(road_width=7.0).resolved(np.random.default_rng(0))
