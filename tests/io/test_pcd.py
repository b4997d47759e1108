"""PCD: ascii / binary round trips, PCL layouts (packed rgb, padding, float intensity), compressed, bad input."""
from __future__ import annotations

import struct

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import FormatError

from tests.io.clouds import assert_columns_equal


def _cloud(n=300, seed=0):
    rng = np.random.default_rng(seed)
    return Cloud(
        rng.normal(size=(n, 3)).astype(np.float32) * 20,
        intensity=rng.integers(0, 65535, n), rgb=rng.integers(0, 256, (n, 3)) * 257,
        label=rng.integers(0, 2**31, n).astype(np.uint32), ring=rng.integers(0, 16, n), time=rng.random(n).astype(np.float32),
    )


@pytest.mark.parametrize("ascii", [False, True])
def test_round_trip(tmp_path, ascii):
    cloud = _cloud()
    path = curbside.write(cloud, tmp_path / "a.pcd", ascii=ascii)
    text = path.read_bytes()[:600].decode("latin-1")
    assert "FIELDS x y z" in text and ("DATA ascii" in text) == ascii
    assert "SIZE 4 4 4" in text  # float32-exact coordinates stay float32 (what PCL expects)
    back = curbside.read(path)
    assert set(back.column_names) == set(cloud.column_names)
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    assert_columns_equal(back, cloud)


def test_float64_coordinates_kept(tmp_path):
    cloud = Cloud([[155000.123456, 463000.654321, 1.25]])
    back = curbside.read(curbside.write(cloud, tmp_path / "d.pcd"))
    np.testing.assert_array_equal(back.xyz, cloud.xyz)


def _pcl_binary(tmp_path, name="pcl.pcd"):
    """A PCL PointXYZRGBL-like layout with a padding field and float intensity in 0..1."""
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_", "<f4"), ("intensity", "<f4"), ("rgb", "<u4"), ("label", "<u4")])
    data = np.zeros(2, dtype=dtype)
    data["x"], data["y"], data["z"] = [1, 2], [3, 4], [np.nan, 6]
    data["intensity"] = [0.25, 1.0]
    data["rgb"] = [(255 << 16) | (128 << 8) | 1, (0 << 16) | (0 << 8) | 255]
    data["label"] = [7, 70000]
    header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z _ intensity rgb label\nSIZE 4 4 4 4 4 4 4\nTYPE F F F F F F U\n"
              "COUNT 1 1 1 1 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA binary\n")
    path = tmp_path / name
    path.write_bytes(header.encode() + data.tobytes())
    return path, header, data


def test_pcl_layout(tmp_path):
    path, _, _ = _pcl_binary(tmp_path)
    cloud = curbside.read(path)
    assert "_" not in cloud.columns
    assert np.isnan(cloud.xyz[0, 2])  # NaN points of PCL clouds are kept
    np.testing.assert_array_equal(cloud["rgb"], [[65535, 128 * 257, 257], [0, 0, 65535]])
    np.testing.assert_array_equal(cloud["intensity"], [round(0.25 * 65535), 65535])
    np.testing.assert_array_equal(cloud["label"], [7, 70000])
    # the 0..1 float intensity is written back exactly as float
    back = curbside.read(curbside.write(cloud, tmp_path / "back.pcd"))
    np.testing.assert_array_equal(back["reflectance"], [0.25, 1.0])
    assert b"TYPE F F F F" in (tmp_path / "back.pcd").read_bytes()[:400]


def _lzf_compress(data: bytes) -> bytes:
    """A small greedy LZF compressor (liblzf's format) to make binary_compressed test files."""
    out, literal, i, last = bytearray(), bytearray(), 0, {}

    def flush():
        while literal:
            run = literal[:32]
            out.append(len(run) - 1)
            out.extend(run)
            del literal[:32]

    while i < len(data):
        key = data[i:i + 3]
        ref = last.get(key) if len(key) == 3 else None
        if len(key) == 3:
            last[key] = i
        if ref is not None and i - ref - 1 < 8192:
            length = 3
            while i + length < len(data) and length < 264 and data[ref + length] == data[i + length]:
                length += 1
            flush()
            off = i - ref - 1
            n = length - 2
            if n < 7:
                out.append((n << 5) | (off >> 8))
            else:
                out.append((7 << 5) | (off >> 8))
                out.append(n - 7)
            out.append(off & 0xFF)
            i += length
        else:
            literal.append(data[i])
            i += 1
    flush()
    return bytes(out)


def test_binary_compressed(tmp_path):
    n = 500
    rng = np.random.default_rng(3)
    x = np.round(rng.normal(size=n), 1).astype("<f4")  # few distinct values: back references happen
    y = np.zeros(n, "<f4")
    z = np.arange(n, dtype="<f4")
    inten = rng.integers(0, 4, n).astype("<u2")
    raw = x.tobytes() + y.tobytes() + z.tobytes() + inten.tobytes()  # structure of arrays
    comp = _lzf_compress(raw)
    assert len(comp) < len(raw)
    header = (f"VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 2\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
              f"POINTS {n}\nDATA binary_compressed\n")
    path = tmp_path / "c.pcd"
    path.write_bytes(header.encode() + struct.pack("<II", len(comp), len(raw)) + comp)
    cloud = curbside.read(path)
    np.testing.assert_array_equal(cloud.xyz, np.column_stack([x, y, z]))
    np.testing.assert_array_equal(cloud["intensity"], inten)
    # a flipped byte in the stream is caught, not decoded into garbage silently
    bad = bytearray(path.read_bytes())
    bad[len(header) + 8] = 0xFF
    path.write_bytes(bytes(bad))
    with pytest.raises(FormatError, match="LZF data is corrupt|compressed"):
        curbside.read(path)


def test_truncated_and_corrupt(tmp_path):
    path, header, data = _pcl_binary(tmp_path, "t.pcd")
    path.write_bytes(header.encode() + data.tobytes()[:-3])
    with pytest.raises(FormatError, match=r"t\.pcd: header says 2 points .* truncated"):
        curbside.read(path)
    (tmp_path / "h.pcd").write_bytes(b"VERSION 0.7\nFIELDS x y z\n")
    with pytest.raises(FormatError, match="ends before its DATA"):
        curbside.read(tmp_path / "h.pcd")
    (tmp_path / "j.pcd").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    with pytest.raises(FormatError, match="not a PCD file"):
        curbside.read(tmp_path / "j.pcd")
    (tmp_path / "a.pcd").write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n")
    with pytest.raises(FormatError, match="only 1 lines"):
        curbside.read(tmp_path / "a.pcd")
    (tmp_path / "k.pcd").write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n")
    with pytest.raises(FormatError, match="unsupported TYPE Q"):
        curbside.read(tmp_path / "k.pcd")


@pytest.mark.parametrize("ascii", [False, True])
def test_empty_cloud(tmp_path, ascii):
    cloud = Cloud(np.zeros((0, 3)), intensity=np.zeros(0))
    back = curbside.read(curbside.write(cloud, tmp_path / "e.pcd", ascii=ascii))
    assert len(back) == 0 and "intensity" in back
