"""The lateral scan's kernel keeps the memory of its walk state alive while it walks.

``strips.scan_profile`` keeps its walk's scalars in one numba record. A numba record is a bare
pointer into its array and holds no reference to it, so ``np.zeros(1, WALK_STATE)[0]`` freed the
array at once and the walk read and wrote freed heap memory. The test workers crashed in the roads
kernel call (a segfault, "Fatal Python error: Aborted", "malloc(): invalid next size (unsorted)")
whenever the allocator had handed that memory out again. The checks run in a child process, so a
regression fails here with the child's crash, not as a dead test worker. Both fail every time
before the fix, through glibc: it hands a freed block to the next allocation of its size (first
test), or, with its per-thread cache off, fills a freed block with a byte pattern (second test).
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from .synthetic import scan_row

ROOT = Path(__file__).resolve().parents[2]
K = 60
CENTERS = 0.125 + 0.25 * np.arange(K)
# Two profiles on 0.25 m strips, each read the same by every window of the road's extrapolation:
# level road (1 cm above the fit) up to a 15 cm kerb at 7 m, and a sidewalk from the axis out.
PROFILES = {"kerb": np.where(CENTERS < 7.0, 0.01, 0.16), "raised": np.full(K, 0.16)}
# scan_profile's answer: labels, curb_k, road_ref, walk_level, raised_start, after_gap, end_kind,
# road_end (the last road strip's outer edge), by_step, face_k.
EXPECTED = {"kerb": ["1" * 28 + "2" * (K - 28), "28", "0.01", "0.16", "0", "0", "0", "7.0", "1", "28"],
            "raised": ["2" * K, "-1", "0.0", "0.16", "1", "0", "0", "-1.0", "0", "-1"]}

CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from tests.roads.test_scan_memory import CENTERS, PROFILES
    from tests.roads.synthetic import scan_row

    for name, level in PROFILES.items():
        for window in [int(w) for w in sys.argv[1].split(",")]:
            labels, *rest = scan_row(level, CENTERS, window=window)
            print(name, window, "".join(map(str, labels)), *[round(float(v), 6) if isinstance(v, float) else int(v)
                                                            for v in rest])
""")


def _run_child(windows, **env):
    """The child's lines (profile, window, then the scan's answer); asserts it exited 0."""
    out = subprocess.run([sys.executable, "-X", "faulthandler", "-c", CHILD, ",".join(map(str, windows))],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, **env}, timeout=300)
    assert out.returncode == 0, f"the scan's child process died ({out.returncode}):\n{out.stderr[-3000:]}"
    return [line.split() for line in out.stdout.splitlines()]


def _expected(windows):
    return [[name, str(w), *EXPECTED[name]] for name in PROFILES for w in windows]


@pytest.fixture(scope="module", autouse=True)
def compiled():
    """The kernel compiled (and cached on disk for the children) once, in this process."""
    scan_row(PROFILES["kerb"], CENTERS)


def test_allocations_the_size_of_the_walk_state_leave_it_alone():
    """Windows of 16 and 17 strips (``--strip-width`` 0.125 or 0.12) make the road's extrapolation
    allocate arrays of the walk state's allocation size: with the state's memory freed, the first
    of them took it over and the walk wrote past its buffers (a segfault at window 16)."""
    windows = list(range(3, 25))
    assert _run_child(windows) == _expected(windows)


def test_the_default_walk_reads_only_what_it_wrote():
    """With glibc's per-thread cache off, a freed block is filled with a byte pattern at once
    (``perturb``): the default walk (window 8) then read its never-set flags from freed memory as
    that pattern (a kerb found from the road came out as a raised start)."""
    lines = _run_child([8], GLIBC_TUNABLES="glibc.malloc.tcache_count=0:glibc.malloc.perturb=85")
    assert lines == _expected([8])
