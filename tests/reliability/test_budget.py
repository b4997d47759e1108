"""The run budget: sizes, the memory limit (option, environment, default share of RAM), estimates."""
from __future__ import annotations

import pytest

from curbside import params
from curbside.errors import ParameterError, RunBudgetError


@pytest.mark.parametrize("text, value", [("8G", 8 * 2 ** 30), ("512M", 512 * 2 ** 20), ("2.5GiB", int(2.5 * 2 ** 30)),
                                         ("1000000", 1_000_000), ("64kb", 64 * 2 ** 10)])
def test_parse_size(text, value):
    assert params.parse_size(text) == value


@pytest.mark.parametrize("text", ["", "lots", "-1G", "0", "nanG"])
def test_parse_size_refuses(text):
    with pytest.raises(ParameterError):
        params.parse_size(text)


def test_memory_limit_sources(monkeypatch):
    monkeypatch.delenv("CURBSIDE_MAX_MEMORY", raising=False)
    params.set_memory_limit(None)
    assert params.memory_limit() == int(params.MEMORY_SHARE * params.physical_memory())
    monkeypatch.setenv("CURBSIDE_MAX_MEMORY", "3G")
    assert params.memory_limit() == 3 * 2 ** 30
    try:
        params.set_memory_limit("1G")  # --max-memory wins over the environment
        assert params.memory_limit() == 2 ** 30
        params.check_memory(2 ** 29, "half of it", "nothing")
        with pytest.raises(RunBudgetError, match=r"needs about 2.0 GiB, more than the memory limit of 1.0 GiB"):
            params.check_memory(2 ** 31, "twice the limit", "shrink it")
    finally:
        params.set_memory_limit(None)


def test_work_estimate_says_how_long():
    with pytest.raises(RunBudgetError, match="hours"):
        params.check_work(1e13, "a huge job", "do less")
    params.check_work(1e6, "a small job", "nothing")


def test_road_grid_estimate_is_central():
    """The split's parameters refuse a strip grid past the limit when they are made, before any frame is read."""
    from curbside.roads.params import SplitParams

    try:
        params.set_memory_limit("1M")
        with pytest.raises(RunBudgetError, match="strips"):
            SplitParams(strip_width=0.05)
    finally:
        params.set_memory_limit(None)
    SplitParams(strip_width=0.05)


@pytest.mark.parametrize("method, options", [("csf", {"iterations": 100_000, "cloth_resolution": 0.1}),
                                             ("smrf", {"cell": 0.05, "window": 400.0})])
def test_ground_work_bounded(method, options):
    """Iterations (CSF) and opening windows (SMRF) in range but absurd together with the grid: refused with a time."""
    import numpy as np

    from curbside.ground import METHODS, classify_ground

    xyz = np.random.default_rng(0).uniform(0, 100, (500, 3))
    with pytest.raises(RunBudgetError, match="steps .*(minutes|hours)"):
        classify_ground(xyz, method, METHODS[method][0](**options))
