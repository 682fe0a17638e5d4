"""The model-mismatch hypothesis (issue 12, point 1): never a wrong name.

The closed loop (compiled chain, the supervisor's own decisions) on fault-free El Centro
runs whose plant has a stiffness or damping other than the model's: no component may
ever be diagnosed ERROR, and every alarm is the ``model_mismatch`` WARN. The same runs
without the hypothesis (``mismatch_level_m_s`` None) name a healthy component: the test
is the difference. The isolator's rule on synthetic patterns: the hypothesis needs the
building to move and the pattern to lie within the damper directions, and sticks to its
episode.
"""

import dataclasses

import numpy as np
import pytest

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop, fast_chain
from fdi_evaluation.fast_supervisor import supervise_fast
from fdi_supervisor.isolation import ISOLATED, MISMATCH, Isolator
from fdi_supervisor.supervisor import ERROR, OK, SUMMARY, WARN, mismatch_signature
from sil_common.contract import MODEL_MISMATCH
from sil_common.parameters import load_parameters

# a coarse grid over the range of the issue; the full sweep is campaign/specs/mismatch.yaml
GRID = [(0.70, 0.5), (0.70, 2.0), (0.85, 1.0), (1.15, 1.0), (1.30, 0.5), (1.30, 2.0)]


@pytest.fixture(scope='module')
def chain():
    # the hypothesis is off by default (docs/supervisor.md says why): on here, with the
    # calibrated thresholds it decides on (the default tracking removes these alarms)
    params = load_parameters(overrides={'supervisor.mismatch_hypothesis': True,
                                        'supervisor.uncertainty_threshold': False})
    return fast_chain.FastChain(params, closed_loop.design(params))


@pytest.fixture(scope='module')
def default_chain():
    params = load_parameters()
    return fast_chain.FastChain(params, closed_loop.design(params))


def mismatched(stiffness_scale, damping_scale, seed=11, duration_s=5.0):
    base = load_scenario('elcentro')
    return dataclasses.replace(
        base, duration_s=duration_s,
        sensor_noise=dataclasses.replace(base.sensor_noise, seed=seed),
        model_mismatch=dataclasses.replace(base.model_mismatch, stiffness_scale=stiffness_scale,
                                           damping_scale=damping_scale))


def component_errors(record):
    return {name for j, name in enumerate(record.status_names)
            if name not in (SUMMARY, MODEL_MISMATCH) and (record.levels[:, j] == ERROR).any()}


@pytest.mark.parametrize(('stiffness_scale', 'damping_scale'), GRID)
def test_no_false_isolation_under_model_mismatch(chain, stiffness_scale, damping_scale):
    simulation, residuals, diagnosis = chain.run(mismatched(stiffness_scale, damping_scale))
    assert component_errors(diagnosis) == set()
    names = diagnosis.status_names
    summary = diagnosis.levels[:, names.index(SUMMARY)]
    mismatch = diagnosis.levels[:, names.index(MODEL_MISMATCH)]
    assert (summary == WARN).any(), 'the mismatch is this large: it alarms'
    # every alarm of these fault-free runs is the mismatch hypothesis, never another WARN
    assert np.array_equal(summary == WARN, mismatch == WARN)
    assert set(np.unique(mismatch)) <= {OK, WARN, 3}
    # without the hypothesis the same residuals name a healthy component
    config = dataclasses.replace(chain.supervisor, mismatch_signature=None,
                                 mismatch_level_m_s=np.inf)
    plain = supervise_fast(config, diagnosis.time_ns, residuals, simulation.measurement,
                           simulation.command)
    if (stiffness_scale, damping_scale) in ((0.85, 1.0), (1.15, 1.0), (1.30, 2.0)):
        assert component_errors(plain) != set()


@pytest.mark.parametrize(('stiffness_scale', 'damping_scale'), GRID)
def test_the_default_tracking_follows_the_building(default_chain, stiffness_scale,
                                                   damping_scale):
    """The same grid with the default monitor (uncertainty threshold with tracking): no
    alarm at all after the warm-up - the model follows the building."""
    assert default_chain.supervisor.uncertainty.tracking_pole > 0
    _, _, diagnosis = default_chain.run(mismatched(stiffness_scale, damping_scale))
    names = diagnosis.status_names
    warmed = diagnosis.time_ns >= 0.5e9
    assert (diagnosis.levels[warmed, names.index(SUMMARY)] == OK).all()


def test_nominal_model_stays_quiet(chain):
    _, _, diagnosis = chain.run(mismatched(1.0, 1.0))
    names = diagnosis.status_names
    warmed = diagnosis.time_ns >= 0.5e9
    assert (diagnosis.levels[warmed, names.index(SUMMARY)] == OK).all()
    assert (diagnosis.levels[warmed, names.index(MODEL_MISMATCH)] == OK).all()


def test_mismatch_signature_is_the_union_of_the_damper_columns():
    structure = np.array([[0, 1, 1, 0], [1, 0, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]], bool)
    names = ('actuator_1', 'actuator_2', 'sensor_1', 'ground_motion')
    assert mismatch_signature(structure, names).tolist() == [True, True, False, False]


def make_isolator():
    # observer 1: dampers and sensor 1; observer 2: sensor 1 alone (outside M); 3: dampers
    structure = np.array([[1, 1, 1, 0], [0, 0, 1, 0], [1, 1, 0, 0]], bool)
    names = ('actuator_1', 'actuator_2', 'sensor_1', 'ground_motion')
    return Isolator(structure, names, np.ones(3, bool), sample_time_ns=1_000_000,
                    confirm_time_ns=0, episode_timeout_ns=10_000_000,
                    mismatch_signature=mismatch_signature(structure, names))


def test_isolator_reads_a_pattern_within_the_dampers_as_mismatch_when_possible():
    isolator = make_isolator()
    state = isolator.step(0, [True, False, True], False, True)
    assert state.state == MISMATCH and state.fault is None
    assert state.candidates == ('actuator_1', 'actuator_2')
    # judged at the first alarm: the flag of later samples does not change the episode
    assert isolator.step(1_000_000, [True, False, True], False, False).state == MISMATCH
    # the pattern leaves M (observer 2 sees sensor 1 alone): mismatch no longer explains
    assert isolator.step(2_000_000, [True, True, False], False, True).state != MISMATCH
    # the episode ends after its timeout: the same pattern, mismatch impossible, is a fault
    isolator = make_isolator()
    isolator.step(0, [True, False, True], False, True)
    isolator.step(20_000_000, [False] * 3, False, False)
    state = isolator.step(21_000_000, [True, False, True], False, False)
    assert state.state != MISMATCH and state.candidates == ('actuator_1', 'actuator_2')


def test_isolator_names_a_fault_outside_the_damper_directions():
    isolator = make_isolator()
    state = isolator.step(0, [True, True, False], False, True)
    assert state.state == ISOLATED and state.fault == 'sensor_1'


def test_isolator_without_mismatch_isolates_as_before():
    isolator = make_isolator()
    assert isolator.step(0, [True, False, False], False, False).state != MISMATCH
    assert isolator.step(1_000_000, [True, True, False], False, True).fault == 'sensor_1'
