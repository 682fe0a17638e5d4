"""``uio.bank: both`` (uio_bank.bank.CombinedBank, docs/supervisor.md "Both banks"): the
robust bank's rows then the paper's, against the two banks designed and run on their own;
the paper rows that see the ground motion count while the building is quiet only; sensor_1
and actuator_1, one signature in the robust bank, told apart in a quiet building."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_evaluation.fast_chain import StackedBank, residuals
from fdi_supervisor.calibration import (
    calibrate,
    read_calibration_file,
    shipped_config_dir,
)
from fdi_supervisor.evaluation import evaluate_segment
from fdi_supervisor.supervisor import make_supervisor_config
from sil_common.parameters import ParameterError, load_parameters
from uio_bank.bank import CombinedBank, bank_from_parameters
from uio_bank.extended import extended_from_parameters
from uio_bank.runtime import ResidualBank, run_bank

PARAMS = load_parameters()
BOTH = dict(PARAMS, **{'uio.bank': 'both'})


@pytest.fixture(scope='module')
def banks():
    """(robust, paper, both), each designed on its own from the parameter file."""
    return tuple(bank_from_parameters(dict(PARAMS, **{'uio.bank': kind}))
                 for kind in ('robust', 'paper', 'both'))


def test_the_combined_bank_is_the_two_banks_stacked(banks):
    robust, paper, both = banks
    assert isinstance(both, CombinedBank) and both.kind == 'both'
    assert both.n_observers == robust.n_observers + paper.n_observers == 16
    assert both.fault_names == robust.fault_names == paper.fault_names
    for name in ('structure', 'peak_gain', 'dc_gain', 'noise_gain', 'noise_peak_gain',
                 'usable'):
        np.testing.assert_array_equal(getattr(both, name), np.concatenate(
            [getattr(robust, name), getattr(paper, name)]), err_msg=name)
    singles = robust.observers + paper.observers
    for number, (observer, single) in enumerate(zip(both.observers, singles, strict=True), 1):
        assert observer.number == number
        assert observer.decoupled_from == single.decoupled_from
        for matrix in ('A', 'B', 'C', 'D'):
            np.testing.assert_array_equal(getattr(observer.design.generator, matrix),
                                          getattr(single.design.generator, matrix))
    # quiet only: the paper rows not decoupled from the ground motion, blind row 16 aside
    expected = [o.number + 8 for o in paper.observers
                if 'ground_motion' not in o.decoupled_from and paper.usable[o.number - 1]]
    assert expected == [9, 10, 11, 13, 14, 15]
    assert list(np.flatnonzero(both.quiet_only) + 1) == expected


def test_the_combined_residuals_are_each_bank_run_alone_sample_by_sample(banks):
    robust, paper, both = banks
    scenario = load_scenario('elcentro_sensor_fault').replace(duration_s=1.5)
    simulation = closed_loop.simulate(PARAMS, scenario)
    y, u = simulation.measurement, simulation.command
    alone = np.stack(run_bank(robust, y, u) + run_bank(paper, y, u), axis=1)
    step = ResidualBank(both)
    stepped = np.array([step.step(y[k], u[k]) for k in range(len(y))])
    compiled = residuals(StackedBank.from_bank(both), y, u)
    assert alone.shape == stepped.shape == compiled.shape == (len(y), 16, 3)
    for i in range(16):
        scale = np.abs(alone[:, i]).max()
        assert np.abs(stepped[:, i] - alone[:, i]).max() <= 1e-10 * scale, i
        assert np.abs(compiled[:, i] - alone[:, i]).max() <= 1e-9 * scale, i


def test_the_calibration_of_both_is_the_two_calibrations_stacked(banks):
    robust, paper, both = banks
    quiet = closed_loop.run(PARAMS, both, load_scenario('fault_free').replace(duration_s=1.5))
    excited = closed_loop.run(PARAMS, both, load_scenario('elcentro').replace(duration_s=2.5))
    options = dict(sample_time_s=1e-3, window_samples=10, excitation_time_constant_s=0.2,
                   false_alarm_probability=1e-9, safety_factor=1.2, warmup_samples=500)
    together = calibrate([quiet.record()], [excited.record()], usable=both.usable, **options)
    rows = {'robust': slice(0, 8), 'paper': slice(8, 16)}
    for kind, bank in (('robust', robust), ('paper', paper)):
        records = [dataclasses.replace(r.record(), residuals=r.residuals[:, rows[kind]])
                   for r in (quiet, excited)]
        alone = calibrate(records[:1], records[1:], usable=bank.usable, **options)
        for name in ('covariance', 'noise_threshold', 'output_gain', 'input_gain'):
            np.testing.assert_array_equal(getattr(together, name)[rows[kind]],
                                          getattr(alone, name), err_msg=f'{kind} {name}')
    # the shipped files: calibration_both.yaml is the robust and the paper files stacked
    files = {kind: read_calibration_file(shipped_config_dir() / f'calibration_{kind}.yaml')
             for kind in ('robust', 'paper', 'both')}
    for name in ('covariance', 'noise_threshold', 'output_gain', 'input_gain'):
        stacked = np.concatenate([getattr(files['robust'], name), getattr(files['paper'], name)])
        np.testing.assert_allclose(getattr(files['both'], name), stacked, rtol=1e-8, atol=0,
                                   err_msg=name)
    # the shipped file fits the design; the structure the isolation uses (sensitivity_ratio
    # on the 16 rows' column maxima) and R_f are each bank's own, stacked
    together = closed_loop.supervisor_config(BOTH, both)
    alone = [closed_loop.supervisor_config(dict(PARAMS, **{'uio.bank': kind}), bank)
             for kind, bank in (('robust', robust), ('paper', paper))]
    for name in ('structure', 'required'):
        np.testing.assert_array_equal(getattr(together, name), np.concatenate(
            [getattr(config, name) for config in alone]), err_msg=name)
    assert not together.structure[0, 3] and not together.structure[4, 0]   # 2.8e-4, 6.4e-4


def quiet_fault(component: str, magnitude: float) -> object:
    """A building at rest (no ground motion), the fault at 1.5 s, 3 s long."""
    base = load_scenario('fault_free')
    kind = 'bias' if component.startswith('sensor') else 'additive'
    return base.replace(duration_s=3.0, faults=(Fault(component, kind, 1.5, magnitude),))


def final_summary(params, bank, scenario) -> str:
    run = closed_loop.run(params, bank, scenario)
    diagnosis = closed_loop.diagnose(params, bank, run)
    return diagnosis.changes[-1][1][-1].message


@pytest.mark.parametrize('component, magnitude', [('sensor_1', 0.02), ('actuator_1', 3.0e4)])
def test_a_quiet_sensor_1_or_actuator_1_fault_is_named_with_both_banks(banks, component,
                                                                       magnitude):
    robust, _, both = banks
    scenario = quiet_fault(component, magnitude)
    assert final_summary(BOTH, both, scenario).startswith(f'fault isolated: {component} ')
    assert final_summary(PARAMS, robust, scenario).startswith(
        'fault detected, not isolated (candidates: actuator_1, sensor_1;')


def test_while_the_building_shakes_both_banks_decide_as_the_robust_bank(banks):
    """El Centro's strong motion, sensor 2 biased at 5 s: the same decisions (levels and
    messages) at the same samples; the paper rows' Th is +inf exactly where the e_y the
    threshold is computed on (here unheld: the e_y of the sample before) is above the
    level, computed again from the evaluation of the record."""
    robust, _, both = banks
    scenario = load_scenario('elcentro_sensor_fault').replace(duration_s=6.0)
    run = closed_loop.run(PARAMS, both, scenario)
    together = closed_loop.diagnose(BOTH, both, run)
    alone = closed_loop.diagnose(PARAMS, robust, closed_loop.Run(run.simulation,
                                                                 run.residuals[:, :8]))
    np.testing.assert_array_equal(together.levels, alone.levels)
    assert [(k, [s.message for s in st]) for k, st in together.changes] == \
        [(k, [s.message for s in st]) for k, st in alone.changes]
    assert together.changes[-1][1][-1].message.startswith('fault isolated: sensor_2 ')
    # (the shipped files agree to their 10 digits, calibrated apart)
    np.testing.assert_allclose(together.threshold[:, :8], alone.threshold, rtol=1e-8, atol=0)
    # before the fault's episode no threshold is held: e_y(k-1) decides
    config = closed_loop.supervisor_config(BOTH, both)
    _, _, e_y, _ = evaluate_segment(config.evaluation, run.residuals,
                                    run.simulation.measurement, run.simulation.command)
    before = slice(500, 5000)
    shaking = np.concatenate([[0.0], e_y[:-1]])[before] > PARAMS['supervisor.quiet_rows_level_m_s']
    assert 0.2 < shaking.mean() < 1.0           # quiet, then shaking: both cases met
    paper_off = np.isinf(together.threshold[before][:, both.quiet_only])
    np.testing.assert_array_equal(paper_off, np.repeat(shaking[:, None], 6, axis=1))
    assert np.isfinite(together.threshold[before][:, ~both.quiet_only]).all()


def test_both_banks_refuse_mr_dampers_and_a_bad_level(banks):
    bank = banks[2]
    with pytest.raises(ParameterError, match='uio.bank: both runs with ideal actuators only'):
        extended_from_parameters(dict(BOTH, **{'building.actuator': 'mr'}), bank)
    n = bank.n_observers
    arguments = dict(residual_covariance_m2_s2=np.tile(np.eye(3), (n, 1, 1)),
                     noise_threshold=np.ones(n), output_gain_s_per_m=np.zeros(n),
                     input_gain_per_N=np.zeros(n), structure=bank.structure,
                     fault_names=bank.fault_names, usable=bank.usable, sample_time_s=1e-3,
                     window_s=0.01, excitation_time_constant_s=0.2, warmup_s=0.5,
                     max_gap_samples=10, confirm_time_s=0.05, episode_timeout_s=1.0,
                     release_time_s=0.0, ground_motion_level_m_s=5e-3)
    with pytest.raises(ValueError, match='quiet_only: expected 16 values'):
        make_supervisor_config(**arguments, quiet_only=bank.quiet_only[:8])
    with pytest.raises(ValueError, match='quiet_rows_level_m_s: must be >= 0'):
        make_supervisor_config(**arguments, quiet_only=bank.quiet_only,
                               quiet_rows_level_m_s=-1.0)
    sequential = dict(sequential_reference=2.0, sequential_limit=np.full(n, 100.0),
                      sequential_drift_gain=np.where(bank.quiet_only, 0.0, 1.0))
    with pytest.raises(ValueError, match='sequential_drift_gain: must be > 0 on the rows'):
        make_supervisor_config(**arguments, quiet_only=bank.quiet_only, **sequential)
    sequential['sequential_drift_gain'] = np.ones(n)
    make_supervisor_config(**arguments, quiet_only=bank.quiet_only, **sequential)
