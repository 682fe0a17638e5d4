"""Leakage of a large fault into the observers decoupled from it, when the model is off.

The decoupling of a UIO from its unknown input is exact for the nominal model only. With
the building 5 % stiffer than the model, a 100 kN step of damper 1 in El Centro's quiet tail
reaches the actuator-1 observer at ~1.2 x its threshold while the observers that see the
fault reach ~600 x (30 kN in the strong motion does the same):
that one alarm excluded actuator_1, and the robust bank (where sensor_1 and actuator_1
share their low-frequency signature, and the isolation tells them apart only through gains
of 3e-4-7e-4 of the best) named sensor_1. ``supervisor.sensitivity_ratio`` drops such weak
sensitivities from the structure the isolation uses, ``supervisor.leakage_ratio`` counts
an alarm only when it is at least that fraction of the sample's largest.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_fast_chain import compare_runs

from building_sim.scenario import Fault, ModelMismatch, load_scenario
from fdi_evaluation import closed_loop, fast_chain
from fdi_supervisor.evaluation import leakage_threshold
from sil_common.parameters import load_parameters

CALIBRATED = {'supervisor.uncertainty_threshold': False}   # the calibrated thresholds


@pytest.fixture(scope='module')
def scenario():
    # one of the map campaign's runs (docs/evaluation.md): El Centro's strong motion
    base = load_scenario('elcentro')
    return dataclasses.replace(
        base, duration_s=4.0, sensor_noise=dataclasses.replace(base.sensor_noise, seed=1),
        faults=(Fault('actuator_1', 'additive', start_s=3.0, magnitude=3.0e4),),
        model_mismatch=ModelMismatch(stiffness_scale=1.05))


def _isolated(params, scenario):
    bank = closed_loop.design(params)
    run = closed_loop.run(params, bank, scenario)
    diagnosis = closed_loop.diagnose(params, bank, run)
    names = diagnosis.status_names
    return {names[j] for j in np.flatnonzero((diagnosis.levels == 2).any(axis=0))
            if names[j] != 'fdi'}, diagnosis


def test_leakage_threshold_is_the_formula_per_sample():
    rng = np.random.default_rng(3)
    evaluation = rng.uniform(0, 50, (200, 8))
    threshold = rng.uniform(0.5, 2, (200, 8))
    usable = np.array([True] * 7 + [False])
    got = leakage_threshold(threshold, evaluation, usable, 0.05)
    for k in range(200):
        largest = max(evaluation[k, j] / threshold[k, j] for j in range(8) if usable[j])
        for i in range(8):
            assert got[k, i] == threshold[k, i] * max(1.0, 0.05 * largest)
        # one sample at a time (the node's path) gives the same numbers
        assert np.array_equal(leakage_threshold(threshold[k], evaluation[k], usable, 0.05),
                              got[k])
    assert leakage_threshold(threshold, evaluation, usable, 0.0) is threshold


def test_a_leaking_large_fault_names_no_wrong_component(scenario):
    # the rules on the calibrated thresholds, where the leak names a wrong component; the
    # default (uncertainty threshold on) checked last
    default = load_parameters(None, {'uio.bank': 'robust'})
    params = dict(default, **CALIBRATED)
    paper_rules = {'supervisor.sensitivity_ratio': 0.0, 'supervisor.leakage_ratio': 0.0}
    named_before, _ = _isolated(dict(params, **paper_rules), scenario)
    named, diagnosis = _isolated(params, scenario)
    assert named_before == {'sensor_1'}        # the failure these rules are for
    assert named <= {'actuator_1'}             # no wrong name with the shipped ones
    assert _isolated(default, scenario)[0] <= {'actuator_1'}    # nor with the default
    # and it is still detected at once: the largest alarm is not raised by the rules
    fdi = diagnosis.status_names.index('fdi')
    first = np.flatnonzero(diagnosis.levels[:, fdi] >= 1)
    onset = np.searchsorted(diagnosis.time_ns, 3_000_000_000)
    assert first[first >= onset][0] - onset <= 10


def test_weak_sensitivities_are_dropped_from_the_isolation_structure():
    """The robust bank sees sensor_1 in the actuator-1 observer and actuator_1 in the
    sensor-1 observer at < 1e-3 of their best observers: with the ratio 0.01 the two
    columns are equal (the pair cannot be told apart), every other entry is kept."""
    params = load_parameters(None, {'uio.bank': 'robust'})
    bank = closed_loop.design(params)
    config = closed_loop.supervisor_config(params, bank)
    relative = bank.peak_gain / bank.peak_gain.max(axis=0)
    expected = bank.structure & (relative >= 0.01)
    assert np.array_equal(config.structure, expected)
    dropped = np.argwhere(bank.structure & ~config.structure)
    names = bank.fault_names
    assert sorted((int(i) + 1, names[j]) for i, j in dropped) == [(1, 'sensor_1'),
                                                                   (5, 'actuator_1')]
    column = names.index
    assert np.array_equal(config.structure[:, column('sensor_1')],
                          config.structure[:, column('actuator_1')])


def test_the_compiled_chain_decides_the_leakage_rule_as_the_supervisor(scenario):
    params = load_parameters(None, {'uio.bank': 'robust', 'supervisor.leakage_ratio': 0.01})
    chain = fast_chain.FastChain(params, closed_loop.design(params))
    compare_runs(chain, scenario)


def test_a_bad_ratio_is_one_line():
    from sil_common.parameters import ParameterError
    for key in ('leakage_ratio', 'sensitivity_ratio'):
        params = load_parameters(None, {f'supervisor.{key}': 1.5})
        with pytest.raises(ParameterError, match=f'supervisor.{key}: must be in'):
            closed_loop.supervisor_config(params, closed_loop.design(params))


def test_a_late_name_is_refused_after_the_isolation_window():
    """One of the map's runs: a 2 mm/s bias on sensor 2 in the strong motion, the building
    5 % softer than the model. Detected at once but not isolated, its episode stayed open
    and gathered the mismatch's alarms until, 1.9 s after the onset, the pattern fitted
    actuator_2. With the 1 s window no component is named then."""
    base = load_scenario('elcentro')
    scenario = dataclasses.replace(
        base, duration_s=5.0, sensor_noise=dataclasses.replace(base.sensor_noise, seed=3),
        faults=(Fault('sensor_2', 'bias', start_s=3.0, magnitude=2.0e-3),),
        model_mismatch=ModelMismatch(stiffness_scale=0.95))
    params = load_parameters(None, {'uio.bank': 'robust', **CALIBRATED})
    named_without, _ = _isolated(dict(params, **{'supervisor.isolation_window_s': 0.0}),
                                 scenario)
    named, diagnosis = _isolated(params, scenario)
    assert named_without == {'actuator_2'}
    assert named <= {'sensor_2'}
    fdi = diagnosis.status_names.index('fdi')
    onset = np.searchsorted(diagnosis.time_ns, 3_000_000_000)
    assert (diagnosis.levels[onset:, fdi] >= 1).any()      # still detected


def test_one_sample_gives_the_record_path_s_bits():
    """The supervisor's step takes the rule on Python floats (one sample): the same bits
    as the array path of a record, for usable and unusable observers, thresholds switched
    off (+inf), ratios below and above 1 / lambda, and non-finite ratios (array path)."""
    rng = np.random.default_rng(3)
    n_obs = 8
    usable = np.ones(n_obs, dtype=bool)
    usable[[2, 5]] = False
    compared = scaled = 0
    for trial in range(400):
        threshold = rng.uniform(1e-5, 1e-3, n_obs)
        evaluation = threshold * rng.choice([0.1, 1.0, 50.0, 900.0], n_obs) \
            * rng.uniform(0.5, 1.5, n_obs)
        if trial % 3 == 0:
            threshold[rng.integers(n_obs)] = np.inf       # a quiet row switched off
        if trial % 50 == 7:
            threshold[2] = 0.0                             # unusable: its 0/0 is masked
            evaluation[2] = 0.0
        if trial % 50 == 11:
            threshold[0] = 0.0                             # usable, J/0: the array path
        for ratio in (0.0, 0.01, 0.2):
            with np.errstate(divide='ignore', invalid='ignore'):
                one = leakage_threshold(threshold, evaluation, usable, ratio)
                record = leakage_threshold(threshold[None], evaluation[None], usable, ratio)[0]
            assert one.shape == (n_obs,)
            assert np.array_equal(one, record, equal_nan=True), (trial, ratio)
            compared += 1
            scaled += int(not np.array_equal(one, threshold, equal_nan=True))
    assert compared == 1200 and scaled > 100     # the rule raised many thresholds
