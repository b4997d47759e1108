"""ROS 1 (``.bag``) and ROS 2 (``.db3`` / ``.mcap`` / bag folder) recordings of sensor_msgs/PointCloud2.

Read through rosbags (pure Python, no ROS install). One Cloud per message: x y z and every other
PointCloud2 field as a column (``intensity`` -> uint16, a 0..1 float intensity also kept as
``reflectance``; ``ring``, ``time``/``t``, packed ``rgb`` -> 16-bit colour, the rest by name).
``meta`` carries the topic, frame_id and the header stamp (``stamp``, float seconds). NaN points
of organised clouds are kept: nothing is dropped.

A ROS 2 storage file is opened with its folder when the folder holds metadata.yaml, else alone.
"""
from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import FormatError, InputFileError, ParameterError
from .registry import Format
from .text import cloud_to_fields, colour_8bit, fields_to_cloud

POINTCLOUD2 = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
# PointField datatype code -> numpy type code
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_CODES = {v: k for k, v in _DATATYPES.items()}


def _bag_paths(path: Path) -> list[Path]:
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    if path.is_file() and path.stat().st_size == 0:
        raise InputFileError(f"{path}: file is empty (0 bytes)")
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return [path.parent]
    return [path]


def _open(path: Path):
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    paths = _bag_paths(path)
    # a corrupt bag reaches rosbags' deserialisers, which fail with whatever their parsing hits
    # (an assert, an index or struct error on short bytes, an overflow on a huge length)
    errors = (AnyReaderError, sqlite3.DatabaseError, OSError, ValueError, KeyError, EOFError, AssertionError,
              IndexError, struct.error, TypeError, OverflowError)
    try:
        from rosbags.rosbag1 import ReaderError as Reader1Error
        from rosbags.rosbag2 import ReaderError as Reader2Error

        errors = errors + (Reader1Error, Reader2Error)
    except ImportError:  # pragma: no cover - older rosbags
        pass
    try:
        # PointCloud2 is the same in every distro; the default store is only used when a bag
        # carries no message definitions (bare .db3 files)
        reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except errors as exc:
        raise FormatError(f"{path}: not a readable ROS bag ({type(exc).__name__}: {exc})") from None
    return reader, errors


def _pointcloud_connections(reader, path: Path, topic: str | None):
    clouds = [c for c in reader.connections if c.msgtype in POINTCLOUD2]
    if topic is not None:
        chosen = [c for c in clouds if c.topic == topic]
        if not chosen:
            names = sorted({c.topic for c in clouds})
            raise ParameterError(f"{path}: no PointCloud2 topic {topic!r}; PointCloud2 topics: {', '.join(names) or 'none'}")
        return chosen
    if not clouds:
        others = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
        raise FormatError(f"{path}: no sensor_msgs/PointCloud2 messages; topics: {', '.join(others) or 'none'}")
    topics = sorted({c.topic for c in clouds})
    if len(topics) > 1:
        raise ParameterError(f"{path}: {len(topics)} PointCloud2 topics ({', '.join(topics)}); pass topic= to pick one")
    return clouds


def message_to_cloud(msg, path="message", topic: str | None = None) -> Cloud:
    """Decode one sensor_msgs/PointCloud2 message (rosbags object) into a Cloud."""
    n = int(msg.width) * int(msg.height)
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        code = _DATATYPES.get(int(f.datatype))
        if code is None:
            raise FormatError(f"{path}: PointCloud2 field {f.name!r} has unknown datatype {f.datatype}")
        names.append(f.name)
        formats.append((order + code, (int(f.count),)) if int(f.count) > 1 else order + code)
        offsets.append(int(f.offset))
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)})
    data = np.asarray(msg.data, dtype=np.uint8)
    row_bytes = int(msg.width) * int(msg.point_step)
    if int(msg.row_step) < row_bytes or data.size < int(msg.row_step) * (int(msg.height) - 1) + row_bytes:
        raise FormatError(f"{path}: PointCloud2 data holds {data.size} bytes, too few for {msg.height} x {msg.width} points of {msg.point_step} bytes")
    if n == 0:
        points = np.zeros(0, dtype=dtype)
    else:
        # rows may carry padding (row_step > width * point_step): cut each row to its points
        rows = np.lib.stride_tricks.as_strided(data, shape=(int(msg.height), row_bytes), strides=(int(msg.row_step), 1))
        points = np.ascontiguousarray(rows).reshape(-1).view(dtype)
    fields: dict[str, np.ndarray] = {}
    for name in names:
        values = points[name].astype(points.dtype[name].base.newbyteorder("="))
        if name in ("rgb", "rgba") and values.dtype.itemsize == 4 and values.ndim == 1:
            packed = values.view(np.uint32)
            fields["red"] = ((packed >> 16) & 0xFF).astype(np.uint8)
            fields["green"] = ((packed >> 8) & 0xFF).astype(np.uint8)
            fields["blue"] = (packed & 0xFF).astype(np.uint8)
        else:
            fields[name] = values
    stamp = msg.header.stamp
    meta = {
        "source": str(path), "topic": topic, "frame_id": msg.header.frame_id,
        "stamp": float(stamp.sec) + float(stamp.nanosec) * 1e-9,
        "ros_fields": {n: _DATATYPES[int(f.datatype)] for n, f in zip(names, msg.fields)},
        "ros_height": int(msg.height), "ros_width": int(msg.width),
    }
    return fields_to_cloud(fields, path, meta)


