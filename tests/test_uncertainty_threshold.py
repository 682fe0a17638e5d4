"""Thresholds matched to the model uncertainty (issue 12, point 2; fdi_supervisor.uncertainty).

The predicted uncertainty response is checked against an independent computation: the
residuals of two noise-free closed-loop runs (plant stiffness or damping scaled, and the
nominal plant) differ, sample by sample, by delta times the response the module filters
from the scaled run's measurement. The exact dA/ds against a central difference of the
discretisation; the per-sample threshold part against the record computed with the
evaluation module's own energy and window (a second code path); the supervisor's
threshold with the switch on against the calibrated one plus that part; the default is
tracking on and the switch off leaves the configuration untouched; the record functions of
the compiled chain against the per-sample evaluator; bad parameters give one-line errors.
"""

import dataclasses

import numpy as np
import pytest
from scipy.signal import lfilter

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop, fast_chain
from fdi_supervisor.evaluation import threshold, whitened_energy
from fdi_supervisor.supervisor import Supervisor
from fdi_supervisor.uncertainty import (
    UncertaintyEvaluator,
    scale_directions,
    stacked_output,
    tracked_estimates,
    uncertainty_part,
    uncertainty_response,
    uncertainty_response_system,
)
from sil_common.model import discretise, load_model
from sil_common.parameters import ParameterError, load_parameters

# the threshold alone (tracking off), and the calibrated thresholds without it
ON = {'supervisor.uncertainty_threshold': True,
      'supervisor.uncertainty_tracking_time_constant_s': 0.0,
      'supervisor.uncertainty_stiffness_bound': 0.06, 'supervisor.uncertainty_damping_bound': 0.0}
OFF = {'supervisor.uncertainty_threshold': False}


@pytest.fixture(scope='module')
def setting():
    params = load_parameters(overrides={'uio.bank': 'robust'})
    bank = closed_loop.design(params)
    building, _ = load_model(params)
    return params, bank, building, fast_chain.FastChain(params, bank)


def scenario(stiffness_scale=1.0, damping_scale=1.0, noise_std=0.0, duration_s=4.0):
    base = load_scenario('elcentro')
    return dataclasses.replace(
        base, duration_s=duration_s,
        sensor_noise=dataclasses.replace(base.sensor_noise, std_m_s=noise_std, seed=5),
        model_mismatch=dataclasses.replace(base.model_mismatch, stiffness_scale=stiffness_scale,
                                           damping_scale=damping_scale))


def test_scale_directions_are_the_derivative_of_the_discretisation(setting):
    _, bank, building, _ = setting
    Ts = bank.model.sample_time
    h = 1e-4
    directions = scale_directions(building, Ts)
    for name, scales in (('stiffness', lambda s: (s, 1.0)), ('damping', lambda s: (1.0, s))):
        plus = discretise(building.scaled(*scales(1 + h)), Ts).A
        minus = discretise(building.scaled(*scales(1 - h)), Ts).A
        central = (plus - minus) / (2 * h)
        np.testing.assert_allclose(directions[name], central, rtol=0,
                                   atol=1e-7 * np.abs(central).max())
        assert np.abs(directions[name]).max() > 0


@pytest.mark.parametrize(('parameter', 'scales', 'delta'),
                         [('stiffness', (1.05, 1.0), 0.05), ('stiffness', (0.7, 1.0), -0.3),
                          ('damping', (1.0, 1.2), 0.2)])
def test_response_is_the_closed_loop_residual_difference(setting, parameter, scales, delta):
    _, bank, building, chain = setting
    scaled = chain.simulate(scenario(*scales))
    nominal = chain.simulate(scenario())
    difference = (chain.residuals(scaled.measurement, scaled.command)
                  - chain.residuals(nominal.measurement, nominal.command))   # (N, n_obs, p)
    system = uncertainty_response_system(bank, building, drift_time_constant_s=10.0)
    predicted = delta * uncertainty_response(system, scaled.measurement)[
        :, system.parameters.index(parameter)]
    assert np.abs(difference).max() > 1e-4          # the mismatch is far above rounding
    for i in range(bank.n_observers):
        error = difference[:, i] - predicted[:, i]
        # measured: 0.4-0.8 % of the peak for the ground-decoupled observers whatever delta
        # (the drift read from the velocities: its leak and the trapezoid), 1.5 % for the
        # plain observer 8 (it also sees the ground through B_d, whose small change with
        # K is not modelled)
        assert np.abs(error).max() < 0.02 * np.abs(difference[:, i]).max(), (parameter, i + 1)
        rms = np.sqrt(np.mean(error ** 2) / np.mean(difference[:, i] ** 2))
        assert rms < 0.02, (parameter, i + 1, rms)


