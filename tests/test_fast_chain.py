"""The compiled offline chain (fdi_evaluation.fast_chain) against the Python chain
(closed_loop.run + closed_loop.diagnose, the cores the nodes call), sample by sample.

Numba compiles once per test process (module-scoped chain; the kernels are cached on
disk, so later runs only load them).
"""

import dataclasses

import numpy as np
import pytest

from building_sim.faults import Fault
from building_sim.scenario import load_scenario, parse_scenario, shipped_scenarios
from building_sim.simulation import PlantDivergedError
from fdi_evaluation import closed_loop, fast_chain
from fdi_evaluation.fast_supervisor import evaluate, supervise_fast
from fdi_supervisor.evaluation import threshold
from fdi_supervisor.supervisor import supervise
from sil_common.parameters import load_parameters

RTOL = 1e-9     # of each stream's largest absolute value over the record


@pytest.fixture(scope='module')
def params():
    return load_parameters()


@pytest.fixture(scope='module')
def robust(params):
    bank = closed_loop.design(params)
    return fast_chain.FastChain(params, bank)


@pytest.fixture(scope='module')
def paper(params):
    paper_params = dict(params, **{'uio.bank': 'paper'})
    return fast_chain.FastChain(paper_params, closed_loop.design(paper_params))


@pytest.fixture(scope='module')
def both(params):
    both_params = dict(params, **{'uio.bank': 'both'})
    return fast_chain.FastChain(both_params, closed_loop.design(both_params))


def assert_close(fast, reference, what):
    fast, reference = np.asarray(fast), np.asarray(reference)
    assert fast.shape == reference.shape, what
    # +inf: a threshold that does not apply (uio.bank: both, shaking) - at the same samples
    infinite = np.isinf(reference)
    assert np.array_equal(np.isinf(fast), infinite), f'{what}: not infinite at the same samples'
    fast, reference = fast[~infinite], reference[~infinite]
    scale = np.abs(reference).max(initial=0.0)
    error = np.abs(fast - reference).max(initial=0.0)
    assert error <= RTOL * scale, f'{what}: error {error:.3g} against scale {scale:.3g}'


def assert_same_diagnosis(fast, reference):
    """Every change of decision at the same sample, with the same statuses (levels,
    messages, isolated component, onset), and the same alarms."""
    assert [k for k, _ in fast.changes] == [k for k, _ in reference.changes]
    for (k, statuses), (_, expected) in zip(fast.changes, reference.changes, strict=True):
        assert statuses == expected, f'decision at sample {k}'
    assert fast.status_names == reference.status_names
    assert np.array_equal(fast.levels, reference.levels)
    assert np.array_equal(fast.alarms, reference.alarms)
    assert np.array_equal(fast.time_ns, reference.time_ns)


def compare_runs(chain, scenario):
    reference = closed_loop.run(chain.params, chain.bank, scenario)
    diagnosis = closed_loop.diagnose(chain.params, chain.bank, reference)
    simulation, residuals, fast_diagnosis = chain.run(scenario)
    expected = reference.simulation
    assert np.array_equal(simulation.time_s, expected.time_s)
    assert np.array_equal(simulation.ground_acceleration, expected.ground_acceleration)
    assert sorted(simulation.fault_active) == sorted(expected.fault_active)
    for name, active in expected.fault_active.items():
        assert np.array_equal(simulation.fault_active[name], active), name
    for name in ('measurement', 'command', 'applied_force', 'state'):
        assert_close(getattr(simulation, name), getattr(expected, name), name)
    assert residuals.shape == reference.residuals.shape
    for i in range(residuals.shape[1]):      # each observer on its own scale
        assert_close(residuals[:, i], reference.residuals[:, i], f'residual {i + 1}')
    assert_close(fast_diagnosis.evaluation, diagnosis.evaluation, 'J')
    assert_close(fast_diagnosis.threshold, diagnosis.threshold, 'Th')
    assert_same_diagnosis(fast_diagnosis, diagnosis)
    return diagnosis


@pytest.mark.parametrize('name', [name for name in shipped_scenarios()    # the ideal building's
                                  if not load_scenario(name).needs_mr_dampers])
def test_every_shipped_scenario_matches_the_python_chain(robust, name):
    diagnosis = compare_runs(robust, load_scenario(name))
    assert len(diagnosis.changes) >= 2       # warm-up, then decisions: something compared


@pytest.mark.parametrize(('stiffness_scale', 'damping_scale', 'fault'), [
    (0.8, 1.0, None), (1.25, 2.0, None),
    (0.9, 1.0, Fault('sensor_3', 'bias', start_s=3.0, magnitude=0.02)),
    (1.0, 1.0, Fault('actuator_2', 'additive', start_s=3.0, magnitude=2.0e4))])
