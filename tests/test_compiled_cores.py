"""The compiled twins of the LQR controller (lqr_controller.compiled) and of the bank's step
(uio_bank.compiled) against the Python cores, sample by sample, and the switch
(``compiled_cores``) reaching them from the parameters, offline as in the nodes. The
supervisor's twins: tests/test_compiled_supervisor.py; the graph: tests/test_compiled_graph.py.
"""

import numpy as np
import pytest
from fast_chain_support import assert_close

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from lqr_controller.command_law import CommandLaw
from lqr_controller.lqr import LqrController
from sil_common.model import load_model
from sil_common.parameters import ParameterError, load_parameters
from uio_bank.extended import ExtendedResiduals
from uio_bank.runtime import ResidualBank, residual_bank

controller_twins = pytest.importorskip('lqr_controller.compiled')
bank_twins = pytest.importorskip('uio_bank.compiled')


@pytest.fixture(scope='module')
def params():
    return load_parameters()


def elcentro(duration_s=4.0, fault=None):
    return load_scenario('elcentro').replace(duration_s=duration_s,
                                             faults=(fault,) if fault else ())


@pytest.mark.parametrize('overrides', [
    {},                                          # the paper's LQR, unlimited forces
    {'controller.force_limit_N': 5.0},           # clipped to the force limit (peaks ~17 N)
    {'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'}])   # applied forces
def test_the_closed_loop_with_the_controller_twin_agrees_to_rounding(params, overrides):
    """closed_loop.simulate with ``compiled_cores`` (the compiled LQR estimator) against the
    Python controller: every plant stream to rounding, over a damper fault."""
    base = dict(params, **overrides)
    fault = Fault('actuator_2', 'additive', start_s=2.0, magnitude=2.0e4)
    if overrides.get('building.actuator') == 'mr':
        fault = Fault('actuator_2', 'driver_failure', start_s=2.0)
    scenario = elcentro(fault=fault)
    expected = closed_loop.simulate(base, scenario)
    value = closed_loop.simulate(dict(base, compiled_cores=True), scenario)
    for name in ('measurement', 'command', 'applied_force', 'state'):
        assert_close(getattr(value, name), getattr(expected, name), name)
    if 'controller.force_limit_N' in overrides:     # the limit was reached: clipping ran
        assert np.abs(expected.command).max() == overrides['controller.force_limit_N']
    assert not np.array_equal(value.command, np.zeros_like(value.command))


def test_the_controller_twin_refuses_wrong_sizes_and_keeps_nan(params):
    _, model = load_model(params)
    twin = LqrController.from_parameters(dict(params, compiled_cores=True), model)
    python = LqrController.from_parameters(params, model)
    assert isinstance(twin, controller_twins.CompiledLqrController)
    assert type(python) is LqrController
    for measurement, force in ((np.zeros(2), None), (np.zeros(4), None),
                               (np.zeros(3), np.zeros(2))):
        with pytest.raises(ValueError):
            python.step(measurement, force)
        with pytest.raises(ValueError, match='step needs y of length 3'):
            twin.step(measurement, force)
    expected = python.step(np.array([np.nan, 0.0, 0.0]))
    value = twin.step(np.array([np.nan, 0.0, 0.0]))
    assert np.isnan(expected).all() and np.isnan(value).all()


def test_the_bank_twin_agrees_to_rounding_over_gaps_resets_and_bad_input(params):
    """step_flat and step of the compiled bank against ResidualBank: a bridged gap, a reset,
    a non-finite and a wrong-size input refused without changing the state."""
    design = closed_loop.design(params)
    sim = closed_loop.simulate(params, elcentro(3.0))
    python, twin = ResidualBank(design), residual_bank(design, compiled=True)
    assert isinstance(twin, bank_twins.CompiledResidualBank)
    values, expected = [], []
    for k in range(len(sim.measurement)):
        y, u = sim.measurement[k], sim.command[k]
        if k == 1000:
            for bank in (python, twin):
                bank.bridge((sim.measurement[k - 8], sim.command[k - 8]), (y, u), 7)
        if k == 2000:
            python.reset()
            twin.reset()
        if k == 1500:
            for bank in (python, twin):
                with pytest.raises(ValueError, match='non-finite'):
                    bank.step_flat(np.array([np.nan, 0.0, 0.0]), u)
                with pytest.raises(ValueError, match='step needs y of length 3'):
                    bank.step_flat(y[:2], u)
        if k % 2:
            values.append(twin.step_flat(y, u))
            expected.append(python.step_flat(y, u))
        else:
            values.append(np.concatenate(twin.step(y, u)))
            expected.append(np.concatenate(python.step(y, u)))
    assert_close(np.array(values), np.array(expected), 'residuals')
    # each observer on its own scale (their sizes differ by orders of magnitude)
    for o in range(design.n_observers):
        rows = slice(3 * o, 3 * o + 3)
        assert_close(np.array(values)[:, rows], np.array(expected)[:, rows], f'observer {o + 1}')


