"""The registration stage's parameters: a light module, ``curbside register``'s parser is built from it alone."""
import subprocess
import sys

import pytest

import curbside.registration as registration
from curbside.errors import ParameterError
from curbside.registration import core
from curbside.registration.params import RegistrationParams


def test_the_parser_imports_no_registration_stage():
    code = ("import argparse, sys, curbside.cli.register\n"
            "curbside.cli.register.add_parser(argparse.ArgumentParser().add_subparsers())\n"
            "print(sorted(m for m in sys.modules if m.startswith('curbside.registration')), 'scipy.spatial' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['curbside.registration', 'curbside.registration.params'] False"


def test_the_package_names_resolve_lazily_to_one_declaration():
    assert core.RegistrationParams is RegistrationParams is registration.RegistrationParams
    assert registration.register_scan is core.register_scan
    for name in registration.__all__:
        assert getattr(registration, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        registration.nothing_here


def test_bad_values_are_refused():
    with pytest.raises(ParameterError, match="robust_loss"):
        RegistrationParams(robust_loss="cauchy")
    with pytest.raises(ParameterError, match="smoothness_xy_choices"):
        RegistrationParams(smoothness_xy_choices="0.001,big")
