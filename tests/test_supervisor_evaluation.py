"""Residual evaluation and thresholds on synthetic residuals with known statistics."""

import numpy as np
import pytest
from scipy import stats

from fdi_supervisor.calibration import Record, calibrate, excitation_gains
from fdi_supervisor.evaluation import (
    EvaluationConstants,
    ResidualEvaluator,
    chi2_noise_threshold,
    evaluate_segment,
    whitened_energy,
    whitening_matrix,
)

P, N_OBS, M = 3, 4, 2


def random_covariance(rng, p=P, scale=1e-8):
    a = rng.normal(size=(p, p))
    return scale * (a @ a.T + 0.5 * np.eye(p))


def constants(rng, window=20, covariances=None, theta=None, a=None, b=None):
    covariances = covariances or [random_covariance(rng) for _ in range(N_OBS)]
    return EvaluationConstants(
        whitening=tuple(whitening_matrix(c) for c in covariances),
        noise_threshold=np.full(N_OBS, 1.5) if theta is None else theta,
        output_gain=rng.uniform(0, 10, N_OBS) if a is None else a,
        input_gain=rng.uniform(0, 1e-3, N_OBS) if b is None else b,
        usable=np.ones(N_OBS, bool), window_samples=window,
        excitation_time_constant_s=0.05, sample_time_s=1e-3)


def test_whitening_makes_identity_covariance_and_drops_null_directions():
    rng = np.random.default_rng(1)
    sigma = random_covariance(rng)
    w = whitening_matrix(sigma)
    np.testing.assert_allclose(w @ sigma @ w.T, np.eye(P), atol=1e-9)
    singular = np.diag([1e-8, 2e-8, 0.0])
    assert whitening_matrix(singular).shape == (2, P)
    assert whitening_matrix(np.zeros((P, P))).shape == (0, P)
    with pytest.raises(ValueError, match='symmetric'):
        whitening_matrix(np.array([[1.0, 2.0], [0.0, 1.0]]))


def mixed_rank_constants(rng, window=10):
    """Observers whose W_i has 3, 2, 1 and 0 rows, and one that may not alarm."""
    def of_rank(rank):
        v = rng.normal(size=(P, rank))
        return 1e-8 * (v @ v.T)
    covariances = [random_covariance(rng), of_rank(2), of_rank(1), np.zeros((P, P)),
                   random_covariance(rng)]
    return EvaluationConstants(
        whitening=tuple(whitening_matrix(c) for c in covariances),
        noise_threshold=np.full(5, 1.5), output_gain=rng.uniform(0, 10, 5),
        input_gain=rng.uniform(0, 1e-3, 5), usable=np.array([1, 1, 1, 1, 0], bool),
        window_samples=window, excitation_time_constant_s=0.05, sample_time_s=1e-3)


@pytest.mark.parametrize('window', [1, 2, 10])
def test_step_equals_batch_bit_for_bit(window):
    """The supervisor's evaluation (one sample at a time) and the calibration's record
    filters give the same bits, for W_i of every rank and any window."""
    rng = np.random.default_rng(2)
    c = mixed_rank_constants(rng, window)
    assert [w.shape[0] for w in c.whitening] == [3, 2, 1, 0, 3]
    n = 500
    r = rng.normal(scale=1e-4, size=(n, 5, P))
    y = rng.normal(scale=1e-2, size=(n, P))
    u = rng.normal(scale=1e3, size=(n, M))
    evaluator = ResidualEvaluator(c)
    stepped = [evaluator.step(r[k], y[k].tolist(), u[k].tolist()) for k in range(n)]
    j, _, ey, eu = evaluate_segment(c, r, y, u)
    assert np.array_equal(np.array([s[0] for s in stepped]), j)
    assert np.array_equal([s[1] for s in stepped], ey)
    assert np.array_equal([s[2] for s in stepped], eu)
    assert np.all(j[:, 3:] == 0) and np.all(j[:, :3] > 0)     # blind and unusable: 0


def test_whitened_energy_is_the_squared_whitened_norm_for_any_shape():
    rng = np.random.default_rng(7)
    c = mixed_rank_constants(rng)
    r = rng.normal(scale=1e-4, size=(40, 5, P))
    energy = whitened_energy(c, r)
    # independent: |W_i r_i|^2 / rho_i by matmul, 0 for rank 0 and the unusable observer
    for i, w in enumerate(c.whitening):
        expected = (np.sum((r[:, i] @ w.T) ** 2, axis=1) / max(w.shape[0], 1)
                    if c.usable[i] else np.zeros(40))
        np.testing.assert_allclose(energy[:, i], expected, rtol=1e-13, atol=0)
    # the same bits for one sample, a record, and a record of records
    evaluator = ResidualEvaluator(c)
    assert np.array_equal(np.array([evaluator.energy(r[k]) for k in range(40)]), energy)
    assert np.array_equal(whitened_energy(c, r.reshape(4, 10, 5, P)).reshape(40, 5), energy)


