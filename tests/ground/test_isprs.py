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
# 5.60, 7.92, mean 8.19; SMRF with the slope 0.3536 x the measured terrain steepness, the plane
# refinement and the terrain-segment test (terrain slope 0.4, gradient 0.6, link and edge 4; segments in
# 256 m blocks, ground searched within 16 m): 7.87, 1.84, 1.60, 2.38, 0.99, mean 2.94, in-sample; session 17's absolute slope 0.05 with the test:
# 8.86, 1.42, 1.29, 2.65, 1.67, mean 3.18; before the segment test, slope 0.125: 8.81, 1.73, 1.62,
# 2.97, 2.54, mean 3.53) plus a margin.  benchmarks/ground_loo.py --steepness gives the leave-one-out
# figure (each sample with every tuned setting chosen on the other four): 3.08 %.
BOUNDS = {
    "samp11": (15.5, 8.4),
    "samp21": (7.0, 2.1),
    "samp31": (8.5, 1.9),
    "samp51": (6.5, 2.7),
    "samp61": (9.0, 1.3),
}


@pytest.fixture(scope="module")
def smrf_errors():
    """Sample -> total error % of the airborne SMRF (run once for the per-sample and the mean test)."""
    errors = {}
    for sample in sorted(BOUNDS):
        cloud = curbside.read(shared_file(f"isprs/{sample}-utm.laz"))
        errors[sample] = ground_errors(classify_ground(cloud, "smrf", ISPRS_SMRF).mask, cloud["classification"])
    return errors


@pytest.mark.parametrize("sample", sorted(BOUNDS))
def test_isprs_sample_total_error(sample, smrf_errors):
    cloud = curbside.read(shared_file(f"isprs/{sample}-utm.laz"))
    csf_bound, smrf_bound = BOUNDS[sample]
    csf = ground_errors(classify_ground(cloud, "csf", ISPRS_CSF).mask, cloud["classification"])
    assert csf["total_error"] < csf_bound, csf
    assert smrf_errors[sample]["total_error"] < smrf_bound, smrf_errors[sample]


def test_isprs_mean_total_error_of_smrf_is_below_3_1_percent(smrf_errors):
    errors = [e["total_error"] for e in smrf_errors.values()]
    assert np.mean(errors) < 3.1, errors  # 2.94 measured; 3.53 for the previous airborne SMRF


def test_the_airborne_default_on_the_ahn_tile_nothing_was_tuned_on_stays_below_the_previous_setting():
    """The AHN tile in ../shared/data/ahn (its producer's class 2 as truth): 0.72 % measured, against 0.81 %
    for the previous airborne SMRF (slope 0.125, no segment test) and 0.88 % for session 17's default."""
    cloud = curbside.read(shared_file("ahn/ahn_2386_9702.laz"))
    error = ground_errors(classify_ground(cloud, "smrf", ISPRS_SMRF).mask, cloud["classification"])["total_error"]
    assert error < 0.78