def test_per_sample_part_equals_the_record_computation(setting):
    params, bank, _, chain = setting
    config = closed_loop.supervisor_config(load_parameters(overrides=ON), bank)
    u = config.uncertainty
    simulation = chain.simulate(scenario(1.05, noise_std=1e-4, duration_s=2.0))
    evaluator = UncertaintyEvaluator(u)
    part = np.array([evaluator.step(y) for y in simulation.measurement])
    # second path: record response, evaluation.py's whitened energy, an FIR window
    response = uncertainty_response(u.system, simulation.measurement)
    constants = dataclasses.replace(config.evaluation, usable=config.evaluation.usable
                                    & u.applies)
    expected = np.zeros_like(part)
    for j, bound in enumerate(u.bounds):
        energy = whitened_energy(constants, response[:, j])
        windowed = lfilter(np.ones(u.window_samples), 1, energy, axis=0) / u.window_samples
        expected += bound * np.sqrt(windowed)
    np.testing.assert_allclose(part, expected, rtol=1e-9, atol=1e-12)
    assert (part[:, u.applies].max(axis=0) > 1).all()    # strong motion: well above theta
    assert not part[:, ~u.applies].any()                 # observer 8 keeps its calibration


def test_supervisor_threshold_with_the_switch_on(setting):
    params, bank, _, chain = setting
    off = closed_loop.supervisor_config(load_parameters(overrides=OFF), bank)
    on = closed_loop.supervisor_config(load_parameters(overrides=ON | {'uio.bank': 'robust'}),
                                       bank)
    assert off.uncertainty is None and on.uncertainty is not None
    applies = on.uncertainty.applies
    assert applies.tolist() == (~bank.structure[:, bank.fault_names.index('ground_motion')]
                                ).tolist()
    # a, b: x uncertainty_excitation_scale (0) where the part applies, kept elsewhere
    np.testing.assert_array_equal(on.evaluation.output_gain,
                                  np.where(applies, 0.0, off.evaluation.output_gain))
    simulation = chain.simulate(scenario(0.95, noise_std=1e-4, duration_s=1.5))
    residuals = chain.residuals(simulation.measurement, simulation.command)
    supervisor, evaluator = Supervisor(on), UncertaintyEvaluator(on.uncertainty)
    ey = eu = 0.0
    for k, (r, y, u) in enumerate(zip(residuals, simulation.measurement, simulation.command,
                                            strict=True)):
        diagnosis = supervisor.step(k * 1_000_000, r, y, u)
        part = evaluator.step(y)
        if supervisor.isolator.episode_open:
            break              # held excitation from here on: the plain formula stops
        expected = threshold(on.evaluation, ey, eu) + part
        np.testing.assert_array_equal(diagnosis.threshold, expected)
        ey, eu = supervisor._previous_excitation
    assert k > 1000


def test_default_tracking_and_bad_parameters(setting):
    params, bank, _, _ = setting
    default = closed_loop.supervisor_config(params, bank).uncertainty
    assert params['supervisor.uncertainty_threshold'] is True
    assert default.tracking_pole == pytest.approx(np.exp(-1e-3 / 2.0))     # tau_t = 2 s
    assert default.tracking_prior == pytest.approx(1 / 0.05 ** 2)
    assert closed_loop.supervisor_config(load_parameters(overrides=OFF), bank
                                         ).uncertainty is None
    for overrides, text in (
            (ON | {'supervisor.uncertainty_tracking_prior_std': 0.0}, 'must be > 0'),
            (ON | {'supervisor.uncertainty_tracking_level_m_s': -1.0}, 'must be >= 0'),
            ({'supervisor.uncertainty_threshold': 'yes'}, 'expected true or false'),
            (ON | {'supervisor.uncertainty_stiffness_bound': -0.1}, 'must be >= 0'),
            (ON | {'supervisor.uncertainty_drift_time_constant_s': 0.0}, 'must be > 0'),
            (ON | {'supervisor.uncertainty_damping_bound': 'x'}, 'expected a number')):
        with pytest.raises(ParameterError, match=text) as error:
            closed_loop.supervisor_config(load_parameters(overrides=overrides), bank)
        assert '\n' not in str(error.value)


