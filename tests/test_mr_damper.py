"""MR damper model (sil_common.mr_damper) against solve_ivp (Radau), closed forms and the
published table; the MR plant (building_sim.simulation, building.actuator: mr) against a
second computation of its coupling."""

from __future__ import annotations

import dataclasses
import math
from importlib import resources

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from building_sim.faults import Fault
from building_sim.ground_motion import GroundMotion
from building_sim.scenario import Scenario, SensorNoise, load_scenario
from building_sim.simulation import BuildingSimulator, damper_kinematics, simulate
from sil_common import mr_damper as mr
from sil_common.model import load_model
from sil_common.parameters import ParameterError, load_parameters

TS = 1e-3
SUBSTEPS = int(load_parameters()['damper.substeps'])
PUBLISHED = mr.published_parameters()


def _radau_rhs(p: mr.MrDamperParameters, motion_of_t, voltage):
    """The model's equations written out again from the paper (state z, y, u per damper);
    ``motion_of_t(t)`` is [x, x'] (2m,)."""
    def rhs(t, s):
        m = s.size // 3
        z, y, u = s[:m], s[m:2 * m], s[2 * m:]
        motion = motion_of_t(t)
        x, xdot = motion[:m], motion[m:]
        alpha = p.alpha_a + p.alpha_b * u
        c0 = p.c0a + p.c0b * u
        c1 = p.c1a + p.c1b * u
        ydot = (alpha * z + c0 * xdot + p.k0 * (x - y)) / (c0 + c1)
        r = xdot - ydot
        zdot = (-p.gamma * np.abs(r) * z * np.abs(z) ** (p.n - 1)
                - p.beta * r * np.abs(z) ** p.n + p.A * r)
        return np.concatenate([zdot, ydot, -p.eta * (u - voltage)])
    return rhs


def _reference_force(p, motion_of_t, voltage, t, x, xdot):
    """f at the sample times t by Radau (rtol 1e-9) from rest with u = v at start; the
    voltage (N, m) held from each sample, integrated piece by piece between its changes;
    x, x' (N, m) are the inputs at the samples."""
    m = x.shape[1]
    state = np.concatenate([np.zeros(2 * m), voltage[0]])
    changes = np.flatnonzero(np.any(np.diff(voltage, axis=0) != 0, axis=1)) + 1
    bounds = sorted({0, *changes.tolist(), t.size - 1})
    states = [state[:, None]]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        solution = solve_ivp(_radau_rhs(p, motion_of_t, voltage[a]), (t[a], t[b]),
                             state, method='Radau', t_eval=t[a + 1:b + 1], rtol=1e-9,
                             atol=1e-12)
        assert solution.success, solution.message
        states.append(solution.y)
        state = solution.y[:, -1]
    s = np.hstack(states).T
    return mr.damper_force(p, mr.MrDamperState(s[:, :m], s[:, m:2 * m], s[:, 2 * m:]), x, xdot)


def _stepped_force(p, x, xdot, voltage, u0, substeps):
    """f at the sample times by mr.advance, inputs given at the samples (N, m)."""
    m = x.shape[1]
    state = mr.MrDamperState(np.zeros(m), np.zeros(m), np.array(u0, float))
    force = [mr.damper_force(p, state, x[0], xdot[0])]
    for k in range(x.shape[0] - 1):
        state = mr.advance(p, state, x[k], x[k + 1], xdot[k], xdot[k + 1], voltage[k], TS,
                           substeps)
        force.append(mr.damper_force(p, state, x[k + 1], xdot[k + 1]))
    return np.array(force)


# -- the published parameters ---------------------------------------------------------------

def test_published_parameters_in_si_units():
    p = PUBLISHED          # Table 1 of Spencer et al. 1997 (N, cm, s, V) -> SI
    assert (p.c0a, p.c0b, p.k0) == pytest.approx((2100.0, 350.0, 4690.0))
    assert (p.c1a, p.c1b, p.k1, p.x0) == pytest.approx((28300.0, 295.0, 500.0, 0.143))
    assert (p.alpha_a, p.alpha_b) == pytest.approx((14000.0, 69500.0))
    assert (p.gamma, p.beta, p.A, p.n, p.eta) == pytest.approx((3.63e6, 3.63e6, 301, 2, 190))
    assert p.voltage_max_V == 2.25
    assert p.z_max_m == pytest.approx(0.01 * math.sqrt(301 / 726))


