"""Residual evaluation J_i(k) and adaptive threshold Th_i(k) (no rclpy).

For observer i with residual r_i(k) in R^p (m/s):

* whitening  ``w_i(k) = W_i r_i(k)``, W_i = Lambda^-1/2 V^T of the fault-free residual
  covariance Sigma_i = V Lambda V^T, restricted to its rank rho_i (directions whose
  variance is below ``RANK_TOLERANCE`` of the largest carry no noise and no information);
* evaluation (windowed RMS of the whitened residual over the last N_w accepted samples)
  ``J_i(k) = sqrt( sum_{j=k-N_w+1..k} |w_i(j)|^2 / (N_w rho_i) )``,
  ~1 under noise; N_w rho_i J_i^2 is chi-square with N_w rho_i degrees of freedom when
  the residual is white and Gaussian;
* excitation (EWMA with time constant tau_e of the squared norms)
  ``e_y(k) = sqrt(EWMA |y(k)|^2)`` (m/s), ``e_u(k) = sqrt(EWMA |u(k)|^2)`` (N);
* threshold ``Th_i = theta_i + a_i e_y + b_i e_u`` (the supervisor applies it to the
  excitation up to the previous sample, e(k-1): y(k), and the command answering it,
  would carry a fault at k into its own threshold): theta_i is the noise part
  (calibrated for a per-sample false-alarm probability), a_i (s/m) and b_i (1/N) bound
  the residual that model mismatch and unmodelled excitation produce per unit of
  measured response and commanded force;
* rows for a quiet building only (``EvaluationConstants.quiet_only``, the combined bank's
  paper rows that see the ground motion, uio_bank.bank.CombinedBank): Th_i = +inf while
  e_y > ``shaking_level_m_s`` (the supervisor's ground-motion level): their J_i answers
  the ground motion then, so they neither alarm nor count in the leakage rule;
* alarm ``J_i(k) > Th_i(k)`` on usable observers only;
* sequential test (optional, ``EvaluationConstants.sequential``): a CUSUM of each
  observer's whitened energy eps_i(k) = |W_i r_i(k)|^2 / rho_i (mean 1 under noise)
  ``S_i(k) = min(c h_i, max(0, S_i(k-1) + eps_i(k) - kappa_i(k)))``, S_i = 0 at a reset,
  with the drift ``kappa_i(k) = kappa_q + kappa_e,i (s_i(k)^2 - 1)``, s_i = Th_i(k) /
  theta_i (the threshold the supervisor applies at k): the drift grows with the
  adaptive threshold, as the residual of model mismatch grows with the excitation.
  Alarm ``S_i(k) > h_i``; the supervisor ORs it with the window alarm. kappa_q, h_i
  (false-alarm probability) and kappa_e,i are calibrated (fdi_supervisor.calibration).

The supervisor evaluates one sample at a time (:class:`ResidualEvaluator`, used by the
node and by ``supervise`` alike). :func:`evaluate_segment` is the calibration's fast path
over a whole record (FIR/IIR filters of scipy): the step evaluator repeats the filters'
arithmetic operation by operation, so both give the same bits sample by sample (test).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, reduce
from operator import add

import numpy as np
from scipy.special import chdtri

# Eigenvalues of a residual covariance below this fraction of the largest are noise-free
# directions (numerical zero of a decoupled or reduced-order residual).
RANK_TOLERANCE = 1e-9


def whitening_matrix(covariance: np.ndarray) -> np.ndarray:
    """W with W Sigma W^T = I on the range of Sigma (rows = rank of Sigma, may be 0).

    Raises ValueError on a covariance that is not symmetric positive semi-definite.
    """
    sigma = np.asarray(covariance, dtype=float)
    if sigma.ndim != 2 or sigma.shape[0] != sigma.shape[1]:
        raise ValueError(f'covariance must be square, got shape {sigma.shape}')
    if not np.all(np.isfinite(sigma)) or not np.allclose(sigma, sigma.T, atol=0.0,
                                                         rtol=1e-9):
        raise ValueError('covariance must be finite and symmetric')
    eigenvalues, vectors = np.linalg.eigh(sigma)
    largest = eigenvalues.max(initial=0.0)
    if eigenvalues.min(initial=0.0) < -1e-6 * max(largest, 1e-300):
        raise ValueError('covariance is not positive semi-definite')
    keep = eigenvalues > RANK_TOLERANCE * largest if largest > 0 else np.zeros_like(
        eigenvalues, dtype=bool)
    return (vectors[:, keep] / np.sqrt(eigenvalues[keep])).T


@dataclass(frozen=True)
class SequentialConstants:
    """The CUSUM of the module docstring, n_obs observers.

    ``reference`` kappa_q (1: the noise energy), ``drift_gain`` kappa_e,i (1),
    ``limit`` h_i (energy x samples), ``cap`` c (S_i <= c h_i, so that the alarm of a
    fault that ends stops within (c - 1) h_i / kappa_q samples).
    """

    reference: float
    drift_gain: np.ndarray
    limit: np.ndarray
    cap: float

    def __post_init__(self):
        if not self.reference > 0:
            raise ValueError(f'reference must be > 0, got {self.reference}')
        if np.shape(self.drift_gain) != np.shape(self.limit):
            raise ValueError('drift_gain and limit: one value per observer each')
        if not np.all(np.asarray(self.drift_gain) >= 0):
            raise ValueError('drift_gain must be >= 0')
        if not np.all(np.asarray(self.limit) > 0):
            raise ValueError('limit must be > 0')
        if not self.cap >= 1:
            raise ValueError(f'cap must be >= 1, got {self.cap}')


@dataclass(frozen=True)
class EvaluationConstants:
    """Every constant of J_i and Th_i (see module docstring), n_obs observers.

    ``whitening``: list of W_i (rho_i x p); ``noise_threshold`` theta_i (1);
    ``output_gain`` a_i (s/m); ``input_gain`` b_i (1/N); ``usable`` observers that may
    alarm; ``window_samples`` N_w; ``excitation_time_constant_s`` tau_e;
    ``sample_time_s`` Ts; ``sequential``: the CUSUM's constants, None: no sequential test;
    ``quiet_only``: observers with no threshold (+inf) while e_y > ``shaking_level_m_s``
    (m/s), None: none (:func:`threshold`).
    """

    whitening: tuple[np.ndarray, ...]
    noise_threshold: np.ndarray
    output_gain: np.ndarray
    input_gain: np.ndarray
    usable: np.ndarray
    window_samples: int
    excitation_time_constant_s: float
    sample_time_s: float
    sequential: SequentialConstants | None = None
    quiet_only: np.ndarray | None = None
    shaking_level_m_s: float = math.inf

    def __post_init__(self):
        n = len(self.whitening)
        if self.quiet_only is not None and np.shape(self.quiet_only) != (n,):
            raise ValueError(f'quiet_only: expected {n} values (one per observer), '
                             f'got shape {np.shape(self.quiet_only)}')
        if self.sequential is not None and np.shape(self.sequential.limit) != (n,):
            raise ValueError(f'sequential limit: expected {n} values (one per observer), '
                             f'got shape {np.shape(self.sequential.limit)}')
        for name in ('noise_threshold', 'output_gain', 'input_gain', 'usable'):
            value = getattr(self, name)
            if np.shape(value) != (n,):
                raise ValueError(f'{name}: expected {n} values (one per observer), '
                                 f'got shape {np.shape(value)}')
        if self.window_samples < 1:
            raise ValueError('window_samples must be >= 1')
        if not self.excitation_time_constant_s > 0 or not self.sample_time_s > 0:
            raise ValueError('time constants must be positive')

    @property
    def n_observers(self) -> int:
        return len(self.whitening)

    @property
    def rank(self) -> np.ndarray:
        """rho_i: number of whitened residual directions of each observer."""
        return np.array([w.shape[0] for w in self.whitening])

    @property
    def excitation_pole(self) -> float:
        """lambda_e = exp(-Ts / tau_e) of the excitation EWMA."""
        return float(np.exp(-self.sample_time_s / self.excitation_time_constant_s))

    @cached_property
    def whitening_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """W_i of the observers that may alarm, zero-padded to rows (rho_max, n_obs, p),
        and rho_i of those observers (0 for the others)."""
        n = self.n_observers
        p = self.whitening[0].shape[1] if n else 0
        ranks = np.array([w.shape[0] if self.usable[i] else 0
                          for i, w in enumerate(self.whitening)], dtype=int)
        rows = np.zeros((max(int(ranks.max(initial=0)), 1), n, p))
        for i, w in enumerate(self.whitening):
            rows[:ranks[i], i] = w[:ranks[i]]
        return rows, ranks


# How the products W_i r_i are rounded (both energy functions below): as ``np.matmul`` of
# a whole record rounded them when the shipped streams were pinned (the golden streams,
# tests/test_fast_chain.py) - elementwise multiply and add, first to last, for a
# single-row W_i (matmul took BLAS gemv), one BLAS ddot per row (``np.vecdot``: fused
# multiply-adds) for a W_i of several rows (matmul took gemm). Each form gives the same
# bits for one sample and for a record.

def whitened_energy(constants: EvaluationConstants, residuals: np.ndarray) -> np.ndarray:
    """|W_i r_i|^2 / rho_i of (..., n_obs, p) residuals -> (..., n_obs), vectorised.

    0 where rho_i = 0 or the observer is not usable: a blind observer's residual is
    numerical noise, and whitening it would only amplify that noise. Equals
    :meth:`ResidualEvaluator.step`'s energies bit for bit (see the rounding note above).
    """
    rows, ranks = constants.whitening_rows
    residuals = np.asarray(residuals, dtype=float)
    fused = np.vecdot(rows, residuals[..., None, :, :])           # (..., rho_max, n_obs)
    plain = _sequential_sum(rows[0] * residuals)                    # (..., n_obs)
    product = np.where(ranks == 1, plain, fused[..., 0, :])
    energy = product * product
    for j in range(1, rows.shape[0]):
        energy = energy + fused[..., j, :] * fused[..., j, :]
    return energy / np.maximum(ranks, 1)


def _sequential_sum(values: np.ndarray) -> np.ndarray:
    """Sum over the last axis, first to last: a fixed order, the same bits for any shape."""
    total = values[..., 0]
    for j in range(1, values.shape[-1]):
        total = total + values[..., j]
    return total


def squared_norm(vector) -> float:
    """|v|^2 summed first to last, as ``np.sum(v ** 2, axis=-1)`` of a record sums it
    (``functools.reduce``: ``sum()`` of floats is compensated from Python 3.12 on)."""
    return reduce(add, [v * v for v in vector], 0.0)


def threshold(constants: EvaluationConstants, output_excitation: np.ndarray,
              input_excitation: np.ndarray) -> np.ndarray:
    """Th_i = theta_i + a_i e_y + b_i e_u; (...,) excitations -> (..., n_obs); +inf on
    the ``quiet_only`` rows where e_y > ``shaking_level_m_s`` (:func:`quiet_rows_off`)."""
    e_y, e_u = output_excitation, input_excitation
    if not (isinstance(e_y, float) and isinstance(e_u, float)):   # arrays: a row per sample
        e_y, e_u = np.asarray(e_y)[..., None], np.asarray(e_u)[..., None]
    value = constants.noise_threshold + constants.output_gain * e_y + constants.input_gain * e_u
    return value if constants.quiet_only is None else quiet_rows_off(constants, value,
                                                                      output_excitation)


def quiet_rows_off(constants: EvaluationConstants, threshold: np.ndarray,
                   output_excitation) -> np.ndarray:
    """``threshold`` (..., n_obs) with +inf on the ``quiet_only`` rows at the samples where
    the excitation e_y (...,) m/s (the one the threshold is computed on) is above
    ``shaking_level_m_s``: while the building shakes those rows do not count."""
    if constants.quiet_only is None:
        return threshold
    shaking = np.asarray(output_excitation)[..., None] > constants.shaking_level_m_s
    return np.where(constants.quiet_only & shaking, np.inf, threshold)


def leakage_threshold(threshold: np.ndarray, evaluation: np.ndarray, usable: np.ndarray,
                      leakage_ratio: float) -> np.ndarray:
    """The threshold an alarm must cross given the sample's largest alarm:
    Th'_i = Th_i max(1, lambda max_j J_j / Th_j) over the usable observers j, per sample
    ((..., n_obs) arrays; ``leakage_ratio`` lambda, 0: Th itself).

    Why: an observer decoupled from a fault is blind to it only for the nominal model. With
    the building's stiffness a few percent off, a large fault leaks into it at a fixed small
    fraction of what the sensitive observers see (a 100 kN damper fault at +5 % stiffness:
    1.2 x Th in the decoupled observer while the others reach 600 x Th), and that one alarm
    would exclude the true fault and name another. An alarm counts only when it is at least
    lambda of the strongest one, so leakage never excludes a fault, while the strongest
    alarm, and with it detection, is unchanged (J/Th' = J/Th for it while lambda < 1)."""
    if not leakage_ratio > 0:
        return threshold
    ratio = evaluation / threshold
    if ratio.ndim == 1:
        # one sample (the supervisor's step): the same operations on Python floats, where
        # numpy's per-call cost was most of the time; non-finite ratios take the array path
        candidates = [r if ok else 0.0
                      for r, ok in zip(ratio.tolist(), usable.tolist(), strict=True)]
        if all(map(math.isfinite, candidates)):
            return threshold * max(1.0, leakage_ratio * max(candidates))
    exceedance = np.where(usable, ratio, 0.0).max(axis=-1, keepdims=True)
    return threshold * np.maximum(1.0, leakage_ratio * exceedance)


class ResidualEvaluator:
    """Step-wise J_i(k), e_y(k), e_u(k): call :meth:`step` once per accepted sample.

    The supervisor's evaluation, one sample at a time, in Python floats where numpy's
    per-call cost would dominate (n_obs x p values). It repeats the arithmetic of the
    record filters of :func:`evaluate_segment` operation by operation, so both give the
    same bits: the window sum is lfilter's FIR in its own transposed direct form (oldest
    sample added first) and the EWMAs are its recursion ``lambda e + (1 - lambda) x``.
    """

    def __init__(self, constants: EvaluationConstants):
        self.constants = c = constants
        rows, ranks = c.whitening_rows
        # single-row W_i transposed (p, n_obs), zero for the others: one product per sample
        self._plain_rows = np.ascontiguousarray(np.where((ranks == 1)[:, None], rows[0], 0.0).T)
        self._fused = [(int(i), int(ranks[i])) for i in np.flatnonzero(ranks > 1)]
        # rows of the several-row W_i only: one vecdot per sample gives all their products
        self._fused_rows = np.where((ranks > 1)[:, None], rows, 0.0)
        self._pole = c.excitation_pole
        self._gain = 1 - self._pole
        if c.sequential is not None:
            q = c.sequential
            theta = np.asarray(c.noise_threshold, dtype=float)
            self._theta = np.where(theta > 0, theta, 1.0)      # a blind observer's: unused
            self._drift_gain = np.asarray(q.drift_gain, dtype=float)
            self._capped = q.cap * np.asarray(q.limit, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Forget the past (after invalid data or a gap): window and EWMAs restart at 0."""
        c = self.constants
        # delay line of the window FIR, one row longer than lfilter's and that row zero:
        # after a step, row j holds the sum of the last N_w - j energies (row 0: J's sum).
        # Two buffers used in turn: the update reads one and writes the other.
        self._delay = np.zeros((c.window_samples + 1, c.n_observers))
        self._spare = np.zeros_like(self._delay)
        self._output_energy = 0.0
        self._input_energy = 0.0
        self._energy = np.zeros(c.n_observers)
        self._statistic = np.zeros(c.n_observers)

    def energy(self, residuals: np.ndarray) -> np.ndarray:
        """|W_i r_i|^2 / rho_i of one sample's (n_obs, p) residuals (as whitened_energy)."""
        products = self._plain_rows * residuals.T
        plain = products[0]
        for row in products[1:]:          # first to last, as whitened_energy
            plain = plain + row
        energy = plain * plain
        if self._fused:
            fused = np.vecdot(self._fused_rows, residuals).T.tolist()    # (n_obs, rho_max)
            for i, rank in self._fused:
                energy[i] = reduce(add, [v * v for v in fused[i][:rank]]) / rank
        return energy

    def step(self, residuals: np.ndarray, measurement, command):
        """(n_obs, p) residuals m/s, y (p,) m/s, u (m,) N -> (J (n_obs,), e_y m/s, e_u N).

        ``measurement`` and ``command``: any sequences of floats (lists are fastest).
        """
        delay, self._spare = self._spare, self._delay
        self._energy = energy = self.energy(residuals)
        np.add(self._spare[1:], energy, out=delay[:-1])
        self._delay = delay
        evaluation = np.sqrt(delay[0] / self.constants.window_samples)
        pole, gain = self._pole, self._gain
        self._output_energy = pole * self._output_energy + gain * squared_norm(measurement)
        self._input_energy = pole * self._input_energy + gain * squared_norm(command)
        return evaluation, math.sqrt(self._output_energy), math.sqrt(self._input_energy)

    def sequential(self, threshold: np.ndarray) -> np.ndarray:
        """S_i(k) of the sample last stepped, given the Th_i(k) applied to it (n_obs,).

        Call once per :meth:`step` (the supervisor does, warm-up included); needs
        ``constants.sequential``. Returns the statistic (a new array).
        """
        scale = threshold / self._theta
        drift = self.constants.sequential.reference + self._drift_gain * (scale * scale - 1.0)
        self._statistic = np.minimum(self._capped,
                                     np.maximum(0.0, self._statistic + self._energy - drift))
        return self._statistic


def evaluate_segment(constants: EvaluationConstants, residuals: np.ndarray,
                     measurement: np.ndarray, command: np.ndarray):
    """Batch J, Th over one contiguous run of accepted samples, from a reset state.

    residuals (N, n_obs, p), measurement (N, p), command (N, m) ->
    J (N, n_obs), Th (N, n_obs), e_y (N,), e_u (N,).
    """
    # here, not at the top: the node steps sample by sample and never needs scipy.signal,
    # which costs a process ~0.75 s to import
    from scipy import signal
    c = constants
    energy = whitened_energy(c, residuals)
    window_sum = signal.lfilter(np.ones(c.window_samples), [1.0], energy, axis=0)
    evaluation = np.sqrt(np.maximum(window_sum, 0.0) / c.window_samples)
    lam = c.excitation_pole
    ewma = ([1 - lam], [1.0, -lam])
    e_y = np.sqrt(np.maximum(signal.lfilter(*ewma, np.sum(measurement ** 2, axis=1)), 0.0))
    e_u = np.sqrt(np.maximum(signal.lfilter(*ewma, np.sum(command ** 2, axis=1)), 0.0))
    return evaluation, threshold(c, e_y, e_u), e_y, e_u


def sequential_increments(constants: EvaluationConstants, energy: np.ndarray,
                          threshold: np.ndarray, drift_gain=None) -> np.ndarray:
    """eps_i(k) - kappa_i(k) of a record: energy and applied Th (N, n_obs) -> (N, n_obs).

    ``drift_gain``: kappa_e,i (default: the constants'); vectorised, for the calibration.
    """
    q = constants.sequential
    gain = q.drift_gain if drift_gain is None else drift_gain
    theta = np.asarray(constants.noise_threshold, dtype=float)
    scale = np.asarray(threshold) / np.where(theta > 0, theta, 1.0)
    return energy - (q.reference + np.asarray(gain) * (scale * scale - 1.0))


def cusum_peak(increments: np.ndarray, skip: int = 0) -> np.ndarray:
    """max over k >= ``skip`` of the uncapped CUSUM S(k) = max(0, S(k-1) + x(k)), S = 0
    before the first sample, of (N, n) increments -> (n,), without a loop: Lindley's
    S(k) = W(k) - min(0, min_{j<=k} W(j)) with W the running sum of x. (A cap above the
    limit does not change whether S ever exceeds the limit.)"""
    running = np.cumsum(increments, axis=0)
    lowest = np.minimum(np.minimum.accumulate(running, axis=0), 0.0)
    statistic = running - lowest
    return statistic[skip:].max(axis=0, initial=0.0)


def chi2_noise_threshold(degrees_of_freedom: float, false_alarm_probability: float,
                         scale: float | None = None, shift: float = 0.0) -> float:
    """theta with P(J > theta) = alpha when J^2 = scale * chi2_nu + shift.

    For a white Gaussian residual nu = N_w rho, scale = 1 / nu, shift = 0 exactly (the
    default); for a coloured one nu, scale, shift come from :func:`moment_matched_chi2`.
    """
    if not 0 < false_alarm_probability < 1:
        raise ValueError('false_alarm_probability must lie in (0, 1)')
    nu = float(degrees_of_freedom)
    scale = 1.0 / nu if scale is None else scale
    return float(np.sqrt(scale * chdtri(nu, false_alarm_probability) + shift))


def moment_matched_chi2(squared_evaluation: np.ndarray) -> tuple[float, float, float]:
    """(nu, g, h) of g chi2_nu + h with the sample mean, variance and skewness of J^2.

    A windowed sum of a coloured Gaussian residual is a weighted sum of chi-squares;
    matching three cumulants (mean g nu + h, variance 2 g^2 nu, skewness sqrt(8 / nu))
    follows its upper tail far better than matching two (Satterthwaite: h = 0,
    nu = 2 mean^2 / variance), which is the fallback when the sample skewness of a short
    record is not positive.
    """
    values = np.asarray(squared_evaluation, dtype=float)
    mean, variance = float(values.mean()), float(values.var())
    if not mean > 0 or not variance > 0:
        raise ValueError('fault-free evaluation has no noise: cannot calibrate a threshold')
    # here, not at the top: the calibration's only, and scipy.stats costs a process ~0.6 s
    # to import
    from scipy import stats
    skewness = float(stats.skew(values))
    if not skewness > 0:
        nu = 2 * mean ** 2 / variance
        return nu, mean / nu, 0.0
    nu = 8.0 / skewness ** 2
    g = np.sqrt(variance / (2 * nu))
    return nu, float(g), mean - g * nu
