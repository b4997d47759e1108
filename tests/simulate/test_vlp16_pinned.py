"""A pinned VLP-16 ride: the bicycle's output of `curbside simulate ride --seed 7 --frames 3` (the
default sensor and street), as its point counts, per-class counts, coordinate sums and poses.

The HDL-64E car shares the ride's code (simulate/ride.py, raycast.py, scene.py): a change made for
the car that moves the bicycle's frames fails here instead of passing unseen. Where a change to the
VLP-16 output is meant, regenerate these numbers and say so in the commit."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.cli.simulate import ride_length
from curbside.simulate.params import RideParams, StreetParams
from curbside.simulate.ride import simulate_ride
from curbside.simulate.scene import generate_street

# per frame: point count, {curbside class code: points}, (sum x, sum y, sum z) in the sensor frame, m
PINNED = [
    (16747, {2: 2188, 5: 1154, 6: 8748, 11: 2273, 64: 523, 65: 287, 66: 21, 67: 26, 69: 195, 70: 1332},
     (-35174.96944501835, 10502.388306173892, -202.01787076934897)),
    (19415, {2: 2438, 5: 1245, 6: 9071, 11: 2165, 64: 941, 65: 368, 66: 86, 67: 38, 69: 1569, 70: 1494},
     (-20663.362685822012, 21505.934596631538, -1631.3093138123209)),
    (21621, {2: 2472, 5: 1270, 6: 9235, 11: 2179, 64: 1132, 65: 371, 66: 104, 67: 46, 69: 3297, 70: 1515},
     (-12310.204436102862, 20479.875192381594, -2140.5937848615963)),
]
# the three sensor poses (4 x 4, world frame): rotation rows and translation
POSES = [
    [[0.9989536175025604, -0.04565302194930619, -0.002733434733898196, 120903.73326797686],
     [0.0455324394870256, 0.9983719896691892, -0.034353561654432194, 488249.49213456066],
     [0.004297328578159449, 0.03419315473717933, 0.9994060041525719, 1.8541897861076229]],
    [[0.998908958199761, -0.04593901121546237, 0.008396456205676889, 120904.15575194515],
     [0.046273707201022335, 0.9978991792998866, -0.04534282715586619, 488249.51139143645],
     [-0.006295812111418299, 0.045681891392085824, 0.998936197936935, 1.8514291220803822]],
    [[0.9990576945368724, -0.039107326305508325, 0.018823921374239636, 120904.56163935573],
     [0.03993064334511007, 0.9981634865408807, -0.045554339624217455, 488249.5279701395],
     [-0.017007842564966225, 0.04626306481187155, 0.998784492333305, 1.848573977524912]],
]


@pytest.fixture(scope="module")
def ride():
    params = RideParams()
    assert ride_length(3, params) == 40.0  # the CLI's street for 3 frames
    return simulate_ride(generate_street(7, ride_length(3, params), StreetParams()), 7, params, n_frames=3)


def test_the_poses_are_pinned(ride):
    assert ride.n_frames == 3
    assert np.allclose(ride.poses[:, :3, :], np.array(POSES), rtol=0, atol=1e-9)
    assert np.array_equal(ride.poses[:, 3, :], np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))


@pytest.mark.parametrize("k", range(3))
def test_each_frame_is_pinned(ride, k):
    frame = ride.frames[k]
    count, classes, sums = PINNED[k]
    assert len(frame) == count
    codes, n = np.unique(np.asarray(frame["classification"]), return_counts=True)
    assert dict(zip(codes.tolist(), n.tolist())) == classes
    assert np.allclose(np.asarray(frame.xyz, dtype=np.float64).sum(axis=0), sums, rtol=0, atol=1e-6)
