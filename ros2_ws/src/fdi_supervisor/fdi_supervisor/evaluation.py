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
* alarm ``J_i(k) > Th_i(k)`` on usable observers only.

Both a step-wise evaluator (ring buffer, one sample per call) and a batch function over
a whole record (FIR/IIR filters of scipy) are given; they agree sample by sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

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


# supervisor.* parameters the calibrated constants depend on: changing one of them makes the
# constants stale, so they are recorded with the calibration and checked by the supervisor
CALIBRATION_SETTINGS = ('window_s', 'excitation_time_constant_s', 'false_alarm_probability',
                        'excitation_safety_factor')


@dataclass(frozen=True)
class EvaluationConstants:
    """Every constant of J_i and Th_i (see module docstring), n_obs observers.

    ``whitening``: list of W_i (rho_i x p); ``noise_threshold`` theta_i (1);
    ``output_gain`` a_i (s/m); ``input_gain`` b_i (1/N); ``usable`` observers that may
    alarm; ``window_samples`` N_w; ``excitation_time_constant_s`` tau_e;
    ``sample_time_s`` Ts.
    """

    whitening: tuple[np.ndarray, ...]
    noise_threshold: np.ndarray
    output_gain: np.ndarray
    input_gain: np.ndarray
    usable: np.ndarray
    window_samples: int
    excitation_time_constant_s: float
    sample_time_s: float

    def __post_init__(self):
        n = len(self.whitening)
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


def whitened_energy(constants: EvaluationConstants, residuals: np.ndarray) -> np.ndarray:
    """|W_i r_i|^2 / rho_i of (..., n_obs, p) residuals -> (..., n_obs).

    0 where rho_i = 0 or the observer is not usable: a blind observer's residual is
    numerical noise, and whitening it would only amplify that noise.
    """
    out = np.zeros(residuals.shape[:-1])
    for i, w in enumerate(constants.whitening):
        if w.shape[0] and constants.usable[i]:
            out[..., i] = np.sum((residuals[..., i, :] @ w.T) ** 2, axis=-1) / w.shape[0]
    return out


def threshold(constants: EvaluationConstants, output_excitation: np.ndarray,
              input_excitation: np.ndarray) -> np.ndarray:
    """Th_i = theta_i + a_i e_y + b_i e_u; (...,) excitations -> (..., n_obs)."""
    e_y = np.asarray(output_excitation)[..., None]
    e_u = np.asarray(input_excitation)[..., None]
    return constants.noise_threshold + constants.output_gain * e_y + constants.input_gain * e_u


class ResidualEvaluator:
    """Step-wise J_i(k), Th_i(k): call :meth:`step` once per accepted sample."""

    def __init__(self, constants: EvaluationConstants):
        self.constants = constants
        self.reset()

    def reset(self) -> None:
        """Forget the past (after invalid data or a gap): window and EWMAs restart at 0."""
        c = self.constants
        self._window = np.zeros((c.window_samples, c.n_observers))
        self._next = 0
        self._output_energy = 0.0
        self._input_energy = 0.0

    def step(self, residuals: np.ndarray, measurement: np.ndarray, command: np.ndarray):
        """(n_obs, p) residuals, y (p,), u (m,) -> (J (n_obs,), Th (n_obs,), e_y, e_u)."""
        c = self.constants
        self._window[self._next] = whitened_energy(c, residuals)
        self._next = (self._next + 1) % c.window_samples
        # Re-summing the short window each step avoids the drift of a running sum, so the
        # step path equals the batch FIR sample by sample.
        evaluation = np.sqrt(self._window.sum(axis=0) / c.window_samples)
        lam = c.excitation_pole
        y_energy, u_energy = float(measurement @ measurement), float(command @ command)
        self._output_energy = lam * self._output_energy + (1 - lam) * y_energy
        self._input_energy = lam * self._input_energy + (1 - lam) * u_energy
        e_y, e_u = np.sqrt(self._output_energy), np.sqrt(self._input_energy)
        return evaluation, threshold(c, e_y, e_u), e_y, e_u


def evaluate_segment(constants: EvaluationConstants, residuals: np.ndarray,
                     measurement: np.ndarray, command: np.ndarray):
    """Batch J, Th over one contiguous run of accepted samples, from a reset state.

    residuals (N, n_obs, p), measurement (N, p), command (N, m) ->
    J (N, n_obs), Th (N, n_obs), e_y (N,), e_u (N,).
    """
    c = constants
    energy = whitened_energy(c, residuals)
    window_sum = signal.lfilter(np.ones(c.window_samples), [1.0], energy, axis=0)
    evaluation = np.sqrt(np.maximum(window_sum, 0.0) / c.window_samples)
    lam = c.excitation_pole
    ewma = ([1 - lam], [1.0, -lam])
    e_y = np.sqrt(np.maximum(signal.lfilter(*ewma, np.sum(measurement ** 2, axis=1)), 0.0))
    e_u = np.sqrt(np.maximum(signal.lfilter(*ewma, np.sum(command ** 2, axis=1)), 0.0))
    return evaluation, threshold(c, e_y, e_u), e_y, e_u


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
    return float(np.sqrt(scale * stats.chi2.isf(false_alarm_probability, nu) + shift))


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
    skewness = float(stats.skew(values))
    if not skewness > 0:
        nu = 2 * mean ** 2 / variance
        return nu, mean / nu, 0.0
    nu = 8.0 / skewness ** 2
    g = np.sqrt(variance / (2 * nu))
    return nu, float(g), mean - g * nu
