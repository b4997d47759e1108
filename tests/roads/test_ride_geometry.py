"""The ride's curb lines lie at the road's level below each sensor, not at the sensor's height."""
import numpy as np

from curbside.roads.fusion import FrameRecord, RideResult, SplitSummary
from curbside.roads.ride_products import curb_lines
from curbside.roads.split import SIDES, SideResult


def _pose(x, z):
    pose = np.eye(4)
    pose[:3, 3] = (x, 0.0, z)
    return pose


def test_curb_line_z_is_the_road_below_the_sensor():
    frames = []
    for i in range(6):
        fs = SplitSummary("ok", {sd: SideResult(sd, "ok") for sd in SIDES})
        # the sensor 1.8 m above a road at z 10; one frame saw too little road (NaN: the ride's median)
        frames.append(FrameRecord(f"{i:06d}", i, fs, _pose(float(i), 11.8), float(i), -1.8 if i != 3 else np.nan))
    result = RideResult(frames, fused={"left": {"sidewalk": np.ones(6, bool), "curb_offset": np.full(6, 3.0)},
                                       "right": {"sidewalk": np.zeros(6, bool), "curb_offset": np.full(6, np.nan)}})
    (line,) = curb_lines(result)["left"]
    assert np.allclose(line[:, 2], 10.0) and np.allclose(line[:, 1], 3.0) and np.allclose(line[:, 0], np.arange(6))


def test_a_geographic_ride_crs_is_refused_and_a_missing_one_is_warned(tmp_path, caplog):
    import logging

    import pytest

    from curbside.errors import CRSError
    from curbside.io.poses import poses_crs

    with pytest.raises(CRSError, match="geographic.*projected"):
        poses_crs(None, "EPSG:4326")
    assert poses_crs(None, "EPSG:25832").to_epsg() == 25832
    poses = tmp_path / "mine.csv"
    poses.write_text("frame,time,x,y,z,roll,pitch,yaw\n")
    with caplog.at_level(logging.WARNING):
        assert poses_crs(poses) is None
    assert "name no CRS" in caplog.text and "--crs" in caplog.text


def test_a_branch_step_too_fine_is_refused():
    import pytest

    from curbside.errors import ParameterError
    from curbside.roads.split import RoadParams

    with pytest.raises(ParameterError, match="branch_step = 0.01 .* 0 \\(off\\) or >= 2"):
        RoadParams(branch_step=0.01)
    RoadParams(branch_step=0.0)
