"""Compiled (numba) per-sample loops of the offline chain, beside the Python cores.

Each kernel runs the same recursion as a per-sample core, over a whole record, on plain
arrays prepared by :mod:`fdi_evaluation.fast_chain`:

* :func:`closed_loop_kernel` - ``BuildingSimulator.sample/advance`` with its
  ``FaultInjector`` and ``LqrController.step`` (current-estimate Kalman filter + LQR: the
  compiled controller's own ``lqr_controller.compiled.lqr_update``, inlined);
* :func:`bank_kernel` - ``ResidualBank.step`` of every observer;
* :func:`evaluation_kernel` - ``ResidualEvaluator.step`` (whitened window energy J_i,
  excitation EWMAs e_y, e_u) and the supervisor's unheld threshold and alarms;
* :func:`sequential_statistic` - ``ResidualEvaluator.sequential`` (the CUSUM) over a
  stretch of applied thresholds;
* :func:`sparse_state_space_output` - ``UncertaintyEvaluator``'s filter of the measurement
  (the uncertainty-to-residual response, a sparse system of order ~80).

The matrix-vector products are loops (a BLAS call per product costs ~100 ns here, four
times the product itself), so sums are taken in another order than numpy's: results
agree with the cores to rounding, not bit for bit (tests/test_fast_chain.py).

Each kernel is made for its sizes (stories, dampers, observer orders, window length):
they are compile-time constants, so the short loops unroll (2x faster than loops over
run-time sizes here). ``cache=True``: the first call for new sizes compiles for a few
seconds and writes the machine code next to this file (keyed on the sizes); later
processes load it in well under a second.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from lqr_controller.compiled import lqr_update

# Fault operations of the kernels (see fast_chain.fault_table): what a fault does to
# the signal of its component while it is active.
ADD, SCALE, STUCK = 0, 1, 2


@njit(cache=True)
def _apply_faults(signal, k, kinds, index, active, value, last, stuck_set, stuck_value):
    """``FaultInjector.measure`` / ``actuate`` of sample k on ``signal`` (in place).

    Faults in their list order; a stuck fault holds the component's last output before
    it became active (one held value per component, as the injector keeps it).
    """
    for f in range(kinds.size):
        j = index[f]
        if not active[f, k]:
            if kinds[f] == STUCK:
                stuck_set[j] = False
            continue
        if kinds[f] == ADD:
            signal[j] += value[f, k]
        elif kinds[f] == SCALE:
            signal[j] *= value[f, k]
        else:
            if not stuck_set[j]:
                stuck_set[j] = True
                stuck_value[j] = last[j]
            signal[j] = stuck_value[j]
    for j in range(signal.size):
        last[j] = signal[j]


@lru_cache(maxsize=16)
def closed_loop_kernel(n_x: int, n_y: int, n_u: int):
    """The plant + faults + Kalman/LQR loop for n_x states, n_y outputs, n_u dampers.

    ``kernel(plant_A, plant_B, plant_Bd, plant_C, model_A, model_B, model_C, L, K,
    force_limit_N, noise, ground_acceleration, <sensor FaultTable arrays>,
    <actuator FaultTable arrays>, measurement, state, command, applied)`` fills the four
    (N, .) output arrays. Sample k: y_k = faults(C x_k + noise_k); u_k = -K x_hat_k with
    x_hat_k = x_pred + L (y_k - C x_pred), clipped to the force limit if > 0; x_pred <-
    A x_hat_k + B u_k (nominal model); applied f_k = faults(u_k); x_{k+1} = A x_k + B f_k
    + B_d a_g,k (plant model). Returns the first k whose x_{k+1} is not finite, or -1.
    """

    @njit(cache=True)
    def closed_loop(plant_A, plant_B, plant_Bd, plant_C, model_A, model_B, model_C, L, K,
                    force_limit_N, noise, ground_acceleration,
                    sensor_kind, sensor_index, sensor_active, sensor_value,
                    actuator_kind, actuator_index, actuator_active, actuator_value,
                    measurement, state, command, applied):
        x = np.zeros(n_x)
        x_next = np.zeros(n_x)
        predicted = np.zeros(n_x)
        estimate = np.zeros(n_x)
        y = np.zeros(n_y)
        u = np.zeros(n_u)
        force = np.zeros(n_u)
        last_y = np.zeros(n_y)
        last_force = np.zeros(n_u)
        y_stuck_set = np.zeros(n_y, np.bool_)
        y_stuck = np.zeros(n_y)
        force_stuck_set = np.zeros(n_u, np.bool_)
        force_stuck = np.zeros(n_u)
        innovation = np.zeros(n_y)
        for k in range(noise.shape[0]):
            # measure
            for i in range(n_y):
                total = 0.0
                for j in range(n_x):
                    total += plant_C[i, j] * x[j]
                y[i] = total + noise[k, i]
            _apply_faults(y, k, sensor_kind, sensor_index, sensor_active, sensor_value,
                          last_y, y_stuck_set, y_stuck)
            # controller: current estimate, command, prediction (the compiled LQR step's
            # own recursion, inlined)
            lqr_update(y, u, False, model_C, L, K, model_A, model_B, force_limit_N,
                       predicted, estimate, innovation, u)
            # actuate and advance the plant
            for i in range(n_u):
                force[i] = u[i]
            _apply_faults(force, k, actuator_kind, actuator_index, actuator_active,
                          actuator_value, last_force, force_stuck_set, force_stuck)
            for i in range(n_y):
                measurement[k, i] = y[i]
            for i in range(n_x):
                state[k, i] = x[i]
            for i in range(n_u):
                command[k, i] = u[i]
                applied[k, i] = force[i]
            finite = True
            for i in range(n_x):
                total = 0.0
                for j in range(n_x):
                    total += plant_A[i, j] * x[j]
                for j in range(n_u):
                    total += plant_B[i, j] * force[j]
                x_next[i] = total + plant_Bd[i] * ground_acceleration[k]
                finite = finite and np.isfinite(x_next[i])
            if not finite:
                return k
            x, x_next = x_next, x
        return -1

    return closed_loop


@lru_cache(maxsize=16)
def bank_kernel(offsets: tuple[int, ...], n_outputs: int, n_inputs: int,
                d_columns: tuple[int, ...]):
    """Every observer's ``xi+ = A xi + B w, r = C xi + D w`` from xi = 0, w = [y_k; u_k].

    Observer i's states are ``offsets[i]:offsets[i+1]`` of the stacked (block-diagonal)
    A (n, n), B (n, p+m), C (n_obs p, n), D (n_obs p, p+m); ``d_columns``: the columns of
    D that are not all zero (D_u = 0 in every design). ``kernel(A, B, C, D, measurement,
    command, residuals)`` fills residuals (N, n_obs, p).
    """
    n_obs, p, n_w = len(offsets) - 1, n_outputs, n_outputs + n_inputs
    n = offsets[-1]

    @njit(cache=True)
    def residual_bank(A, B, C, D, measurement, command, residuals):
        xi = np.zeros(n)
        xi_next = np.zeros(n)
        w = np.zeros(n_w)
        for k in range(measurement.shape[0]):
            for j in range(p):
                w[j] = measurement[k, j]
            for j in range(n_w - p):
                w[p + j] = command[k, j]
            for i in range(n_obs):
                a, b = offsets[i], offsets[i + 1]
                for row in range(p):
                    out = i * p + row
                    total = 0.0
                    for j in range(a, b):
                        total += C[out, j] * xi[j]
                    for j in d_columns:
                        total += D[out, j] * w[j]
                    residuals[k, i, row] = total
                for row in range(a, b):
                    total = 0.0
                    for j in range(a, b):
                        total += A[row, j] * xi[j]
                    for j in range(n_w):
                        total += B[row, j] * w[j]
                    xi_next[row] = total
            xi, xi_next = xi_next, xi

    return residual_bank


@lru_cache(maxsize=16)
def evaluation_kernel(ranks: tuple[int, ...], n_outputs: int, window_samples: int):
    """J_i(k), e_y(k), e_u(k) from a reset, the unheld threshold Th_i(k) = theta_i +
    a_i e_y(k-1) + b_i e_u(k-1) and the alarms J_i > Th_i of usable observers (bit i).

    ``ranks[i]``: rows of W_i, 0 for an observer that is blind or not usable (energy 0,
    as in whitened_energy). ``kernel(whitening (n_obs, rho_max, p), usable,
    excitation_pole, noise_threshold, output_gain, input_gain, residuals, measurement,
    command, evaluation, output_excitation, input_excitation, threshold, alarm_mask)``.
    """
    n_obs, p = len(ranks), n_outputs

    @njit(cache=True)
    def evaluation(whitening, usable, excitation_pole, noise_threshold, output_gain,
                   input_gain, residuals, measurement, command, out_evaluation,
                   out_output_excitation, out_input_excitation, out_threshold,
                   out_alarm_mask):
        window = np.zeros((window_samples, n_obs))
        output_energy = 0.0
        input_energy = 0.0
        previous_y = 0.0
        previous_u = 0.0
        lam = excitation_pole
        slot = 0
        for k in range(residuals.shape[0]):
            for i in range(n_obs):
                energy = 0.0
                for row in range(ranks[i]):
                    projected = 0.0
                    for j in range(p):
                        projected += whitening[i, row, j] * residuals[k, i, j]
                    energy += projected * projected
                window[slot, i] = energy / ranks[i] if ranks[i] > 0 else 0.0
            slot = slot + 1 if slot + 1 < window_samples else 0
            mask = 0
            for i in range(n_obs):
                total = 0.0
                for s in range(window_samples):
                    total += window[s, i]
                value = np.sqrt(total / window_samples)
                out_evaluation[k, i] = value
                # the same operations, in the same order, as fdi_supervisor's threshold()
                limit = (noise_threshold[i] + output_gain[i] * previous_y
                         + input_gain[i] * previous_u)
                out_threshold[k, i] = limit
                if usable[i] and value > limit:
                    mask |= 1 << i
            out_alarm_mask[k] = mask
            y_energy = 0.0
            for j in range(measurement.shape[1]):
                y_energy += measurement[k, j] * measurement[k, j]
            u_energy = 0.0
            for j in range(command.shape[1]):
                u_energy += command[k, j] * command[k, j]
            output_energy = lam * output_energy + (1 - lam) * y_energy
            input_energy = lam * input_energy + (1 - lam) * u_energy
            previous_y = np.sqrt(output_energy)
            previous_u = np.sqrt(input_energy)
            out_output_excitation[k] = previous_y
            out_input_excitation[k] = previous_u

    return evaluation


@njit(cache=True)
def sequential_statistic(energy, threshold, theta, reference, drift_gain, capped, start, out):
    """The supervisor's CUSUM (``ResidualEvaluator.sequential``) over a stretch: energies
    eps (N, n_obs) and applied thresholds Th (N, n_obs) from the state ``start`` (n_obs,)
    -> S (N, n_obs) in ``out``. The same operations in the same order as the Python step,
    so the same bits for the same inputs."""
    for i in range(energy.shape[1]):
        s = start[i]
        for k in range(energy.shape[0]):
            scale = threshold[k, i] / theta[i]
            drift = reference + drift_gain[i] * (scale * scale - 1.0)
            s = min(capped[i], max(0.0, s + energy[k, i] - drift))
            out[k, i] = s


@njit(cache=True)
def sparse_state_space_output(a_pointer, a_index, a_value, input_matrix, o_pointer, o_index,
                              o_value, inputs, out):
    """``out[k] = O s(k)``, ``s(k+1) = A s(k) + B u(k)`` from s(0) = 0 (strictly proper:
    out[k] uses u up to k-1), A and O as CSR arrays (pointer, index, value), B dense
    (order, n_u): the uncertainty response's matrices are ~10 % full, so the products
    over their nonzeros cost a tenth of dense ones."""
    order = input_matrix.shape[0]
    state = np.zeros(order)
    following = np.zeros(order)
    for k in range(inputs.shape[0]):
        for r in range(out.shape[1]):
            total = 0.0
            for q in range(o_pointer[r], o_pointer[r + 1]):
                total += o_value[q] * state[o_index[q]]
            out[k, r] = total
        for r in range(order):
            total = 0.0
            for q in range(a_pointer[r], a_pointer[r + 1]):
                total += a_value[q] * state[a_index[q]]
            driven = 0.0
            for j in range(inputs.shape[1]):
                driven += input_matrix[r, j] * inputs[k, j]
            following[r] = total + driven
        state, following = following, state
