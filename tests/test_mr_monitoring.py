"""Monitoring the MR building: the bank on the load cells, the damper-model residuals, the
extended structure matrix and the supervisor's isolation over it (docs/mr_damper.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop as offline
from fdi_supervisor.supervisor import ERROR
from sil_common import mr_damper
from sil_common.parameters import load_parameters
from uio_bank.damper_residual import (
    DamperResidual,
    capacity_N,
    damper_residual_from_parameters,
    run_damper_residual,
)
from uio_bank.extended import ExtendedDesign, ExtendedResiduals, stack_residuals
from uio_bank.runtime import known_input

MR = {'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'}
PARAMS = dict(load_parameters(), **MR)


@pytest.fixture(scope='module')
def design() -> ExtendedDesign:
    return offline.design(PARAMS)


def _scenario(faults=(), seed=3, duration_s=6.0, stiffness=1.0, load_cell_std_N=10.0):
    base = load_scenario('elcentro').replace(duration_s=duration_s)
    noise = dataclasses.replace(base.sensor_noise, seed=seed, load_cell_std_N=load_cell_std_N)
    mismatch = dataclasses.replace(base.model_mismatch, stiffness_scale=stiffness)
    return base.replace(sensor_noise=noise, model_mismatch=mismatch, faults=tuple(faults))


def test_known_input_is_the_command_or_the_load_cells():
    command, force = np.array([1.0, 2.0]), np.array([30.0, 40.0])
    assert known_input('ideal', command, force) is command
    assert known_input('mr', command, force) is force
    with pytest.raises(ValueError, match='ideal or mr'):
        known_input('hydraulic', command, force)


def test_leaky_drift_follows_its_closed_form():
    """A constant velocity c from k = 0: x_0 = Ts c / 2, then each trapezoid step adds
    Ts c, so x_k = Ts c [(1 - lambda^k) / (1 - lambda) + lambda^k / 2]."""
    d = damper_residual_from_parameters(PARAMS).replace(drift_time_constant_s=0.3)
    residual = DamperResidual(d)
    c, ts, lam = 0.02, d.sample_time_s, d.drift_pole
    for k in range(400):
        residual.step(np.full(3, c), np.zeros(3), np.zeros(3))
        expected = ts * c * ((1 - lam ** k) / (1 - lam) + lam ** k / 2)
        np.testing.assert_allclose(residual.drift_m, expected, rtol=1e-12)


def test_damper_residual_fed_the_true_motion_is_the_load_cell_noise():
    """The residual's damper model is the plant's: fed the plant's true drift and velocity
    (a second path: the plant's states through sil_common.mr_damper, written out here) the
    residual is the load-cell noise exactly; fed the measured velocities and the leaky
    drift it stays within 0.6 % of the damper's capacity (measured: 0.4 %)."""
    scenario = _scenario(duration_s=4.0, load_cell_std_N=0.0)
    sim = offline.simulate(PARAMS, scenario)
    d = damper_residual_from_parameters(PARAMS)
    x, v = sim.state[:, :3], sim.state[:, 3:]
    state = mr_damper.rest_state(3)
    predicted = []
    for k in range(len(x)):
        if k:
            state = mr_damper.advance(d.parameters, state, x[k - 1], x[k], v[k - 1], v[k],
                                      np.clip(sim.command[k - 1], 0, 2.25), d.sample_time_s,
                                      d.substeps)
        predicted.append(-mr_damper.damper_force(d.parameters, state, x[k], v[k]))
    np.testing.assert_allclose(np.array(predicted), sim.measured_force, rtol=0, atol=1e-6)
    r = run_damper_residual(d, sim.measurement, sim.measured_force, sim.command)
    peak = np.abs(sim.measured_force).max(axis=0)
    assert np.all(peak > 3e3)                                     # the dampers work
    capacity = capacity_N(d, d.parameters.voltage_max_V)
    assert 12e3 < capacity < 13e3                                 # docs/mr_damper.md: 12.6 kN
    assert np.all(np.abs(r[500:]).max(axis=0) < 0.006 * capacity)


def test_extended_residuals_step_equals_the_record_path(design):
    sim = offline.simulate(PARAMS, _scenario(duration_s=1.0))
    batch = offline.residuals_of(design, sim)
    stepper = ExtendedResiduals(design)
    for k in range(len(sim.time_s)):
        r = stepper.step(sim.measurement[k], sim.measured_force[k], sim.command[k])
        np.testing.assert_allclose(r, batch[k], rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match='length'):
        stepper.step(np.zeros(2), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match='non-finite'):
        stepper.step(np.zeros(3), np.array([0.0, np.nan, 0.0]), np.zeros(3))


def test_stack_residuals_puts_each_damper_in_a_row_of_its_own():
    out = stack_residuals(np.ones((5, 8, 3)), np.arange(15.0).reshape(5, 3))
    assert out.shape == (5, 11, 3)
    np.testing.assert_array_equal(out[:, 8:, 0], np.arange(15.0).reshape(5, 3))
    assert not out[:, 8:, 1:].any()


def test_extended_structure_follows_from_the_design(design):
    bank = design.bank
    names, s = design.fault_names, design.structure
    n, m = bank.n_observers, design.n_dampers
    col = {name: j for j, name in enumerate(names)}
    for i in range(1, m + 1):
        # a load-cell error enters the bank as a damper force: the ideal bank's column
        np.testing.assert_array_equal(s[:n, col[f'load_cell_{i}']],
                                      bank.structure[:, bank.fault_names.index(f'actuator_{i}')])
        # a damper fault read by its load cell cancels in every observer
        assert not s[:n, col[f'actuator_{i}']].any()
        top = design.gain[:n, col[f'load_cell_{i}']].max()
        assert design.gain[:n, col[f'actuator_{i}']].max() < 1e-6 * top
        # damper rows: its own damper and load cell, its story's sensor (G = I, C_v = I)
        expected = np.zeros(m, bool)
        expected[i - 1] = True
        for kind in ('actuator', 'load_cell', 'sensor'):
            np.testing.assert_array_equal(s[n:, col[f'{kind}_{i}']], expected)
    for j in range(1, bank.n_outputs + 1):
        np.testing.assert_array_equal(s[:n, col[f'sensor_{j}']],
                                      bank.structure[:, bank.fault_names.index(f'sensor_{j}')])
    assert not s[n:, col['ground_motion']].any()
    # every component's signature on the usable rows differs from every other's
    usable = design.usable
    assert not usable[:n][bank.structure[:, bank.fault_names.index('ground_motion')]].any()
    columns = [tuple(s[usable, j]) for j, name in enumerate(names) if name != 'ground_motion']
    assert len(set(columns)) == len(columns)


@pytest.mark.parametrize('fault', [
    Fault('actuator_2', 'driver_failure', 2.0),
    Fault('actuator_2', 'mr_degradation', 2.0, 0.5),
    Fault('load_cell_2', 'bias', 2.0, 600.0),
])
def test_faults_move_the_residuals_the_structure_names(design, fault):
    """Same noise and ground motion, with and without the fault: the difference of the
    residuals is the fault's effect. It exceeds 5 x the noise RMS on every row the
    extended structure marks sensitive; on the bank rows it marks insensitive it is
    rounding (the bank on the load cells is exact for any force, whatever the damper or
    the controller did), on the other damper rows within the noise."""
    healthy = offline.run(PARAMS, design, _scenario())
    faulty = offline.run(PARAMS, design, _scenario([fault]))
    after = healthy.simulation.time_s >= 2.0
    effect = np.abs(faulty.residuals[after] - healthy.residuals[after]).max(axis=(0, 2))
    noise = design.noise_rms
    column = design.structure[:, design.fault_names.index(fault.component)]
    bank_rows = (np.arange(design.n_observers) < design.n_bank) & design.usable
    damper_rows = np.arange(design.n_observers) >= design.n_bank
    assert np.all(effect[column] > 5 * noise[column]), effect / noise
    assert np.all(effect[bank_rows & ~column] < 1e-3 * noise[bank_rows & ~column]), effect
    assert np.all(effect[damper_rows & ~column] < 5 * noise[damper_rows & ~column]), effect


@pytest.mark.parametrize('fault,expected', [
    (None, None),
    (Fault('actuator_1', 'driver_failure', 3.0), 'actuator_1'),
    (Fault('actuator_3', 'stuck_voltage', 3.0, 2.25), 'actuator_3'),
    (Fault('load_cell_2', 'bias', 3.0, 630.0), 'load_cell_2'),
])
def test_supervisor_isolates_over_the_extended_structure(design, fault, expected):
    """The shipped MR calibration: fault-free El Centro names nothing; a damper fault and a
    load-cell fault in the strong motion are isolated to the component (hence the kind)
    within 1 s, and nothing else is named."""
    faults = [] if fault is None else [fault]
    run = offline.run(PARAMS, design, _scenario(faults, seed=11, duration_s=5.0))
    diagnosis = offline.diagnose(PARAMS, design, run)
    named = {name for name in offline.supervisor_config(PARAMS, design).components
             if diagnosis.first_time_s(name, ERROR) is not None}
    assert named == (set() if expected is None else {expected})
    if expected is not None:
        assert diagnosis.first_time_s(expected, ERROR) - fault.start_s <= 1.0


def test_design_report_shows_the_extended_structure_with_mr_dampers_only():
    from fdi_evaluation.design_report import design_report
    mr = design_report(PARAMS, sweep=False)
    assert '## Extended structure, MR building (robust bank' in mr
    assert '- actuator_2: damper model 2\n' in mr
    # observer 8 sees the ground motion: not usable in the MR design (uio_bank.extended)
    assert '- load_cell_1: observer 2, observer 3, observer 4, observer 5, observer 6, ' \
           'observer 7, damper model 1\n' in mr
    assert 'Every signature differs from every other' in mr
    assert 'Extended structure' not in design_report(load_parameters(), sweep=False)
