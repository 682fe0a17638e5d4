"""Ground motions, scenario files and fault injection."""

import numpy as np
import pytest

from building_sim.faults import Fault
from building_sim.ground_motion import GroundMotion, elcentro_record
from building_sim.scenario import (
    Scenario,
    ScenarioError,
    SensorNoise,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)
from fdi_evaluation.closed_loop import simulate
from sil_common.parameters import load_parameters

TS = 1e-3


def test_shipped_scenarios_load():
    names = shipped_scenarios()
    for required in ('fault_free', 'paper_sensor_fault', 'paper_actuator_fault',
                     'paper_sinusoid', 'elcentro'):
        assert required in names
    for name in names:
        assert load_scenario(name).duration_s > 0
    s1 = load_scenario('paper_sensor_fault')
    assert s1.faults == (Fault('sensor_1', 'bias', 13.33, 4.0),)
    s2 = load_scenario('paper_actuator_fault')
    assert s2.faults == (Fault('actuator_2', 'additive', 13.33, 5e5),)


def test_sinusoid_is_10_mm_displacement_at_2_hz():
    motion = load_scenario('paper_sinusoid').ground_motion
    t = np.arange(0, 2, TS)
    accel = motion.acceleration(t)
    # integrate twice (trapezoid) and compare with x_g = A sin(w t) from its start values
    omega = 2 * np.pi * 2.0
    np.testing.assert_allclose(np.max(np.abs(accel)), 0.010 * omega**2, rtol=1e-4)
    velocity = np.concatenate([[0.010 * omega], 0.010 * omega
                               + np.cumsum((accel[1:] + accel[:-1]) / 2) * TS])
    displacement = np.concatenate([[0.0], np.cumsum((velocity[1:] + velocity[:-1]) / 2) * TS])
    np.testing.assert_allclose(displacement, 0.010 * np.sin(omega * t), atol=1e-5)


def test_elcentro_scaled_to_peak_and_interpolated():
    record_t, record_a = elcentro_record()
    assert record_t.size == 4000 and abs(np.max(np.abs(record_a)) - 3.0683) < 1e-3
    motion = GroundMotion(kind='elcentro', peak_m_s2=1.0)
    t = np.arange(0, 40, TS)
    accel = motion.acceleration(t)
    assert np.max(np.abs(accel)) == pytest.approx(1.0, rel=1e-12)
    scale = 1.0 / np.max(np.abs(record_a))
    np.testing.assert_allclose(accel[::10], scale * record_a, rtol=0, atol=1e-9)
    assert GroundMotion(kind='elcentro', peak_m_s2=2.5).acceleration(t).max() > 2.0


@pytest.mark.parametrize('text, line, fragment', [
    ('duration_s: 5\ncolour: red\n', 2, "unknown key 'colour'"),
    ('duration_s: 5\nfaults:\n  - {component: sensor_9, kind: bias, start_s: 1}\n', 3,
     "unknown 'sensor_9'"),
    ('duration_s: 5\nfaults:\n  - component: actuator_1\n    kind: additive\n'
     '    start_s: -1.0\n', 5, 'must not be negative'),
    ('duration_s: five\n', 1, 'must be a number'),
    ('duration_s: 5\nground_motion: {kind: tornado}\n', 2, "unknown 'tornado'"),
    ('duration_s: 5\nfaults:\n  - {component: sensor_1, kind: additive, start_s: 1}\n', 3,
     "unknown 'additive'"),
    ('duration_s: 5\nfaults:\n  - {component: sensor_1, kind: bias, start_s: 9, '
     'magnitude: 1}\n', 3, 'not before duration_s'),
    ('duration_s: 5\nfaults:\n  - {component: sensor_1, kind: bias, start_s: 1}\n', 3,
     "missing 'magnitude'"),
    ('duration_s: 5\nfaults:\n  - {component: sensor_1, kind: intermittent, start_s: 1,\n'
     '     magnitude: 1, duty: 5}\n', 4, 'duty'),
    ('duration_s: 5\nground_motion: {kind: elcentro, start_s: 2, end_s: 1}\n', 2,
     'end_s must be after start_s'),
    ('duration_s: 5\nground_motion: {kind: sinusoid, amplitude: 0.01, frequency_hz: 0}\n', 2,
     'frequency_hz must be positive'),
    ('duration_s: 1:30\n', 1, 'must be a number'),
    ('duration_s: 5\nsensor_noise: {std_m_s: 1e-4, seed: 1.5}\n', 2, 'integer'),
    ('faults: []\n', 1, "missing 'duration_s'"),
    ('duration_s: [5\n', 2, 'not valid YAML'),
])
def test_malformed_scenario_names_line_and_problem(text, line, fragment):
    with pytest.raises(ScenarioError) as error:
        parse_scenario(text, 'bad.yaml')
    message = str(error.value)
    assert message.startswith(f'bad.yaml:{line}:'), message
    assert fragment in message


