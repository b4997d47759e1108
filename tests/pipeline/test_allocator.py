"""settle_allocator: a Dask worker's MALLOC_TRIM_THRESHOLD_=65536 made every large temporary array fault
its pages in afresh; after it, freed arrays are reused as in a plain process."""
import subprocess
import sys

import pytest

CODE = """
import resource, numpy as np
from curbside.pipeline.usage import settle_allocator

def faults():
    a = None
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        a = np.ones(2_000_000)  # 16 MB: over glibc's first mmap threshold, under 32 MiB
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0

before = faults()
first, second = settle_allocator(), settle_allocator()
print(before, faults(), first, second)
"""


def _run(value):
    env = {"MALLOC_TRIM_THRESHOLD_": value} if value is not None else {}
    import os

    env = {**{k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}, **env}
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, check=True).stdout.split()
    return int(out[0]), int(out[1]), out[2] == "True", out[3] == "True"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_dasks_trim_threshold_is_undone_once_and_arrays_are_reused():
    before, after, first, second = _run("65536")
    assert first and not second  # once per process
    assert before > 100 and after < before / 4  # every 16 MB array faulted its pages in afresh; then reused


@pytest.mark.parametrize("value", [None, "1048576"])
def test_no_variable_or_the_users_own_value_is_left_alone(value):
    _, _, first, _ = _run(value)
    assert not first
