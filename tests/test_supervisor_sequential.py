"""The sequential test (CUSUM of the whitened energy, docs/supervisor.md "Sequential
test"): the supervisor's per-sample statistic against a plain loop written here, its
alarms ORed with the window test's, its calibration (Lundberg limit checked by the alarm
rate of quiet records at a testable alpha, least excitation drift), the calibration
file's section and the refusals, and the compiled supervisor routing it to ``supervise``."""

import dataclasses

import numpy as np
import pytest
import yaml
from scipy import stats

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop as offline
from fdi_evaluation.fast_supervisor import supervise_fast
from fdi_supervisor.calibration import (
    calibrate_sequential,
    least_drift_gain,
    read_calibration_file,
    sequential_limit,
    shipped_config_dir,
)
from fdi_supervisor.evaluation import cusum_peak, whitened_energy
from fdi_supervisor.supervisor import Supervisor, supervise
from sil_common.parameters import ParameterError, load_parameters

# the CUSUM beside the window test, on the calibrated thresholds (the formulas below)
ON = {'supervisor.sequential_test': True, 'supervisor.uncertainty_threshold': False}


@pytest.fixture(scope='module')
def robust():
    params = load_parameters(None, {'uio.bank': 'robust', **ON})
    return params, offline.design(params)


def fault_run(params, bank, fault, duration_s=4.0, seed=3):
    base = load_scenario('elcentro')
    scenario = base.replace(duration_s=duration_s, faults=(fault,),
                            sensor_noise=dataclasses.replace(base.sensor_noise, seed=seed))
    return offline.run(params, bank, scenario)


def loop_statistic(config, run, threshold):
    """S_i(k) by the formula of the docs, a plain Python loop over floats."""
    c = config.evaluation
    q = c.sequential
    energy = whitened_energy(c, run.residuals)
    out = np.zeros_like(energy)
    for i in range(c.n_observers):
        s = 0.0
        for k in range(energy.shape[0]):
            ratio = threshold[k, i] / c.noise_threshold[i]
            drift = q.reference + q.drift_gain[i] * (ratio * ratio - 1.0)
            s = min(q.cap * q.limit[i], max(0.0, s + energy[k, i] - drift))
            out[k, i] = s
    return out


def test_the_statistic_is_the_formula_and_either_test_alarms(robust):
    params, bank = robust
    config = offline.supervisor_config(params, bank)
    # a gain error on sensor 3 in the strong motion: the CUSUM rises, reaches its cap
    run = fault_run(params, bank, Fault('sensor_3', 'gain', start_s=2.5, magnitude=0.9))
    record = supervise(config, run.time_ns, run.residuals, run.simulation.measurement,
                       run.simulation.command)
    expected = loop_statistic(config, run, record.threshold)
    assert record.sequential.shape == expected.shape
    np.testing.assert_allclose(record.sequential, expected, rtol=1e-9, atol=1e-9)
    q = config.evaluation.sequential
    assert (record.sequential > q.limit).any(), 'the fault must drive some CUSUM over h'
    assert np.isclose(record.sequential.max(), (q.cap * q.limit).max())  # the cap acts
    window = record.evaluation > record.threshold
    assert np.array_equal(record.alarms, config.evaluation.usable
                          & (window | (record.sequential > q.limit)))
    # samples where only the CUSUM alarms exist: it adds information
    assert (record.alarms & ~window).any()


def test_a_gap_restarts_the_statistic(robust):
    params, bank = robust
    config = offline.supervisor_config(params, bank)
    c = config.evaluation
    q = c.sequential
    run = fault_run(params, bank, Fault('sensor_3', 'gain', start_s=2.5, magnitude=0.9))
    sim = run.simulation
    whole = supervise(config, run.time_ns, run.residuals, sim.measurement, sim.command)
    # the gap where some S_i is neither 0 nor capped
    inside = ((whole.sequential > 0) & (whole.sequential < q.cap * q.limit)).any(axis=1)
    gap = int(np.flatnonzero(inside[600:])[0]) + 600 + 1
    t = run.time_ns.copy()
    t[gap:] += 20 * config.sample_time_ns            # a gap of 20 samples
    supervisor = Supervisor(config)
    before = [supervisor.step(t[k], run.residuals[k], sim.measurement[k], sim.command[k])
              for k in range(gap + 1)]
    assert np.array_equal(before[gap - 1].sequential, whole.sequential[gap - 1])
    # after the gap S restarts from 0: S = min(c h, max(0, eps - kappa)) of that sample
    energy = whitened_energy(c, run.residuals[gap:gap + 1])[0]
    ratio = before[gap].threshold / c.noise_threshold
    drift = q.reference + q.drift_gain * (ratio * ratio - 1.0)
    restarted = np.minimum(q.cap * q.limit, np.maximum(0.0, energy - drift))
    np.testing.assert_allclose(before[gap].sequential, restarted, rtol=1e-12, atol=0)
    continued = np.minimum(q.cap * q.limit, np.maximum(
        0.0, before[gap - 1].sequential + energy - drift))
    assert not np.allclose(continued, restarted)     # the test can tell the two apart


