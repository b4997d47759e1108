"""Ground parameters that are NaN, or so small that the grid could not be built, are refused in one line."""
import numpy as np
import pytest

from curbside import Cloud
from curbside.errors import ParameterError


def test_nan_and_absurd_ground_parameters():
    from curbside.ground import classify_ground
    from curbside.ground.csf import CSFParams
    from curbside.ground.smrf import SMRFParams

    with pytest.raises(ParameterError, match="finite"):
        CSFParams(cloth_resolution=float("nan"))
    cloud = Cloud(np.random.default_rng(1).uniform(0, 50, (500, 3)))
    with pytest.raises(ParameterError, match="use a larger cell"):
        classify_ground(cloud, "smrf", SMRFParams(cell=1e-5))
    with pytest.raises(ParameterError, match="cloth_resolution"):
        classify_ground(cloud, "csf", CSFParams(cloth_resolution=1e-4))
