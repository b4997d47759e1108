"""Shared fixtures: the real samples in ../shared/data (skipped with a reason when absent)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

# numba writes its on-disk cache without a lock: two pytest-xdist workers compiling the same kernel
# into a fresh cache at once can load each other's half-written entry and crash (numba issues #4807
# and #10128). So each worker, and the processes it starts, keeps a cache of its own. It is set here, before any test imports numba.
_XDIST_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _XDIST_WORKER and "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = str(Path(__file__).resolve().parents[1] / ".numba_cache" / _XDIST_WORKER)

SHARED_DATA = Path(os.environ.get("CURBSIDE_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ../shared/data; the test is skipped when the folder is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real sample data not found at {SHARED_DATA} (set CURBSIDE_SHARED_DATA)")
    return SHARED_DATA


def shared_file(relative: str) -> Path:
    """One file of ../shared/data, skipping the test when it is absent."""
    path = SHARED_DATA / relative
    if not path.exists():
        pytest.skip(f"real sample {relative} not found under {SHARED_DATA}")
    return path
