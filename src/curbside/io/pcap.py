"""Raw Velodyne packets in a ``.pcap`` capture, decoded with velodyne-decoder.

One Cloud per rotation (velodyne-decoder cuts the stream where the azimuth wraps). Columns:
``ring`` (laser id, 0-15 on a VLP-16, ordered by elevation as the decoder gives them),
``azimuth`` (radians, atan2(y, x) of the point, counter-clockwise from the sensor's +x axis),
``timestamp`` (float64 Unix seconds of the firing, from the sensor clock as the decoder rebuilds it),
``intensity`` (the sensor's 0-255 reflectivity, in the uint16 column unscaled) and
``return_type`` (the decoder's return flag). The first and last rotation of a capture are
usually partial; they are kept (nothing is lost) and ``meta["complete"]`` says whether a frame
covers a full turn. Reading only: pcap is a capture format, not an output.
"""
from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import FormatError
from .registry import Format, check_readable

logger = logging.getLogger(__name__)

# A frame counts as a full rotation when its azimuths leave no gap wider than this (radians).
FULL_TURN_MAX_GAP = np.deg2rad(10.0)
_PCAP_MAGICS = {b"\xd4\xc3\xb2\xa1", b"\xa1\xb2\xc3\xd4", b"\x4d\x3c\xb2\xa1", b"\xa1\xb2\x3c\x4d"}
_PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"


def _check_pcap(path: Path) -> None:
    check_readable(path)
    with open(path, "rb") as fh:
        head = fh.read(24)
    if head[:4] == _PCAPNG_MAGIC:
        raise FormatError(f"{path}: pcapng capture; convert it to classic pcap first (editcap -F pcap in.pcapng out.pcap)")
    if len(head) < 24 or head[:4] not in _PCAP_MAGICS:
        raise FormatError(f"{path}: not a pcap capture (no pcap file header)")


def _iter_packets(path: Path):
    """(host stamp, UDP payload) of every packet whose payload has a Velodyne data packet's size."""
    import dpkt
    import velodyne_decoder as vd

    with open(path, "rb") as fh:
        try:
            reader = dpkt.pcap.Reader(fh)
            for stamp, buf in reader:
                try:
                    data = dpkt.ethernet.Ethernet(buf)
                except (dpkt.dpkt.UnpackError, struct.error):
                    continue
                while hasattr(data, "data") and not isinstance(data.data, bytes):
                    data = data.data
                payload = data.data if hasattr(data, "data") else data
                if isinstance(payload, bytes) and len(payload) == vd.PACKET_SIZE:
                    yield stamp, payload
        except (ValueError, struct.error, dpkt.dpkt.NeedData) as exc:
            # dpkt stops mid-record on a truncated capture; keep what was decoded so far
            logger.warning("%s: capture ends in a partial record (%s); decoding the packets before it", path, exc)


def _is_velodyne(payload: bytes) -> bool:
    """A data packet: 12 blocks each opening with the 0xEEFF flag (0xDDFF..0xEEFF upper/lower banks)."""
    flags = np.frombuffer(payload[: 12 * 100], dtype="<u2").reshape(12, 50)[:, 0]
    return bool(np.isin(flags, (0xEEFF, 0xDDFF, 0xCCFF, 0xBBFF)).all())


def _frame_cloud(stamp, points: np.ndarray, path: Path, index: int) -> Cloud:
    import velodyne_decoder as vd

    pf = vd.PointField
    xyz = points[:, [pf.x, pf.y, pf.z]].astype(np.float64)
    azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
    timestamp = float(stamp.device) + points[:, pf.time].astype(np.float64)
    cloud = Cloud(
        xyz,
        {
            "ring": points[:, pf.ring].astype(np.uint16),
            "azimuth": azimuth,
            "timestamp": timestamp,
            "intensity": points[:, pf.intensity].astype(np.uint16),
            "return_type": points[:, pf.return_type].astype(np.uint8),
        },
        meta={"source": str(path), "sensor": "velodyne", "frame_index": index, "host_time": float(stamp.host),
              "device_time": float(stamp.device)},
    )
    cloud.meta["complete"] = _covers_full_turn(azimuth)
    return cloud


