"""The supervisor's compiled evaluation (``compiled_cores``, fdi_supervisor.compiled) against
the Python evaluation it stands in for: the twins sample by sample (the same bits where the
module says so, rounding elsewhere), the supervisor's diagnoses on shortened shipped
scenarios, ideal and MR building, records with bad samples, and the parameter's errors. The
graph with ``--compiled``: tests/test_compiled_graph.py."""

import dataclasses
import sys

import numpy as np
import pytest
from fast_chain_support import assert_close, assert_same_diagnosis, synthetic_record

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_supervisor.evaluation import ResidualEvaluator
from fdi_supervisor.supervisor import Supervisor, SupervisorConfig, supervise
from fdi_supervisor.uncertainty import UncertaintyEvaluator
from sil_common.parameters import ParameterError, load_parameters

compiled = pytest.importorskip('fdi_supervisor.compiled')


@pytest.fixture(scope='module')
def params():
    return load_parameters()


@pytest.fixture(scope='module')
def config(params):
    return closed_loop.supervisor_config(params, closed_loop.design(params))


def compiled_config(config):
    return dataclasses.replace(config, compiled_evaluation=True)


def test_the_evaluator_twin_keeps_the_bits_it_claims(config):
    """J of the single-row observers, e_y and e_u: the same bits as the Python step; J of
    the several-row observers (numpy's vecdot there): to rounding. Over a reset too."""
    rng = np.random.default_rng(3)
    _, residuals, measurement, command = synthetic_record(rng, config, n=3000)
    python = ResidualEvaluator(config.evaluation)
    twin = compiled.CompiledResidualEvaluator(config.evaluation)
    ranks = config.evaluation.whitening_rows[1]
    assert (ranks == 1).any() and (ranks > 1).any()      # both kinds are checked
    single = ranks <= 1
    several = []
    for k in range(len(residuals)):
        if k == 1700:
            python.reset()
            twin.reset()
        y, u = measurement[k].tolist(), command[k].tolist()
        expected, expected_y, expected_u = python.step(residuals[k], y, u)
        value, e_y, e_u = twin.step(residuals[k], y, u)
        assert (e_y, e_u) == (expected_y, expected_u), k
        assert np.array_equal(value[single], expected[single]), k
        several.append((value[~single], expected[~single]))
    value, expected = (np.array(part) for part in zip(*several, strict=True))
    assert_close(value, expected, 'J of the several-row observers')


def test_the_uncertainty_twin_agrees_to_rounding(config):
    """correct, step, learn (on a random half of the samples), a bridged gap, a restarted
    window and a reset: every output and delta_hat to rounding of the Python evaluator."""
    assert config.uncertainty is not None and config.uncertainty.tracking_pole > 0
    rng = np.random.default_rng(5)
    _, residuals, measurement, _ = synthetic_record(rng, config, n=3000)
    measurement *= 20       # the building moves: delta_hat learns something
    python = UncertaintyEvaluator(config.uncertainty)
    twin = compiled.CompiledUncertaintyEvaluator(config.uncertainty)
    corrected, parts, estimates = [], [], []
    for k in range(len(residuals)):
        if k == 1000:
            for evaluator in (python, twin):
                evaluator.bridge(measurement[k - 1], measurement[k], 7)
        if k == 1800:
            python.restart_window()
            twin.restart_window()
        if k == 2500:
            python.reset()
            twin.reset()
        corrected.append((twin.correct(residuals[k]), python.correct(residuals[k])))
        parts.append((twin.step(measurement[k]), python.step(measurement[k])))
        if rng.random() < 0.5:
            python.learn()
            twin.learn()
        estimates.append((twin.estimate.copy(), python.estimate.copy()))
    for name, pairs in (('corrected residuals', corrected), ('uncertainty part', parts),
                        ('delta_hat', estimates)):
        value, expected = (np.array(part) for part in zip(*pairs, strict=True))
        assert_close(value, expected, name)
    assert np.abs(np.array([e for _, e in estimates])).max() > 1e-3    # it did learn


@pytest.fixture(scope='module')
def runs(params):
    """(params, bank, Run) of shortened shipped scenarios with a fault, ideal and MR."""
    chosen = []
    for name in ('elcentro_sensor_fault', 'elcentro_actuator_fault',
                 'elcentro_mr_driver_failure'):
        scenario = load_scenario(name).replace(duration_s=6.0)     # the faults: at 5 s
        run_params = dict(params, **({'building.actuator': 'mr', 'controller.kind':
                                      'clipped_optimal'} if scenario.needs_mr_dampers
                                     else {}))
        bank = closed_loop.design(run_params)
        chosen.append((name, run_params, bank, closed_loop.run(run_params, bank, scenario)))
    return chosen