def test_model_mismatch_episodes_match_the_python_chain(params, stiffness_scale,
                                                        damping_scale, fault):
    """The model_mismatch hypothesis (judged at an episode's first alarm) decided by the
    compiled chain as by the supervisor at every sample."""
    # the hypothesis alone (the default tracking removes the mismatch's alarms it decides on)
    on = dict(params, **{'supervisor.mismatch_hypothesis': True,
                         'supervisor.uncertainty_threshold': False})
    robust = fast_chain.FastChain(on, closed_loop.design(on))
    base = load_scenario('elcentro')
    scenario = dataclasses.replace(
        base, duration_s=5.0, faults=() if fault is None else (fault,),
        model_mismatch=dataclasses.replace(base.model_mismatch,
                                           stiffness_scale=stiffness_scale,
                                           damping_scale=damping_scale))
    diagnosis = compare_runs(robust, scenario)
    column = diagnosis.status_names.index('model_mismatch')
    if fault is None or fault.kind == 'bias':
        assert (diagnosis.levels[:, column] == 1).any()     # the hypothesis was exercised


@pytest.mark.parametrize(('stiffness_scale', 'fault'), [
    (0.8, None),
    (0.9, Fault('sensor_3', 'bias', start_s=3.0, magnitude=0.02)),
    (1.1, Fault('sensor_2', 'intermittent', 1.5, 0.02, 4.0, period_s=2.0, duty=0.3))])
def test_tracking_matches_the_python_chain(robust, stiffness_scale, fault):
    """The default uncertainty threshold with tracking: the compiled record functions and
    the recomputation where an episode stops the learning (and where it resumes after an
    episode that ends) decide as the supervisor does at every sample."""
    tracking = robust.supervisor.uncertainty
    assert tracking is not None and tracking.tracking_pole > 0      # the default
    base = load_scenario('elcentro')
    scenario = dataclasses.replace(
        base, duration_s=6.0, faults=() if fault is None else (fault,),
        model_mismatch=dataclasses.replace(base.model_mismatch,
                                           stiffness_scale=stiffness_scale))
    diagnosis = compare_runs(robust, scenario)
    fdi = diagnosis.levels[:, diagnosis.status_names.index('fdi')]
    if fault is None:
        assert (fdi[500:] == 0).all()       # tracked: 20 % softer and no alarm
    else:
        column = diagnosis.status_names.index(fault.component)
        assert (diagnosis.levels[:, column] == 2).any()     # isolated: the learning stopped
        if fault.kind == 'intermittent':    # an episode that ended: the learning resumed
            assert (diagnosis.levels[:, column] == 1).any()


@pytest.mark.parametrize('fault', [
    Fault('sensor_2', 'intermittent', 1.0, 0.015, 5.5, period_s=1.5, duty=0.4),
    Fault('sensor_1', 'bias', 1.0, 0.02, 2.0),
    Fault('actuator_3', 'additive', 1.0, 2.0e4, 2.0)])
def test_episodes_that_end_match_the_python_chain(robust, fault):
    """Isolated episodes that end (ERROR, then the latched WARN) and start again."""
    scenario = load_scenario('fault_free').replace(duration_s=6.0, faults=(fault,))
    diagnosis = compare_runs(robust, scenario)
    column = diagnosis.status_names.index(fault.component)
    ended = (diagnosis.levels[:, column] == 1).any()
    assert ended == fault.component.startswith('sensor')    # a damper's stays ERROR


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


def weak_elcentro(peak_m_s2: float, fault: Fault, duration_s: float = 5.0):
    base = load_scenario('elcentro')
    return base.replace(duration_s=duration_s, faults=(fault,), ground_motion=dataclasses.replace(
        base.ground_motion, peak_m_s2=peak_m_s2))


@pytest.mark.parametrize('scenario', [
    load_scenario('fault_free').replace(duration_s=3.0, faults=(
        Fault('sensor_1', 'bias', 1.5, 0.02),)),                 # quiet: the paper rows count
    load_scenario('elcentro_sensor_fault').replace(duration_s=6.0),
    # e_y crosses the quiet rows' level (5 mm/s) at 2-2.2 s: their Th_i goes to +inf
    weak_elcentro(0.1, Fault('sensor_1', 'intermittent', 2.0, 0.01, period_s=0.5, duty=0.5)),
    weak_elcentro(0.2, Fault('actuator_1', 'additive', 2.1, 3.0e4))])
def test_both_banks_match_the_python_chain(both, scenario):
    """uio.bank: both (16 rows, the paper rows' threshold +inf while the building shakes)."""
    diagnosis = compare_runs(both, scenario)
    assert len(diagnosis.changes) >= 3


