"""Compiled (numba) twins of the supervisor's per-sample evaluation (opt-in).

``compiled_cores: true`` (``SupervisorConfig.compiled_evaluation``; the run script's
``--compiled``) makes :class:`~fdi_supervisor.supervisor.Supervisor` evaluate with
:class:`CompiledResidualEvaluator` and :class:`CompiledUncertaintyEvaluator` instead of
``evaluation.ResidualEvaluator`` and ``uncertainty.UncertaintyEvaluator``: the same
methods, the same state, the same recursions, each per-sample method one call of a numba
loop. The decision (thresholds, leakage, isolation, messages) stays the Python one.

Why: measured on the shipped MR-free building (8 observers, 3 outputs, an uncertainty
response of order 76), the supervisor's step costs ~145 us per sample, ~90 us of it these
evaluations: numpy's per-call cost (~1 us) on arrays of 2 to 76 values, ~25 calls per
sample. A numba call costs ~1-2 us whatever it does on such sizes.

Equivalence: the window sums, the excitation EWMAs and the single-row whitening take the
same operations in the same order as the Python step, so they give the same bits; the
several-row whitening (numpy's ``vecdot``), the uncertainty response's matrix products
(BLAS) and the RLS sums are loops here, summed first to last, so those agree to rounding
(~1e-15 of their size), not bit for bit (tests/test_compiled_supervisor.py checks both,
and that the diagnoses are the same on every shipped scenario). The graph with the
compiled evaluation and ``supervise`` with the same config run the same code, so they agree
to the bit.

Cost of the option: importing numba (~1.5 s of a process's start) and, the first time for
a type of input, compiling the kernels (seconds; cached on disk next to this file,
``cache=True``).

The kernels use numba's ``error_model='numpy'``: a division by zero gives inf or NaN, as
in the numpy core, not an exception.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fdi_supervisor.evaluation import ResidualEvaluator
from fdi_supervisor.uncertainty import UncertaintyEvaluator, gap_inputs
from sil_common.arrays import csr_arrays


def _checked(values, shape: tuple[int, ...]) -> np.ndarray:
    """``values`` as a float array of ``shape``, else ValueError: the kernels do not check
    their indices, numpy's products refuse a wrong size in the Python step."""
    values = np.asarray(values, dtype=float)
    if values.shape != shape:
        raise ValueError(f'expected an array of shape {shape}, got {values.shape}')
    return values


