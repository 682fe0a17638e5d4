"""Episodes, not only latches (issue 12, point 6): an isolated fault is ERROR while its
residuals say it is present, then a latched WARN "occurred at t, for d" until reset; the
next episode is ERROR again with the episode count up."""

import numpy as np
import pytest

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop as offline
from fdi_evaluation.fast_supervisor import supervise_fast
from fdi_supervisor.isolation import ISOLATED, QUIET, EndedEpisode, Isolator
from fdi_supervisor.supervisor import (
    ERROR,
    OK,
    WARN,
    Supervisor,
    make_supervisor_config,
    persistent_faults,
    supervise,
)
from sil_common.parameters import load_parameters

NAMES = ('actuator_1', 'actuator_2', 'sensor_1', 'sensor_2', 'ground_motion')
MS = 1_000_000
ONSET_TOLERANCE_S = 0.005    # quiet building, faults of 10-20 mm/s: seen at once
# the last alarm trails the fault's end: the residual decays with the observer dynamics
# after the bias is removed (measured 0.37-0.51 s for 10-20 mm/s on the robust bank with
# the calibrated thresholds; 0.70 s with the default uncertainty thresholds, which have no
# excitation term a_i e_y for the decaying bias to raise)
END_LAG_S = 0.75


def structure():
    """Observer i blind to fault i (i = 1..4), observer 5 sees every fault: the whole
    signature of a fault isolates it at its first alarm."""
    s = np.ones((5, 5), bool)
    for i in range(4):
        s[i, i] = False
    s[:, 4] = False
    return s


def isolator(hold_ms, ending=('sensor_1', 'sensor_2')):
    return Isolator(structure(), NAMES, np.ones(5, bool), sample_time_ns=MS,
                    confirm_time_ns=50 * MS, episode_timeout_ns=1000 * MS,
                    hold_time_ns=hold_ms * MS, ending_faults=ending)


def expected_episodes(alarm_samples, hold):
    """Independent reading of an alarm sequence: stretches of alarms joined while the gap
    from one's last alarm to the next's first is at most ``hold`` samples (an alarm at
    the sample the hold expires keeps the episode); (first, last) alarm of each."""
    episodes = []
    for k in alarm_samples:
        if episodes and k - episodes[-1][1] <= hold:
            episodes[-1][1] = k
        else:
            episodes.append([k, k])
    return [tuple(e) for e in episodes]


@pytest.mark.parametrize('seed', range(6))
def test_isolator_episodes_follow_the_alarm_sequence(seed):
    rng = np.random.default_rng(seed)
    hold = int(rng.integers(5, 200))
    n = 6000
    fault_column = 3                          # sensor_2: the signature persists, it ends
    alarms = np.zeros((n, 5), bool)
    for _ in range(int(rng.integers(1, 12))):
        start = int(rng.integers(0, n - 300))
        length = int(rng.integers(1, 300))
        alarms[start:start + length] = structure()[:, fault_column]
        if rng.random() < 0.5:                # a gap of exactly the hold time: still one
            alarms[min(start + length + hold - 1, n - 1)] = structure()[:, fault_column]
    iso = isolator(hold)
    states = [iso.step(k * MS, alarms[k], False) for k in range(n)]
    alarm_samples = np.flatnonzero(alarms.any(axis=1))
    expected = expected_episodes(alarm_samples, hold)
    assert iso.ended_episodes == tuple(EndedEpisode('sensor_2', a * MS, b * MS)
                                       for a, b in expected if b + hold < n)
    for k, state in enumerate(states):      # ERROR inside an episode and its hold, else not
        inside = any(a <= k < b + hold for a, b in expected)
        assert (state.state == ISOLATED) == inside, k
        if inside:
            assert state.fault == 'sensor_2'
        else:
            assert state.state == QUIET
        assert state.ended == tuple(EndedEpisode('sensor_2', a * MS, b * MS)
                                    for a, b in expected if b + hold <= k)
    iso.reset()
    assert iso.ended_episodes == () and iso.latched_fault is None


def test_a_transient_signature_stays_isolated_until_reset():
    """actuator_1 is not among the ending faults (zero DC gain): silent residuals do not
    show that it ended, so it stays isolated; a reset clears it."""
    iso = isolator(10)
    column = structure()[:, 0]
    for k in range(2000):
        state = iso.step(k * MS, column if k < 5 else np.zeros(5, bool), False)
    assert state.state == ISOLATED and state.fault == 'actuator_1' and state.ended == ()
    iso.reset()
    assert iso.step(2000 * MS, np.zeros(5, bool), False).state == QUIET
    # the hold time 0 (the default) keeps every isolation: the behaviour before episodes
    never = isolator(0, ending=None)
    for k in range(3000):
        state = never.step(k * MS, structure()[:, 2] if k < 5 else np.zeros(5, bool), False)
    assert state.state == ISOLATED and never.ended_episodes == ()


