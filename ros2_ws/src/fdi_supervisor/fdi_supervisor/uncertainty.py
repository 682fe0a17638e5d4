"""Thresholds matched to the model uncertainty (issue 12, point 2; no rclpy).

A stiffness or damping scale error of the plant, ``K_true = (1 + delta_K) K`` and
``C_true = (1 + delta_C) C``, changes its ZOH transition matrix by
``A(1 + delta) - A = delta dA/ds + O(Ts^2 delta^2)`` (exact derivative of the matrix
exponential by Van Loan's block formula, ``scale_directions``). The true state then obeys
``x(k+1) = A x + B u + B_d a_g + v(k)`` with ``v = delta dA/ds x``: in drift coordinates the
rows of ``dA/ds`` are story forces proportional to the drifts (stiffness) or the
inter-story velocities (damping). Each observer's residual is linear in y and u and blind
to u by construction, so its response to the mismatch is its generator's y-part driven by
the plant's output response to ``v``:

    xi_j(k+1) = A xi_j(k) + dA_j x_hat(k)        y_delta,j = C xi_j            (per parameter j)
    r_delta,j,i = G_y,i(z) y_delta,j                                           (per observer i)

and ``r_i(k) - r_i,nominal(k) = sum_j delta_j r_delta,j,i(k)`` to first order in delta (test:
closed-loop runs at stiffness 1.05 and 1.00, noise-free, sample by sample).

``x_hat`` is the state read from the measurement: in drift coordinates ``x = [d; v]``,
``y = v`` (all inter-story velocities are measured) and ``d' = v``, so
``d_hat(k) = lambda d_hat(k-1) + Ts (y(k) + y(k-1)) / 2`` (trapezoid; ``lambda`` =
exp(-Ts / ``drift_time_constant_s``), a leak that keeps sensor noise and a sensor bias
from integrating for ever). ``r_delta(k)`` uses y up to k-1 only (the plant filter is
strictly proper), the same timing as the excitation part of the threshold.

Threshold generator (Ding, *Model-based Fault Diagnosis Techniques*, ch. 10: the residual
evaluation function of the fault-free residual bounded by the noise bound plus the
uncertainty bound times the norm of the uncertainty response). With J the windowed RMS of
the whitened residual (``evaluation.py``), a norm over the window, the triangle inequality
gives ``J_i(r) <= J_i(noise) + sum_j |delta_j| J_i(r_delta,j)``, hence

    Th_i(k) = theta_i + a'_i e_y(k-1) + b'_i e_u(k-1) + sum_j delta_max,j J_delta,j,i(k)
    J_delta,j,i(k) = sqrt( sum_{l=k-N_w+1..k} |W_i r_delta,j,i(l)|^2 / (N_w rho_i) )

(theta_i, W_i, N_w of the calibration; ``delta_max`` the ``supervisor.uncertainty_*_bound``
parameters; a', b' = ``uncertainty_excitation_scale`` x the calibrated a, b, for what the
uncertainty response does not model).

Tracking (on by default; ``uncertainty_tracking_time_constant_s`` > 0): delta is estimated on
line by recursive least squares with forgetting lambda = exp(-Ts / tau_t) on the whitened
residuals of the observers the part applies to, ``w(k) = Phi(k) delta + noise`` with
Phi(k) = [W r_delta,j(k)]_j, learning only from warmed-up samples while no alarm episode is
open and no fault is latched (a fault must not be learnt as a softer building); the
evaluated residual is then ``r_i - sum_j delta_hat_j r_delta,j,i`` and ``delta_max`` bounds
the tracking error. It learns only while the building moves (e_y(k-1) above
``uncertainty_tracking_level_m_s``, a few times the sensor noise's e_y): at rest the
regressor is a filter of the sensor noise the residual is made of. The RLS starts from
the nominal model with a prior of standard deviation ``uncertainty_tracking_prior_std`` on
each delta (a ridge 1/std^2 on its information, in the whitened units of Phi). Both for
the same reason: in a still building the information is ~170 (stiffness) and ~2
(damping) per forgetting time, and without them the estimate follows the noise (a damping
error of +1.6 "learnt" in 0.2 s at rest, which a large fault's motion then turns into
alarms of the observers decoupled from it); El Centro gives 3e4-7e8, where a prior of 400
(std 0.05) shrinks the estimate by < 2 %.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.linalg import block_diag, expm

from sil_common.arrays import gap_inputs
from sil_common.model import BuildingModel, load_model
from sil_common.parameters import ParameterError, get_float

UNCERTAIN_PARAMETERS = ('stiffness', 'damping')


def scale_directions(building: BuildingModel, sample_time_s: float) -> dict[str, np.ndarray]:
    """dA/ds at s = 1 of the ZOH transition matrix A = expm(A_c(s) Ts) for a scale s of
    K ('stiffness') and of C ('damping'), each (2n, 2n), exactly (Van Loan: the top-right
    block of expm([[A_c, dA_c], [0, A_c]] Ts); A_c is linear in K and C)."""
    A_c = building.A_c
    n_x = A_c.shape[0]
    directions = {}
    for name, scaled in (('stiffness', building.scaled(2.0, 1.0)),
                         ('damping', building.scaled(1.0, 2.0))):
        dA_c = scaled.A_c - A_c          # exact: A_c(s) = A_c + (s - 1) dA_c
        block = np.block([[A_c, dA_c], [np.zeros((n_x, n_x)), A_c]])
        directions[name] = expm(block * sample_time_s)[:n_x, n_x:]
    return directions


@dataclass(frozen=True)
class UncertaintyResponse:
    """The LTI system y (p,) -> r_delta (n_par, n_obs, p), m/s per unit scale error.

    ``s(k+1) = A s(k) + B y(k)``, ``r_delta(k) = C s(k)`` (no feedthrough: r_delta(k) uses
    y up to k-1). State: [xi_j (2n each), generator states per (j, i), d_hat(k-1) (n),
    y(k-1) (p)]. ``parameters`` names the j axis.
    """

    parameters: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    n_observers: int
    n_outputs: int
    sample_time_s: float

    @property
    def order(self) -> int:
        return self.A.shape[0]


def uncertainty_response_system(bank, building: BuildingModel, drift_time_constant_s: float,
                                parameters: Sequence[str] = UNCERTAIN_PARAMETERS
                                ) -> UncertaintyResponse:
    """The uncertainty-to-residual system of every observer of ``bank`` (a uio_bank
    ``BankDesign`` designed for ``building``'s nominal model)."""
    model = bank.model
    Ts = model.sample_time
    n_x, p = model.n_states, model.n_outputs
    n = n_x // 2
    if p != n or not np.array_equal(model.C, np.hstack([np.zeros((n, n)), np.eye(n)])):
        raise ValueError('the uncertainty response reads the state from the measurement: '
                         'it needs every inter-story velocity measured (C = [0 I])')
    if not drift_time_constant_s > 0:
        raise ValueError(f'drift_time_constant_s must be > 0, got {drift_time_constant_s}')
    unknown = [name for name in parameters if name not in UNCERTAIN_PARAMETERS]
    if unknown or not parameters:
        raise ValueError(f'uncertain parameters must be among {UNCERTAIN_PARAMETERS}, '
                         f'got {tuple(parameters)}')
    directions = scale_directions(building, Ts)
    generators = [o.design.generator for o in bank.observers]
    # the generators' y-parts, stacked: input y_delta (p), output all residuals (n_obs p)
    g_A = block_diag(*[g.A.reshape(g.order, g.order) for g in generators])
    g_B = np.vstack([g.B[:, :p].reshape(g.order, p) for g in generators])
    g_C = block_diag(*[g.C.reshape(p, g.order) for g in generators])
    g_D = np.vstack([g.D[:, :p] for g in generators])
    n_g, n_par, n_obs = g_A.shape[0], len(parameters), len(generators)
    leak = math.exp(-Ts / drift_time_constant_s)
    half = Ts / 2
    # x_hat(k) = P [d_hat(k-1); y(k-1)] + Q y(k)
    P = np.block([[leak * np.eye(n), half * np.eye(n)], [np.zeros((n, 2 * n))]])
    Q = np.vstack([half * np.eye(n), np.eye(n)])
    size = n_par * (n_x + n_g) + n + p
    A = np.zeros((size, size))
    B = np.zeros((size, p))
    C = np.zeros((n_par * n_obs * p, size))
    memory = slice(n_par * (n_x + n_g), size)            # [d_hat(k-1); y(k-1)]
    for j, name in enumerate(parameters):
        xi = slice(j * n_x, (j + 1) * n_x)
        g = slice(n_par * n_x + j * n_g, n_par * n_x + (j + 1) * n_g)
        dA = directions[name]
        A[xi, xi] = model.A
        A[xi, memory] = dA @ P
        B[xi] = dA @ Q
        A[g, g] = g_A
        A[g, xi] = g_B @ model.C
        rows = slice(j * n_obs * p, (j + 1) * n_obs * p)
        C[rows, g] = g_C
        C[rows, xi] = g_D @ model.C
    # memory update: d_hat(k) = leak d_hat(k-1) + half (y(k) + y(k-1)), then y(k)
    A[memory.start:memory.start + n, memory] = P[:n]
    B[memory.start:memory.start + n] = Q[:n]
    B[memory.start + n:] = np.eye(p)
    return UncertaintyResponse(tuple(parameters), A, B, C, n_obs, p, Ts)


def uncertainty_response(system: UncertaintyResponse, measurement: np.ndarray) -> np.ndarray:
    """r_delta over a record: measurement (N, p) m/s -> (N, n_par, n_obs, p) m/s per unit
    scale error, from zero initial state (a building at rest)."""
    Y = np.asarray(measurement, dtype=float)
    if Y.ndim != 2 or Y.shape[1] != system.n_outputs:
        raise ValueError(f'measurement must be (N, {system.n_outputs}), got {Y.shape}')
    state = np.zeros(system.order)
    out = np.empty((Y.shape[0], system.C.shape[0]))
    for k, y in enumerate(Y):
        out[k] = system.C @ state
        state = system.A @ state + system.B @ y
    return out.reshape(Y.shape[0], len(system.parameters), system.n_observers,
                       system.n_outputs)


@dataclass(frozen=True)
class UncertaintyThreshold:
    """Constants of the uncertainty part of Th_i (module docstring).

    ``system`` with its output whitened: ``whitened_output`` (n_par sum_i rho_i, order),
    ``segments`` (n_obs,) start of each observer's rho_i rows in one parameter's block,
    ``rank`` rho_i (0: an observer that never alarms), ``bounds`` delta_max,j (1),
    ``window_samples`` N_w, ``excitation_scale`` the factor on the calibrated a_i, b_i of
    the observers it ``applies`` to (n_obs bool: those decoupled from the ground motion;
    the others keep their calibrated threshold, which bounds the ground motion they see
    and the mismatch with it).
    """

    system: UncertaintyResponse
    whitened_output: np.ndarray
    segments: np.ndarray
    rank: np.ndarray
    bounds: np.ndarray
    window_samples: int
    excitation_scale: float
    applies: np.ndarray
    whitening_block: np.ndarray | None = None   # (sum rho_i, n_obs p): W_i stacked
    tracking_pole: float = 0.0      # lambda of the RLS (0: no tracking)
    tracking_prior: float = 1.0     # ridge 1/std^2 on the RLS information (whitened units)
    tracking_level_m_s: float = 0.0     # learn only while e_y(k-1) is above this (m/s)

    @property
    def n_observers(self) -> int:
        return self.system.n_observers


def make_uncertainty_threshold(system: UncertaintyResponse, whitening: Sequence[np.ndarray],
                               usable, bounds: Mapping[str, float], window_samples: int,
                               excitation_scale: float, applies=None,
                               tracking_time_constant_s: float = 0.0,
                               tracking_prior_std: float = 1.0,
                               tracking_level_m_s: float = 0.0) -> UncertaintyThreshold:
    """Whitening W_i of the calibration folded into the system's output; ``applies``
    (n_obs bool, default all): the observers whose threshold gets the uncertainty part."""
    n_obs, p = system.n_observers, system.n_outputs
    applies = np.ones(n_obs, bool) if applies is None else np.asarray(applies, dtype=bool)
    if applies.shape != (n_obs,):
        raise ValueError(f'applies: expected {n_obs} values, got shape {applies.shape}')
    if len(whitening) != n_obs:
        raise ValueError(f'whitening: expected {n_obs} matrices, got {len(whitening)}')
    for name in system.parameters:
        if not (name in bounds and bounds[name] >= 0 and math.isfinite(bounds[name])):
            raise ValueError(f'bound of {name}: need a finite number >= 0, got '
                             f'{bounds.get(name)}')
    if not excitation_scale >= 0:
        raise ValueError(f'excitation_scale must be >= 0, got {excitation_scale}')
    usable = np.asarray(usable, dtype=bool) & applies
    W = [w if usable[i] else np.zeros((0, p)) for i, w in enumerate(whitening)]
    rank = np.array([w.shape[0] for w in W], dtype=int)
    W_block = block_diag(*[w.reshape(-1, p) for w in W]) if rank.sum() else \
        np.zeros((0, n_obs * p))
    W_block = W_block.reshape(int(rank.sum()), n_obs * p)
    whitened = np.vstack([W_block @ system.C[j * n_obs * p:(j + 1) * n_obs * p]
                          for j in range(len(system.parameters))])
    segments = np.concatenate([[0], np.cumsum(rank)[:-1]]).astype(int)
    if not tracking_time_constant_s >= 0:
        raise ValueError(f'tracking_time_constant_s must be >= 0, got '
                         f'{tracking_time_constant_s}')
    Ts = system.sample_time_s
    pole = math.exp(-Ts / tracking_time_constant_s) if tracking_time_constant_s > 0 else 0.0
    if not (tracking_prior_std > 0 and math.isfinite(tracking_prior_std)):
        raise ValueError(f'tracking_prior_std must be a finite number > 0, got '
                         f'{tracking_prior_std}')
    return UncertaintyThreshold(system, whitened, segments, rank,
                                np.array([float(bounds[n]) for n in system.parameters]),
                                int(window_samples), float(excitation_scale), applies,
                                W_block, pole, 1.0 / float(tracking_prior_std) ** 2,
                                float(tracking_level_m_s))



class UncertaintyEvaluator:
    """Per-sample uncertainty part of Th_i: :meth:`step` (y) once per accepted sample."""

    def __init__(self, constants: UncertaintyThreshold):
        self.constants = c = constants
        self._n_par = len(c.system.parameters)
        # sums the squared whitened rows of each (parameter, observer)
        self._sum = block_diag(*[observer_rows(c)] * self._n_par)
        scale = np.where(c.rank > 0, 1.0 / (c.window_samples * np.maximum(c.rank, 1)), 0.0)
        self._scale = np.tile(scale, self._n_par).reshape(self._n_par, c.n_observers)
        self._tracking = c.tracking_pole > 0
        self.estimate = np.zeros(self._n_par)      # delta_hat (1), kept across resets
        self._information = np.zeros((self._n_par, self._n_par))
        self._moment = np.zeros(self._n_par)
        self._regressor = self._target = self._whitened = None
        if self._tracking:
            self._stacked = stacked_output(c)
            self._split = c.whitened_output.shape[0]
        self.reset()

    def reset(self) -> None:
        """A building at rest and an empty window (after a restart of the evaluation)."""
        c = self.constants
        self._state = np.zeros(c.system.order)
        self._window = np.zeros((c.window_samples, self._n_par * c.n_observers))
        self._slot = 0
        self._regressor = self._target = self._whitened = None

    def restart_window(self) -> None:
        """An empty window, the filter state kept (after a gap the filter was bridged
        over: :meth:`bridge`; the building did not come to rest meanwhile)."""
        self._window[:] = 0.0
        self._slot = 0
        self._regressor = self._target = self._whitened = None

    def bridge(self, before, after, missing: int) -> None:
        """The filter over ``missing`` lost samples between the measurements ``before``
        (y of the last accepted sample, already stepped) and ``after``, on the straight
        line between them, as the bank bridges its observers (sil_common.arrays.gap_inputs).
        Restarting it at rest instead left the tracked correction wrong for seconds: with
        the exact residuals and a 20-sample gap at 0.7 s of El Centro, J up to 14 x
        noise at 2.8 s and a fault isolated in a fault-free run."""
        c = self.constants
        for y in gap_inputs(before, after, missing):
            self._state = c.system.A @ self._state + c.system.B @ y
        self._whitened = None

    def correct(self, residuals: np.ndarray) -> np.ndarray:
        """(n_obs, p) residuals minus delta_hat x r_delta(k) where the part applies (call
        before :meth:`step` of the same sample; the residuals unchanged without tracking)."""
        if not self._tracking:
            return residuals
        out = self._stacked @ self._state
        self._whitened = out[:self._split]          # reused by step() for this state
        self._regressor = self._whitened.reshape(self._n_par, -1)
        self._target = self.constants.whitening_block @ np.ravel(residuals)
        offset = self.estimate @ out[self._split:].reshape(self._n_par, -1)
        return residuals - offset.reshape(np.shape(residuals))

    def learn(self) -> None:
        """RLS update of delta_hat with the sample of the last :meth:`correct` (the
        supervisor calls it only while no episode is open and no fault latched)."""
        if self._regressor is None:
            return
        c = self.constants
        phi, pole = self._regressor, c.tracking_pole
        self._information = pole * self._information + phi @ phi.T
        self._moment = pole * self._moment + phi @ self._target
        self.estimate = _solve(self._information, self._moment, c.tracking_prior)
        self._regressor = None

    def response(self) -> np.ndarray:
        """J_delta (n_par, n_obs) of the window ending at the current sample."""
        return np.sqrt(self._window.sum(axis=0).reshape(self._n_par, -1) * self._scale)

    def step(self, measurement) -> np.ndarray:
        """y(k) (p,) m/s -> sum_j delta_max,j J_delta,j,i(k) (n_obs,), from y up to k-1."""
        c = self.constants
        whitened = c.whitened_output @ self._state if self._whitened is None else self._whitened
        self._whitened = None
        self._window[self._slot] = self._sum @ (whitened * whitened)
        self._slot = (self._slot + 1) % c.window_samples
        self._state = c.system.A @ self._state + c.system.B @ np.asarray(measurement, float)
        return c.bounds @ self.response()


def observer_rows(constants: UncertaintyThreshold) -> np.ndarray:
    """(n_obs, sum rho_i): 1 where a whitened row belongs to the observer."""
    c = constants
    rows = np.zeros((c.n_observers, int(c.rank.sum())))
    for i in range(c.n_observers):
        rows[i, c.segments[i]:c.segments[i] + c.rank[i]] = 1.0
    return rows


def stacked_output(constants: UncertaintyThreshold) -> np.ndarray:
    """The output matrix (rows, order) of the whitened response (the regressor, first
    ``whitened_output.shape[0]`` rows) and of r_delta where the part applies (zero rows
    elsewhere: the other observers' residuals are not corrected): one product per sample
    gives both."""
    system = constants.system
    n_par = len(system.parameters)
    rows = np.repeat(constants.applies, system.n_outputs)
    response = system.C.reshape(n_par, rows.size, system.order)
    masked = np.where(rows[None, :, None], response, 0.0)
    return np.vstack([constants.whitened_output, masked.reshape(-1, system.order)])


def _solve(information: np.ndarray, moment: np.ndarray, ridge: float) -> np.ndarray:
    """(information + ridge I)^-1 moment for one (n_par, n_par) or a stack (N, n_par,
    n_par): closed form for two parameters (numpy's solve costs more than the rest of a
    step), on Python floats for one (numpy's per-call cost was a third of a supervisor
    step); the same operations in both, so the node and the batch path agree to the bit."""
    n_par = information.shape[-1]
    if n_par == 2 and information.ndim == 2:
        (a, b), (_, d) = information.tolist()
        a, d = a + ridge, d + ridge
        m0, m1 = moment.tolist()
        det = a * d - b * b
        return np.array([(d * m0 - b * m1) / det, (a * m1 - b * m0) / det])
    information = information + ridge * np.eye(n_par)
    if n_par == 2:
        a, b, d = information[..., 0, 0], information[..., 0, 1], information[..., 1, 1]
        m0, m1 = moment[..., 0], moment[..., 1]
        det = a * d - b * b
        return np.stack([(d * m0 - b * m1) / det, (a * m1 - b * m0) / det], axis=-1)
    return np.linalg.solve(information, moment[..., None])[..., 0]


def uncertainty_part(constants: UncertaintyThreshold, output: np.ndarray) -> np.ndarray:
    """sum_j delta_max,j J_delta,j,i(k) over a record (N, n_obs), from the
    :func:`stacked_output` response of the record (N, rows) (what
    :meth:`UncertaintyEvaluator.step` returns sample by sample, from a reset)."""
    c = constants
    n_par, total = len(c.system.parameters), int(c.rank.sum())
    whitened = output[:, :n_par * total].reshape(-1, n_par, total)
    energy = np.einsum('kjt,it->kji', whitened * whitened, observer_rows(c))
    # the window's sum, of its N_w terms (an empty window before the record)
    padded = np.concatenate([np.zeros((c.window_samples - 1,) + energy.shape[1:]), energy])
    window = np.lib.stride_tricks.sliding_window_view(padded, c.window_samples,
                                                      axis=0).sum(axis=-1)
    scale = np.where(c.rank > 0, 1.0 / (c.window_samples * np.maximum(c.rank, 1)), 0.0)
    response = np.sqrt(window * scale)
    return np.einsum('j,kji->ki', c.bounds, response)


def tracked_estimates(constants: UncertaintyThreshold, output: np.ndarray,
                      residuals: np.ndarray, learning: np.ndarray) -> np.ndarray:
    """delta_hat after each sample (N, n_par) of a record, the RLS of
    :meth:`UncertaintyEvaluator.learn` run where ``learning`` (N bool) is true and frozen
    elsewhere, from a reset (delta_hat = 0): ``output`` the :func:`stacked_output`
    response (N, rows), ``residuals`` (N, n_obs, p) m/s as received."""
    c = constants
    n_par, total = len(c.system.parameters), int(c.rank.sum())
    n = output.shape[0]
    regressor = output[:, :n_par * total].reshape(n, n_par, total)
    target = np.reshape(residuals, (n, -1)) @ c.whitening_block.T
    gain = np.einsum('kjt,kmt->kjm', regressor, regressor)
    drive = np.einsum('kjt,kt->kj', regressor, target)
    estimates = np.zeros((n, n_par))
    information, moment, estimate = np.zeros((n_par, n_par)), np.zeros(n_par), np.zeros(n_par)
    learning = np.asarray(learning, dtype=bool)
    edges = np.flatnonzero(np.diff(learning.astype(np.int8))) + 1
    for start, end in zip(np.concatenate([[0], edges]), np.concatenate([edges, [n]]),
                          strict=True):
        if not learning[start]:
            estimates[start:end] = estimate
            continue
        # information(k) = lambda information(k-1) + phi phi', a first-order recursion
        info = _recursion(gain[start:end], c.tracking_pole, information)
        mom = _recursion(drive[start:end], c.tracking_pole, moment)
        estimates[start:end] = _solve(info, mom, c.tracking_prior)
        information, moment, estimate = info[-1], mom[-1], estimates[end - 1]
    return estimates


def _recursion(drive: np.ndarray, pole: float, initial: np.ndarray) -> np.ndarray:
    """x(k) = pole x(k-1) + drive(k) from x(-1) = initial, along axis 0 (the same
    operations as the per-sample update)."""
    # here, not at the top: the node's per-sample path never needs scipy.signal, which
    # costs a process ~0.75 s to import
    from scipy.signal import lfilter
    flat = drive.reshape(drive.shape[0], -1)
    state = (pole * np.ravel(initial))[None, :]
    out = lfilter([1.0], [1.0, -pole], flat, axis=0, zi=state)[0]
    return out.reshape(drive.shape)


# supervisor.* keys of the uncertainty threshold (read when uncertainty_threshold is true)
PARAMETER_KEYS = ('uncertainty_stiffness_bound', 'uncertainty_damping_bound',
                  'uncertainty_drift_time_constant_s', 'uncertainty_excitation_scale',
                  'uncertainty_tracking_time_constant_s', 'uncertainty_tracking_prior_std',
                  'uncertainty_tracking_level_m_s')


def uncertainty_from_parameters(params: Mapping[str, Any], bank, building: BuildingModel,
                                whitening, usable, window_samples: int
                                ) -> UncertaintyThreshold | None:
    """The uncertainty threshold of the ``supervisor.uncertainty_*`` parameters, or None
    when ``supervisor.uncertainty_threshold`` is false (the default: thresholds as
    calibrated). It applies to the observers decoupled from the ground motion."""
    switch = params.get('supervisor.uncertainty_threshold', False)
    if not isinstance(switch, bool):
        raise ParameterError(f'parameter supervisor.uncertainty_threshold: expected true or '
                             f'false, got {switch!r}')
    if not switch:
        return None
    values = {key: get_float(params, 'supervisor.' + key) for key in PARAMETER_KEYS}
    positive = ('uncertainty_drift_time_constant_s', 'uncertainty_tracking_prior_std')
    for key, value in values.items():
        if value < 0 or (key in positive and value == 0):
            raise ParameterError(f'parameter supervisor.{key}: must be '
                                 f'{"> 0" if key in positive else ">= 0"}, got {value:g}')
    system = uncertainty_response_system(bank, building,
                                         values['uncertainty_drift_time_constant_s'])
    return make_uncertainty_threshold(
        system, whitening, usable,
        {'stiffness': values['uncertainty_stiffness_bound'],
         'damping': values['uncertainty_damping_bound']},
        window_samples, values['uncertainty_excitation_scale'],
        applies=~bank.structure[:, list(bank.fault_names).index('ground_motion')],
        tracking_time_constant_s=values['uncertainty_tracking_time_constant_s'],
        tracking_prior_std=values['uncertainty_tracking_prior_std'],
        tracking_level_m_s=values['uncertainty_tracking_level_m_s'])


def with_uncertainty_threshold(config, params: Mapping[str, Any], bank):
    """``config`` (a SupervisorConfig) with the uncertainty threshold of ``params``, its
    calibrated a_i, b_i scaled by ``uncertainty_excitation_scale``; ``config`` itself when
    ``supervisor.uncertainty_threshold`` is false."""
    evaluation = config.evaluation
    if not hasattr(bank, 'model'):
        # the MR building's extended design (bank + damper-model rows): the uncertainty
        # response of its damper rows is not derived, so its thresholds stay calibrated
        return config
    try:
        uncertainty = uncertainty_from_parameters(
            params, bank, load_model(params)[0], evaluation.whitening, evaluation.usable,
            evaluation.window_samples)
    except ValueError as error:
        if isinstance(error, ParameterError):
            raise
        raise ParameterError(f'parameter supervisor.uncertainty_threshold: {error}') from None
    if uncertainty is None:
        return config
    scale = np.where(uncertainty.applies, uncertainty.excitation_scale, 1.0)
    evaluation = replace(evaluation, output_gain=scale * evaluation.output_gain,
                         input_gain=scale * evaluation.input_gain)
    return replace(config, evaluation=evaluation, uncertainty=uncertainty)
