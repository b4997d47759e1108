import laspy
import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import DataError, FormatError, InputFileError
from tests.conftest import shared_file


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return Cloud(
        rng.uniform(0, 100, (n, 3)) + [121000, 487000, 0],
        classification=rng.choice([2, 11, 64, 65, 70, 71], n),
        intensity=rng.integers(0, 65535, n),
        rgb=rng.integers(0, 65535, (n, 3)),
        gps_time=rng.uniform(0, 1e5, n),
        ring=rng.integers(0, 16, n),
        crs="EPSG:7415",
    )


@pytest.mark.parametrize("ext", [".las", ".laz"])
def test_round_trip_keeps_values_classes_crs(tmp_path, ext):
    c = _cloud()
    path = curbside.write(c, tmp_path / f"a{ext}")
    d = curbside.read(path)
    assert np.abs(d.xyz - c.xyz).max() <= 0.0005 + 1e-9
    assert d["classification"].tolist() == c["classification"].tolist()  # classes >= 64 survive
    for name in ("intensity", "rgb", "ring"):
        assert np.array_equal(d[name], c[name])
    assert np.allclose(d["gps_time"], c["gps_time"])
    assert d.crs.equals(c.crs) and d.crs.to_epsg() == 7415
    assert d.meta["las_point_format"] >= 6 and d.meta["las_version"] == "1.4"


def test_classification_lookup_vlr_names_curbside_codes(tmp_path):
    path = curbside.write(_cloud(), tmp_path / "a.laz")
    with laspy.open(path) as r:
        vlr = next(v for v in r.header.vlrs if v.user_id == "LASF_Spec" and v.record_id == 0)
    assert vlr[64] == "sidewalk" and vlr[65] == "curb" and vlr[66] == "road marking" and vlr[71] == "cone"
    assert min(vlr.lookups) >= 64  # 0-63 are ASPRS's: curbside's "bush" would contradict "medium vegetation"


def test_scale_offset_preserved_from_source(tmp_path):
    src = shared_file("pdal/autzen_trim.laz")
    c = curbside.read(src)
    curbside.write(c, tmp_path / "b.laz")
    with laspy.open(src) as a, laspy.open(tmp_path / "b.laz") as b:
        assert np.allclose(a.header.scales, b.header.scales) and np.allclose(a.header.offsets, b.header.offsets)
        la, lb = a.read(), b.read()
    assert np.array_equal(np.asarray(la.X), np.asarray(lb.X)) and np.array_equal(np.asarray(la.red), np.asarray(lb.red))
    assert b.header.parse_crs() is not None


def test_las14_extra_bytes_survive(tmp_path):
    src = shared_file("pdal/las_with_several_extra_byte_bloc.laz")
    c = curbside.read(src)
    extra = c.meta["las_extra_dims"]
    assert extra and all(name in c for name in extra)
    curbside.write(c, tmp_path / "eb.laz")
    with laspy.open(tmp_path / "eb.laz") as r:
        described = {d.name: d.description for d in r.header.point_format.extra_dimensions}
    assert described["Deviation"] == "Pulse shape deviation"  # the producer's description is kept
    curbside.write(c, tmp_path / "x.laz")
    d = curbside.read(tmp_path / "x.laz")
    for name in extra:
        assert np.array_equal(d[name], c[name]), name
    assert np.array_equal(d["classification"], c["classification"]) and 65 in set(d["classification"].tolist())
    assert d.meta["las_point_format"] == 8


def test_iter_chunks_bounded(tmp_path):
    c = _cloud(2500)
    path = curbside.write(c, tmp_path / "c.laz")
    sizes = [len(ch) for ch in curbside.iter_chunks(path, 1000)]
    assert sizes == [1000, 1000, 500]


def test_real_samples_read(shared_data):
    ahn = curbside.read(shared_data / "ahn/ahn_2386_9702.laz")
    assert len(ahn) == 43536 and ahn.crs is None
    isprs = curbside.read(shared_data / "isprs/samp11-utm.laz")
    assert set(np.unique(isprs["classification"]).tolist()) <= {0, 2}


