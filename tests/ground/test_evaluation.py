"""ISPRS error convention (Sithole & Vosselman 2004) on counts worked out by hand."""
from __future__ import annotations

import json

import numpy as np
import pytest

from curbside.errors import DataError
from curbside.evaluation.ground import ground_errors, plot_errors, write_json


def test_type_i_type_ii_total():
    # 8 ground points, 2 rejected; 4 object points, 1 accepted.
    truth = np.array([True] * 8 + [False] * 4)
    pred = np.array([True] * 6 + [False] * 2 + [True] + [False] * 3)
    e = ground_errors(pred, truth)
    assert e["type_i_error"] == pytest.approx(25.0)
    assert e["type_ii_error"] == pytest.approx(25.0)
    assert e["total_error"] == pytest.approx(100 * 3 / 12)
    assert (e["ground_kept"], e["ground_rejected"], e["object_accepted"], e["object_rejected"]) == (6, 2, 1, 3)


def test_class_codes_are_accepted():
    e = ground_errors(np.array([2, 2, 1, 6]), np.array([2, 0, 0, 0]))
    assert e["type_i_error"] == 0 and e["type_ii_error"] == pytest.approx(100 / 3)


def test_perfect_and_mismatched():
    m = np.array([True, False, True])
    assert ground_errors(m, m)["total_error"] == 0 and ground_errors(m, m)["kappa"] == pytest.approx(100)
    with pytest.raises(DataError, match="same points"):
        ground_errors(m, m[:2])


def test_report_files(tmp_path):
    e = ground_errors(np.array([True, False]), np.array([True, True]))
    j = write_json(e, tmp_path / "r.json")
    assert json.loads(j.read_text())["type_i_error"] == 50.0
    png = plot_errors({"a": e, "b": e}, tmp_path / "r.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
