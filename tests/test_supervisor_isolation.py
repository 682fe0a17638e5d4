"""Isolation on every column of synthetic structure matrices, and the supervisor's data rules."""

import itertools

import numpy as np
import pytest

from fdi_supervisor.evaluation import EvaluationConstants
from fdi_supervisor.isolation import DETECTED, EXCITATION, ISOLATED, QUIET, Isolator
from fdi_supervisor.supervisor import (
    ERROR,
    OK,
    STALE,
    WARN,
    Supervisor,
    SupervisorConfig,
    supervise,
)

NAMES = ('actuator_1', 'actuator_2', 'actuator_3', 'sensor_1', 'sensor_2', 'sensor_3',
         'ground_motion')
MS = 1_000_000


def paper_structure():
    """Observers 1-3 blind to actuator i, 4 to the ground motion, 5-7 to sensor j, 8 blind."""
    s = np.ones((8, 7), bool)
    for i in range(3):
        s[i, i] = False
        s[4 + i, 3 + i] = False
    s[3, 6] = False
    s[7] = False
    return s, np.array([True] * 7 + [False])


def robust_structure():
    """Every observer also blind to the ground motion but 8; observer 4 sees all faults;
    sensor_3 and actuator_3 given the same signature (not isolable)."""
    s, _ = paper_structure()
    s[:, 6] = False
    s[7] = True
    s[6, 5] = True
    s[2, 2] = True
    s[:, 2] = s[:, 5]
    return s, np.ones(8, bool)


def isolator(structure, usable, **kw):
    return Isolator(structure, NAMES, usable, sample_time_ns=MS,
                    confirm_time_ns=kw.get('confirm', 50 * MS),
                    episode_timeout_ns=kw.get('timeout', 1000 * MS),
                    release_time_ns=kw.get('release', 0))


def expected_isolable(structure, usable, j):
    """Independent rule: a fault column is isolable iff its usable signature is non-zero
    and equals no other fault column; ``nested``: another column contains it, so the
    pattern must first stay unchanged for the confirmation time."""
    column = structure[usable, j]
    others = [structure[usable, k] for k in range(6) if k != j]
    isolable = column.any() and not any(np.array_equal(column, o) for o in others)
    nested = any(np.all(o >= column) for o in others)
    return isolable, nested


@pytest.mark.parametrize('make', [paper_structure, robust_structure])
@pytest.mark.parametrize('j', range(6))
def test_every_fault_column_isolates_its_component_or_says_not_isolated(make, j):
    structure, usable = make()
    iso = isolator(structure, usable)
    alarms = structure[:, j] & usable
    states = [iso.step(k * MS, alarms, False) for k in range(1, 100)]
    final = states[-1]
    isolable, nested = expected_isolable(structure, usable, j)
    if isolable:
        assert final.state == ISOLATED and final.fault == NAMES[j]
        first = next(k for k, s in enumerate(states) if s.state == ISOLATED)
        assert first == (50 if nested else 0)   # nested: after the confirmation time
    else:
        assert final.state == DETECTED and NAMES[j] in final.candidates
    assert final.onset_ns == MS


@pytest.mark.parametrize('j', range(6))
def test_a_pattern_growing_bit_by_bit_never_isolates_the_wrong_component(j):
    structure, usable = paper_structure()
    rng = np.random.default_rng(j)
    bits = np.nonzero(structure[:, j] & usable)[0]
    for order in itertools.islice(itertools.permutations(bits), 0, 720, 37):
        iso = isolator(structure, usable)
        alarms = np.zeros(8, bool)
        for k, bit in enumerate(order, 1):
            alarms = np.zeros(8, bool)
            alarms[bit] = True          # one observer at a time: the pattern is the union
            state = iso.step(k * MS, alarms, bool(rng.integers(2)))
            assert state.state != ISOLATED or state.fault == NAMES[j]
        assert state.state == ISOLATED and state.fault == NAMES[j]


def test_ground_motion_column_is_excitation_when_shaking_and_not_a_fault():
    structure, usable = paper_structure()
    iso = isolator(structure, usable)
    alarms = structure[:, 6] & usable
    for k in range(1, 200):
        state = iso.step(k * MS, alarms, True)
        assert state.state == EXCITATION and state.fault is None
    quiet = isolator(structure, usable)
    assert quiet.step(MS, np.zeros(8, bool), False).state == QUIET
    assert quiet.step(2 * MS, np.zeros(8, bool), True).state == EXCITATION


def test_pattern_matching_no_column_is_detected_not_isolated():
    structure, usable = paper_structure()
    iso = isolator(structure, usable)
    state = iso.step(MS, np.ones(8, bool), False)
    assert state.state == DETECTED and state.candidates == ()


def test_isolation_latches_and_release_rule():
    structure, usable = paper_structure()
    latched = isolator(structure, usable)
    released = isolator(structure, usable, release=200 * MS)
    alarms = structure[:, 3] & usable
    for iso in (latched, released):
        iso.step(MS, alarms, False)
    silent = np.zeros(8, bool)
    for k in range(2, 400):
        a, b = latched.step(k * MS, silent, False), released.step(k * MS, silent, False)
        assert a.state == ISOLATED and a.fault == 'sensor_1'
        assert (b.state == ISOLATED) == (k - 1 < 200)