def test_persistent_faults_from_the_bank_gains():
    params = load_parameters()
    for kind in ('robust', 'paper'):
        bank = offline.design(dict(params, **{'uio.bank': kind}))
        sensitive = bank.structure & bank.usable[:, None]
        # independent: a fault persists if some usable sensitive observer has DC/peak > 1 %
        ratio = np.where(sensitive, bank.dc_gain / np.where(bank.peak_gain > 0,
                                                              bank.peak_gain, 1.0), 0.0)
        expected = tuple(name for j, name in enumerate(bank.fault_names)
                         if name != 'ground_motion' and ratio[:, j].max() > 0.01)
        assert persistent_faults(sensitive, bank.fault_names, bank.dc_gain,
                                 bank.peak_gain) == expected
        assert expected == ('sensor_1', 'sensor_2', 'sensor_3')    # dampers: zero DC gain
    with pytest.raises(ValueError, match='dc_gain'):
        make_supervisor_config(
            residual_covariance_m2_s2=np.eye(1)[None], noise_threshold=[1.0],
            output_gain_s_per_m=[0.0], input_gain_per_N=[0.0], structure=[[True, True]],
            fault_names=('sensor_1', 'ground_motion'), sample_time_s=1e-3, window_s=0.01,
            excitation_time_constant_s=0.2, warmup_s=0.5, max_gap_samples=10,
            confirm_time_s=0.05, episode_timeout_s=1.0, release_time_s=0.0,
            ground_motion_level_m_s=5e-3, dc_gain=[[1.0, 0.0]])


# ---- the closed loop (robust bank, quiet building) ------------------------------------------

@pytest.fixture(scope='module')
def chain():
    params = load_parameters()
    bank = offline.design(params)
    return params, bank, offline.supervisor_config(params, bank)


def closed_loop(chain, faults, duration_s):
    params, bank, config = chain
    scenario = load_scenario('fault_free').replace(duration_s=duration_s, faults=faults)
    run = offline.run(params, bank, scenario)
    return run, (run.time_ns, run.residuals, run.simulation.measurement,
                 run.simulation.command)


def status_runs(record, name):
    """(first sample, last sample + 1, status) of each stretch of one status."""
    column = record.status_names.index(name)
    out = []
    bounds = [k for k, _ in record.changes] + [record.time_ns.size]
    for (k, statuses), end in zip(record.changes, bounds[1:], strict=True):
        status = statuses[column]
        if out and out[-1][2] == status:
            out[-1] = (out[-1][0], end, status)
        else:
            out.append((k, end, status))
    return out


def check_episodes(record, config, component, truth):
    """Each (start_s, end_s) of ``truth``: ERROR from its onset while its alarms last and
    the hold time after, then the latched WARN with onset, end, duration and count."""
    t = record.time_ns / 1e9
    hold_s = config.episode_hold_ns / 1e9
    runs = [(k, end, s) for k, end, s in status_runs(record, component) if s.level != OK]
    errors = [r for r in runs if r[2].level == ERROR]
    assert len(errors) == len(truth)
    alarm = record.alarms.any(axis=1)
    for number, ((start_s, end_s), (k0, k1, error)) in enumerate(
            zip(truth, errors, strict=True), 1):
        values = dict(error.values)
        onset = float(values['onset_time'])
        assert abs(onset - start_s) <= ONSET_TOLERANCE_S
        assert t[k0] - start_s <= 0.02                      # isolated within 20 ms
        # the WARN that follows: the last alarm of the episode, the hold time before it
        warn_k, _, warn = next(r for r in runs if r[0] == k1)
        assert warn.level == WARN
        assert warn.message.startswith(f'fault ended: occurred at {onset:.3f} s, for ')
        got = dict(warn.values)
        last_alarm = k0 + np.flatnonzero(alarm[k0:k1])[-1]
        assert got['end_time'] == f'{t[last_alarm]:.3f}'
        assert got['onset_time'] == f'{onset:.3f}'
        assert got['duration'] == f'{t[last_alarm] - onset:.3f}'
        assert got['episodes'] == str(number)
        assert end_s <= float(got['end_time']) <= end_s + END_LAG_S
        assert abs(t[warn_k] - (t[last_alarm] + hold_s)) < 0.5e-3   # ends after the hold
        if number > 1:
            assert values['episodes'] == str(number)
            assert f'episode {number})' in error.message
        else:
            assert 'episodes' not in values     # the first episode: reported as before
    return runs


