"""Text XYZ / CSV / TXT / PTS: headers, aliases, delimiters, column specs, chunks, bad input."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import FormatError, InputFileError

from tests.io.clouds import assert_columns_equal


def _cloud(n=300, seed=0):
    rng = np.random.default_rng(seed)
    return Cloud(
        rng.normal(size=(n, 3)) * 50 + [155000.0, 463000.0, 2.0],
        intensity=rng.integers(0, 65535, n),
        rgb=rng.integers(0, 256, (n, 3)) * 257,
        classification=rng.integers(0, 70, n),
        height_above_ground=rng.random(n),
    )


@pytest.mark.parametrize("ext", ["csv", "xyz", "txt"])
def test_round_trip(tmp_path, ext):
    cloud = _cloud()
    path = curbside.write(cloud, tmp_path / f"a.{ext}")
    header = path.read_text().splitlines()[0]
    assert header.split("," if ext == "csv" else " ")[:3] == ["x", "y", "z"]
    back = curbside.read(path)
    assert set(back.column_names) == set(cloud.column_names)
    np.testing.assert_allclose(back.xyz, cloud.xyz, atol=1e-6)
    assert_columns_equal(back, cloud, ("intensity", "rgb", "classification"))
    np.testing.assert_array_equal(back["height_above_ground"], cloud["height_above_ground"])


@pytest.mark.parametrize("delim", [",", ";", "\t", " ", "   "])
def test_delimiters_and_aliases(tmp_path, delim):
    names = ["X", "Y", "Z", "Intensity", "Red", "Green", "Blue", "Classification"]
    rows = [[1.5, 2.5, 3.5, 100, 255, 0, 10, 2], [4.0, 5.0, 6.0, 200, 0, 128, 20, 11]]
    text = delim.join(names) + "\n" + "".join(delim.join(str(v) for v in r) + "\n" for r in rows)
    (tmp_path / "p.txt").write_text(text)
    cloud = curbside.read(tmp_path / "p.txt")
    np.testing.assert_array_equal(cloud.xyz, [[1.5, 2.5, 3.5], [4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(cloud["intensity"], [100, 200])
    np.testing.assert_array_equal(cloud["rgb"], [[65535, 0, 2570], [0, 128 * 257, 5140]])  # 8 bit -> 16 bit
    np.testing.assert_array_equal(cloud["classification"], [2, 11])


def test_cloudcompare_header_and_16bit_colour(tmp_path):
    (tmp_path / "cc.txt").write_text("//X,Y,Z,R,G,B\n1,2,3,1000,2000,65535\n")
    cloud = curbside.read(tmp_path / "cc.txt")
    np.testing.assert_array_equal(cloud["rgb"], [[1000, 2000, 65535]])


def test_column_spec_without_header(tmp_path):
    (tmp_path / "n.xyz").write_text("1 2 3 7\n4 5 6 8\n")
    cloud = curbside.read(tmp_path / "n.xyz", columns="x,y,z,intensity")
    np.testing.assert_array_equal(cloud["intensity"], [7, 8])
    plain = curbside.read(tmp_path / "n.xyz")
    np.testing.assert_array_equal(plain["column_3"], [7.0, 8.0])
    with pytest.raises(FormatError, match="3 column names"):
        curbside.read(tmp_path / "n.xyz", columns="x,y,z")


def test_pts_with_count_line(tmp_path):
    (tmp_path / "s.pts").write_text("2\n1 2 3 -2048 10 20 30\n4 5 6 2047 40 50 60\n")
    cloud = curbside.read(tmp_path / "s.pts")
    np.testing.assert_array_equal(cloud["intensity"], [0, 4095])
    np.testing.assert_array_equal(cloud["rgb"][:, 0], [10 * 257, 40 * 257])
    curbside.write(cloud, tmp_path / "t.pts")
    lines = (tmp_path / "t.pts").read_text().splitlines()
    assert lines[0] == "2" and lines[1].split()[3] == "-2048"


def test_iter_chunks_matches_read(tmp_path):
    cloud = _cloud(1001)
    curbside.write(cloud, tmp_path / "big.csv")
    chunks = list(curbside.iter_chunks(tmp_path / "big.csv", 250))
    assert [len(c) for c in chunks] == [250, 250, 250, 250, 1]
    joined = Cloud.concat(chunks)
    whole = curbside.read(tmp_path / "big.csv")
    np.testing.assert_array_equal(joined.xyz, whole.xyz)
    np.testing.assert_array_equal(joined["rgb"], whole["rgb"])


def test_empty_cloud_round_trip(tmp_path):
    cloud = Cloud(np.zeros((0, 3)), intensity=np.zeros(0))
    back = curbside.read(curbside.write(cloud, tmp_path / "e.csv"))
    assert len(back) == 0 and "intensity" in back


def test_nan_written_and_read(tmp_path):
    cloud = Cloud([[np.nan, 1.0, 2.0], [3.0, 4.0, 5.0]])
    curbside.write(cloud, tmp_path / "n.csv")
    back = curbside.read(tmp_path / "n.csv")
    assert np.isnan(back.xyz[0, 0]) and back.xyz[1, 2] == 5.0


@pytest.mark.parametrize(
    "content, match",
    [
        ("x,y,z\n1,2,abc\n", "unreadable values near line 2"),
        ("x,y,z\n1,2,3\n4,5\n", "unreadable values|values per line"),
        ("1 2\n3 4\n", "at least x y z"),
        ("a,b,c\n1,2,3\n", "no x/y/z field"),
    ],
)
def test_bad_text(tmp_path, content, match):
    (tmp_path / "bad.csv").write_text(content)
    with pytest.raises(FormatError, match=match) as info:
        curbside.read(tmp_path / "bad.csv")
    assert "bad.csv" in str(info.value) and "\n" not in str(info.value)


def test_binary_and_empty_text(tmp_path):
    (tmp_path / "b.xyz").write_bytes(bytes(range(256)) * 4)
    with pytest.raises(FormatError, match="binary"):
        curbside.read(tmp_path / "b.xyz")
    (tmp_path / "e.xyz").write_text("")
    with pytest.raises(InputFileError, match="empty"):
        curbside.read(tmp_path / "e.xyz")


def test_header_only_text_is_refused_by_chunks_too(tmp_path):
    (tmp_path / "h.csv").write_text("hello world\n")
    with pytest.raises(curbside.CurbsideError, match="no x/y/z field"):
        list(curbside.iter_chunks(tmp_path / "h.csv", 10))
