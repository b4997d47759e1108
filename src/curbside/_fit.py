"""Whether a column's values fit an integer type: numpy's cast wraps them without a word
(intensity 70000 -> 4464 in uint16, -1 -> 65535), which would be a silently wrong product."""
from __future__ import annotations

import numpy as np


def range_problem(values, dtype) -> str | None:
    """What keeps ``values`` from fitting the integer ``dtype``, or None where they fit.

    Values whose type already casts safely are not scanned, so the usual uint8/uint16 columns cost
    nothing; others cost one min and one max.

    Parameters
    ----------
    values : array_like
        The column's values.
    dtype : numpy.dtype
        The target type (non-integer targets always fit).

    Returns
    -------
    str or None
        "values LO to HI, outside TYPE's LO to HI" (or "non-finite values"), or None.
    """
    dtype = np.dtype(dtype)
    values = np.asarray(values)
    if dtype.kind not in "iu" or values.size == 0 or values.dtype.kind not in "iufb" \
            or np.can_cast(values.dtype, dtype, "safe"):
        return None
    lo, hi = values.min(), values.max()
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "non-finite values (NaN or infinite)"
    info = np.iinfo(dtype)
    if lo < info.min or hi > info.max:
        return f"values {lo:g} to {hi:g}, outside {dtype.name}'s {info.min} to {info.max}"
    return None
