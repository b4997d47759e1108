import json

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.main import main
from curbside.errors import DataError
from curbside.evaluation.harmonise import dtm_holdout, evaluate_run
from curbside.harmonise.compare import cloud_to_cloud, cross_profiles, plane_deviation

from .synthetic import national_cloud, scan_cloud


def _noisy_plane(n=3000, sigma=0.02, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 20, (n, 2)) + [121000.0, 487000.0]
    z = 1.0 + 0.02 * (xy[:, 0] - 121000) + rng.normal(0, sigma, n)
    return Cloud(np.column_stack([xy, z]), classification=np.full(n, 2, np.uint8), crs="EPSG:7415")


def test_dtm_holdout_rmse_is_the_noise():
    d = dtm_holdout(_noisy_plane(), folds=3)
    # a held-out point differs from the surface by its own noise (2 cm) plus the DTM's error
    assert 0.018 < d["rmse"] < 0.03 and d["covered"] > 0.99
    assert 0.018 < d["tin_rmse"] < 0.04 and len(d["rmse_per_fold"]) == 3
    with pytest.raises(DataError, match="too few"):
        dtm_holdout(_noisy_plane(20), folds=5)


def test_c2c_measures_a_known_offset_and_plane_deviation_a_known_tilt():
    ref = national_cloud()
    scan = scan_cloud()
    shifted = scan.xyz + [0.0, 0.0, 0.05]
    c2c = cloud_to_cloud(shifted, ref.xyz)
    assert c2c["signed_mean"] == pytest.approx(0.05, abs=0.01) and c2c["mean"] == pytest.approx(0.05, abs=0.01)
    corners = np.array([[121008.0, 487008.0, 0.5], [121011.0, 487008.0, 0.5], [121008.0, 487011.0, 0.5]])
    tilted = scan.xyz.copy()
    tilted[:, 2] += 0.1 * (tilted[:, 0] - 121009.5)
    dev = plane_deviation(tilted, corners)
    assert dev["rmse"] == pytest.approx(0.1 * 3.0 / np.sqrt(12), rel=0.05)  # a uniform ramp over 3 m
    profiles = cross_profiles({"scan": scan.xyz}, scan.xyz[:, :2])
    assert [p["label"] for p in profiles] == ["A", "B", "C"] and all(len(p["clouds"]["scan"][1]) for p in profiles)


def test_evaluate_a_run_without_truth(tmp_path, capsys):
    scan, nat = tmp_path / "scan.laz", tmp_path / "ahn.laz"
    curbside.write(scan_cloud(), scan)
    curbside.write(national_cloud(), nat)
    assert main(["harmonise", str(scan), str(nat), "--out", str(tmp_path / "run"), "--no-pictures"]) == 0
    row = evaluate_run(tmp_path / "run")
    assert row["table3"][0]["points"] == len(curbside.read(scan))
    assert "truth_rmse_3d" not in row  # no simulator truth beside this scan
    assert row["c2c"]["after_icp"]["mean"] < 0.02  # both lie on z = 0.5
    assert main(["evaluate", "harmonise", str(tmp_path / "run"), "--out", str(tmp_path / "ev")]) == 0
    assert json.loads((tmp_path / "ev.json").read_text())["table4"][0]["run"].endswith("run")
    assert main(["evaluate", "harmonise"]) == 2