def test_missing_scenario_is_a_clear_error():
    with pytest.raises(ScenarioError, match='no shipped scenario'):
        load_scenario('no_such_scenario')


# -- every fault kind changes exactly its signal, from its start ---------------------------

START = 0.2
START_K = int(round(START / TS))


def _open_loop(faults, command=None):
    """Open loop with a known command, so faulty and healthy runs share the plant input."""
    scenario = Scenario(duration_s=0.5, ground_motion=GroundMotion(kind='sinusoid',
                        amplitude=1.0, amplitude_of='acceleration', frequency_hz=3.0),
                        sensor_noise=SensorNoise(std_m_s=1e-4, seed=3), faults=tuple(faults))
    command = command or (lambda y: np.array([100.0, -200.0, 300.0]))
    return simulate(load_parameters(), scenario, command=command)


@pytest.fixture(scope='module')
def healthy():
    return _open_loop([])


@pytest.mark.parametrize('kind, magnitude, expected', [
    ('bias', 0.01, lambda y, t: y + 0.01),
    ('drift', 0.5, lambda y, t: y + 0.5 * (t - START)),
    ('gain', 0.5, lambda y, t: 0.5 * y),
    ('intermittent', 0.01, lambda y, t: y + 0.01 * (((t - START) / 0.1) % 1.0 < 0.3)),
])
def test_sensor_fault_changes_only_its_sensor(healthy, kind, magnitude, expected):
    fault = Fault('sensor_2', kind, START, magnitude, period_s=0.1, duty=0.3)
    faulty = _open_loop([fault])
    np.testing.assert_array_equal(faulty.state, healthy.state)
    for j in (0, 2):
        np.testing.assert_array_equal(faulty.measurement[:, j], healthy.measurement[:, j])
    np.testing.assert_array_equal(faulty.measurement[:START_K, 1],
                                  healthy.measurement[:START_K, 1])
    t = healthy.time_s[START_K:]
    np.testing.assert_allclose(faulty.measurement[START_K:, 1],
                               expected(healthy.measurement[START_K:, 1], t), rtol=1e-12,
                               atol=1e-15)
    assert faulty.fault_active['sensor_2'][START_K] and not faulty.fault_active['sensor_2'][0]


def test_stuck_sensor_holds_last_value(healthy):
    faulty = _open_loop([Fault('sensor_3', 'stuck', START, end_s=0.3)])
    end_k = int(round(0.3 / TS))
    held = healthy.measurement[START_K - 1, 2]
    np.testing.assert_array_equal(faulty.measurement[START_K:end_k, 2], held)
    np.testing.assert_array_equal(faulty.measurement[end_k:, 2], healthy.measurement[end_k:, 2])
    np.testing.assert_array_equal(faulty.measurement[:, :2], healthy.measurement[:, :2])


