"""Checks on the few values of one sample (a measurement, a command, a residual row)."""

from __future__ import annotations

import math

import numpy as np

# Up to this many values Python's math.isfinite over the list beats numpy's ufunc and
# reduction (~0.5 us against ~1.5-3 us for 3-24 values); beyond, numpy.
_SMALL = 64


def all_finite(values: np.ndarray) -> bool:
    """Whether every value of a float array is finite (no NaN, no inf); the answer of
    ``np.isfinite(values).all()``, cheaper for the short vectors of one sample."""
    if values.size <= _SMALL:
        return all(map(math.isfinite, values.ravel().tolist()))
    return bool(np.isfinite(values).all())