def test_sequential_limit_by_the_white_chi_square_moment_generating_function():
    # white residual of rank rho: J^2 = chi2_{N rho} / (N rho); the limit's t solves the
    # per-sample equation -(rho/2) ln(1 - 2t/rho) = t kappa (closed form for rho = 2:
    # -ln(1 - t) = t kappa)
    for kappa in (1.5, 2.0, 4.0):
        h = sequential_limit(20.0, 1 / 20.0, 0.0, 10, kappa, 1e-9)
        t = np.log(1e9) / h
        assert np.isclose(-np.log(1 - t), t * kappa, rtol=1e-9)
    with pytest.raises(ValueError, match='must exceed the mean noise energy'):
        sequential_limit(20.0, 1 / 20.0, 0.0, 10, 0.9, 1e-9)


@pytest.mark.parametrize('alpha', [1e-1, 1e-2])
def test_the_false_alarm_rate_is_at_most_alpha_on_quiet_records(robust, alpha):
    """At a testable alpha: upward crossings of h per sample on quiet records the
    calibration has not seen are within the binomial 99.9 % interval of alpha (Lundberg's
    bound holds although successive samples are correlated)."""
    params, bank = robust
    base = load_scenario('fault_free')
    cal = read_calibration_file(shipped_config_dir() / 'calibration_robust.yaml')

    def quiet(seed, duration_s):
        scenario = base.replace(duration_s=duration_s, sensor_noise=dataclasses.replace(
            base.sensor_noise, seed=seed))
        return offline.run(params, bank, scenario).record()
    ts = params['sample_time_s']
    made = calibrate_sequential(cal, [quiet(2000, 6.0), quiet(2001, 6.0)], [], usable=bank.usable,
                                sample_time_s=ts, window_samples=10,
                                excitation_time_constant_s=0.2, false_alarm_probability=alpha,
                                reference=2.0, safety_factor=1.0, warmup_samples=500)
    limit = made.sequential.limit
    crossings = samples = 0
    config = offline.supervisor_config(params, bank)
    config = dataclasses.replace(config, evaluation=dataclasses.replace(
        config.evaluation, sequential=made.sequential.constants(cap=10.0)))
    for seed in (3000, 3001):
        record = quiet(seed, 6.0)
        diagnosis = supervise(config, np.arange(record.measurement.shape[0]) * 1_000_000,
                              record.residuals, record.measurement, record.command)
        over = diagnosis.sequential[500:, bank.usable] > limit[bank.usable]
        crossings += int((over[1:] & ~over[:-1]).sum())
        samples += over[1:].size
    assert crossings <= stats.binom.ppf(0.999, samples, alpha), (crossings, samples)
    print(f'alpha {alpha:g}: {crossings} crossings in {samples} samples '
          f'({crossings / samples:.2e} per sample)')


def test_least_drift_gain_is_the_least():
    rng = np.random.default_rng(4)
    energy = rng.chisquare(2, size=(5000, 1)) / 2 + np.linspace(0, 3, 5000)[:, None]
    excess = np.linspace(0, 4, 5000)[:, None]          # s^2 - 1, growing

    def increments(gain):
        return energy - 2.0 - gain * excess
    gain = least_drift_gain(increments, 30.0, 0)
    assert cusum_peak(increments(gain), 0) <= 30.0 < cusum_peak(increments(gain * 0.999), 0)
    assert least_drift_gain(lambda g: -np.ones((10, 1)), 1.0, 0) == 0.0