def _ramp():
    counter = iter(range(10**6))
    return lambda y: np.array([100.0, -200.0, 300.0 + next(counter)])


@pytest.mark.parametrize('kind, magnitude, expected_force', [
    ('additive', 1e3, 300.0 + 1e3),
    ('loss_of_effectiveness', 0.25, 0.75 * 300.0),
    ('stuck', 0.0, 300.0),
])
def test_actuator_fault_changes_only_its_force(healthy, kind, magnitude, expected_force):
    if kind == 'stuck':     # a ramping command, so that holding differs from following
        healthy = _open_loop([], _ramp())
        faulty = _open_loop([Fault('actuator_3', kind, START, magnitude)], _ramp())
        expected_force = 300.0 + START_K - 1
    else:
        faulty = _open_loop([Fault('actuator_3', kind, START, magnitude)])
    np.testing.assert_array_equal(faulty.command, healthy.command)
    np.testing.assert_array_equal(faulty.applied_force[:START_K], healthy.applied_force[:START_K])
    np.testing.assert_array_equal(faulty.applied_force[START_K:, :2],
                                  healthy.applied_force[START_K:, :2])
    np.testing.assert_allclose(faulty.applied_force[START_K:, 2], expected_force, rtol=1e-12)
    # the measurement is unchanged up to the fault sample and changes right after it
    np.testing.assert_array_equal(faulty.measurement[:START_K + 1],
                                  healthy.measurement[:START_K + 1])
    assert np.all(faulty.measurement[START_K + 1] != healthy.measurement[START_K + 1])


# -- MR damper and load-cell faults (building.actuator: mr) ---------------------------------

MR_PARAMS = {**load_parameters(), 'building.actuator': 'mr'}
V_MAX = 2.25


def _mr_run(faults, command=None, load_cell_std_N=25.0, params=MR_PARAMS):
    """Open loop (a known voltage law), El Centro-like shaking at 1.5 m/s^2, 3 Hz."""
    scenario = Scenario(duration_s=0.5, ground_motion=GroundMotion(
        kind='sinusoid', amplitude=1.5, amplitude_of='acceleration', frequency_hz=3.0),
        sensor_noise=SensorNoise(std_m_s=1e-4, seed=3, load_cell_std_N=load_cell_std_N),
        faults=tuple(faults))
    return simulate(params, scenario, command=command or (lambda y: np.array([V_MAX, 1.0, 0.5])))


@pytest.fixture(scope='module')
def mr_healthy():
    return _mr_run([])


def _from_sample(k0, column, value, base=(V_MAX, 1.0, 0.5)):
    """A voltage law that sets damper ``column`` to ``value`` from sample k0 on."""
    counter = iter(range(10**6))

    def law(y):
        voltage = np.array(base)
        if next(counter) >= k0:
            voltage[column] = value
        return voltage
    return law


@pytest.mark.parametrize('kind, magnitude, value', [
    ('driver_failure', None, 0.0),          # passive-off from the onset
    ('stuck_voltage', V_MAX, V_MAX),        # passive-on from the onset
    ('stuck_voltage', 1.7, 1.7),
])
def test_driver_faults_equal_that_voltage_commanded(mr_healthy, kind, magnitude, value):
    """Second computation: a healthy damper commanded the voltage the faulty driver outputs."""
    column = 0 if kind == 'driver_failure' else 2
    fault = Fault(f'actuator_{column + 1}', kind, START, magnitude or 0.0)
    faulty = _mr_run([fault])
    commanded = _mr_run([], _from_sample(START_K, column, value))
    np.testing.assert_array_equal(faulty.command, mr_healthy.command)
    np.testing.assert_array_equal(faulty.applied_force, commanded.applied_force)
    np.testing.assert_array_equal(faulty.state, commanded.state)
    # the driver lag: nothing changes at the onset, the force changes right after it
    np.testing.assert_array_equal(faulty.applied_force[:START_K + 1],
                                  mr_healthy.applied_force[:START_K + 1])
    assert faulty.applied_force[START_K + 1, column] != mr_healthy.applied_force[START_K + 1,
                                                                                 column]
    assert faulty.fault_active[fault.component][START_K] and not \
        faulty.fault_active[fault.component][START_K - 1]