def test_bad_inputs(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        curbside.read(tmp_path / "missing.laz")
    (tmp_path / "empty.laz").write_bytes(b"")
    with pytest.raises(InputFileError, match="empty"):
        curbside.read(tmp_path / "empty.laz")
    (tmp_path / "junk.las").write_bytes(b"not a las file at all" * 20)
    with pytest.raises(FormatError, match="junk.las"):
        curbside.read(tmp_path / "junk.las")
    with pytest.raises(InputFileError, match="unknown file extension"):
        curbside.read(tmp_path / "a.xyzzy")


def test_truncated_laz_is_noticed(tmp_path):
    src = curbside.write(_cloud(20000), tmp_path / "full.laz")
    data = src.read_bytes()
    (tmp_path / "cut.laz").write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="cut.laz"):
        curbside.read(tmp_path / "cut.laz")
    with pytest.raises(FormatError, match="cut.laz"):
        list(curbside.iter_chunks(tmp_path / "cut.laz", 5000))


def test_nan_refused_and_nothing_half_written(tmp_path):
    c = _cloud(10)
    c.xyz[3, 2] = np.nan
    with pytest.raises(DataError, match="NaN"):
        curbside.write(c, tmp_path / "n.laz")
    assert list(tmp_path.iterdir()) == []


def test_laspy_interop():
    c = _cloud(50)
    las = c.to_laspy()
    assert las.header.point_format.id == 7 and list(las.classification) == list(c["classification"])
    back = Cloud.from_laspy(las)
    assert np.abs(back.xyz - c.xyz).max() <= 0.0005 + 1e-9 and np.array_equal(back["ring"], c["ring"])


def test_acquisition_date_and_gps_time_type_round_trip(tmp_path):
    c = _cloud(20)
    c.meta.update(acquisition_date="2023-03-14", gps_time_type="standard")
    d = curbside.read(curbside.write(c, tmp_path / "d.laz"))
    assert d.meta["acquisition_date"] == "2023-03-14" and d.meta["gps_time_type"] == "standard"
    c.meta["acquisition_date"] = "14/03/2023"
    with pytest.raises(FormatError, match="not an ISO date"):
        curbside.write(c, tmp_path / "e.laz")


def _lookup_of(path):
    with laspy.open(path) as r:
        return next((dict(v.lookups) for v in r.header.vlrs if v.user_id == "LASF_Spec" and v.record_id == 0), None)


def test_a_conversion_keeps_the_producers_class_names_and_a_stage_writes_curbsides(tmp_path):
    from curbside.ground import apply_ground, classify_ground

    c = _cloud()
    curbside.write(c, tmp_path / "ours.laz")
    theirs = curbside.read(tmp_path / "ours.laz")
    theirs.meta["las_class_lookup"] = None  # as read from a producer that named no classes
    curbside.write(theirs, tmp_path / "converted.laz")
    assert _lookup_of(tmp_path / "converted.laz") is None  # curbside's names are not stamped on their codes
    named = curbside.read(tmp_path / "ours.laz")
    named.meta["las_class_lookup"] = {2: "Ground", 65: "Bollard"}
    curbside.write(named, tmp_path / "named.laz")
    assert _lookup_of(tmp_path / "named.laz") == {2: "Ground", 65: "Bollard"}
    rng = np.random.default_rng(0)
    flat = curbside.Cloud(np.column_stack([rng.uniform(0, 30, 2000), rng.uniform(0, 30, 2000), rng.normal(0, 0.02, 2000)]))
    flat.meta["las_class_lookup"] = None
    out = apply_ground(flat, classify_ground(flat, "csf"))
    curbside.write(out, tmp_path / "ground.laz")
    assert _lookup_of(tmp_path / "ground.laz")[65] == "curb"
