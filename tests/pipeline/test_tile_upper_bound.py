"""A tile larger than the tiler allows is told the upper bound from the tiler's own constant."""
from __future__ import annotations

import pytest

from curbside.errors import ParameterError


def test_a_too_large_tile_is_told_the_upper_bound():
    """--tile 1e6 was once told 'give --tile 64 or more'; the fix must name MAX_TILING_M."""
    from curbside.pipeline.tiles import MAX_TILING_M, check_tile_size

    with pytest.raises(ParameterError, match=rf"--tile 1e\+06: .* give --tile {MAX_TILING_M:g} or less") as err:
        check_tile_size(1e6, 64.0, "--tile", "ground.smrf")
    assert "64 or more" not in str(err.value)
