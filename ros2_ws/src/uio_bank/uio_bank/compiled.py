"""Compiled (numba) twin of the bank's per-sample step (``compiled_cores: true``).

:class:`CompiledResidualBank` is ``runtime.ResidualBank`` with :meth:`step_flat` (and so
:meth:`step`) one numba call: r_k = C xi_k + D w_k, xi_{k+1} = A xi_k + B w_k over the
block-diagonal stacked observers, their nonzeros only (A, C and D are ~15-30 % full). Why:
the Python step is four matrix-vector products, ~12 us per sample of numpy's per-call cost.
Equivalence: sums first to last over the nonzeros, BLAS's in its own order, so the
residuals agree with the Python bank's to rounding, as the offline batch path
(``run_bank``) does already (tests/test_compiled_cores.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from uio_bank.runtime import ResidualBank


def csr(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pointer, index, value) of a dense matrix's nonzeros, row by row."""
    matrix = np.asarray(matrix, dtype=float)
    rows, columns = np.nonzero(matrix)
    pointer = np.searchsorted(rows, np.arange(matrix.shape[0] + 1)).astype(np.int64)
    return pointer, columns.astype(np.int64), np.ascontiguousarray(matrix[rows, columns])


@njit(cache=True)
def _csr_times(pointer, index, value, vector, out):
    for r in range(pointer.size - 1):
        total = 0.0
        for q in range(pointer[r], pointer[r + 1]):
            total += value[q] * vector[index[q]]
        out[r] = total


@njit(cache=True)
def bank_step(w, a_pointer, a_index, a_value, b_pointer, b_index, b_value, c_pointer, c_index,
              c_value, d_pointer, d_index, d_value, state, following):
    """One ``ResidualBank.step_flat``: the residuals (a new array); ``state`` advanced in
    place (``following``: its scratch)."""
    residual = np.empty(c_pointer.size - 1)
    for r in range(residual.size):
        total = 0.0
        for q in range(c_pointer[r], c_pointer[r + 1]):
            total += c_value[q] * state[c_index[q]]
        for q in range(d_pointer[r], d_pointer[r + 1]):
            total += d_value[q] * w[d_index[q]]
        residual[r] = total
    for r in range(state.size):
        total = 0.0
        for q in range(a_pointer[r], a_pointer[r + 1]):
            total += a_value[q] * state[a_index[q]]
        for q in range(b_pointer[r], b_pointer[r + 1]):
            total += b_value[q] * w[b_index[q]]
        following[r] = total
    for r in range(state.size):
        state[r] = following[r]
    return residual


class CompiledResidualBank(ResidualBank):
    """``ResidualBank`` whose per-sample step is one compiled call (module docstring); the
    state is updated in place (:meth:`bridge` and :meth:`reset` are the parent's)."""

    def __init__(self, bank, observers=None):
        super().__init__(bank, observers)
        self._matrices = (*csr(self._A), *csr(self._B), *csr(self._C), *csr(self._D))
        self._following = np.zeros(self.order)
        # load (or compile) the kernel now, on a scratch state: not at the first sample
        bank_step(np.zeros_like(self._w), *self._matrices, np.zeros(self.order),
                  self._following)

    def step_flat(self, y, u) -> np.ndarray:
        return bank_step(self.inputs(y, u), *self._matrices, self._state, self._following)