def test_mr_degradation_is_the_field_dependent_force_lost():
    """Closed form: alpha, c0, c1 are linear in u and u follows v linearly, so a damper
    with a fraction d of its field-dependent parts lost at voltage V is a healthy one at
    (1 - d) V (from rest)."""
    fraction = 0.6
    voltages = np.array([V_MAX, 1.0, 0.5])
    degraded = _mr_run([Fault('actuator_2', 'mr_degradation', 0.0, fraction)],
                       lambda y: voltages)
    healthy = _mr_run([], lambda y: voltages * [1.0, 1.0 - fraction, 1.0])
    np.testing.assert_allclose(degraded.applied_force, healthy.applied_force, rtol=1e-9,
                               atol=1e-6)
    np.testing.assert_allclose(degraded.state, healthy.state, rtol=1e-9, atol=1e-15)
    total_loss = _mr_run([Fault('actuator_2', 'mr_degradation', 0.0, 1.0)], lambda y: voltages)
    passive_off = _mr_run([], lambda y: voltages * [1.0, 0.0, 1.0])
    np.testing.assert_allclose(total_loss.applied_force, passive_off.applied_force, rtol=1e-9,
                               atol=1e-6)


def test_mr_degradation_acts_from_its_onset_on_its_damper(mr_healthy):
    faulty = _mr_run([Fault('actuator_1', 'mr_degradation', START, 0.5)])
    np.testing.assert_array_equal(faulty.applied_force[:START_K],
                                  mr_healthy.applied_force[:START_K])
    # the field-dependent coefficients drop at the onset: |f| smaller at once
    assert abs(faulty.applied_force[START_K, 0]) < 0.9 * abs(mr_healthy.applied_force[START_K, 0])
    np.testing.assert_array_equal(faulty.applied_force[START_K, 1:],
                                  mr_healthy.applied_force[START_K, 1:])


@pytest.mark.parametrize('kind, magnitude, expected', [
    ('bias', 500.0, lambda f, t: f + 500.0),
    ('drift', 2e3, lambda f, t: f + 2e3 * (t - START)),
    ('gain', 0.8, lambda f, t: 0.8 * f),
    ('intermittent', 300.0, lambda f, t: f + 300.0 * (((t - START) / 0.1) % 1.0 < 0.3)),
])
def test_load_cell_fault_changes_only_its_reading(mr_healthy, kind, magnitude, expected):
    fault = Fault('load_cell_2', kind, START, magnitude, period_s=0.1, duty=0.3)
    faulty = _mr_run([fault])
    np.testing.assert_array_equal(faulty.state, mr_healthy.state)        # open loop
    np.testing.assert_array_equal(faulty.applied_force, mr_healthy.applied_force)
    np.testing.assert_array_equal(faulty.measurement, mr_healthy.measurement)
    for i in (0, 2):
        np.testing.assert_array_equal(faulty.measured_force[:, i], mr_healthy.measured_force[:, i])
    np.testing.assert_array_equal(faulty.measured_force[:START_K, 1],
                                  mr_healthy.measured_force[:START_K, 1])
    t = mr_healthy.time_s[START_K:]
    np.testing.assert_allclose(faulty.measured_force[START_K:, 1],
                               expected(mr_healthy.measured_force[START_K:, 1], t), rtol=1e-12)
    assert faulty.fault_active['load_cell_2'][START_K] and not faulty.fault_active[
        'load_cell_2'][START_K - 1]


