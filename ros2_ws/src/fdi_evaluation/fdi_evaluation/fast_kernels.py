"""Compiled (numba) per-sample loops of the offline chain, beside the Python cores.

Each kernel runs the same recursion as a per-sample core, over a whole record, on plain
arrays prepared by :mod:`fdi_evaluation.fast_chain`:

* :func:`closed_loop` - ``BuildingSimulator.sample/advance`` with its ``FaultInjector``
  and ``LqrController.step`` (current-estimate Kalman filter + LQR), sample by sample;
* :func:`residual_bank` - ``ResidualBank.step`` of every observer;
* :func:`evaluation` - ``ResidualEvaluator.step``: whitened window energy J_i and the
  excitation EWMAs e_y, e_u.

The matrix-vector products are written as loops (a BLAS call per product costs ~100 ns
here, four times the product itself), so sums are taken in another order than numpy's:
results agree with the cores to rounding, not bit for bit (tests/test_fast_chain.py).
``cache=True``: the first call in a fresh environment compiles for a few seconds and
writes the machine code next to this file; later processes load it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Fault operations of the kernels (see fast_chain.fault_table): what a fault does to
# the signal of its component while it is active.
ADD, SCALE, STUCK = 0, 1, 2


@njit(cache=True, inline='always')
def _matvec_into(out, A, x):
    """out = A @ x (A (r, c) C-contiguous)."""
    rows, cols = A.shape
    for i in range(rows):
        total = 0.0
        for j in range(cols):
            total += A[i, j] * x[j]
        out[i] = total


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


@njit(cache=True)
def closed_loop(plant_A, plant_B, plant_Bd, plant_C, model_A, model_B, model_C, L, K,
                force_limit_N, noise, ground_acceleration,
                sensor_kind, sensor_index, sensor_active, sensor_value,
                actuator_kind, actuator_index, actuator_active, actuator_value,
                measurement, state, command, applied):
    """Plant + faults + Kalman/LQR over N samples; fills the four (N, .) output arrays.

    Sample k: y_k = faults(C x_k + noise_k); u_k = -K x_hat_k with x_hat_k = x_pred +
    L (y_k - C x_pred); x_pred <- A x_hat_k + B u_k (nominal model); applied f_k =
    faults(u_k); x_{k+1} = A x_k + B f_k + B_d a_g,k (plant model). Returns the first
    k whose x_{k+1} is not finite, or -1.
    """
    n_samples = noise.shape[0]
    n_x, n_y, n_u = plant_A.shape[0], plant_C.shape[0], plant_B.shape[1]
    x = np.zeros(n_x)
    x_next = np.zeros(n_x)
    predicted = np.zeros(n_x)
    estimate = np.zeros(n_x)
    y = np.zeros(n_y)
    innovation = np.zeros(n_y)
    u = np.zeros(n_u)
    force = np.zeros(n_u)
    last_y = np.zeros(n_y)
    last_force = np.zeros(n_u)
    y_stuck_set = np.zeros(n_y, np.bool_)
    y_stuck = np.zeros(n_y)
    force_stuck_set = np.zeros(n_u, np.bool_)
    force_stuck = np.zeros(n_u)
    for k in range(n_samples):
        # measure
        _matvec_into(y, plant_C, x)
        for i in range(n_y):
            y[i] += noise[k, i]
        _apply_faults(y, k, sensor_kind, sensor_index, sensor_active, sensor_value,
                      last_y, y_stuck_set, y_stuck)
        # controller
        _matvec_into(innovation, model_C, predicted)
        for i in range(n_y):
            innovation[i] = y[i] - innovation[i]
        _matvec_into(estimate, L, innovation)
        for i in range(n_x):
            estimate[i] += predicted[i]
        _matvec_into(u, K, estimate)
        for i in range(n_u):
            u[i] = -u[i]
            if force_limit_N > 0:
                u[i] = min(max(u[i], -force_limit_N), force_limit_N)
        _matvec_into(predicted, model_A, estimate)
        for i in range(n_x):
            total = 0.0
            for j in range(n_u):
                total += model_B[i, j] * u[j]
            predicted[i] += total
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


@njit(cache=True)
def residual_bank(offsets, A, B, C, D, measurement, command, residuals):
    """Every observer's ``xi+ = A xi + B w, r = C xi + D w`` from xi = 0, w = [y_k; u_k].

    Observer i's state is xi[offsets[i]:offsets[i+1]] of the stacked (block-diagonal)
    A (n, n), B (n, p+m), C (n_obs p, n), D (n_obs p, p+m); fills residuals (N, n_obs, p).
    """
    n_samples, p = measurement.shape
    m = command.shape[1]
    n_obs = offsets.size - 1
    xi = np.zeros(A.shape[0])
    xi_next = np.zeros(A.shape[0])
    w = np.zeros(p + m)
    for k in range(n_samples):
        for j in range(p):
            w[j] = measurement[k, j]
        for j in range(m):
            w[p + j] = command[k, j]
        for i in range(n_obs):
            a, b = offsets[i], offsets[i + 1]
            for row in range(p):
                out = i * p + row
                total = 0.0
                for j in range(a, b):
                    total += C[out, j] * xi[j]
                for j in range(p + m):
                    total += D[out, j] * w[j]
                residuals[k, i, row] = total
            for row in range(a, b):
                total = 0.0
                for j in range(a, b):
                    total += A[row, j] * xi[j]
                for j in range(p + m):
                    total += B[row, j] * w[j]
                xi_next[row] = total
        xi, xi_next = xi_next, xi


@njit(cache=True)
def evaluation(whitening, rank, window_samples, excitation_pole, residuals, measurement,
               command, out_evaluation, out_output_excitation, out_input_excitation):
    """J_i(k) (windowed RMS of the whitened residual) and e_y(k), e_u(k), from a reset.

    ``whitening`` (n_obs, rho_max, p): W_i in its first ``rank[i]`` rows (rank 0 for an
    observer that is blind or not usable: its energy is 0, as in whitened_energy).
    """
    n_samples, n_obs, p = residuals.shape
    window = np.zeros((window_samples, n_obs))
    output_energy = 0.0
    input_energy = 0.0
    lam = excitation_pole
    for k in range(n_samples):
        slot = k % window_samples
        for i in range(n_obs):
            energy = 0.0
            for row in range(rank[i]):
                projected = 0.0
                for j in range(p):
                    projected += whitening[i, row, j] * residuals[k, i, j]
                energy += projected * projected
            window[slot, i] = energy / rank[i] if rank[i] > 0 else 0.0
        for i in range(n_obs):
            total = 0.0
            for s in range(window_samples):
                total += window[s, i]
            out_evaluation[k, i] = np.sqrt(total / window_samples)
        y_energy = 0.0
        for j in range(measurement.shape[1]):
            y_energy += measurement[k, j] * measurement[k, j]
        u_energy = 0.0
        for j in range(command.shape[1]):
            u_energy += command[k, j] * command[k, j]
        output_energy = lam * output_energy + (1 - lam) * y_energy
        input_energy = lam * input_energy + (1 - lam) * u_energy
        out_output_excitation[k] = np.sqrt(output_energy)
        out_input_excitation[k] = np.sqrt(input_energy)