def read_frames(path, topic: str | None = None) -> Iterator[Cloud]:
    """Yield one Cloud per PointCloud2 message (in time order) of ``topic`` (default: the only one)."""
    path = Path(path)
    reader, errors = _open(path)
    try:
        connections = _pointcloud_connections(reader, path, topic)
        try:
            for conn, _t, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, conn.msgtype)
                cloud = message_to_cloud(msg, path, conn.topic)
                cloud.meta["bag_time"] = _t * 1e-9
                yield cloud
        except errors as exc:
            raise FormatError(f"{path}: a message could not be read ({type(exc).__name__}: {exc}); the bag may be truncated") from None
    finally:
        reader.close()


def read_bag(path, topic: str | None = None) -> Cloud:
    """All messages concatenated with a ``frame`` column (0, 1, ... in time order) and a per-point ``stamp``."""
    frames = []
    for k, frame in enumerate(read_frames(path, topic)):
        frame["frame"] = np.full(len(frame), k, dtype=np.uint32)
        frame["stamp"] = np.full(len(frame), frame.meta["stamp"], dtype=np.float64)
        frames.append(frame)
    if not frames:
        raise FormatError(f"{path}: PointCloud2 topic has no messages")
    cloud = Cloud.concat(frames)
    cloud.meta = {**frames[0].meta, "source": str(path), "frames": len(frames)}
    return cloud


def bag_summary(path, topic: str | None = None) -> dict:
    """Topics, PointCloud2 messages, points and duration (seconds), for ``curbside info``."""
    path = Path(path)
    reader, errors = _open(path)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        duration = reader.duration * 1e-9 if reader.message_count else 0.0
        try:
            connections = _pointcloud_connections(reader, path, topic)
        except (FormatError, ParameterError):
            if topic is not None:
                raise
            connections = [c for c in reader.connections if c.msgtype in POINTCLOUD2]
        frames = points = 0
        fields: set[str] = set()
        for conn, _t, raw in reader.messages(connections=connections) if connections else ():
            msg = reader.deserialize(raw, conn.msgtype)
            frames += 1
            points += int(msg.width) * int(msg.height)
            fields.update(f.name for f in msg.fields)
    except errors as exc:
        raise FormatError(f"{path}: a message could not be read ({type(exc).__name__}: {exc}); the bag may be truncated") from None
    finally:
        reader.close()
    return {"topics": topics, "pointcloud_topics": sorted({c.topic for c in connections}), "frames": frames,
            "points": points, "fields": sorted(fields), "duration": duration}


def cloud_to_message(cloud: Cloud, typestore, frame_id: str = "lidar", stamp: float | None = None):
    """A sensor_msgs/PointCloud2 (rosbags object of ``typestore``) holding the cloud: float32 x y z
    unless float32 loses them, every numeric column as a field, colour packed in ``rgb``.

    Parameters
    ----------
    cloud : Cloud
        The points; 64-bit integer columns become float64 fields, booleans uint8.
    typestore : rosbags typestore
        Provides the message classes (ROS 1 or ROS 2).
    frame_id : str
        The header's frame id.
    stamp : float, optional
        Header time in seconds; default the cloud's ``meta["stamp"]`` or 0.

    Returns
    -------
    sensor_msgs/msg/PointCloud2
        An unorganised cloud (height 1), little-endian.
    """
    fields = cloud_to_fields(cloud)
    for c in ("red", "green", "blue"):
        fields.pop(c, None)
    if "rgb" in cloud:
        rgb8 = colour_8bit(cloud["rgb"]).astype(np.uint32)
        fields["rgb"] = ((rgb8[:, 0] << 16) | (rgb8[:, 1] << 8) | rgb8[:, 2]).view(np.float32)
    codes = {}
    for name, values in fields.items():
        values = np.asarray(values)
        code = values.dtype.str[1:]
        if name in ("x", "y", "z"):
            exact32 = np.array_equal(values.astype(np.float32).astype(np.float64), values, equal_nan=True)
            code = "f4" if exact32 else "f8"
        elif code in ("i8", "u8"):
            code = "f8"
        elif code == "b1":
            code = "u1"
        codes[name] = code
    dtype = np.dtype([(n, "<" + c) for n, c in codes.items()])
    table = np.empty(len(cloud), dtype=dtype)
    for name in codes:
        table[name] = fields[name]
    T = typestore.types
    msg_fields = [T["sensor_msgs/msg/PointField"](name=n, offset=dtype.fields[n][1], datatype=_CODES[c], count=1)
                  for n, c in codes.items()]
    stamp = float(cloud.meta.get("stamp", 0.0)) if stamp is None else float(stamp)
    sec = int(np.floor(stamp))
    time = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((stamp - sec) * 1e9)))
    header_cls = T["std_msgs/msg/Header"]
    try:
        header = header_cls(stamp=time, frame_id=frame_id)
    except TypeError:  # ROS 1 headers have a seq
        header = header_cls(seq=0, stamp=time, frame_id=frame_id)
    return T["sensor_msgs/msg/PointCloud2"](
        header=header, height=1, width=len(cloud), fields=msg_fields, is_bigendian=False,
        point_step=dtype.itemsize, row_step=dtype.itemsize * len(cloud),
        data=np.frombuffer(table.tobytes(), dtype=np.uint8), is_dense=bool(np.isfinite(cloud.xyz).all()),
    )


FORMAT = Format(name="rosbag", read=read_bag, write=None)