def test_the_compiled_supervisor_makes_the_same_decisions(runs):
    """Every change of decision at the same sample with the same statuses, the same alarms,
    J and Th to rounding: shipped scenarios with a fault, shortened (ideal and MR)."""
    isolated = []
    for name, run_params, bank, run in runs:
        config = closed_loop.supervisor_config(run_params, bank)
        sim = run.simulation
        inputs = (run.time_ns, run.residuals, sim.measurement, closed_loop.supervisor_input(sim))
        expected = supervise(config, *inputs)
        value = supervise(compiled_config(config), *inputs)
        assert_close(value.evaluation, expected.evaluation, f'{name}: J')
        assert_close(value.threshold, expected.threshold, f'{name}: Th')
        assert_same_diagnosis(value, expected)
        isolated.append({s.name for _, statuses in value.changes for s in statuses
                         if s.level == 2 and s.name not in expected.status_names[-3:]})
    # each run names its fault (decisions were made): the sensor, the damper, the MR damper
    assert isolated == [{'sensor_2'}, {'actuator_2'}, {'actuator_2'}], isolated


def test_bad_samples_take_the_same_paths(config):
    """NaN, out-of-order and lost samples (invalid data, gaps bridged and not): the same
    diagnoses, sample by sample."""
    rng = np.random.default_rng(11)
    time_ns, residuals, measurement, command = synthetic_record(rng, config, n=4000)
    residuals[900, 2, 1] = np.nan
    measurement[1500, 0] = np.inf
    keep = np.ones(len(time_ns), bool)
    keep[2000:2006] = False          # a bridged gap
    keep[3000:3400] = False          # a gap longer than the bridge: a restart
    time_ns, residuals = time_ns[keep], residuals[keep]
    measurement, command = measurement[keep], command[keep]
    time_ns[100], time_ns[101] = time_ns[101], time_ns[100]     # out of order
    python, twin = Supervisor(config), Supervisor(compiled_config(config))
    for k in range(len(time_ns)):
        step = (int(time_ns[k]), residuals[k], measurement[k], command[k])
        expected, value = python.step(*step), twin.step(*step)
        assert value.statuses == expected.statuses, k
        assert np.array_equal(np.isnan(value.evaluation), np.isnan(expected.evaluation)), k
        assert value.evaluation == pytest.approx(expected.evaluation, rel=1e-9, abs=1e-18,
                                                 nan_ok=True), k
    assert python.intake.counts == twin.intake.counts
    assert twin.intake.counts['invalid'] == 2 and twin.intake.counts['gaps'] == 1


@pytest.mark.parametrize('value', ['yes', 1, None])
def test_a_non_boolean_switch_is_a_one_line_parameter_error(params, value):
    bank = closed_loop.design(params)
    with pytest.raises(ParameterError) as error:
        SupervisorConfig.from_parameters(dict(params, compiled_cores=value), bank)
    assert str(error.value) == f'parameter compiled_cores: expected true or false, got {value!r}'


def test_the_switch_of_the_parameters_reaches_the_config(params):
    bank = closed_loop.design(params)
    assert not SupervisorConfig.from_parameters(params, bank).compiled_evaluation
    config = SupervisorConfig.from_parameters(dict(params, compiled_cores=True), bank)
    assert config.compiled_evaluation
    supervisor = Supervisor(config)
    assert isinstance(supervisor.evaluator, compiled.CompiledResidualEvaluator)
    assert isinstance(supervisor.uncertainty, compiled.CompiledUncertaintyEvaluator)


def test_without_numba_the_switch_is_a_one_line_parameter_error(config, monkeypatch):
    monkeypatch.setitem(sys.modules, 'numba', None)       # import numba raises ImportError
    monkeypatch.delitem(sys.modules, 'fdi_supervisor.compiled')
    with pytest.raises(ParameterError) as error:
        Supervisor(compiled_config(config))
    assert str(error.value).startswith('parameter compiled_cores: needs numba (pip install '
                                       'numba): ')
    assert '\n' not in str(error.value)
    # the Python evaluation needs no numba
    assert isinstance(Supervisor(config).evaluator, ResidualEvaluator)


def test_the_twins_refuse_wrong_sizes_as_the_python_evaluators_do(config):
    """The kernels do not check their indices: a wrong size must be an error before them."""
    n_obs = config.evaluation.n_observers
    python = ResidualEvaluator(config.evaluation)
    twin = compiled.CompiledResidualEvaluator(config.evaluation)
    for residuals in (np.zeros((n_obs + 1, 3)), np.zeros((n_obs, 4))):
        with pytest.raises(ValueError):
            python.step(residuals, [0.0] * 3, [0.0] * 3)
        with pytest.raises(ValueError, match='expected an array of shape'):
            twin.step(residuals, [0.0] * 3, [0.0] * 3)
    python = UncertaintyEvaluator(config.uncertainty)
    twin = compiled.CompiledUncertaintyEvaluator(config.uncertainty)
    for call, argument in (('correct', np.zeros((n_obs, 4))), ('step', np.zeros(4))):
        with pytest.raises(ValueError):
            getattr(python, call)(argument)
        with pytest.raises(ValueError, match='expected an array of shape'):
            getattr(twin, call)(argument)
