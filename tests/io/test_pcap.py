"""Raw Velodyne VLP-16 captures: real samples, frames, summary, captures without Velodyne data."""
from __future__ import annotations

import struct

import numpy as np
import pytest

import curbside
from curbside.errors import FormatError
from curbside.io import pcap
from tests.conftest import shared_file


def _udp_pcap(path, payloads, port=5353):
    """A classic pcap of Ethernet/IPv4/UDP packets carrying ``payloads``."""
    import dpkt

    with open(path, "wb") as fh:
        writer = dpkt.pcap.Writer(fh)
        for k, payload in enumerate(payloads):
            udp = dpkt.udp.UDP(sport=port, dport=port, data=payload)
            udp.ulen = len(udp)
            ip = dpkt.ip.IP(src=b"\x0a\x00\x00\x01", dst=b"\x0a\x00\x00\x02", p=dpkt.ip.IP_PROTO_UDP, data=udp)
            ip.len = len(ip)
            eth = dpkt.ethernet.Ethernet(src=b"\x00" * 6, dst=b"\xff" * 6, type=dpkt.ethernet.ETH_TYPE_IP, data=ip)
            writer.writepkt(bytes(eth), ts=1000.0 + k * 0.01)
    return path


def test_real_vlp16_one_full_rotation():
    path = shared_file("velodyne/vlp16_example.pcap")
    frames = list(pcap.read_frames(path))
    complete = [f for f in frames if f.meta["complete"]]
    assert len(complete) == 1
    full = complete[0]
    np.testing.assert_array_equal(np.unique(full["ring"]), np.arange(16))
    assert full["ring"].dtype == np.uint16 and full["intensity"].dtype == np.uint16
    # azimuth is the point's horizontal angle in radians and covers the whole turn
    np.testing.assert_allclose(full["azimuth"], np.arctan2(full.y, full.x))
    assert full["azimuth"].min() < -3.1 and full["azimuth"].max() > 3.1
    # one rotation of a VLP-16 at 10 Hz lasts about 0.1 s
    span = full["timestamp"].max() - full["timestamp"].min()
    assert 0.08 < span < 0.12
    # ranges are a street scene's: metres to tens of metres, nothing beyond the VLP-16's 100 m
    r = np.linalg.norm(full.xyz, axis=1)
    assert r.min() >= 0.1 and r.max() < 130


def test_read_concatenates_with_frame_column():
    path = shared_file("velodyne/vlp16_example.pcap")
    frames = list(pcap.read_frames(path))
    cloud = curbside.read(path)
    assert len(cloud) == sum(len(f) for f in frames)
    np.testing.assert_array_equal(np.bincount(cloud["frame"]), [len(f) for f in frames])
    summary = pcap.pcap_summary(path)
    assert summary["frames"] == len(frames) and summary["rings"] == 16 and summary["points"] == len(cloud)
    assert summary["complete_frames"] == 1 and 0.1 < summary["duration"] < 0.13


def test_decimated_capture_with_position_packets():
    path = shared_file("velodyne/vlp16_decimated.pcap")
    summary = pcap.pcap_summary(path)
    assert summary["rings"] == 16 and summary["points"] > 10_000
    assert summary["duration"] == pytest.approx(0.36, abs=0.03)
    chunks = list(curbside.iter_chunks(path, 5000))
    assert sum(len(c) for c in chunks) == summary["points"] and max(len(c) for c in chunks) == 5000


def test_truncated_capture_keeps_decoded_packets(tmp_path):
    data = shared_file("velodyne/vlp16_example.pcap").read_bytes()
    cut = tmp_path / "cut.pcap"
    cut.write_bytes(data[: len(data) // 2 + 17])  # ends mid-record
    cloud = curbside.read(cut)
    assert 0 < len(cloud) < 31_630


def test_no_velodyne_packets(tmp_path):
    other = _udp_pcap(tmp_path / "dns.pcap", [b"\x12\x34" * 20, b"hello" * 10, bytes(1206)])
    with pytest.raises(FormatError, match=r"dns\.pcap: no Velodyne packets"):
        curbside.read(other)
    empty = _udp_pcap(tmp_path / "none.pcap", [])
    with pytest.raises(FormatError, match="no Velodyne packets"):
        pcap.pcap_summary(empty)


def test_not_a_pcap(tmp_path):
    (tmp_path / "r.pcap").write_bytes(np.random.default_rng(0).bytes(3000))
    with pytest.raises(FormatError, match=r"r\.pcap: not a pcap capture"):
        curbside.read(tmp_path / "r.pcap")
    (tmp_path / "ng.pcap").write_bytes(b"\x0a\x0d\x0d\x0a" + struct.pack("<I", 28) + bytes(40))
    with pytest.raises(FormatError, match="pcapng"):
        curbside.read(tmp_path / "ng.pcap")


def test_pcap_is_read_only(tmp_path):
    cloud = curbside.read(shared_file("velodyne/vlp16_example.pcap"))
    with pytest.raises(curbside.CurbsideError, match="does not write"):
        curbside.write(cloud, tmp_path / "x.pcap")