def _residual_kinds(n_observers: int, n_outputs: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero (n_obs, p) residuals as an array and as a read-only one (numba compiles one
    version of a kernel for each)."""
    writable, read_only = np.zeros((n_observers, n_outputs)), np.zeros((n_observers, n_outputs))
    read_only.flags.writeable = False
    return writable, read_only


@njit(cache=True, error_model='numpy')
def _csr_times(pointer, index, value, vector, out):
    """out = M vector, M as CSR; sums first to last over each row's nonzeros."""
    for r in range(pointer.size - 1):
        total = 0.0
        for q in range(pointer[r], pointer[r + 1]):
            total += value[q] * vector[index[q]]
        out[r] = total


@njit(cache=True, error_model='numpy')
def evaluation_step(residuals, measurement, command, plain_rows, fused_rows, ranks, delay,
                    energy, excitation, pole, gain):
    """``ResidualEvaluator.step``: residuals (n_obs, p), y (p,), u (m,) -> (J (n_obs,)
    a new array, e_y, e_u); ``delay`` (N_w + 1, n_obs), ``energy`` (n_obs,) and
    ``excitation`` (2,) [output, input energy] updated in place."""
    n_obs, p = residuals.shape
    for i in range(n_obs):
        # the single-row W_i: products added first to last, as ResidualEvaluator.energy
        total = plain_rows[0, i] * residuals[i, 0]
        for j in range(1, p):
            total = total + plain_rows[j, i] * residuals[i, j]
        value = total * total
        rank = ranks[i]
        if rank > 1:
            value = 0.0
            for row in range(rank):
                projected = 0.0
                for j in range(p):
                    projected += fused_rows[row, i, j] * residuals[i, j]
                value += projected * projected
            value = value / rank
        energy[i] = value
    # the window's delay line: row s <- row s + 1 + energy (in place, ascending s: row s + 1
    # is read before it is written); the last row stays zero
    window_samples = delay.shape[0] - 1
    for s in range(window_samples):
        for i in range(n_obs):
            delay[s, i] = delay[s + 1, i] + energy[i]
    evaluation = np.empty(n_obs)
    for i in range(n_obs):
        evaluation[i] = np.sqrt(delay[0, i] / window_samples)
    y_energy = 0.0
    for j in range(measurement.size):
        y_energy = y_energy + measurement[j] * measurement[j]
    u_energy = 0.0
    for j in range(command.size):
        u_energy = u_energy + command[j] * command[j]
    excitation[0] = pole * excitation[0] + gain * y_energy
    excitation[1] = pole * excitation[1] + gain * u_energy
    return evaluation, np.sqrt(excitation[0]), np.sqrt(excitation[1])


class CompiledResidualEvaluator(ResidualEvaluator):
    """``ResidualEvaluator`` whose :meth:`step` is one compiled call (module docstring);
    :meth:`sequential` and the constants are the parent's."""

    def __init__(self, constants):
        super().__init__(constants)
        rows, ranks = constants.whitening_rows
        self._ranks = np.ascontiguousarray(ranks, dtype=np.int64)
        self._fused_rows = np.ascontiguousarray(self._fused_rows, dtype=float)
        # load (or compile) the kernel now, for the residuals as the node has them (read-only
        # views of a message's bytes) and as arrays: not at the first sample
        for residuals in _residual_kinds(rows.shape[1], rows.shape[2]):
            evaluation_step(residuals, np.zeros(rows.shape[2]), np.zeros(1), self._plain_rows,
                            self._fused_rows, self._ranks, self._delay.copy(),
                            self._energy.copy(), np.zeros(2), self._pole, self._gain)

    def reset(self) -> None:
        super().reset()
        self._excitation = np.zeros(2)      # output, input energy (the EWMAs' states)

    def step(self, residuals, measurement, command):
        residuals = _checked(residuals, self._fused_rows.shape[1:])
        evaluation, e_y, e_u = evaluation_step(
            residuals, np.asarray(measurement, dtype=float), np.asarray(command, dtype=float),
            self._plain_rows, self._fused_rows, self._ranks, self._delay, self._energy,
            self._excitation, self._pole, self._gain)
        return evaluation, e_y, e_u


@njit(cache=True, error_model='numpy')
def uncertainty_correct(residuals, state, s_pointer, s_index, s_value, split, estimate,
                        whitening_block, output, target):
    """``UncertaintyEvaluator.correct`` with tracking: ``output`` <- the stacked response
    (whitened rows first, then r_delta), ``target`` <- W r; returns the corrected (n_obs,
    p) residuals (a new array)."""
    _csr_times(s_pointer, s_index, s_value, state, output)
    n_obs, p = residuals.shape
    for t in range(whitening_block.shape[0]):
        total = 0.0
        for q in range(n_obs * p):
            total += whitening_block[t, q] * residuals[q // p, q % p]
        target[t] = total
    n_par = estimate.size
    width = n_obs * p
    corrected = np.empty((n_obs, p))
    for q in range(width):
        offset = 0.0
        for j in range(n_par):
            offset += estimate[j] * output[split + j * width + q]
        corrected[q // p, q % p] = residuals[q // p, q % p] - offset
    return corrected


@njit(cache=True, error_model='numpy')
def uncertainty_step(measurement, state, following, a_pointer, a_index, a_value, input_matrix,
                     w_pointer, w_index, w_value, whitened, whitened_ready, row_sum, window,
                     slot, scale, bounds):
    """``UncertaintyEvaluator.step``: y (p,) -> the uncertainty part (n_obs,) (a new
    array); the filter ``state`` (order,) is advanced in place (``following`` its
    scratch), ``whitened`` (computed here unless ``whitened_ready[0]``: correct() left it),
    ``window`` (N_w, n_par n_obs) and ``slot`` (1,) updated."""
    if whitened_ready[0] == 0:
        _csr_times(w_pointer, w_index, w_value, state, whitened)
    whitened_ready[0] = 0
    k = slot[0]
    for r in range(row_sum.shape[0]):
        total = 0.0
        for t in range(row_sum.shape[1]):
            total += row_sum[r, t] * (whitened[t] * whitened[t])
        window[k, r] = total
    slot[0] = k + 1 if k + 1 < window.shape[0] else 0
    # state <- A state + B y (following: the scratch of the new state)
    for r in range(state.size):
        total = 0.0
        for q in range(a_pointer[r], a_pointer[r + 1]):
            total += a_value[q] * state[a_index[q]]
        driven = 0.0
        for j in range(measurement.size):
            driven += input_matrix[r, j] * measurement[j]
        following[r] = total + driven
    for r in range(state.size):
        state[r] = following[r]
    n_par, n_obs = scale.shape
    part = np.zeros(n_obs)
    for j in range(n_par):
        for i in range(n_obs):
            total = 0.0
            for s in range(window.shape[0]):
                total += window[s, j * n_obs + i]
            part[i] += bounds[j] * np.sqrt(total * scale[j, i])
    return part


@njit(cache=True, error_model='numpy')
def uncertainty_learn(output, target, information, moment, estimate, pole, ridge):
    """``UncertaintyEvaluator.learn``: the RLS update of delta_hat (in place) with the
    regressor (the first n_par x rho rows of ``output``) and ``target`` of correct()."""
    n_par = estimate.size
    rows = target.size
    for a in range(n_par):
        for b in range(n_par):
            total = 0.0
            for t in range(rows):
                total += output[a * rows + t] * output[b * rows + t]
            information[a, b] = pole * information[a, b] + total
        total = 0.0
        for t in range(rows):
            total += output[a * rows + t] * target[t]
        moment[a] = pole * moment[a] + total
    if n_par == 2:      # the closed form of uncertainty._solve
        first, second = information[0, 0] + ridge, information[1, 1] + ridge
        cross = information[0, 1]
        det = first * second - cross * cross
        estimate[0] = (second * moment[0] - cross * moment[1]) / det
        estimate[1] = (first * moment[1] - cross * moment[0]) / det
    else:
        solution = np.linalg.solve(information + ridge * np.eye(n_par), moment)
        for j in range(n_par):
            estimate[j] = solution[j]


class CompiledUncertaintyEvaluator(UncertaintyEvaluator):
    """``UncertaintyEvaluator`` whose :meth:`correct`, :meth:`step` and :meth:`learn` are
    one compiled call each (module docstring); its state lives in arrays updated in place
    (``estimate`` too)."""

    def __init__(self, constants):
        c = constants
        self._a_csr = csr_arrays(c.system.A)
        self._input_matrix = np.ascontiguousarray(c.system.B, dtype=float)
        self._w_csr = csr_arrays(c.whitened_output)
        super().__init__(constants)
        self._row_sum = np.ascontiguousarray(self._sum, dtype=float)
        self._scale = np.ascontiguousarray(self._scale, dtype=float)
        self._bounds = np.ascontiguousarray(c.bounds, dtype=float)
        if self._tracking:
            self._s_csr = csr_arrays(self._stacked)
            self._output = np.zeros(self._stacked.shape[0])
            self._target = np.zeros(c.whitening_block.shape[0])
            self._block = np.ascontiguousarray(c.whitening_block, dtype=float)
        else:
            self._output = np.zeros(c.whitened_output.shape[0])
        self._warm_up()

    def _warm_up(self) -> None:
        """Load (or compile) the kernels now, on scratch copies of the state: not at the
        first sample."""
        c = self.constants
        state, output = self._state.copy(), self._output.copy()
        if self._tracking:
            n_obs = c.n_observers
            for residuals in _residual_kinds(n_obs, self._block.shape[1] // n_obs):
                uncertainty_correct(residuals, state, *self._s_csr, self._split,
                                    self.estimate.copy(), self._block, output,
                                    self._target.copy())
            uncertainty_learn(output, self._target.copy(), self._information.copy(),
                              self._moment.copy(), self.estimate.copy(), c.tracking_pole,
                              c.tracking_prior)
        uncertainty_step(np.zeros(c.system.n_outputs), state, self._following.copy(),
                         *self._a_csr, self._input_matrix, *self._w_csr, output,
                         self._ready.copy(), self._row_sum, self._window.copy(),
                         self._slot.copy(), self._scale, self._bounds)

    def reset(self) -> None:
        c = self.constants
        self._state = np.zeros(c.system.order)
        self._following = np.zeros(c.system.order)
        self._window = np.zeros((c.window_samples, self._n_par * c.n_observers))
        self._slot = np.zeros(1, dtype=np.int64)
        # [0]: whitened rows of this state in _output (correct() made them for step());
        # [1]: a regressor and target for learn()
        self._ready = np.zeros(2, dtype=np.int64)

    def restart_window(self) -> None:
        self._window[:] = 0.0
        self._slot[0] = 0
        self._ready[:] = 0

    def bridge(self, before, after, missing: int) -> None:
        c = self.constants
        for y in gap_inputs(before, after, missing):
            self._state[:] = c.system.A @ self._state + c.system.B @ y
        self._ready[0] = 0

    def correct(self, residuals):
        if not self._tracking:
            return residuals
        n_obs = self.constants.n_observers
        residuals = _checked(residuals, (n_obs, self._block.shape[1] // n_obs))
        corrected = uncertainty_correct(residuals, self._state,
                                        *self._s_csr, self._split, self.estimate,
                                        self._block, self._output, self._target)
        self._ready[:] = 1
        return corrected

    def learn(self) -> None:
        if not self._ready[1]:
            return
        c = self.constants
        uncertainty_learn(self._output, self._target, self._information, self._moment,
                          self.estimate, c.tracking_pole, c.tracking_prior)
        self._ready[1] = 0

    def step(self, measurement):
        # the whitened rows are the first of the stacked output (stacked_output), so the
        # one buffer serves correct() and step()
        return uncertainty_step(_checked(measurement, self._input_matrix.shape[1:]), self._state,
                                self._following, *self._a_csr, self._input_matrix,
                                *self._w_csr, self._output, self._ready, self._row_sum,
                                self._window, self._slot, self._scale, self._bounds)