def test_evaluation_equals_direct_formula():
    """J from the definition: Mahalanobis norms with inv(Sigma), summed by slicing."""
    rng = np.random.default_rng(3)
    covariances = [random_covariance(rng) for _ in range(N_OBS)]
    c = constants(rng, window=7, covariances=covariances)
    n = 60
    r = rng.normal(scale=1e-4, size=(n, N_OBS, P))
    y = rng.normal(size=(n, P))
    u = rng.normal(size=(n, M))
    j, th, ey, eu = evaluate_segment(c, r, y, u)
    lam = np.exp(-1e-3 / 0.05)
    for i, sigma in enumerate(covariances):
        q = np.einsum('kp,pq,kq->k', r[:, i], np.linalg.inv(sigma), r[:, i]) / P
        direct = np.array([np.sqrt(q[max(0, k - 6):k + 1].sum() / 7) for k in range(n)])
        np.testing.assert_allclose(j[:, i], direct, rtol=1e-9)
    weights = (1 - lam) * lam ** np.arange(n)
    direct_ey = [np.sqrt(np.sum(weights[:k + 1][::-1] * np.sum(y[:k + 1] ** 2, axis=1)))
                 for k in range(n)]
    np.testing.assert_allclose(ey, direct_ey, rtol=1e-9)
    np.testing.assert_allclose(th, c.noise_threshold + np.outer(ey, c.output_gain)
                               + np.outer(eu, c.input_gain), rtol=1e-12)


def _exceedances(c, residuals, theta, window):
    """Alarms at independent samples: every window-th, so windows do not overlap."""
    zero = np.zeros((residuals.shape[0], P))
    j, _, _, _ = evaluate_segment(c, residuals, zero, np.zeros((residuals.shape[0], M)))
    independent = j[window - 1::window]
    return int(np.sum(independent > theta)), independent.size


@pytest.mark.parametrize('alpha', [1e-2, 1e-3])
def test_white_residual_false_alarm_rate_matches_chi2_threshold(alpha):
    rng = np.random.default_rng(4)
    window = 10
    sigma = random_covariance(rng)
    c = constants(rng, window=window, covariances=[sigma] * N_OBS, a=np.zeros(N_OBS),
                  b=np.zeros(N_OBS))
    theta = chi2_noise_threshold(window * P, alpha)
    n = 400_000
    r = rng.multivariate_normal(np.zeros(P), sigma, size=(n, N_OBS))
    hits, trials = _exceedances(c, r, theta, window)
    low, high = stats.binom.interval(0.999, trials, alpha)
    assert low <= hits <= high, (hits, trials * alpha)


def _coloured(rng, n, sigma_root, pole):
    """AR(1) residuals: correlated in time, so the white-noise chi-square is wrong."""
    e = rng.normal(size=(n, N_OBS, P)) @ sigma_root.T
    from scipy.signal import lfilter
    return lfilter([np.sqrt(1 - pole ** 2)], [1, -pole], e, axis=0)


def test_calibrated_threshold_gives_stated_false_alarm_rate_on_coloured_residuals():
    rng = np.random.default_rng(5)
    window, alpha, pole = 20, 1e-2, 0.6
    root = np.linalg.cholesky(random_covariance(rng))
    n = 200_000
    zeros_y, zeros_u = np.zeros((n, P)), np.zeros((n, M))
    quiet = [Record(_coloured(rng, n, root, pole), zeros_y, zeros_u)]
    cal = calibrate(quiet, [], usable=np.ones(N_OBS, bool), sample_time_s=1e-3,
                    window_samples=window, excitation_time_constant_s=0.05,
                    false_alarm_probability=alpha, safety_factor=1.0, warmup_samples=window)
    c = cal.constants(np.ones(N_OBS, bool), window, 0.05, 1e-3)
    # Independent test data; samples 3 windows apart are practically independent.
    test = _coloured(rng, 3 * 200_000, root, pole)
    j, _, _, _ = evaluate_segment(c, test, np.zeros((test.shape[0], P)),
                                  np.zeros((test.shape[0], M)))
    picked = j[3 * window::3 * window]
    hits = int(np.sum(picked > cal.noise_threshold))
    low, high = stats.binom.interval(0.999, picked.size, alpha)
    assert low <= hits <= high, (hits, picked.size * alpha)
    # The white-noise threshold would be too low for this coloured residual.
    white = chi2_noise_threshold(window * P, alpha)
    assert np.all(cal.noise_threshold > white)


def test_excitation_gains_are_the_least_that_bound_the_calibration_data():
    rng = np.random.default_rng(6)
    n = 5000
    e_y = np.abs(rng.normal(size=n)) * 1e-2
    e_u = np.zeros(n)
    theta = 1.5
    evaluation = theta + 40.0 * e_y * rng.uniform(0, 1, n)
    a, b = excitation_gains(evaluation, theta, e_y, e_u)
    assert b == 0.0
    excess = evaluation - theta
    # Independent: with e_u = 0 the least a is the largest ratio excess / e_y.
    np.testing.assert_allclose(a, np.max(excess / e_y), rtol=1e-6)
    assert np.all(evaluation <= theta + a * e_y + 1e-9)
    assert excitation_gains(np.full(n, 1.0), theta, e_y, e_u) == (0.0, 0.0)
