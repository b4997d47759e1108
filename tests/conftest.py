"""Shared fixtures: the real samples in ../shared/data (skipped with a reason when absent)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

# The test workers (pytest-xdist) and the processes they start share one numba cache of their own,
# kept out of the package's __pycache__. curbside.numba_cache locks numba's cache files, and a
# kernel's top-level compile, per function: a kernel two workers need at once is compiled once and
# loaded by the other (the road split alone is about 100 s of compiling into an empty cache, which
# per-worker caches paid once per worker). It is set here, before any test imports numba.
if os.environ.get("PYTEST_XDIST_WORKER") and "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = str(Path(__file__).resolve().parents[1] / ".numba_cache" / "tests")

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
