"""ROS 1 and ROS 2 bags of sensor_msgs/PointCloud2, written in the test with rosbags' writers."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import FormatError, InputFileError, ParameterError
from curbside.io import rosbag

MSG = "sensor_msgs/msg/PointCloud2"


def _frames(n_frames=3, n=64, seed=0):
    rng = np.random.default_rng(seed)
    return [
        Cloud(rng.normal(size=(n, 3)).astype(np.float32) * 10, intensity=rng.integers(0, 255, n), ring=rng.integers(0, 16, n),
              time=rng.random(n).astype(np.float32) * 0.1, meta={"stamp": 100.25 + 0.1 * k})
        for k in range(n_frames)
    ]


def _ros2(path, frames, topic="/velodyne_points", extra_topic=None):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=9) as writer:
        conn = writer.add_connection(topic, MSG, typestore=ts)
        other = writer.add_connection(extra_topic, MSG, typestore=ts) if extra_topic else None
        chatter = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        for k, frame in enumerate(frames):
            t = int(frame.meta["stamp"] * 1e9)
            writer.write(conn, t, ts.serialize_cdr(rosbag.cloud_to_message(frame, ts, frame_id="velodyne"), MSG))
            if other is not None:
                writer.write(other, t + 1, ts.serialize_cdr(rosbag.cloud_to_message(frame, ts), MSG))
            writer.write(chatter, t + 2, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data=f"hi {k}"), "std_msgs/msg/String"))
    return path


def _ros1(path, frames, topic="/velodyne_points"):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        conn = writer.add_connection(topic, MSG, typestore=ts)
        for frame in frames:
            writer.write(conn, int(frame.meta["stamp"] * 1e9), ts.serialize_ros1(rosbag.cloud_to_message(frame, ts), MSG))
    return path


def _check_frames(got, frames):
    assert len(got) == len(frames)
    for a, b in zip(got, frames):
        np.testing.assert_array_equal(a.xyz, b.xyz)
        for name in ("intensity", "ring"):
            assert a[name].dtype == b[name].dtype
            np.testing.assert_array_equal(a[name], b[name])
        np.testing.assert_array_equal(a["time"], b["time"])
        assert a.meta["stamp"] == pytest.approx(b.meta["stamp"], abs=1e-9)
        assert a.meta["topic"] == "/velodyne_points"


def test_ros2_bag_folder_and_db3(tmp_path):
    frames = _frames()
    bag = _ros2(tmp_path / "ride", frames)
    _check_frames(list(rosbag.read_frames(bag)), frames)
    db3 = next(bag.glob("*.db3"))
    _check_frames(list(rosbag.read_frames(db3)), frames)
    cloud = curbside.read(db3)  # through the registry
    np.testing.assert_array_equal(np.bincount(cloud["frame"]), [64, 64, 64])
    assert cloud.meta["frame_id"] == "velodyne"
    summary = rosbag.bag_summary(db3)
    assert summary["frames"] == 3 and summary["points"] == 192
    assert summary["pointcloud_topics"] == ["/velodyne_points"] and "/chatter" in summary["topics"]
    assert summary["duration"] == pytest.approx(0.2, abs=1e-6)
    assert {"x", "y", "z", "intensity", "ring", "time"} <= set(summary["fields"])


def test_ros1_bag(tmp_path):
    frames = _frames(seed=1)
    bag = _ros1(tmp_path / "ride.bag", frames)
    _check_frames(list(rosbag.read_frames(bag)), frames)
    cloud = curbside.read(bag)
    assert len(cloud) == 192 and cloud["frame"].max() == 2
    assert rosbag.bag_summary(bag)["frames"] == 3


def test_organised_cloud_with_padding_and_colour(tmp_path):
    """A 2 x 3 organised cloud whose rows carry 4 padding bytes, NaN points and packed rgb."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4")])
    pts = np.zeros(6, dtype=dtype)
    pts["x"] = np.arange(6)
    pts["z"][2] = np.nan
    pts["rgb"] = np.array([(255 << 16) | (2 << 8) | 3] * 6, dtype=np.uint32).view(np.float32)
    rows = [pts[:3].tobytes() + b"\0" * 4, pts[3:].tobytes() + b"\0" * 4]
    fields = [T["sensor_msgs/msg/PointField"](name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("x y z rgb".split())]
    msg = T[MSG](header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=5, nanosec=500_000_000), frame_id="cam"),
                 height=2, width=3, fields=fields, is_bigendian=False, point_step=16, row_step=52,
                 data=np.frombuffer(b"".join(rows), dtype=np.uint8), is_dense=False)
    cloud = rosbag.message_to_cloud(ts.deserialize_cdr(ts.serialize_cdr(msg, MSG), MSG))
    np.testing.assert_array_equal(cloud.x, np.arange(6))
    assert np.isnan(cloud.z[2]) and len(cloud) == 6
    np.testing.assert_array_equal(cloud["rgb"][0], [65535, 514, 771])
    assert cloud.meta["stamp"] == 5.5


def test_topic_choice(tmp_path):
    bag = _ros2(tmp_path / "two", _frames(2), extra_topic="/front/points")
    with pytest.raises(ParameterError, match="2 PointCloud2 topics"):
        curbside.read(next(bag.glob("*.db3")))
    assert len(list(rosbag.read_frames(bag, topic="/front/points"))) == 2
    with pytest.raises(ParameterError, match="no PointCloud2 topic '/nope'"):
        list(rosbag.read_frames(bag, topic="/nope"))


def test_bag_without_pointclouds(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(tmp_path / "talk", version=9) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        writer.write(conn, 1, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    with pytest.raises(FormatError, match=r"no sensor_msgs/PointCloud2 messages; topics: /chatter"):
        list(rosbag.read_frames(tmp_path / "talk"))


def test_corrupt_bags(tmp_path):
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(200))
    with pytest.raises(FormatError, match=r"junk\.bag: not a readable ROS bag"):
        curbside.read(tmp_path / "junk.bag")
    (tmp_path / "junk.db3").write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(FormatError, match=r"junk\.db3: not a readable ROS bag"):
        curbside.read(tmp_path / "junk.db3")
    (tmp_path / "e.bag").write_bytes(b"")
    with pytest.raises(InputFileError, match="empty"):
        curbside.read(tmp_path / "e.bag")
    bag = _ros1(tmp_path / "cut.bag", _frames())
    data = bag.read_bytes()
    bag.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match=r"cut\.bag"):
        curbside.read(bag)
