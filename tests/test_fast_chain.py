"""The compiled offline chain (fdi_evaluation.fast_chain) against the Python chain
(closed_loop.run + closed_loop.diagnose, the cores the nodes call), sample by sample; and
the Python chain's streams against their golden fingerprints.

Simulation, residuals and the shipped scenarios' diagnoses; the compiled supervisor's
decisions are compared in tests/test_fast_supervisor.py (shared: fast_chain_support).

The golden streams: every per-sample stream of every shipped scenario is byte-identical to
the recorded fingerprints (tests/golden_streams.py): refactoring must not change a number.
They are checked here, in the file that compares the compiled chain on the same runs, so
that each shipped scenario's Python run is computed once (``shipped_reference_run``).
"""

import dataclasses
import json

import numpy as np
import pytest
from evaluation_api import shipped_reference_run
from fast_chain_support import (
    assert_close,
    chain_fixture,
    compare_runs,
    parameters_fixture,
)
from golden_streams import GOLDEN_FILE, SCENARIOS, fingerprints

from building_sim.faults import Fault
from building_sim.scenario import load_scenario, parse_scenario, shipped_scenarios
from building_sim.simulation import PlantDivergedError
from fdi_evaluation import closed_loop, fast_chain

params = parameters_fixture
robust = chain_fixture()
paper = chain_fixture('paper')
both = chain_fixture('both')


@pytest.mark.parametrize('name', [name for name in shipped_scenarios()    # the ideal building's
                                  if not load_scenario(name).needs_mr_dampers])
def test_every_shipped_scenario_matches_the_python_chain(robust, name):
    # robust: the shipped parameters' chain, as the shared reference run's
    diagnosis = compare_runs(robust, load_scenario(name), shipped_reference_run(name))
    assert len(diagnosis.changes) >= 2       # warm-up, then decisions: something compared


@pytest.mark.parametrize('scenario', SCENARIOS)
def test_streams_are_byte_identical_to_the_golden_run(scenario):
    golden = json.loads(GOLDEN_FILE.read_text())[scenario]
    now = fingerprints(scenario)
    assert sorted(now) == sorted(golden)
    changed = [name for name in golden if now[name] != golden[name]]
    assert changed == [], f'{scenario}: streams changed: {changed}'


@pytest.mark.parametrize('name', ['elcentro_sensor_fault', 'paper_sensor_fault'])
def test_paper_bank_matches_the_python_chain(paper, name):
    # the paper bank is not decoupled from the ground motion: on El Centro it stays in
    # one long 'detected, not isolated' episode (15 000 samples), which the fast
    # supervisor decides only at a few of them
    diagnosis = compare_runs(paper, load_scenario(name))
    assert any(s.level == 1 for _, statuses in diagnosis.changes for s in statuses)


def random_scenario(rng, duration_s=1.5):
    """A short scenario with a random fault list: every kind, ends, several faults on
    one component, model mismatch, ground motion."""
    kinds = {'sensor': ['bias', 'drift', 'gain', 'stuck', 'intermittent'],
             'actuator': ['additive', 'loss_of_effectiveness', 'stuck']}
    magnitude = {'bias': 0.01, 'drift': 0.02, 'gain': 0.5, 'intermittent': 0.01,
                 'additive': 2e4, 'loss_of_effectiveness': 0.7, 'stuck': 0.0}
    faults = []
    for _ in range(rng.integers(1, 5)):
        target = rng.choice(['sensor', 'actuator'])
        kind = str(rng.choice(kinds[target]))
        start = float(rng.choice([0.0, 0.25, rng.uniform(0, duration_s)]))
        end = float(start + rng.uniform(0.05, 1.0)) if rng.random() < 0.5 else None
        faults.append(Fault(f'{target}_{rng.integers(1, 4)}', kind, start,
                            magnitude[kind] * rng.uniform(0.5, 2.0), end,
                            period_s=float(rng.uniform(0.01, 0.3)),
                            duty=float(rng.uniform(0.1, 1.0))))
    ground = rng.choice(['{kind: none}', '{kind: elcentro, peak_m_s2: 1.0}',
                         '{kind: sinusoid, amplitude: 0.5, amplitude_of: acceleration, '
                         'frequency_hz: 2.0}'])
    scenario = parse_scenario(
        f'duration_s: {duration_s}\nground_motion: {ground}\n'
        f'sensor_noise: {{std_m_s: 1.0e-4, seed: {rng.integers(0, 1000)}}}\n'
        f'model_mismatch: {{stiffness_scale: {rng.uniform(0.9, 1.1)}, '
        f'damping_scale: {rng.uniform(0.8, 1.2)}}}\n')
    return scenario.replace(faults=tuple(faults))


