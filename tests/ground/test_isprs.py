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
# 5.60, 7.92, mean 8.19; SMRF slope 0.125 with the plane refinement: 8.81, 1.73, 1.62, 2.97, 2.54,
# mean 3.53) plus a margin.
# benchmarks/ground_loo.py gives the leave-one-out figure (each sample with the slope best on the others).
BOUNDS = {
    "samp11": (15.5, 10.0),
    "samp21": (7.0, 2.2),
    "samp31": (8.5, 2.0),
    "samp51": (6.5, 3.5),
    "samp61": (9.0, 3.0),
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


def test_isprs_mean_total_error_of_smrf_is_below_3_6_percent():
    errors = []
    for sample in sorted(BOUNDS):
        cloud = curbside.read(shared_file(f"isprs/{sample}-utm.laz"))
        errors.append(ground_errors(classify_ground(cloud, "smrf", ISPRS_SMRF).mask, cloud["classification"])["total_error"])
    assert np.mean(errors) < 3.6, errors
