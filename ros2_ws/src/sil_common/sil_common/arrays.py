"""Checks on the few values of one sample (a measurement, a command, a residual row), the
values a node puts in for lost samples, and the row-by-row nonzeros the compiled cores'
loops take."""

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


def gap_inputs(before, after, missing: int) -> np.ndarray:
    """The values of ``missing`` lost samples between two received ones: (missing, n),
    row j (1..missing) = before + (after - before) j / (missing + 1), the straight line
    between the sample before the gap and the one after it. The bank's observers and the
    supervisor's uncertainty filter are both run over a gap on it, so they stay in step."""
    before = np.asarray(before, dtype=float)
    fraction = np.arange(1, missing + 1)[:, None] / (missing + 1)
    return before + fraction * (np.asarray(after, dtype=float) - before)


def csr_arrays(matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pointer, index, value) of a dense (rows, columns) matrix's nonzeros, row by row
    (compressed sparse rows: row r's are ``pointer[r]:pointer[r + 1]``), for the compiled
    twins' loops (the stacked observers' and the uncertainty response's matrices are
    10-30 % full)."""
    matrix = np.asarray(matrix, dtype=float)
    rows, columns = np.nonzero(matrix)
    pointer = np.searchsorted(rows, np.arange(matrix.shape[0] + 1)).astype(np.int64)
    return pointer, columns.astype(np.int64), np.ascontiguousarray(matrix[rows, columns])