def test_unisolated_episode_ends_after_timeout():
    structure, usable = paper_structure()
    iso = isolator(structure, usable, timeout=100 * MS)
    one = np.zeros(8, bool)
    one[0] = True
    assert iso.step(MS, one, False).state == DETECTED
    silent = np.zeros(8, bool)
    states = [iso.step(k * MS, silent, False).state for k in range(2, 200)]
    assert states[98] == DETECTED and states[99] == QUIET


# ---- Supervisor: warm-up, bad data, step == batch ------------------------------------

def config(structure, usable, warmup=20, window=5):
    n_obs, p = structure.shape[0], 3
    evaluation = EvaluationConstants(
        whitening=tuple(np.eye(p) / 1e-4 if usable[i] else np.zeros((0, p))
                        for i in range(n_obs)),
        noise_threshold=np.full(n_obs, 3.0), output_gain=np.full(n_obs, 10.0),
        input_gain=np.zeros(n_obs), usable=usable, window_samples=window,
        excitation_time_constant_s=0.05, sample_time_s=1e-3)
    return SupervisorConfig(evaluation=evaluation, structure=structure, required=structure,
                            fault_names=NAMES, sample_time_ns=MS, warmup_samples=warmup,
                            max_gap_samples=3, confirm_time_ns=50 * MS,
                            episode_timeout_ns=500 * MS, release_time_ns=0,
                            ground_motion_level_m_s=1e-2)


def synthetic_record(structure, fault=3, n=600, onset=300, seed=0):
    rng = np.random.default_rng(seed)
    r = rng.normal(scale=1e-4, size=(n, 8, 3))
    r[onset:, structure[:, fault]] += 2e-3          # a fault seen by its signature
    y = rng.normal(scale=1e-4, size=(n, 3))
    u = rng.normal(size=(n, 3))
    return np.arange(1, n + 1) * MS, r, y, u


def test_step_equals_batch_with_bad_samples_and_reports_the_fault():
    structure, usable = paper_structure()
    cfg = config(structure, usable)
    t, r, y, u = synthetic_record(structure)
    r[100, 2, 1] = np.nan                 # invalid sample: STALE and warm-up again
    y[150] = np.inf
    t = t.copy()
    t[200] = t[199]                       # out of order: ignored
    t[250:] += 10 * MS                    # a gap of 10 samples > max_gap: warm-up
    record = supervise(cfg, t, r, y, u)
    supervisor = Supervisor(cfg)
    for k in range(len(t)):
        d = supervisor.step(t[k], r[k], y[k], u[k])
        assert [s.level for s in d.statuses] == list(record.levels[k]), k
        assert d.statuses == record.statuses_at(k), k
        assert np.array_equal(d.evaluation, record.evaluation[k], equal_nan=True), k
        assert np.array_equal(d.threshold, record.threshold[k], equal_nan=True), k
    names = record.status_names
    fdi = record.levels[:, names.index('fdi')]
    assert np.all(fdi[:20] == STALE)              # warm-up
    assert fdi[100] == STALE and fdi[150] == STALE and fdi[200] == STALE
    assert np.all(fdi[250:270] == STALE) and fdi[270] == OK   # warm-up: 20 samples
    assert np.all(fdi[151:171] == STALE) and fdi[171] == OK
    assert fdi[20] == OK
    sensor_1 = record.levels[:, names.index('sensor_1')]
    assert sensor_1[299] == OK and sensor_1[300] == ERROR
    assert np.all(record.levels[300:, names.index('actuator_1')] == OK)
    final = record.statuses_at(len(t) - 1)
    status = {s.name: s for s in final}
    assert status['sensor_1'].message.startswith('fault isolated: sensor_1')
    assert dict(status['sensor_1'].values)['onset_time'] == f'{t[300] / 1e9:.3f}'
    assert status['ground_motion'].level == OK


def test_nan_everywhere_and_wrong_sizes_never_crash_nor_isolate():
    structure, usable = paper_structure()
    supervisor = Supervisor(config(structure, usable))
    inputs = [(np.full((8, 3), np.nan), np.zeros(3), np.zeros(3)),
              (np.zeros((7, 3)), np.zeros(3), np.zeros(3)),
              (np.zeros((8, 3)), np.zeros(2), np.zeros(3)),
              ([[1, 2], [3]], np.zeros(3), np.zeros(3)),
              (None, None, None)]
    for k, (r, y, u) in enumerate(inputs * 10, 1):
        d = supervisor.step(k * MS, r, y, u)
        assert all(s.level == STALE for s in d.statuses)
        assert d.status('fdi').message


def test_fault_during_shaking_reports_ground_motion_as_warn_not_fault():
    structure, usable = paper_structure()
    cfg = config(structure, usable)
    t, r, y, u = synthetic_record(structure, fault=0)
    y += 0.05                                     # shaking building
    record = supervise(cfg, t, r, y, u)
    names = record.status_names
    assert record.levels[200, names.index('ground_motion')] == WARN
    assert record.levels[200, names.index('fdi')] == OK
    # the adaptive part (10 * e_y ~ 0.9) still lets the fault through
    assert record.levels[-1, names.index('actuator_1')] == ERROR
