"""The ISPRS filter-test samples (Sithole & Vosselman 2004): one parameter set for all samples.

Bounds are the total errors measured with these parameter sets plus a margin; a regression
in either filter fails here.  The CSF paper reports 4.39 % mean over its samples (tuned per sample).
"""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside.evaluation.ground import ground_errors
from curbside.ground import AIRBORNE_PARAMS, classify_ground

from ..conftest import shared_file

# One parameter set for every sample (benchmarks/ground_bench.py --isprs prints the table).
ISPRS_CSF = AIRBORNE_PARAMS["csf"]
ISPRS_SMRF = AIRBORNE_PARAMS["smrf"]
# sample -> (CSF bound, SMRF bound), total error in percent: measured (CSF 13.89, 6.06, 7.50,
# 5.60, 7.92, mean 8.19; SMRF slope 0.05 with the plane refinement and the terrain-segment test
# (terrain slope 0.2, gradient 0.7): 8.86, 1.42, 1.29, 2.65, 1.67, mean 3.18; before the segment
# test, slope 0.125: 8.81, 1.73, 1.62, 2.97, 2.54, mean 3.53) plus a margin.
# benchmarks/ground_loo.py --segments gives the leave-one-out figure (each sample with the settings
# best on the other four): 3.41 %.
BOUNDS = {
    "samp11": (15.5, 9.5),
    "samp21": (7.0, 1.8),
    "samp31": (8.5, 1.6),
    "samp51": (6.5, 3.0),
    "samp61": (9.0, 2.2),
}


@pytest.mark.parametrize("sample", sorted(BOUNDS))
def test_isprs_sample_total_error(sample):
    cloud = curbside.read(shared_file(f"isprs/{sample}-utm.laz"))
    truth = cloud["classification"]
    csf_bound, smrf_bound = BOUNDS[sample]
    csf = ground_errors(classify_ground(cloud, "csf", ISPRS_CSF).mask, truth)
    smrf = ground_errors(classify_ground(cloud, "smrf", ISPRS_SMRF).mask, truth)
    assert csf["total_error"] < csf_bound, csf
    assert smrf["total_error"] < smrf_bound, smrf


def test_isprs_mean_total_error_of_smrf_is_below_3_3_percent():
    errors = []
    for sample in sorted(BOUNDS):
        cloud = curbside.read(shared_file(f"isprs/{sample}-utm.laz"))
        errors.append(ground_errors(classify_ground(cloud, "smrf", ISPRS_SMRF).mask, cloud["classification"])["total_error"])
    assert np.mean(errors) < 3.3, errors  # 3.53 without the terrain-segment test


def test_isprs_mean_total_error_of_the_tiled_fallback_is_below_3_7_percent():
    """What a tiled airborne run runs (the tile engine equals the untiled run of the same settings,
    test_cli_tiled.py): the previous airborne SMRF, measured 3.53 % mean in-sample (3.71 % leave-one-out,
    benchmarks/ground_loo.py --tiled)."""
    from curbside.ground.params import AIRBORNE_TILED_SMRF

    errors = []
    for sample in sorted(BOUNDS):
        cloud = curbside.read(shared_file(f"isprs/{sample}-utm.laz"))
        mask = classify_ground(cloud, "smrf", AIRBORNE_TILED_SMRF).mask
        errors.append(ground_errors(mask, cloud["classification"])["total_error"])
    assert np.mean(errors) < 3.7, errors
