"""The fast paths of io.las give what the plain ones give: coordinates, packed records, prefetched chunks."""
from __future__ import annotations

import laspy
import numpy as np
import pytest

import curbside
from curbside.cloud import Cloud
from curbside.errors import FormatError
from curbside.io import las as las_io

N = 120_000  # above the kernels' thresholds (100 k)


def _big_cloud(n: int = N, rgb: bool = True) -> Cloud:
    rng = np.random.default_rng(7)
    xyz = np.column_stack([rng.uniform(121_000, 121_400, n), rng.uniform(487_000, 487_300, n), rng.uniform(-4, 25, n)])
    xyz[:500] = np.round(xyz[:500], 3) + 0.0005  # ties of the quantisation (half to even)
    cloud = Cloud(xyz, crs="EPSG:7415")
    cloud["gps_time"] = np.sort(rng.uniform(0, 300, n))
    cloud["intensity"] = rng.integers(0, 65535, n).astype(np.uint16)
    cloud["classification"] = rng.integers(0, 80, n).astype(np.uint8)
    cloud["return_number"] = rng.integers(1, 5, n).astype(np.uint8)
    cloud["number_of_returns"] = np.full(n, 5, np.uint8)
    cloud["synthetic"] = (np.arange(n) % 2).astype(np.uint8)
    cloud["scanner_channel"] = (np.arange(n) % 4).astype(np.uint8)
    cloud["ident"] = np.arange(n, dtype=np.int32)  # an extra-bytes column
    cloud["normal"] = rng.normal(size=(n, 3)).astype(np.float32)  # 2-D extra bytes
    if rgb:
        cloud["rgb"] = rng.integers(0, 65535, (n, 3)).astype(np.uint16)
    return cloud


def test_scaled_xyz_is_numpy_arithmetic():
    rng = np.random.default_rng(3)
    header = laspy.LasHeader(point_format=7, version="1.4")
    header.scales = np.array([0.00025, 0.001, 0.01])
    header.offsets = np.array([121_144.0, 486_506.5, -3.0])
    record = laspy.ScaleAwarePointRecord.zeros(N, header=header)
    for axis in "XYZ":
        record[axis] = rng.integers(-2**31, 2**31 - 1, N, dtype=np.int64).astype(np.int32)
    got = las_io.scaled_xyz(record)
    for k, axis in enumerate("xyz"):
        want = np.asarray(record[axis.upper()]) * header.scales[k] + header.offsets[k]
        assert np.array_equal(got[:, k].view(np.uint64), np.asarray(want).view(np.uint64))
        assert np.array_equal(got[:, k], np.asarray(getattr(record, axis)))  # laspy's own scaling


@pytest.mark.parametrize("point_format,rgb", [(7, True), (6, False), (8, True)])
def test_packed_record_is_fill_record(point_format, rgb):
    cloud = _big_cloud(rgb=rgb)
    if point_format == 8:
        cloud["nir"] = np.arange(len(cloud), dtype=np.uint16)
    header = las_io.make_header(cloud, point_format=point_format)
    fast = las_io.packed_record(cloud, header)
    plain = laspy.ScaleAwarePointRecord.zeros(len(cloud), header=header)
    las_io.fill_record(plain, cloud)
    assert fast.array.dtype == plain.array.dtype
    assert fast.array.tobytes() == plain.array.tobytes()


def test_packed_record_refuses_what_fill_record_refuses():
    cloud = _big_cloud()
    no_colour = las_io.make_header(cloud.subset(slice(0, 5)), point_format=6)
    with pytest.raises(ValueError, match="red"):  # laspy's own refusal, both ways
        las_io.fill_record(laspy.ScaleAwarePointRecord.zeros(len(cloud), header=no_colour), cloud)
    with pytest.raises(ValueError, match="red"):
        las_io.packed_record(cloud, no_colour)
    cloud.xyz[10, 0] = 1e12  # overflows int32 at 1 mm
    header = las_io.make_header(cloud.subset(slice(0, 5)), point_format=7)
    with pytest.raises(FormatError, match="int32 overflow"):
        las_io.packed_record(cloud, header)


def test_big_las_round_trip(tmp_path):
    cloud = _big_cloud()
    for name in ("big.las", "big.laz"):
        curbside.write(cloud, tmp_path / name)
        back = curbside.read(tmp_path / name)
        assert np.abs(back.xyz - cloud.xyz).max() <= 0.0005 + 1e-9
        for col in ("gps_time", "intensity", "classification", "return_number", "synthetic", "scanner_channel",
                    "ident", "rgb"):
            np.testing.assert_array_equal(back[col], cloud[col])
        for k in range(3):  # a 2-D extra column comes back as one column per component
            np.testing.assert_array_equal(back[f"normal_{k}"], cloud["normal"][:, k])


def test_prefetched_chunks_are_the_chunks(tmp_path):
    path = curbside.write(_big_cloud(), tmp_path / "big.laz")
    plain = list(las_io.iter_las_chunks(path, 50_000))
    fetched = list(las_io.iter_las_chunks(path, 50_000, prefetch=True))
    assert [len(c) for c in fetched] == [len(c) for c in plain] == [50_000, 50_000, 20_000]
    for a, b in zip(plain, fetched):
        assert np.array_equal(a.xyz, b.xyz) and a.columns.keys() == b.columns.keys()
        for name in a.columns:
            assert a[name].dtype == b[name].dtype and np.array_equal(a[name], b[name]), name
        assert a.meta.keys() == b.meta.keys() and a.crs == b.crs


