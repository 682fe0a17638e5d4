"""The compiled supervisor (fdi_evaluation.fast_supervisor, in the fast chain) against the
supervisor the node runs (fdi_supervisor.supervisor.supervise), decision by decision:
synthetic records, both banks, episodes that end, the tracking, the model-mismatch
hypothesis, bad samples. The chains' simulation and bank: tests/test_fast_chain.py.
"""

import dataclasses

import numpy as np
import pytest
from fast_chain_support import (
    assert_same_diagnosis,
    chain_fixture,
    compare_runs,
    parameters_fixture,
    synthetic_record,
    weak_elcentro,
)

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop, fast_chain
from fdi_evaluation.fast_supervisor import evaluate, supervise_fast
from fdi_supervisor.evaluation import threshold
from fdi_supervisor.supervisor import supervise

params = parameters_fixture
robust = chain_fixture()
both = chain_fixture('both')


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