def test_force_scale_multiplies_the_force_and_keeps_the_state():
    t = np.arange(0, 0.4, TS)
    x = 0.01 * np.sin(2 * np.pi * 3 * t)[:, None]
    xdot = 0.01 * 2 * np.pi * 3 * np.cos(2 * np.pi * 3 * t)[:, None]
    voltage = np.where(t < 0.2, 2.25, 0.5)[:, None]
    base = _stepped_force(PUBLISHED, x, xdot, voltage, [0.0], SUBSTEPS)
    scaled = _stepped_force(PUBLISHED.scaled(37.0), x, xdot, voltage, [0.0], SUBSTEPS)
    np.testing.assert_allclose(scaled, 37.0 * base, rtol=1e-10, atol=1e-9)


def test_driver_lag_is_integrated_exactly():
    state = mr.MrDamperState(np.zeros(2), np.zeros(2), np.array([0.3, 2.0]))
    voltage = np.array([2.25, 0.0])
    after = mr.advance(PUBLISHED, state, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2),
                       voltage, TS, SUBSTEPS)
    np.testing.assert_allclose(after.u_V, voltage + (state.u_V - voltage)
                               * math.exp(-190.0 * TS), rtol=1e-13)


@pytest.mark.parametrize('voltage', [0.0, 2.25])
def test_steady_sliding_follows_the_closed_form(voltage):
    """At constant velocity z saturates at z_max within ms; then e = x - y obeys the linear
    (c0 + c1) e' = c1 V - alpha z_max - k0 e, and f = c1 (V - e') + k1 (x - x0)."""
    p, speed = PUBLISHED, 0.05
    t = np.arange(0, 5.0, TS)
    x, xdot = (speed * t)[:, None], np.full((t.size, 1), speed)
    state = mr.MrDamperState(np.zeros(1), np.zeros(1), np.array([voltage]))
    forces, e_at = [], {}
    for k in range(t.size - 1):
        state = mr.advance(p, state, x[k], x[k + 1], xdot[k], xdot[k + 1],
                           np.array([voltage]), TS, SUBSTEPS)
        if k + 1 == 500:
            e_at[0.5] = float(x[k + 1, 0] - state.y_m[0])
        forces.append(mr.damper_force(p, state, x[k + 1], xdot[k + 1])[0])
    assert state.z_m[0] == pytest.approx(p.z_max_m, rel=1e-9)
    alpha, c0, c1 = (float(c) for c in mr.field_coefficients(p, np.array(voltage)))
    e_inf = (c1 * speed - alpha * p.z_max_m) / p.k0
    later = t[500:]
    e = e_inf + (e_at[0.5] - e_inf) * np.exp(-p.k0 * (later - 0.5) / (c0 + c1))
    e_rate = (c1 * speed - alpha * p.z_max_m - p.k0 * e) / (c0 + c1)
    closed_form = c1 * (speed - e_rate) + p.k1 * (speed * later - p.x0)
    np.testing.assert_allclose(np.array(forces)[499:], closed_form, rtol=1e-4)


# -- convergence to Radau -----------------------------------------------------------------

@pytest.mark.parametrize('voltage', [0.0, 0.75, 1.5, 2.25])
def test_paper_sine_converges_to_radau(voltage):
    """The model paper's test: 2.5 Hz, 1.5 cm, constant voltage; two cycles from rest."""
    omega, amplitude = 2 * np.pi * 2.5, 0.015
    t = np.arange(0, 0.8 + TS / 2, TS)

    def motion_of_t(tt):
        return amplitude * np.array([np.sin(omega * tt), omega * np.cos(omega * tt)])

    x, xdot = motion_of_t(t)[:, :, None]
    reference = _reference_force(PUBLISHED, motion_of_t, np.full((t.size, 1), voltage), t, x,
                                 xdot)[:, 0]
    errors = {}
    for substeps in (SUBSTEPS, 2 * SUBSTEPS):
        force = _stepped_force(PUBLISHED, x, xdot, np.full((t.size, 1), voltage), [voltage],
                               substeps)[:, 0]
        peak = np.abs(reference).max()
        assert abs(np.abs(force).max() - peak) < 0.01 * peak
        errors[substeps] = np.abs(force - reference).max() / peak
        print(f'{voltage} V, {substeps} sub-steps: peak {peak:.1f} N, peak error '
              f'{abs(np.abs(force).max() / peak - 1):.1e}, largest error {errors[substeps]:.1e}'
              ' of the peak')
    assert errors[SUBSTEPS] < 0.02, errors         # sample by sample, 2 % of the peak
    # first order: twice the sub-steps, about half the error
    assert errors[2 * SUBSTEPS] < 0.65 * errors[SUBSTEPS], errors


