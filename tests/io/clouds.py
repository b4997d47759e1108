"""Shared check for the format round-trip tests: a cloud read back holds the columns it was written with."""
from __future__ import annotations

import numpy as np


def assert_columns_equal(back, cloud, names=None) -> None:
    """Assert that `back` holds each of `cloud`'s columns (all of them, or `names`) with the same dtype
    and the same values."""
    for name in cloud.columns if names is None else names:
        assert back[name].dtype == cloud[name].dtype, name
        np.testing.assert_array_equal(back[name], cloud[name])