def test_the_switch_reaches_the_mr_monitor_and_the_eight_node_form(params):
    mr = dict(params, **{'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'})
    extended = ExtendedResiduals(closed_loop.design(mr), compiled=True)
    assert isinstance(extended.bank, bank_twins.CompiledResidualBank)
    assert type(ExtendedResiduals(closed_loop.design(mr)).bank) is ResidualBank
    one = residual_bank(closed_loop.design(params), (3,), compiled=True)
    assert one.observers == (3,) and one.order < residual_bank(
        closed_loop.design(params), compiled=True).order
    _, model = load_model(mr)
    law = CommandLaw.from_parameters(dict(mr, compiled_cores=True), model)
    assert isinstance(law.clipped.lqr, controller_twins.CompiledLqrController)


@pytest.mark.parametrize('value', ['true', 0])
def test_a_non_boolean_switch_is_a_one_line_error(params, value):
    _, model = load_model(params)
    with pytest.raises(ParameterError, match=f'^parameter compiled_cores: expected true or '
                                             f'false, got {value!r}$'):
        LqrController.from_parameters(dict(params, compiled_cores=value), model)


@pytest.mark.parametrize('exponent', [None, 1.5])      # the published n = 2; a general n
def test_the_damper_model_twin_agrees_to_rounding(params, exponent):
    """sil_common.compiled's advance and damper_force against sil_common.mr_damper's over
    random states, motions and voltages of the shipped dampers: healthy, degraded field
    (per damper and one scalar), a NaN kept as NaN."""
    import dataclasses

    from sil_common import compiled as damper_twins
    from sil_common import mr_damper
    p = mr_damper.DamperSettings.from_parameters(params).parameters   # with its preload x0
    assert p.x0 != 0
    if exponent is not None:
        p = dataclasses.replace(p, n=exponent)
    rng = np.random.default_rng(7)
    pairs = []
    for trial in range(400):
        state = mr_damper.MrDamperState(rng.uniform(-1, 1, 3) * p.z_max_m,
                                        rng.normal(0, 0.01, 3), rng.uniform(0, 2.25, 3))
        x0, x1 = rng.normal(0, 0.01, 3), rng.normal(0, 0.01, 3)
        v0, v1 = rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3)
        voltage = rng.uniform(0, 2.25, 3)
        scale = (1.0, np.array([1.0, 0.5, 0.0]))[trial % 2]
        for name in ('advance', 'damper_force'):
            arguments = ((p, state, x0, x1, v0, v1, voltage, 1e-3, 2, scale)
                         if name == 'advance' else (p, state, x1, v1, scale))
            value = getattr(damper_twins, name)(*arguments)
            expected = getattr(mr_damper, name)(*arguments)
            if name == 'advance':
                value, expected = (np.concatenate([s.z_m, s.y_m, s.u_V])
                                   for s in (value, expected))
            pairs.append((value, expected))
    value, expected = (np.array(part) for part in zip(*pairs[0::2], strict=True))
    assert_close(value, expected, 'advanced state')
    value, expected = (np.array(part) for part in zip(*pairs[1::2], strict=True))
    assert_close(value, expected, 'damper force')
    nan_state = mr_damper.MrDamperState(np.array([np.nan, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    for module in (damper_twins, mr_damper):
        advanced = module.advance(p, nan_state, np.zeros(3), np.zeros(3), np.zeros(3),
                                  np.zeros(3), np.zeros(3), 1e-3, 2)
        assert np.isnan(advanced.z_m[0]) and np.isfinite(advanced.z_m[1:]).all()


def test_the_mr_monitor_with_its_twins_agrees_to_rounding(params):
    """ExtendedResiduals (the MR monitor: bank on the load cells, damper-model residuals)
    with the compiled twins against the Python one over an MR closed loop with a fault."""
    mr = dict(params, **{'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'})
    design = closed_loop.design(mr)
    sim = closed_loop.simulate(mr, elcentro(3.0, Fault('actuator_2', 'driver_failure',
                                                       start_s=1.5)))
    python, twin = ExtendedResiduals(design), ExtendedResiduals(design, compiled=True)
    values, expected = [], []
    for k in range(len(sim.measurement)):
        inputs = sim.measurement[k], sim.measured_force[k], sim.command[k]
        values.append(twin.step(*inputs))
        expected.append(python.step(*inputs))
    values, expected = np.array(values), np.array(expected)
    for row in range(values.shape[1]):      # each residual on its own scale (m/s and N)
        assert_close(values[:, row], expected[:, row], f'residual row {row + 1}')
    assert np.abs(expected[:, -3:, 0]).max() > 1.0     # the damper rows moved (N)