@pytest.mark.parametrize('force_limit_N', [0.0, 5.0])
def test_random_fault_lists_simulate_as_the_injector_does(params, force_limit_N):
    limited = dict(params, **{'controller.force_limit_N': force_limit_N})
    rng = np.random.default_rng(int(force_limit_N) + 7)
    clipped = 0
    for _ in range(8):
        scenario = random_scenario(rng)
        expected = closed_loop.simulate(limited, scenario)
        simulation = fast_chain.simulate(limited, scenario)
        for name, active in expected.fault_active.items():
            assert np.array_equal(simulation.fault_active[name], active), (name, scenario)
        for name in ('measurement', 'command', 'applied_force', 'state'):
            assert_close(getattr(simulation, name), getattr(expected, name),
                         f'{name} of {scenario.faults}')
        if force_limit_N:
            assert np.abs(simulation.command).max() <= force_limit_N
            clipped += np.abs(simulation.command).max() == force_limit_N
    assert clipped or not force_limit_N          # the limit acted in some run


def test_fault_masks_are_the_faults_own_answers():
    time_s = np.arange(3000) * 1e-3
    faults = [Fault('sensor_1', 'intermittent', 0.1, 1.0, 2.5, period_s=0.07, duty=0.3),
              Fault('sensor_2', 'bias', 0.5, 1.0),          # starts exactly on a sample
              Fault('actuator_1', 'stuck', 0.0105, end_s=0.7)]
    for fault in faults:
        assert np.array_equal(fast_chain.fault_active(fault, time_s),
                              [fault.active(t) for t in time_s])
        assert np.array_equal(fast_chain.fault_present(fault, time_s),
                              [fault.present(t) for t in time_s])


def test_another_building_size(params):
    """Stories and dampers follow the parameter file: a 2-story building, 1 damper."""
    two_story = dict(params, **{'building.story_mass_kg': [1e3, 1e3],
                                'building.stiffness_N_per_m': [2e6, -1e6, -1e6, 1e6],
                                'building.damping_N_s_per_m': [2e3, -1e3, -1e3, 1e3],
                                'building.damper_location': [-1.0, 0.0]})
    scenario = parse_scenario(
        'duration_s: 2.0\nground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
        'sensor_noise: {std_m_s: 1.0e-4, seed: 3}\nfaults:\n'
        '  - {component: sensor_2, kind: drift, start_s: 0.5, magnitude: 0.01}\n'
        '  - {component: actuator_1, kind: stuck, start_s: 1.0}\n', n_stories=2, n_dampers=1)
    expected = closed_loop.simulate(two_story, scenario)
    simulation = fast_chain.simulate(two_story, scenario)
    assert simulation.measurement.shape == (2000, 2) and simulation.command.shape == (2000, 1)
    for name in ('measurement', 'command', 'applied_force', 'state'):
        assert_close(getattr(simulation, name), getattr(expected, name), name)


def test_bank_of_any_orders_matches_run_bank(paper, robust, both):
    """Observer orders 0..6 (the paper bank has an order-0 observer)."""
    rng = np.random.default_rng(2)
    y, u = 1e-3 * rng.standard_normal((3000, 3)), 1e3 * rng.standard_normal((3000, 3))
    for chain in (paper, robust, both):
        expected = closed_loop.residual_array(chain.bank, y, u)
        residuals = chain.residuals(y, u)
        for i in range(expected.shape[1]):
            assert_close(residuals[:, i], expected[:, i], f'{chain.bank.kind} residual {i + 1}')


def test_a_diverging_plant_raises_the_plant_error(params):
    # beyond the scenario schema's bounds (a gain of at most 100): made in code, as a
    # caller of the cores may
    scenario = parse_scenario(
        'duration_s: 0.5\nsensor_noise: {std_m_s: 1.0e-4, seed: 1}\nfaults:\n'
        '  - {component: sensor_1, kind: gain, start_s: 0.0, magnitude: 2.0}\n')
    scenario = scenario.replace(faults=(dataclasses.replace(scenario.faults[0],
                                                            magnitude=1.0e300),))
    with np.errstate(all='ignore'), pytest.raises(PlantDivergedError, match='not finite'):
        fast_chain.simulate(params, scenario)


def test_run_closed_loop_gives_the_chain_types(params, robust):
    scenario = load_scenario('paper_actuator_fault').replace(duration_s=1.0)
    simulation, residuals, diagnosis = fast_chain.run_closed_loop(params, scenario,
                                                                  robust.bank)
    reference = closed_loop.run(params, robust.bank, scenario)
    assert type(simulation) is type(reference.simulation)
    assert type(diagnosis) is type(closed_loop.diagnose(params, robust.bank, reference))
    assert residuals.shape == reference.residuals.shape == (1000, 8, 3)
    assert diagnosis.changes[1][0] == robust.supervisor.warmup_samples == 500
    # a supervisor configuration of the caller's (e.g. another calibration) is the one used
    short_warmup = dataclasses.replace(robust.supervisor, warmup_samples=100)
    _, _, diagnosis = fast_chain.run_closed_loop(params, scenario, robust.bank, short_warmup)
    assert diagnosis.changes[1][0] == 100
