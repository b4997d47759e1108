"""The harmonise stage's parameters: a light module, the CLI builds its parsers from it alone."""
import subprocess
import sys

import pytest

from curbside.errors import ParameterError
from curbside.harmonise import DTMParams, HarmoniseParams
from curbside.harmonise import dtm, engine


def test_the_parameters_and_parsers_import_without_numba():
    code = ("import argparse, sys, curbside.harmonise.params, curbside.cli.harmonise, curbside.cli.dtm\n"
            "sub = argparse.ArgumentParser().add_subparsers()\n"
            "curbside.cli.harmonise.add_parser(sub); curbside.cli.dtm.add_parser(sub)\n"
            "print('numba' in sys.modules, 'curbside.harmonise.engine' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False False"


def test_engine_and_dtm_re_export_the_one_declaration():
    assert engine.HarmoniseParams is HarmoniseParams
    assert dtm.DTMParams is DTMParams


def test_bad_values_are_refused():
    with pytest.raises(ParameterError):
        HarmoniseParams(voxel_size=0.0)
    with pytest.raises(ParameterError):
        DTMParams(ground_classes="2,road")
