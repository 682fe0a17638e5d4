"""Clipped-optimal control (lqr_controller.clipped_optimal) and the controller kinds of the
offline closed loop (fdi_evaluation.closed_loop.simulate)."""

from __future__ import annotations

import numpy as np
import pytest

from building_sim.scenario import load_scenario
from fdi_evaluation.closed_loop import simulate
from lqr_controller.clipped_optimal import (
    ClippedOptimalController,
    clipped_optimal_design,
    clipped_optimal_voltage,
)
from lqr_controller.lqr import LqrController, LqrDesign
from sil_common.model import load_model
from sil_common.mr_damper import DamperSettings
from sil_common.parameters import ParameterError, load_parameters

PARAMS = load_parameters()
MR = {**PARAMS, 'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'}
V_MAX = 2.25


def test_the_law_is_full_voltage_only_while_the_force_should_grow():
    desired = np.array([5.0, 1.0, -5.0, -1.0, 5.0, -5.0, 3.0, 0.0])
    measured = np.array([2.0, 2.0, -2.0, -2.0, -2.0, 2.0, 0.0, 2.0])
    #                    grow  too big  grow  too big  wrong sign     f = 0  f_c = 0
    np.testing.assert_array_equal(clipped_optimal_voltage(desired, measured, V_MAX),
                                  [V_MAX, 0, V_MAX, 0, 0, 0, 0, 0])


def test_the_design_is_the_lqr_with_the_clipped_optimal_weights():
    _, model = load_model(PARAMS)
    design = clipped_optimal_design(PARAMS, model)
    weights = {'controller.state_weight': PARAMS['controller.clipped_optimal.state_weight'],
               'controller.input_weight': PARAMS['controller.clipped_optimal.input_weight']}
    reference = LqrDesign.from_parameters({**PARAMS, **weights}, model)
    np.testing.assert_array_equal(design.K, reference.K)
    np.testing.assert_array_equal(design.L, LqrDesign.from_parameters(PARAMS, model).L)
    with pytest.raises(ParameterError, match='clipped_optimal.state_weight'):
        clipped_optimal_design({**PARAMS, 'controller.clipped_optimal.state_weight': -1.0},
                               model)


def test_the_estimator_predicts_with_the_measured_forces():
    """Kalman recursion written out: x+ = A x_hat + B f_measured, not B f_c."""
    _, model = load_model(PARAMS)
    controller = ClippedOptimalController.from_parameters(PARAMS, model, V_MAX)
    design = controller.lqr.design
    rng = np.random.default_rng(1)
    predicted = np.zeros(model.n_states)
    for _ in range(200):
        y, f = 0.05 * rng.standard_normal(3), 3e3 * rng.standard_normal(3)
        voltage = controller.step(y, f)
        estimate = predicted + design.L @ (y - model.C @ predicted)
        desired = -design.K @ estimate
        np.testing.assert_allclose(controller.desired_force, desired, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(voltage, np.where((desired - f) * f > 0, V_MAX, 0.0))
        predicted = model.A @ estimate + model.B @ f


@pytest.fixture(scope='module')
def elcentro_runs():
    scenario = load_scenario('elcentro').replace(duration_s=8.0)
    return {kind: simulate({**MR, 'controller.kind': kind}, scenario)
            for kind in ('clipped_optimal', 'passive_off', 'passive_on')} | {
        'uncontrolled': simulate(PARAMS, scenario, lambda y: np.zeros(3))}


def test_closed_loop_commands_follow_the_law_on_the_measured_forces(elcentro_runs):
    """Second code path: the record's voltages from an LQR stepped on the record."""
    record = elcentro_runs['clipped_optimal']
    _, model = load_model(MR)
    lqr = LqrController(clipped_optimal_design(MR, model), model)
    for k in range(record.time_s.size):
        desired = lqr.step(record.measurement[k], applied_force=record.measured_force[k])
        np.testing.assert_array_equal(record.command[k], clipped_optimal_voltage(
            desired, record.measured_force[k], V_MAX))
    on = record.command > 0
    assert 0.01 < on.mean() < 0.99          # it switches: neither passive case


def test_passive_kinds_hold_their_voltage(elcentro_runs):
    assert np.all(elcentro_runs['passive_off'].command == 0.0)
    assert np.all(elcentro_runs['passive_on'].command == V_MAX)
    assert V_MAX == DamperSettings.from_parameters(MR).parameters.voltage_max_V


def test_clipped_optimal_reduces_every_story_s_peak_drift(elcentro_runs):
    """Behaviour of the shipped weights: at least 30 % below uncontrolled on every story,
    between passive-off and passive-on (a semi-active damper only resists)."""
    peak = {kind: np.abs(run.state[:, :3]).max(axis=0) for kind, run in elcentro_runs.items()}
    np.testing.assert_array_less(peak['clipped_optimal'], 0.7 * peak['uncontrolled'])
    np.testing.assert_array_less(peak['clipped_optimal'], peak['passive_off'])
    force = {kind: np.abs(run.applied_force).max() for kind, run in elcentro_runs.items()}
    assert force['clipped_optimal'] < force['passive_on']


@pytest.mark.parametrize('actuator, kind', [('ideal', 'clipped_optimal'), ('ideal', 'passive_on'),
                                            ('mr', 'lqr')])
def test_a_controller_for_the_other_actuator_is_a_one_line_error(actuator, kind):
    params = {**PARAMS, 'building.actuator': actuator, 'controller.kind': kind}
    with pytest.raises(ParameterError, match=f'controller.kind {kind} needs building.actuator'):
        simulate(params, load_scenario('fault_free').replace(duration_s=0.01))
    with pytest.raises(ParameterError, match='is not one of'):
        simulate({**params, 'controller.kind': 'pid'}, load_scenario('fault_free'))