TRACKING = ON | {'supervisor.uncertainty_tracking_time_constant_s': 2.0,
                 'supervisor.uncertainty_stiffness_bound': 0.02,
                 'supervisor.uncertainty_damping_bound': 0.02}     # the default's values


def tracked(chain, bank, run_scenario):
    """(supervisor, estimates (N, 2), summary levels (N,)) of a run with tracking on."""
    config = closed_loop.supervisor_config(load_parameters(overrides=TRACKING), bank)
    simulation = chain.simulate(run_scenario)
    residuals = chain.residuals(simulation.measurement, simulation.command)
    supervisor = Supervisor(config)
    estimates, levels, episode = [], [], []
    for k, (r, y, u) in enumerate(zip(residuals, simulation.measurement, simulation.command,
                                      strict=True)):
        diagnosis = supervisor.step(k * 1_000_000, r, y, u)
        estimates.append(supervisor.uncertainty.estimate.copy())
        levels.append(diagnosis.status('fdi').level)
        episode.append(supervisor.isolator.episode_open
                       or supervisor.isolator.latched_fault is not None)
    return np.array(estimates), np.array(levels), np.array(episode)


def test_tracking_finds_the_plant_scales(setting):
    _, bank, _, chain = setting
    estimates, levels, _ = tracked(chain, bank, scenario(1.2, 0.75, noise_std=1e-4,
                                                         duration_s=3.0))
    # the simulated plant has K x 1.2 and C x 0.75: delta = (0.2, -0.25); measured over
    # the last second: stiffness within 1e-3, damping within 0.017
    error = np.abs(estimates[-1000:] - [0.2, -0.25]).max(axis=0)
    assert error[0] < 0.003 and error[1] < 0.025, error
    assert set(levels[500:].tolist()) == {0}        # tracked: no alarm, bound 0.02 only


def test_tracking_is_frozen_during_an_alarm_episode(setting):
    _, bank, _, chain = setting
    faulty = dataclasses.replace(scenario(1.1, noise_std=1e-4, duration_s=3.0), faults=(
        dataclasses.replace(load_scenario('elcentro_actuator_fault').faults[0], start_s=2.0),))
    estimates, levels, frozen = tracked(chain, bank, faulty)
    start = int(np.argmax(frozen))
    assert 2000 <= start < 2050 and frozen[start:].all()     # isolated and latched
    assert np.abs(estimates[start - 1] - [0.1, 0.0]).max() < 0.01
    # learning stops with the sample of the first alarm: delta_hat constant from there
    assert (estimates[start:] == estimates[start - 1]).all()
    assert (levels[start:] != 0).all()


def test_record_functions_equal_the_per_sample_evaluator(setting):
    """uncertainty_part and tracked_estimates (whole records, the compiled chain's) against
    UncertaintyEvaluator's correct/step/learn sample by sample, with the learning stopped
    for a stretch and resumed (as an alarm episode that ends does)."""
    _, bank, _, chain = setting
    config = closed_loop.supervisor_config(load_parameters(overrides=TRACKING), bank)
    u = config.uncertainty
    simulation = chain.simulate(scenario(1.15, 0.8, noise_std=1e-4, duration_s=2.5))
    residuals = chain.residuals(simulation.measurement, simulation.command)
    learning = np.ones(len(residuals), dtype=bool)
    learning[900:1600] = False
    evaluator = UncertaintyEvaluator(u)
    parts, estimates, corrected = [], [], []
    for r, y, learns in zip(residuals, simulation.measurement, learning, strict=True):
        corrected.append(evaluator.correct(r))
        parts.append(evaluator.step(y))
        if learns:
            evaluator.learn()
        estimates.append(evaluator.estimate.copy())
    # the stacked output's response over the record, by the system's own recursion
    readout, state, output = stacked_output(u), np.zeros(u.system.order), []
    for y in simulation.measurement:
        output.append(readout @ state)
        state = u.system.A @ state + u.system.B @ y
    output = np.array(output)
    np.testing.assert_allclose(uncertainty_part(u, output), parts, rtol=1e-9, atol=1e-12)
    record = tracked_estimates(u, output, residuals, learning)
    np.testing.assert_allclose(record, estimates, rtol=1e-7, atol=1e-9)
    assert (record[899] == record[900:1600]).all() and not (record[1600] == record[899]).all()
    assert np.abs(record[-1] - [0.15, -0.2]).max() < 0.05       # it learnt the plant
