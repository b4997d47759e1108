"""Fuzzing: every reader fed mutated bytes of a sample of its format (a seeded mutator, the real
VLP-16 capture for pcap); a clean CurbsideError or a correct read, never another exception, a hang
or a dead process. Plus the headers the fuzzer found that hung or killed the process."""
from __future__ import annotations

import struct

import pytest

from curbside.errors import CurbsideError, FormatError

from ..conftest import SHARED_DATA
from .fuzzing import fuzz_isolated, make_samples

pytestmark = pytest.mark.fuzz

CASES_PER_SAMPLE = 150  # x 14 samples: 2,100 cases, about 15 s on one core
SEED = 18


def test_readers_survive_mutated_bytes(tmp_path):
    shared = SHARED_DATA if SHARED_DATA.is_dir() else None
    tried, failures = fuzz_isolated(tmp_path / "samples", CASES_PER_SAMPLE, SEED, tmp_path / "work", timeout=300,
                                    shared_data=shared)
    assert tried >= 13 * CASES_PER_SAMPLE
    assert failures == [], "\n".join(failures[:20])


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    return make_samples(tmp_path_factory.mktemp("fuzz_samples"))


def _patched(samples, name, tmp_path, at, fmt, value):
    data = bytearray(samples[name].read_bytes())
    struct.pack_into(fmt, data, at, value)
    path = tmp_path / samples[name].name
    path.write_bytes(bytes(data))
    return path


def test_vlr_count_no_file_holds(samples, tmp_path):
    """laspy looped for ever over 4 billion VLRs."""
    import curbside

    with pytest.raises(FormatError, match="VLRs"):
        curbside.read(_patched(samples, "s.las", tmp_path, 100, "<I", 0xFFFFFFFF))


def test_evlr_count_no_file_holds(samples, tmp_path):
    import curbside

    with pytest.raises(FormatError, match="extended VLRs"):
        curbside.read(_patched(samples, "s.las", tmp_path, 243, "<I", 0x7FFFFFFF))


def test_laz_chunk_table_with_billions_of_chunks(samples, tmp_path):
    """lazrs allocated 57 GB for it and aborted the process."""
    import curbside

    data = samples["s.laz"].read_bytes()
    offset = struct.unpack_from("<I", data, 96)[0]
    table = struct.unpack_from("<q", data, offset)[0]
    with pytest.raises(FormatError, match="chunk table"):
        curbside.read(_patched(samples, "s.laz", tmp_path, table + 4, "<I", 0xD6000000))


def test_point_count_past_the_memory_limit(samples, tmp_path):
    import curbside
    from curbside.params import set_memory_limit

    path = _patched(samples, "s.laz", tmp_path, 247, "<Q", 2 ** 33)  # LAS 1.4 point count
    try:
        set_memory_limit("1G")
        with pytest.raises(CurbsideError, match="memory limit|chunk table"):
            curbside.read(path)
    finally:
        set_memory_limit(None)


def test_multiline_library_reason_is_one_line():
    assert "\n" not in str(FormatError("x: not a readable ROS bag (Error: first\nsecond\n third)"))