def test_cusum_peak_is_lindleys_recursion():
    x = np.random.default_rng(5).normal(-0.1, 1.0, size=(3000, 2))
    s, peak = np.zeros(2), np.zeros(2)
    for k, row in enumerate(x):
        s = np.maximum(0.0, s + row)
        if k >= 100:
            peak = np.maximum(peak, s)
    np.testing.assert_allclose(cusum_peak(x, 100), peak, rtol=1e-12, atol=1e-12)


def test_shipped_files_hold_the_section_and_a_test_on_needs_it(robust, tmp_path):
    params, bank = robust
    for kind in ('paper', 'robust'):
        cal = read_calibration_file(shipped_config_dir() / f'calibration_{kind}.yaml')
        assert cal.sequential is not None and cal.sequential.excited_peak.max() <= 1.0
    document = yaml.safe_load((shipped_config_dir() / 'calibration_robust.yaml').read_text())
    document.pop('sequential')
    path = tmp_path / 'calibration_robust.yaml'
    path.write_text(yaml.safe_dump(document))
    custom = {**params, 'supervisor.calibration_files.robust': str(path)}
    with pytest.raises(ParameterError, match='no constants of the sequential test.*run '
                                             '`calibrate` again') as error:
        offline.supervisor_config(custom, bank)
    assert '\n' not in str(error.value)
    off = offline.supervisor_config({**custom, 'supervisor.sequential_test': False}, bank)
    assert off.evaluation.sequential is None                # off: no section needed
    with pytest.raises(ParameterError, match=r'supervisor.sequential_reference = 3 '
                                             r'\(calibrated with 2\).*run `calibrate` again'):
        offline.supervisor_config({**params, 'supervisor.sequential_reference': 3.0}, bank)


@pytest.mark.parametrize('bank_kind, fault, stiffness', [
    ('robust', Fault('actuator_2', 'additive', start_s=2.0, magnitude=3000.0), 1.0),
    ('robust', Fault('sensor_2', 'drift', start_s=1.5, magnitude=0.005), 1.0),
    ('robust', Fault('sensor_3', 'gain', start_s=2.5, magnitude=0.9), 1.0),
    ('robust', Fault('sensor_1', 'bias', start_s=1.5, magnitude=0.002), 1.05),
    ('paper', Fault('sensor_2', 'stuck', start_s=1.5), 0.95),
    ('paper', Fault('actuator_1', 'additive', start_s=1.5, magnitude=1000.0), 1.0),
])
def test_the_compiled_supervisor_gives_the_same_record_with_the_test_on(bank_kind, fault,
                                                                        stiffness):
    """supervise_fast with the CUSUM in its compiled path: the same decisions at the same
    samples, alarms and S_i as supervise, on records with episodes that open, are held,
    time out and isolate (the held threshold changes S_i after every episode)."""
    params = load_parameters(None, {'uio.bank': bank_kind, **ON})
    bank = offline.design(params)
    config = offline.supervisor_config(params, bank)
    base = load_scenario('elcentro')
    scenario = base.replace(duration_s=6.0, faults=(fault,), model_mismatch=dataclasses.replace(
        base.model_mismatch, stiffness_scale=stiffness))
    run = offline.run(params, bank, scenario)
    args = (config, run.time_ns, run.residuals, run.simulation.measurement,
            run.simulation.command)
    slow, fast = supervise(*args), supervise_fast(*args)
    assert np.array_equal(slow.levels, fast.levels) and slow.changes == fast.changes
    assert np.array_equal(slow.alarms, fast.alarms)
    np.testing.assert_allclose(fast.sequential, slow.sequential, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fast.threshold, slow.threshold, rtol=1e-12)
    assert len(slow.changes) > 2 and (slow.sequential > config.evaluation.sequential.limit).any()


def test_the_campaign_spec_compares_off_with_on():
    from fdi_evaluation.campaign.spec import load_spec
    spec = load_spec('sequential')
    groups = {r['group'] for r in spec.runs}
    assert groups == {f'{g}_{m}' for g in ('strong', 'quiet', 'still', 'fault_free')
                      for m in ('off', 'on')}
    files = {r['group'].rsplit('_', 1)[1]: r['parameters'] for r in spec.runs}
    assert not load_parameters(files['off'])['supervisor.sequential_test']
    assert load_parameters(files['on'])['supervisor.sequential_test']
    assert {r['noise_seed'] for r in spec.runs} == set(range(1, 11))
    assert len(spec.runs) == 2160     # 600 strong, 600 quiet, 840 at rest, 120 fault-free