def test_both_banks_decisions_on_synthetic_records(both):
    """Synthetic records whose e_y crosses the quiet rows' level in and out of episodes."""
    rng = np.random.default_rng(12)
    quiet_rows = both.supervisor.evaluation.quiet_only
    off_in_episode = off_outside = 0
    for trial in range(8):
        config = both.supervisor
        if trial % 2:
            config = dataclasses.replace(
                config, episode_timeout_ns=int(rng.integers(5, 300)) * 1_000_000,
                confirm_time_ns=int(rng.integers(0, 100)) * 1_000_000,
                episode_hold_ns=int(rng.integers(1, 300)) * 1_000_000)
        record = synthetic_record(rng, config)
        expected = supervise(config, *record)
        assert_same_diagnosis(supervise_fast(config, *record), expected)
        off = np.isinf(expected.threshold[:, quiet_rows]).all(axis=1)
        episode = expected.levels[:, expected.status_names.index('fdi')] == 1
        off_in_episode += int((off & episode).sum())
        off_outside += int((off & ~episode).sum())
    assert off_in_episode > 0 and off_outside > 0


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


@pytest.mark.parametrize('kind', ['robust', 'both'])
def test_unheld_threshold_is_the_supervisors_formula_bit_for_bit(request, kind):
    robust = request.getfixturevalue(kind)
    run = robust.run(load_scenario('elcentro_actuator_fault'))
    unheld = evaluate(robust.supervisor, run.residuals, run.simulation.measurement,
                      run.simulation.command)
    previous_y = np.concatenate([[0.0], unheld.output_excitation[:-1]])
    previous_u = np.concatenate([[0.0], unheld.input_excitation[:-1]])
    expected = threshold(robust.supervisor.evaluation, previous_y, previous_u)
    assert np.array_equal(unheld.threshold, expected)
    bits = (robust.supervisor.evaluation.usable & (unheld.evaluation > expected)) @ (
        1 << np.arange(expected.shape[1]))
    assert np.array_equal(unheld.alarm_mask, bits) and bits.any()


def synthetic_record(rng, config, n=5000):
    """Residual noise of the calibrated covariance (from the whitening: r = W_i^+ z) with
    bursts on random observer subsets (episodes, isolations, timeouts) and stretches of
    large response (shaking on and off)."""
    residuals = np.zeros((n, config.evaluation.n_observers, 3))
    for i, whitening in enumerate(config.evaluation.whitening):
        residuals[:, i] = rng.standard_normal((n, whitening.shape[0])) @ np.linalg.pinv(
            whitening).T
    for _ in range(rng.integers(0, 25)):
        start = rng.integers(0, n - 10)
        observers = rng.random(residuals.shape[1]) < 0.4
        residuals[start:start + rng.integers(1, 400), observers] *= rng.uniform(1, 4)
    measurement = 1e-4 * rng.standard_normal((n, 3))
    for _ in range(rng.integers(0, 4)):
        start = rng.integers(0, n - 10)
        measurement[start:start + rng.integers(1, 2000)] *= rng.uniform(1, 300)
    command = rng.standard_normal((n, 3)) * rng.choice([1e-3, 1e-2, 0.05])
    return np.arange(n, dtype=np.int64) * 1_000_000, residuals, measurement, command


def test_supervisor_decisions_on_synthetic_records(robust):
    rng = np.random.default_rng(11)
    seen = set()
    for trial in range(18):
        config = robust.supervisor
        if trial % 3 == 1:     # a latched fault is released after a quiet stretch
            config = dataclasses.replace(config, release_time_ns=int(
                rng.integers(1, 500)) * 1_000_000)
        elif trial % 3 == 2:   # short episodes, nested signatures confirmed, short holds
            config = dataclasses.replace(
                config, episode_timeout_ns=int(rng.integers(5, 300)) * 1_000_000,
                confirm_time_ns=int(rng.integers(0, 100)) * 1_000_000,
                episode_hold_ns=int(rng.integers(1, 300)) * 1_000_000)
        record = synthetic_record(rng, robust.supervisor)
        expected = supervise(config, *record)
        assert_same_diagnosis(supervise_fast(config, *record), expected)
        if trial == 0:         # residuals as run_bank gives them: one (N, p) per observer
            time_ns, residuals, measurement, command = record
            as_list = list(residuals.transpose(1, 0, 2))
            assert_same_diagnosis(supervise_fast(config, time_ns, as_list, measurement,
                                                 command), expected)
        seen |= {s.message.split(' (')[0].split(':')[0]
                 for _, statuses in expected.changes for s in statuses if s.name == 'fdi'}
    assert {'fault isolated', 'fault detected, not isolated', 'no fault',
            'fault episode ended'} <= seen


def test_records_with_bad_samples_go_through_supervise(robust):
    time_ns, residuals, measurement, command = synthetic_record(np.random.default_rng(5),
                                                                robust.supervisor, 2000)
    residuals[700, 2, 1] = np.nan
    gap = np.concatenate([time_ns[:1200], time_ns[1200:] + 50_000_000])   # 50 missing
    for record in ((time_ns, residuals, measurement, command),
                   (gap, np.nan_to_num(residuals), measurement, command)):
        expected = supervise(robust.supervisor, *record)
        fast = supervise_fast(robust.supervisor, *record)
        assert_same_diagnosis(fast, expected)
        assert np.array_equal(fast.evaluation, expected.evaluation, equal_nan=True)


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