@pytest.fixture(scope='module')
def elcentro_motion():
    """Drift and velocity histories of the uncontrolled building, El Centro at 1 m/s^2."""
    record = simulate(load_parameters(), load_scenario('elcentro').replace(duration_s=4.0),
                      lambda y: np.zeros(3))
    return record.time_s, record.state[:, :3], record.state[:, 3:]


def test_elcentro_histories_converge_to_radau(elcentro_motion):
    """Three dampers at once (one per story), the building's scaled device, the voltage
    switched between 0 and V_max every 0.25 s; the strong motion 1.5-3 s."""
    time_s, drift, velocity = elcentro_motion
    window = (time_s >= 1.5) & (time_s <= 3.0)
    t, x, xdot = time_s[window] - 1.5, drift[window], velocity[window]
    p = mr.DamperSettings.from_parameters(load_parameters()).parameters
    switching = np.where((t // 0.25) % 2 == 1, p.voltage_max_V, 0.0)
    # damper 2 in antiphase, damper 3 at half the voltage
    voltage = np.stack([switching, p.voltage_max_V - switching, 0.5 * switching], axis=1)

    # smooth histories through the samples for Radau; the stepper sees only the samples
    reference = _reference_force(p, CubicSpline(t, np.hstack([x, xdot])), voltage, t, x, xdot)
    force = _stepped_force(p, x, xdot, voltage, voltage[0], SUBSTEPS)
    peak = np.abs(reference).max(axis=0)
    print('El Centro: peak', np.round(peak), 'N, peak error', np.abs(np.abs(force).max(axis=0)
          / peak - 1), ', largest error', np.abs(force - reference).max(axis=0) / peak)
    assert np.all(peak > 1e3)                         # kN-size forces, not a trivial case
    np.testing.assert_array_less(np.abs(np.abs(force).max(axis=0) - peak), 0.01 * peak)
    np.testing.assert_array_less(np.abs(force - reference).max(axis=0), 0.02 * peak)


def test_dampers_are_independent_columns(elcentro_motion):
    """Vectorised over dampers: three at once equal three one at a time, bit for bit."""
    _, drift, velocity = elcentro_motion
    x, xdot = drift[:800], velocity[:800]
    voltage = np.tile([2.25, 0.0, 1.1], (800, 1))
    together = _stepped_force(PUBLISHED, x, xdot, voltage, np.zeros(3), SUBSTEPS)
    for i in range(3):
        alone = _stepped_force(PUBLISHED, x[:, i:i + 1], xdot[:, i:i + 1],
                               voltage[:, i:i + 1], [0.0], SUBSTEPS)[:, 0]
        np.testing.assert_array_equal(together[:, i], alone)


# -- bad input ----------------------------------------------------------------------------

def test_bad_damper_files_and_settings_are_one_line_errors(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('c0a: 21.0\n')
    with pytest.raises(mr.DamperModelError, match='missing c0b'):
        mr.published_parameters(bad)
    text = (resources.files('sil_common') / 'data' / 'mr_damper_spencer1997.yaml').read_text()
    bad.write_text(text.replace('beta: 363.0', 'beta: 400.0'))
    with pytest.raises(mr.DamperModelError, match='gamma < beta'):
        mr.published_parameters(bad)
    bad.write_text(text.replace('eta: 190.0', 'eta: fast'))
    with pytest.raises(mr.DamperModelError, match='eta must be a non-negative number'):
        mr.published_parameters(bad)
    with pytest.raises(mr.DamperModelError, match='cannot read damper model'):
        mr.published_parameters('no_such_device')
    params = load_parameters()
    for key, value, fragment in (('damper.force_scale', 0.0, 'must be positive'),
                                 ('damper.substeps', 1.5, 'positive integer'),
                                 ('damper.substeps', 0, 'positive integer')):
        with pytest.raises(ParameterError, match=fragment):
            mr.DamperSettings.from_parameters({**params, key: value})


# -- the MR plant ---------------------------------------------------------------------------

MR_PARAMS = {**load_parameters(), 'building.actuator': 'mr'}


def _mr_scenario(duration_s=1.0, faults=(), load_cell_std_N=0.0):
    return Scenario(duration_s=duration_s,
                    ground_motion=GroundMotion(kind='sinusoid', amplitude=1.5,
                                               amplitude_of='acceleration', frequency_hz=1.2),
                    sensor_noise=SensorNoise(std_m_s=1e-4, seed=5,
                                             load_cell_std_N=load_cell_std_N),
                    faults=tuple(faults))


def _switching(y):
    """A voltage law that exercises the whole range, from the measurement only."""
    return np.where(y > 0, 2.25, 0.4)


def test_mr_plant_is_the_damper_model_fed_the_plant_motion():
    """Second computation of the documented timing: f_k from the damper state and the
    true motion at t_k is applied over [t_k, t_k+1); the damper then advances with the
    voltage v_k and the motion interpolated between t_k and t_k+1."""
    record = simulate(MR_PARAMS, _mr_scenario(load_cell_std_N=20.0), _switching)
    model, plant = load_model(MR_PARAMS)
    settings = mr.DamperSettings.from_parameters(MR_PARAMS)
    p = dataclasses.replace(settings.parameters, x0=0.0)
    G = damper_kinematics(model)
    np.testing.assert_array_equal(G, np.eye(3))          # the paper's L_u
    state = mr.rest_state(3)
    n = 3
    for k in range(record.time_s.size - 1):
        s0, s1 = record.state[k], record.state[k + 1]
        force = -mr.damper_force(p, state, s0[:n], s0[n:])
        np.testing.assert_allclose(record.applied_force[k], force, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(s1, plant.A @ s0 + plant.B @ force
                                   + plant.B_d[:, 0] * record.ground_acceleration[k],
                                   rtol=1e-12, atol=1e-15)
        voltage = np.clip(record.command[k], 0, 2.25)
        state = mr.advance(p, state, s0[:n], s1[:n], s0[n:], s1[n:], voltage, TS,
                           settings.substeps)
    noise = record.measured_force - record.applied_force
    assert noise.std() == pytest.approx(20.0, rel=0.1)
    assert abs(noise.mean()) < 2.0


def test_mr_dampers_dissipate_and_reduce_the_drift():
    """The sign of the coupling: u_i = -f_i works against the damper's motion."""
    uncontrolled = simulate(load_parameters(), _mr_scenario(3.0), lambda y: np.zeros(3))
    passive_on = simulate(MR_PARAMS, _mr_scenario(3.0), lambda y: np.full(3, 2.25))
    velocity = passive_on.state[:, 3:]
    dissipated = -np.sum(passive_on.applied_force * velocity, axis=0) * TS   # J per damper
    assert np.all(dissipated > 0)
    np.testing.assert_array_less(np.abs(passive_on.state[:, :3]).max(0),
                                 0.8 * np.abs(uncontrolled.state[:, :3]).max(0))


def test_voltage_is_clipped_to_the_device_range():
    low_high = simulate(MR_PARAMS, _mr_scenario(0.3), lambda y: np.array([-1.0, 9.0, 1.0]))
    in_range = simulate(MR_PARAMS, _mr_scenario(0.3), lambda y: np.array([0.0, 2.25, 1.0]))
    np.testing.assert_array_equal(low_high.applied_force, in_range.applied_force)


def test_velocity_noise_is_the_same_with_either_actuator():
    ideal = simulate(load_parameters(), _mr_scenario(0.5), lambda y: np.zeros(3))
    damped = simulate(MR_PARAMS, _mr_scenario(0.5, load_cell_std_N=5.0),
                      lambda y: np.full(3, 2.25))
    np.testing.assert_allclose(ideal.measurement - ideal.state[:, 3:],
                               damped.measurement - damped.state[:, 3:], rtol=0, atol=1e-15)
    assert ideal.measured_force.shape == (500, 0) and damped.measured_force.shape == (500, 3)


def test_mr_only_faults_with_ideal_actuators_are_one_line_errors():
    for fault in (Fault('load_cell_1', 'bias', 0.1, 10.0),
                  Fault('actuator_2', 'mr_degradation', 0.1, 0.5),
                  Fault('actuator_3', 'driver_failure', 0.1)):
        with pytest.raises(ValueError, match='needs MR dampers'):
            BuildingSimulator(load_parameters(), _mr_scenario(faults=[fault]))
    with pytest.raises(ValueError, match='above the damper\'s V_max = 2.25 V'):
        BuildingSimulator(MR_PARAMS, _mr_scenario(
            faults=[Fault('actuator_1', 'stuck_voltage', 0.1, 3.0)]))
    with pytest.raises(ParameterError, match='building.actuator'):
        BuildingSimulator({**MR_PARAMS, 'building.actuator': 'hydraulic'}, _mr_scenario())
