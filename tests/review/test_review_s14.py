"""Regression tests for session 14's review findings, each fixed by its owner (the reproductions
are in /work/notes/requests.md, '[review -> ...]' lines). Each test fails on the code before the fix."""
from __future__ import annotations

import pytest

from curbside.errors import ParameterError


def test_a_too_large_tile_is_told_the_upper_bound():
    """scale, 7a61b9b: --tile 1e6 was told 'give --tile 64 or more'."""
    from curbside.pipeline.tiles import MAX_TILING_M, check_tile_size

    with pytest.raises(ParameterError, match=rf"--tile 1e\+06: .* give --tile {MAX_TILING_M:g} or less") as err:
        check_tile_size(1e6, 64.0, "--tile", "ground.smrf")
    assert "64 or more" not in str(err.value)