def _covers_full_turn(azimuth: np.ndarray) -> bool:
    if len(azimuth) < 2:
        return False
    a = np.sort(azimuth)
    gaps = np.diff(np.concatenate([a, [a[0] + 2 * np.pi]]))
    return bool(gaps.max() <= FULL_TURN_MAX_GAP)


def read_frames(path, model: str | None = None, min_range: float = 0.1, max_range: float = 200.0) -> Iterator[Cloud]:
    """Yield one Cloud per rotation. ``model`` (e.g. 'VLP16') overrides the model byte of the packets.

    Parameters
    ----------
    path : str or Path
        A .pcap capture; packets that are not Velodyne data packets are skipped.
    model : str, optional
        A ``velodyne_decoder.Model`` name.
    min_range, max_range : float
        Returns nearer or farther than these (m) are dropped by the decoder.

    Yields
    ------
    Cloud
        One rotation, with ring, azimuth and timestamp columns.
    """
    import velodyne_decoder as vd

    path = Path(path)
    _check_pcap(path)
    config = vd.Config(min_range=min_range, max_range=max_range)
    if model is not None:
        try:
            config.model = getattr(vd.Model, model)
        except AttributeError:
            from ..errors import ParameterError

            raise ParameterError(f"unknown Velodyne model {model!r}; known: {', '.join(m.name for m in vd.Model)}") from None
    decoder = vd.StreamDecoder(config)
    n_velodyne = 0
    index = 0
    try:
        for stamp, payload in _iter_packets(path):
            if not _is_velodyne(payload):
                continue
            n_velodyne += 1
            result = decoder.decode(stamp, payload, False)
            if result is not None and len(result[1]):
                yield _frame_cloud(result[0], result[1], path, index)
                index += 1
        if n_velodyne == 0:
            raise FormatError(f"{path}: no Velodyne packets (no 1206-byte UDP data packets with Velodyne block flags)")
        result = decoder.finish(False)
    except (RuntimeError, ValueError) as exc:  # the decoder's own complaints: unknown model byte and the like
        raise FormatError(f"{path}: Velodyne packets could not be decoded ({exc}); pass model='VLP16' or the right one") from None
    if result is not None and len(result[1]):
        yield _frame_cloud(result[0], result[1], path, index)


def read_pcap(path, **kw) -> Cloud:
    """All rotations concatenated, with a ``frame`` column (0, 1, ...) saying which rotation a point came from."""
    frames = []
    for k, frame in enumerate(read_frames(path, **kw)):
        frame["frame"] = np.full(len(frame), k, dtype=np.uint32)
        frames.append(frame)
    cloud = Cloud.concat(frames)
    cloud.meta = {"source": str(path), "sensor": "velodyne", "frames": len(frames),
                  "complete_frames": sum(f.meta["complete"] for f in frames)}
    return cloud


def iter_pcap_chunks(path, n_points: int, **kw) -> Iterator[Cloud]:
    """Rotations streamed and re-cut to at most ``n_points`` points (memory: about one rotation)."""
    buffer: list[Cloud] = []
    held = 0
    for k, frame in enumerate(read_frames(path, **kw)):
        frame["frame"] = np.full(len(frame), k, dtype=np.uint32)
        buffer.append(frame)
        held += len(frame)
        while held >= n_points:
            merged = Cloud.concat(buffer)
            yield merged.subset(slice(0, n_points))
            rest = merged.subset(slice(n_points, None))
            buffer, held = ([rest], len(rest)) if len(rest) else ([], 0)
    if held:
        yield Cloud.concat(buffer)


def pcap_summary(path, **kw) -> dict:
    """Frames, complete rotations, rings, points and duration (seconds) of a capture, for ``curbside info``."""
    frames = points = complete = 0
    rings: set[int] = set()
    t0 = t1 = None
    for frame in read_frames(path, **kw):
        frames += 1
        points += len(frame)
        complete += bool(frame.meta["complete"])
        rings.update(np.unique(frame["ring"]).tolist())
        lo, hi = float(frame["timestamp"].min()), float(frame["timestamp"].max())
        t0 = lo if t0 is None else min(t0, lo)
        t1 = hi if t1 is None else max(t1, hi)
    return {"frames": frames, "complete_frames": complete, "rings": len(rings), "points": points,
            "duration": (t1 - t0) if frames else 0.0}


FORMAT = Format(name="pcap", read=read_pcap, write=None, iter_chunks=iter_pcap_chunks)