def test_an_intermittent_sensor_fault_is_reported_episode_by_episode(chain):
    """sensor_2, 15 mm/s on for 2 s every 4 s: three episodes, each ERROR at its onset and
    a latched WARN after it, counted 1, 2, 3; the compiled chain decides the same."""
    params, bank, config = chain
    fault = Fault('sensor_2', 'intermittent', 2.0, 0.015, 12.5, period_s=4.0, duty=0.5)
    run, record = closed_loop(chain, (fault,), 14.0)
    diagnosis = supervise(config, *record)
    # the truth: the injector's own on/off answer at every sample (bias applied or not)
    t = run.time_ns / 1e9
    active = np.array([fault.active(time_s) for time_s in t], dtype=int)
    edges = np.diff(np.concatenate([[0], active, [0]]))
    truth = list(zip(t[edges[:-1] == 1], t[np.flatnonzero(edges[1:] == -1)] + 1e-3,
                     strict=True))
    assert len(truth) == 3 and np.allclose(truth, [(2, 4), (6, 8), (10, 12)])
    check_episodes(diagnosis, config, 'sensor_2', truth)
    summary = status_runs(diagnosis, 'fdi')[-1][2]
    assert summary.level == WARN and dict(summary.values)['episodes'] == '3'
    for name in ('actuator_1', 'actuator_2', 'actuator_3', 'sensor_1', 'sensor_3'):
        assert not (diagnosis.levels[:, diagnosis.status_names.index(name)] == ERROR).any()
    fast = supervise_fast(config, *record)
    assert fast.changes == diagnosis.changes
    assert np.array_equal(fast.levels, diagnosis.levels)


def test_a_fault_that_ends_goes_error_then_latched_warn_until_reset(chain):
    params, bank, config = chain
    fault = Fault('sensor_3', 'bias', 3.0, 0.01, 5.0)
    _, record = closed_loop(chain, (fault,), 9.0)
    diagnosis = supervise(config, *record)
    runs = check_episodes(diagnosis, config, 'sensor_3', [(3.0, 5.0)])
    warn = runs[-1][2]
    assert float(dict(warn.values)['duration']) == pytest.approx(2.0, abs=END_LAG_S)
    assert runs[-1][1] == record[0].size                  # latched to the end of the run
    # an operator's reset at 8 s clears it: every status OK from there
    reset = supervise(config, *record, reset_at_ns=[8 * 10**9])
    k = int(np.searchsorted(record[0], 8 * 10**9))
    assert np.array_equal(reset.levels[:k], diagnosis.levels[:k])
    assert (reset.levels[k:] == OK).all()
    assert reset.statuses_at(k)[-1].message == 'no fault'
    # the same with Supervisor.reset() between steps
    supervisor = Supervisor(config)
    for j in range(k):
        supervisor.step(record[0][j], record[1][j], record[2][j], record[3][j])
    assert supervisor.step(record[0][k], record[1][k], record[2][k], record[3][k]).status(
        'sensor_3').level == WARN
    supervisor.reset()
    after = supervisor.step(record[0][k + 1], record[1][k + 1], record[2][k + 1],
                            record[3][k + 1])
    assert after.changed and all(s.level == OK for s in after.statuses)


def test_a_damper_fault_that_ends_stays_error_until_reset(chain):
    """A constant damper force has zero DC gain to the residuals: silence does not show
    that it ended, so it is not reported as ended; a reset clears it, and nothing is
    isolated again once the fault is gone."""
    params, bank, config = chain
    _, record = closed_loop(chain, (Fault('actuator_2', 'additive', 3.0, 2.0e4, 5.0),), 9.0)
    diagnosis = supervise(config, *record)
    column = diagnosis.status_names.index('actuator_2')
    first = diagnosis.first_time_s('actuator_2', ERROR)
    assert first == pytest.approx(3.0, abs=0.02)
    assert (diagnosis.levels[int(first * 1000):, column] == ERROR).all()
    reset = supervise(config, *record, reset_at_ns=[7 * 10**9])
    # every component and the summary OK (ground_motion reports the motion, not a latch)
    judged = [reset.status_names.index(name) for name in config.components + ['fdi']]
    assert (reset.levels[7000:, judged] == OK).all()
    assert (reset.levels[:7000] == diagnosis.levels[:7000]).all()
