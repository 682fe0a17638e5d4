"""Compiled (numba) twins of the MR damper model's per-sample functions (``compiled_cores``).

:func:`advance` and :func:`damper_force` take and return what ``sil_common.mr_damper``'s
functions of the same names do, and run the same operations damper by damper in one numba
call. Why: the numpy versions are ~25 calls per backward Euler sub-step on arrays of m = 3
values; the MR plant's sample and advance cost ~64 + 230 us per sample of the graph's
control loop (measured, 5 s of the shipped MR scenario), most of it the damper model, and
the damper-model residual of the MR monitor steps the same model again.

Equivalence: the arithmetic is the numpy version's, in its order; exp and the power
|z|^(n - 1) come from the C library here and from numpy's own loops there, so results
agree to rounding, not bit for bit (tests/test_compiled_cores.py). Select them with
:func:`sil_common.mr_damper.model_functions`.

The kernels use numba's ``error_model='numpy'``: a division by zero gives inf or NaN, as
in the numpy core, not an exception.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

from sil_common.mr_damper import NEWTON_ITERATIONS, MrDamperParameters, MrDamperState

if NEWTON_ITERATIONS != 1:      # checked once, here, not at every sample
    raise NotImplementedError('the compiled damper model takes one Newton step per sub-step '
                              f'(mr_damper.NEWTON_ITERATIONS is {NEWTON_ITERATIONS})')

# the parameters the kernels read, in the order of their indices there
COEFFICIENTS = ('alpha_a', 'alpha_b', 'c0a', 'c0b', 'c1a', 'c1b', 'k0', 'k1', 'x0', 'gamma',
                'beta', 'A', 'n', 'eta', 'z_max_m')


@functools.lru_cache(maxsize=32)
def _coefficients(p: MrDamperParameters) -> np.ndarray:
    """:data:`COEFFICIENTS` of ``p`` as one array (one kernel argument)."""
    return np.array([getattr(p, name) for name in COEFFICIENTS])


@njit(cache=True, error_model='numpy')
def _field(c, effective):
    """alpha, c0, c1 at the effective (field-scaled) voltage: mr_damper.field_coefficients."""
    return c[0] + c[1] * effective, c[2] + c[3] * effective, c[4] + c[5] * effective


@njit(cache=True, error_model='numpy')
def _clip(value, limit):
    """np.minimum(np.maximum(value, -limit), limit), a NaN kept (the plant's divergence
    check needs it)."""
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value


@njit(cache=True, error_model='numpy')
def _advance(c, z_in, y_in, u_in, x_start, x_end, xdot_start, xdot_end, voltage, duration_s,
             substeps, field_scale, z_out, y_out, u_out):
    k0, gamma, beta, A, n, eta, z_max = c[6], c[9], c[10], c[11], c[12], c[13], c[14]
    h = duration_s / substeps
    hA, h_gamma, h_beta = h * A, h * gamma, h * beta
    for i in range(z_in.size):
        z, y = z_in[i], y_in[i]
        u = u_in[i]
        for j in range(substeps):
            end = j + 1.0
            fraction = end / substeps
            x = x_start[i] + fraction * (x_end[i] - x_start[i])
            xdot = xdot_start[i] + fraction * (xdot_end[i] - xdot_start[i])
            u = voltage[i] + (u_in[i] - voltage[i]) * np.exp(-eta * h * end)
            alpha, c0, c1 = _field(c, field_scale[i] * u)
            denominator = c0 + c1 + h * k0
            q = alpha / denominator
            c0_xdot = c0 * xdot / denominator
            k0_share = k0 / denominator
            slope_base = 1.0 + hA * q
            known = c0_xdot + k0_share * (x - y)
            r0 = xdot - known
            z_start = z
            # NEWTON_ITERATIONS = 1 (sil_common.mr_damper): one Newton step
            r = r0 - q * z
            abs_z = np.abs(z)
            if n == 2.0:
                w, signed_w = abs_z, z
            else:
                w = abs_z ** (n - 1.0)
                signed_w = np.sign(z) * abs_z ** (n - 1.0)
            g = h_gamma * np.abs(r)
            b = h_beta * r
            residual = z - z_start - hA * r + w * (g * z + b * abs_z)
            slope = (slope_base + n * w * g + n * b * signed_w
                     - q * w * (h_gamma * np.sign(r) * z + h_beta * abs_z))
            z = _clip(z - residual / slope, z_max)
            y = y + h * (q * z + known)
        z_out[i], y_out[i], u_out[i] = z, y, u


@njit(cache=True, error_model='numpy')
def _force(c, z, y, u, x, xdot, field_scale, out):
    k0, k1, x0 = c[6], c[7], c[8]
    for i in range(z.size):
        alpha, c0, c1 = _field(c, field_scale[i] * u[i])
        ydot = (alpha * z[i] + c0 * xdot[i] + k0 * (x[i] - y[i])) / (c0 + c1)
        out[i] = c1 * ydot + k1 * (x[i] - x0)


def _per_damper(values, m: int) -> np.ndarray:
    """``values`` as a writable contiguous (m,) float array (a scalar: broadcast): one
    argument type for the kernels, whose every other type would compile again."""
    array = np.asarray(values, dtype=float)
    if array.shape != (m,) or not (array.flags.writeable and array.flags.c_contiguous):
        array = np.array(np.broadcast_to(array, (m,)))
    return array


def advance(p: MrDamperParameters, state: MrDamperState, x_start_m, x_end_m, xdot_start_m_s,
            xdot_end_m_s, voltage_V, duration_s: float, substeps: int,
            field_scale=1.0) -> MrDamperState:
    """``mr_damper.advance``, compiled (module docstring)."""
    m = state.z_m.size
    z, y, u = np.empty(m), np.empty(m), np.empty(m)
    _advance(_coefficients(p), *(_per_damper(v, m) for v in (
        state.z_m, state.y_m, state.u_V, x_start_m, x_end_m, xdot_start_m_s, xdot_end_m_s,
        voltage_V)), float(duration_s), int(substeps), _per_damper(field_scale, m), z, y, u)
    return MrDamperState(z, y, u)


def damper_force(p: MrDamperParameters, state: MrDamperState, x_m, xdot_m_s,
                 field_scale=1.0) -> np.ndarray:
    """``mr_damper.damper_force``, compiled (module docstring)."""
    m = state.z_m.size
    out = np.empty(m)
    _force(_coefficients(p), *(_per_damper(v, m) for v in (
        state.z_m, state.y_m, state.u_V, x_m, xdot_m_s, field_scale)), out)
    return out


def warm_up() -> None:
    """Load (or compile) the kernels now, on made-up values of one damper."""
    one, coefficients = np.ones(1), np.ones(len(COEFFICIENTS))
    _advance(coefficients, one, one, one, one, one, one, one, one, 1e-3, 1, one, np.empty(1),
             np.empty(1), np.empty(1))
    _force(coefficients, one, one, one, one, one, one, np.empty(1))
