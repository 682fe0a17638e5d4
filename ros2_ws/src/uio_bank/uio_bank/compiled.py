"""Compiled (numba) twin of the bank's per-sample step (``compiled_cores: true``).

:class:`CompiledResidualBank` is ``runtime.ResidualBank`` with :meth:`step_flat` (and so
:meth:`step`) one numba call: r_k = C xi_k + D w_k, xi_{k+1} = A xi_k + B w_k over the
block-diagonal stacked observers, their nonzeros only (A, C and D are ~15-30 % full). Why:
the Python step is four matrix-vector products, ~12 us per sample of numpy's per-call cost.
Equivalence: sums first to last over the nonzeros, BLAS's in its own order, so the
residuals agree with the Python bank's to rounding, as the offline batch path
(``run_bank``) does already (tests/test_compiled_cores.py).

The kernels use numba's ``error_model='numpy'``: a division by zero gives inf or NaN, as
in the numpy core, not an exception.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sil_common.arrays import csr_arrays
from uio_bank.runtime import ResidualBank


@njit(cache=True, error_model='numpy')
def _two_products(first_pointer, first_index, first_value, first, second_pointer, second_index,
                  second_value, second, out):
    """out = M first + N second, M and N as CSR, each row's terms summed in order."""
    for r in range(out.size):
        total = 0.0
        for q in range(first_pointer[r], first_pointer[r + 1]):
            total += first_value[q] * first[first_index[q]]
        for q in range(second_pointer[r], second_pointer[r + 1]):
            total += second_value[q] * second[second_index[q]]
        out[r] = total


@njit(cache=True, error_model='numpy')
def bank_step(w, a_pointer, a_index, a_value, b_pointer, b_index, b_value, c_pointer, c_index,
              c_value, d_pointer, d_index, d_value, state, following):
    """One ``ResidualBank.step_flat``: r = C xi + D w (a new array); xi <- A xi + B w in
    place (``following``: its scratch)."""
    residual = np.empty(c_pointer.size - 1)
    _two_products(c_pointer, c_index, c_value, state, d_pointer, d_index, d_value, w, residual)
    _two_products(a_pointer, a_index, a_value, state, b_pointer, b_index, b_value, w, following)
    state[:] = following
    return residual


class CompiledResidualBank(ResidualBank):
    """``ResidualBank`` whose per-sample step is one compiled call (module docstring); the
    state is updated in place (:meth:`bridge` and :meth:`reset` are the parent's)."""

    def __init__(self, bank, observers=None):
        super().__init__(bank, observers)
        self._matrices = tuple(array for matrix in (self._A, self._B, self._C, self._D)
                               for array in csr_arrays(matrix))
        self._following = np.zeros(self.order)
        # load (or compile) the kernel now, on a scratch state: not at the first sample
        bank_step(np.zeros_like(self._w), *self._matrices, np.zeros(self.order),
                  self._following)

    def step_flat(self, y, u) -> np.ndarray:
        return bank_step(self.inputs(y, u), *self._matrices, self._state, self._following)
