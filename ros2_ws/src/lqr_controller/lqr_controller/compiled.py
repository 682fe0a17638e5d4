"""Compiled (numba) twin of the LQR controller's step (``compiled_cores: true``).

:class:`CompiledLqrController` is ``lqr.LqrController`` with :meth:`step` one numba call:
the current-estimate Kalman update, u = -K x_hat (clipped to the force limit), the
prediction. Why: the Python step is four small matrix-vector products, ~12 us per sample of
numpy's per-call cost; the call costs ~2 us. Equivalence: the products are loops summed
first to last (numpy's BLAS sums in its own order), so commands agree with the Python
controller's to rounding (tests/test_compiled_cores.py); the graph and the offline chain
with the same switch run this same code, so they agree to the bit.

The kernels use numba's ``error_model='numpy'``: a division by zero gives inf or NaN, as
in the numpy core, not an exception.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lqr_controller.lqr import LqrController


@njit(inline='always', error_model='numpy')
def lqr_update(measurement, applied_force, use_applied, C, L, K, A, B, force_limit_N,
               predicted, estimate, innovation, command):
    """``LqrController.step`` in place: ``estimate`` <- x_hat_k = x_pred + L (y_k - C
    x_pred), ``command`` <- u_k = -K x_hat_k (clipped to the force limit if > 0; a NaN stays
    NaN, as with np.clip), ``predicted`` <- A x_hat_k + B f (f: ``applied_force`` if
    ``use_applied``, else the command); ``innovation``: scratch. Inlined into its callers:
    the per-sample :func:`lqr_step` and the compiled offline chain's closed loop
    (fdi_evaluation.fast_kernels), one recursion for both. numba's disk cache of a caller
    in another file does not see an edit here: after one, touch fast_kernels.py (or remove
    its ``__pycache__/*.nbi``)."""
    n_x, n_y, n_u = predicted.size, measurement.size, command.size
    for i in range(n_y):
        total = 0.0
        for j in range(n_x):
            total += C[i, j] * predicted[j]
        innovation[i] = measurement[i] - total
    for i in range(n_x):
        total = 0.0
        for j in range(n_y):
            total += L[i, j] * innovation[j]
        estimate[i] = predicted[i] + total
    for i in range(n_u):
        total = 0.0
        for j in range(n_x):
            total += K[i, j] * estimate[j]
        value = -total
        if force_limit_N > 0:
            if value > force_limit_N:
                value = force_limit_N
            elif value < -force_limit_N:
                value = -force_limit_N
        command[i] = value
    force = applied_force if use_applied else command
    for i in range(n_x):
        total = 0.0
        for j in range(n_x):
            total += A[i, j] * estimate[j]
        driven = 0.0
        for j in range(n_u):
            driven += B[i, j] * force[j]
        predicted[i] = total + driven


@njit(cache=True, error_model='numpy')
def lqr_step(measurement, applied_force, use_applied, C, L, K, A, B, force_limit_N, predicted,
             estimate):
    """One :func:`lqr_update`: the command (a new array)."""
    command = np.empty(K.shape[0])
    lqr_update(measurement, applied_force, use_applied, C, L, K, A, B, force_limit_N,
               predicted, estimate, np.empty(measurement.size), command)
    return command


class CompiledLqrController(LqrController):
    """``LqrController`` whose :meth:`step` is one compiled call (module docstring); its
    estimate arrays are updated in place."""

    def __init__(self, design, model):
        super().__init__(design, model)
        self._matrices = tuple(np.ascontiguousarray(m, dtype=float)
                               for m in (model.C, design.L, design.K, model.A, model.B))
        self._no_force = np.zeros(model.n_inputs)
        # load (or compile) the kernel now, on scratch state: not at the first sample
        lqr_step(np.zeros(model.n_outputs), self._no_force, False, *self._matrices,
                 float(design.force_limit_N), self._predicted.copy(),
                 self.state_estimate.copy())

    def step(self, measurement, applied_force=None):
        # the kernel does not check its indices: a wrong size is refused here, as numpy's
        # products refuse it in the Python step
        measurement = np.asarray(measurement, dtype=float)
        use_applied = applied_force is not None
        force = np.asarray(applied_force, dtype=float) if use_applied else self._no_force
        if measurement.shape != (self.model.n_outputs,) or force.shape != self._no_force.shape:
            raise ValueError(f'step needs y of length {self.model.n_outputs} and a force of '
                             f'length {self.model.n_inputs}, got {measurement.shape} and '
                             f'{force.shape}')
        return lqr_step(measurement, force, use_applied, *self._matrices,
                        float(self.design.force_limit_N), self._predicted,
                        self.state_estimate)