def test_stuck_load_cell_holds_its_last_reading(mr_healthy):
    faulty = _mr_run([Fault('load_cell_3', 'stuck', START, end_s=0.3)])
    end_k = int(round(0.3 / TS))
    np.testing.assert_array_equal(faulty.measured_force[START_K:end_k, 2],
                                  mr_healthy.measured_force[START_K - 1, 2])
    np.testing.assert_array_equal(faulty.measured_force[end_k:, 2],
                                  mr_healthy.measured_force[end_k:, 2])
    np.testing.assert_array_equal(faulty.measured_force[:, :2], mr_healthy.measured_force[:, :2])


def test_load_cells_read_the_force_really_applied(mr_healthy):
    """The paper's additive force fault with MR dampers: the applied force is the damper's
    plus the magnitude, and the load cell (in series) reads it."""
    faulty = _mr_run([Fault('actuator_2', 'additive', START, 2e3)])
    np.testing.assert_array_equal(faulty.applied_force[:START_K],
                                  mr_healthy.applied_force[:START_K])
    assert faulty.applied_force[START_K, 1] == mr_healthy.applied_force[START_K, 1] + 2e3
    noise = mr_healthy.measured_force - mr_healthy.applied_force
    np.testing.assert_allclose(faulty.measured_force - faulty.applied_force, noise, atol=1e-9)


def test_mr_fault_truth_names_the_load_cells(mr_healthy):
    assert sorted(mr_healthy.fault_active) == sorted(
        ['actuator_1', 'actuator_2', 'actuator_3', 'sensor_1', 'sensor_2', 'sensor_3',
         'load_cell_1', 'load_cell_2', 'load_cell_3', 'ground_motion'])
    assert 'load_cell_1' not in _open_loop([]).fault_active


def test_new_fault_kinds_parse_and_bad_ones_name_line_and_problem():
    scenario = parse_scenario(
        'duration_s: 5\nsensor_noise: {std_m_s: 1e-4, load_cell_std_N: 30, seed: 2}\n'
        'faults:\n'
        '  - {component: actuator_1, kind: mr_degradation, start_s: 1, magnitude: 0.5}\n'
        '  - {component: actuator_2, kind: driver_failure, start_s: 1}\n'
        '  - {component: actuator_3, kind: stuck_voltage, start_s: 1, magnitude: 2.25}\n'
        '  - {component: load_cell_2, kind: bias, start_s: 2, magnitude: 600}\n')
    assert scenario.sensor_noise.load_cell_std_N == 30.0
    assert [(f.component, f.target, f.index, f.kind) for f in scenario.faults] == [
        ('actuator_1', 'actuator', 0, 'mr_degradation'),
        ('actuator_2', 'actuator', 1, 'driver_failure'),
        ('actuator_3', 'actuator', 2, 'stuck_voltage'),
        ('load_cell_2', 'load_cell', 1, 'bias')]
    for text, line, fragment in [
        ('  - {component: actuator_1, kind: mr_degradation, start_s: 1, magnitude: 1.5}\n', 3,
         'fraction in [0, 1]'),
        ('  - {component: actuator_1, kind: stuck_voltage, start_s: 1}\n', 3,
         "missing 'magnitude'"),
        ('  - {component: actuator_1, kind: stuck_voltage, start_s: 1, magnitude: -1}\n', 3,
         'must not be negative'),
        ('  - {component: load_cell_4, kind: bias, start_s: 1, magnitude: 1}\n', 3,
         "unknown 'load_cell_4'"),
        ('  - {component: load_cell_1, kind: additive, start_s: 1, magnitude: 1}\n', 3,
         "unknown 'additive'"),
        ('  - {component: sensor_1, kind: driver_failure, start_s: 1}\n', 3,
         "unknown 'driver_failure'"),
    ]:
        with pytest.raises(ScenarioError) as error:
            parse_scenario('duration_s: 5\nfaults:\n' + text, 'bad.yaml')
        assert str(error.value).startswith(f'bad.yaml:{line}:'), str(error.value)
        assert fragment in str(error.value)
