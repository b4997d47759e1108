"""PLY: binary and ascii round trips, foreign property layouts, truncated and corrupt files."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import DataError, FormatError
from curbside.io import ply

from tests.io.clouds import assert_columns_equal


def _cloud(n=400, seed=0, rgb16=False):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 65536, (n, 3)) if rgb16 else rng.integers(0, 256, (n, 3)) * 257
    return Cloud(
        rng.normal(size=(n, 3)) * 30 + [500000.0, 5400000.0, 10.0],
        intensity=rng.integers(0, 65535, n), rgb=rgb, classification=rng.integers(0, 72, n),
        gps_time=rng.random(n) * 1e5, curvature=rng.random(n).astype(np.float32), segment=rng.integers(-5, 5, n).astype(np.int32),
    )


@pytest.mark.parametrize("ascii", [False, True])
@pytest.mark.parametrize("rgb16", [False, True])
def test_round_trip(tmp_path, ascii, rgb16):
    cloud = _cloud(rgb16=rgb16)
    path = curbside.write(cloud, tmp_path / "a.ply", ascii=ascii)
    head = path.read_bytes()[:400]
    assert (b"format ascii" in head) == ascii
    assert (b"property uchar red" in head) == (not rgb16)  # 8-bit colour stays uchar, 16-bit goes ushort
    back = curbside.read(path)
    assert set(back.column_names) == set(cloud.column_names)
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    assert_columns_equal(back, cloud)


def _foreign(tmp_path, fmt="binary_little_endian", order="<"):
    """A PLY laid out as other tools write it: float xyz, uchar colour, float intensity, a face element."""
    dtype = np.dtype([("x", order + "f4"), ("y", order + "f4"), ("z", order + "f4"), ("nx", order + "f4"),
                      ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1"), ("scalar_Intensity", order + "f4")])
    data = np.zeros(3, dtype=dtype)
    data["x"], data["y"], data["z"] = [1.5, 2.5, 3.5], [0, 1, 2], [-1, -2, -3]
    data["nx"] = [0.1, 0.2, 0.3]
    data["red"], data["green"], data["blue"], data["alpha"] = [255, 0, 1], [0, 255, 2], [0, 0, 3], 255
    data["scalar_Intensity"] = [10, 20, 30]
    header = (
        f"ply\nformat {fmt} 1.0\ncomment made by hand\nelement vertex 3\n"
        + "".join(f"property {t} {n}\n" for n, t in [("x", "float"), ("y", "float"), ("z", "float"), ("nx", "float"),
                                                     ("red", "uchar"), ("green", "uchar"), ("blue", "uchar"), ("alpha", "uchar"),
                                                     ("scalar_Intensity", "float")])
        + "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    path = tmp_path / f"f_{fmt}.ply"
    if fmt == "ascii":
        body = "".join(" ".join(str(v) for v in row) + "\n" for row in data.tolist()) + "3 0 1 2\n"
        path.write_bytes(header.encode() + body.encode())
    else:
        path.write_bytes(header.encode() + data.tobytes() + b"\x03" + np.array([0, 1, 2], order + "i4").tobytes())
    return path


@pytest.mark.parametrize("fmt, order", [("binary_little_endian", "<"), ("binary_big_endian", ">"), ("ascii", "<")])
def test_foreign_layout(tmp_path, fmt, order):
    cloud = curbside.read(_foreign(tmp_path, fmt, order))
    np.testing.assert_array_equal(cloud.xyz, [[1.5, 0, -1], [2.5, 1, -2], [3.5, 2, -3]])
    np.testing.assert_array_equal(cloud["rgb"], [[65535, 0, 0], [0, 65535, 0], [257, 514, 771]])
    np.testing.assert_array_equal(cloud["intensity"], [10, 20, 30])
    np.testing.assert_allclose(cloud["nx"], [0.1, 0.2, 0.3], rtol=1e-6)
    assert cloud["alpha"].dtype == np.uint8
    # float32 coordinates are written back as float32
    out = curbside.write(cloud, tmp_path / "back.ply")
    assert b"property float x" in out.read_bytes()[:300]


def test_nan_allowed(tmp_path):
    cloud = Cloud([[np.nan, 0.0, 1.0], [1.0, 2.0, 3.0]])
    back = curbside.read(curbside.write(cloud, tmp_path / "n.ply"))
    assert np.isnan(back.xyz[0, 0]) and back.xyz[1, 2] == 3.0


def test_truncated_binary(tmp_path):
    path = curbside.write(_cloud(50), tmp_path / "t.ply")
    data = path.read_bytes()
    path.write_bytes(data[:-10])
    with pytest.raises(FormatError, match=r"t\.ply: header says 50 vertices .* truncated"):
        curbside.read(path)


@pytest.mark.parametrize(
    "content, match",
    [
        (b"not a ply\n", "not a PLY file"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n", "no 'end_header'"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty quad x\nend_header\n", "bad PLY header line"),
        (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n", "only 1 lines"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n", "no z field"),
        (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n", "no vertex element"),
    ],
)
def test_bad_ply(tmp_path, content, match):
    (tmp_path / "bad.ply").write_bytes(content)
    with pytest.raises(FormatError, match=match) as info:
        ply.read_ply(tmp_path / "bad.ply")
    assert "bad.ply" in str(info.value)


def test_string_column_refused(tmp_path):
    cloud = Cloud(np.zeros((2, 3)), name=np.array(["a", "b"]))
    with pytest.raises(DataError, match="only numeric"):
        curbside.write(cloud, tmp_path / "s.ply")
    assert not list(tmp_path.iterdir())  # nothing half-written


@pytest.mark.parametrize("ascii", [False, True])
def test_empty_cloud(tmp_path, ascii):
    cloud = Cloud(np.zeros((0, 3)), intensity=np.zeros(0))
    back = curbside.read(curbside.write(cloud, tmp_path / "e.ply", ascii=ascii))
    assert len(back) == 0 and "intensity" in back


def test_16_bit_colour_of_small_values_survives_ply(tmp_path):
    c = Cloud(np.random.default_rng(0).random((5, 3)), rgb=np.full((5, 3), 200))
    curbside.write(c, tmp_path / "d.ply")
    assert curbside.read(tmp_path / "d.ply")["rgb"].tolist() == c["rgb"].tolist()