def _same_chunks(plain, other) -> None:
    assert [len(c) for c in other] == [len(c) for c in plain]
    for a, b in zip(plain, other):
        assert np.array_equal(a.xyz, b.xyz) and a.columns.keys() == b.columns.keys()
        for name in a.columns:
            assert a[name].dtype == b[name].dtype and np.array_equal(a[name], b[name]), name


def _forks(monkeypatch) -> list:
    """Calls of the forking decoder, recorded (it still runs)."""
    calls = []
    forking = las_io._prefetched_records

    def spy(*args):
        calls.append(args[0])
        return forking(*args)

    monkeypatch.setattr(las_io, "_prefetched_records", spy)
    return calls


def test_prefetch_forks_only_where_it_is_safe(tmp_path, monkeypatch):
    """With another thread running, on a platform other than Linux, or without the "fork" start method,
    prefetch=True decodes in process and gives the same chunks; alone on Linux it forks."""
    import multiprocessing as mp
    import sys
    import threading

    path = curbside.write(_big_cloud(), tmp_path / "big.laz")
    plain = list(las_io.iter_las_chunks(path, 50_000))
    forks = _forks(monkeypatch)
    _same_chunks(plain, list(las_io.iter_las_chunks(path, 50_000, prefetch=True)))
    assert len(forks) == 1  # the test runs alone in its process: the fast path is the one checked above

    release = threading.Event()
    other = threading.Thread(target=release.wait, daemon=True)
    other.start()
    try:
        _same_chunks(plain, list(las_io.iter_las_chunks(path, 50_000, prefetch=True)))
    finally:
        release.set()
        other.join()
    with monkeypatch.context() as m:
        m.setattr(sys, "platform", "darwin")
        assert "darwin" in las_io._fork_unsafe()
        _same_chunks(plain, list(las_io.iter_las_chunks(path, 50_000, prefetch=True)))
    with monkeypatch.context() as m:
        m.setattr(mp, "get_all_start_methods", lambda: ["spawn"])
        assert "'fork'" in las_io._fork_unsafe()
        _same_chunks(plain, list(las_io.iter_las_chunks(path, 50_000, prefetch=True)))
    assert len(forks) == 1 and las_io._fork_unsafe() is None


def test_prefetch_reports_a_truncated_file_and_stops_early(tmp_path):
    path = curbside.write(_big_cloud(), tmp_path / "big.laz")
    data = path.read_bytes()
    (tmp_path / "cut.laz").write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="cut.laz"):
        list(las_io.iter_las_chunks(tmp_path / "cut.laz", 30_000, prefetch=True))
    chunks = las_io.iter_las_chunks(path, 30_000, prefetch=True)
    assert len(next(chunks)) == 30_000
    chunks.close()  # the child is stopped, nothing waits
    import multiprocessing as mp

    assert not [p for p in mp.active_children() if p.name == "curbside-laz-decode"]


def test_bit_fields_of_big_records_are_laspys(monkeypatch):
    """record_to_cloud's bit fields of a big record array (one contiguous copy per parent field) are
    the values and dtypes laspy's own sub-field views give (the small-array path)."""
    header = laspy.LasHeader(point_format=7, version="1.4")
    record = laspy.ScaleAwarePointRecord.zeros(N, header=header)
    rng = np.random.default_rng(5)
    record.array["bit_fields"] = rng.integers(0, 256, N).astype(np.uint8)
    record.array["classification_flags"] = rng.integers(0, 256, N).astype(np.uint8)
    fast = las_io.record_to_cloud(record, header, "mem", keep_empty=True)
    monkeypatch.setattr(las_io, "_XYZ_KERNEL_MIN", N + 1)
    plain = las_io.record_to_cloud(record, header, "mem", keep_empty=True)
    assert fast.columns.keys() == plain.columns.keys()
    for name in plain.columns:
        assert fast[name].dtype == plain[name].dtype and np.array_equal(fast[name], plain[name]), name
    assert np.array_equal(fast["return_number"], np.asarray(record.return_number))
    assert np.array_equal(fast["scanner_channel"], np.asarray(record.scanner_channel))


def test_las_and_copc_writers_share_the_packer_without_an_import_cycle():
    """io.las and io.copc both use io._packer, which imports neither; io.las does not import io.copc."""
    import ast
    from pathlib import Path

    def imported(module: str) -> set[str]:
        path = Path(curbside.__file__).parent / "io" / f"{module}.py"
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names.add(("." * node.level) + (node.module or ""))
            elif isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
        return names

    assert not {".copc", "curbside.io.copc"} & imported("las")
    assert not {".las", ".copc", "curbside.io.las", "curbside.io.copc"} & imported("_packer")
    assert "._packer" in imported("las") and "._packer" in imported("copc")


@pytest.mark.parametrize("n,name", [(10, "flag.las"), (N, "flag.laz"), (N, "flag.copc.laz")])
def test_bool_column_is_written_as_uint8(tmp_path, n, name):
    cloud = _big_cloud(n)
    cloud["flag"] = np.arange(n) % 3 == 0
    curbside.write(cloud, tmp_path / name)
    back = curbside.read(tmp_path / name)
    assert back["flag"].dtype == np.uint8
    order = np.argsort(back["ident"])  # COPC stores points in octree order
    assert np.array_equal(back["flag"][order], cloud["flag"].astype(np.uint8))


def test_column_las_cannot_hold_is_a_one_line_error(tmp_path):
    cloud = _big_cloud(10)
    cloud["label"] = np.array(["kerb"] * 10)
    with pytest.raises(FormatError, match="column 'label' has type .*cast it to a numeric type"):
        curbside.write(cloud, tmp_path / "label.las")
