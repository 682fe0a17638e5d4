"""Offline analysis and plots of a closed-loop bag: the residuals and diagnoses recomputed
from the bag equal a second code path (the sample-by-sample ResidualBank, the batch run
on the simulation before it was serialised), tampering is found, faults are scored."""

from __future__ import annotations

import dataclasses

import matplotlib.image
import numpy as np
import pytest

from building_sim.scenario import load_scenario
from fdi_evaluation.bag_analysis import analyze, load_record, summary_lines
from fdi_evaluation.cli import analyze_main, plot_main
from fdi_evaluation.simulated_bag import write_simulated_bag
from sil_bag.reader import iter_time_ordered, read_bag
from sil_bag.writer import BagWriter
from sil_common import cdr, contract
from sil_common.parameters import load_parameters

FAULT_START_S = 1.5


@pytest.fixture(scope='module')
def closed_loop(tmp_path_factory):
    params = load_parameters()
    shipped = load_scenario('elcentro_sensor_fault')
    scenario = dataclasses.replace(shipped, duration_s=3.0, faults=tuple(
        dataclasses.replace(f, start_s=FAULT_START_S) for f in shipped.faults))
    path = write_simulated_bag(tmp_path_factory.mktemp('analysis') / 'closed_loop', params,
                               scenario)
    return path, params, scenario


def test_recomputed_residuals_equal_the_step_by_step_bank(closed_loop):
    from fdi_evaluation.closed_loop import design
    from uio_bank.runtime import ResidualBank
    path, params, _ = closed_loop
    analysis = analyze(load_record(path), params)
    bank = ResidualBank(design(params))
    record = analysis.record
    stepped = np.array([bank.step(y, u) for y, u in zip(record.measurement, record.command,
                                                        strict=True)])
    scale = np.abs(stepped).max()
    np.testing.assert_allclose(analysis.residuals, stepped, rtol=1e-9, atol=1e-9 * scale)
    # and the bag holds what the monitor computed: the analysis finds no difference
    assert np.all(analysis.residual_difference <= 1e-9 * scale)
    assert analysis.levels_compared > 0 and analysis.level_mismatches == 0


def test_faults_injected_and_diagnosed_are_scored(closed_loop):
    from fdi_evaluation.closed_loop import design, diagnose, run
    path, params, scenario = closed_loop
    analysis = analyze(load_record(path), params)
    (fault,) = scenario.faults
    assert list(analysis.injected) == [fault.component]
    assert analysis.injected[fault.component][0] == pytest.approx(FAULT_START_S, abs=1e-9)
    # second path: the batch monitor on the simulation itself, never serialised
    bank = design(params)
    direct = diagnose(params, bank, run(params, bank, scenario))
    for name in direct.status_names:
        if name in ('fdi', 'ground_motion'):
            continue
        assert analysis.diagnosed.get(name) == direct.first_time_s(name, 2), name
    lines = summary_lines(analysis)
    assert any(line.startswith(fault.component) and '1.500' in line for line in lines)


def test_a_tampered_residual_is_found(closed_loop, tmp_path):
    """Observer 3's residual rewritten with an offset: only observer 3 differs, by it."""
    path, params, _ = closed_loop
    bag = read_bag(path)
    record = load_record(path)
    n_obs, p = record.residuals.shape[1:]
    encoder = cdr.JointStateEncoder(contract.residual_names(n_obs, p), n_velocity=n_obs * p)
    offset = 1e-6
    tampered = tmp_path / 'tampered'
    index = {int(t): k for k, t in enumerate(record.time_ns)}
    with BagWriter(tampered, bag.types) as writer:
        for time_ns, topic, data in iter_time_ordered(bag):
            if topic == contract.RESIDUALS:
                residuals = record.residuals[index[time_ns]].copy()
                residuals[2] += offset
                data = encoder.encode(time_ns, velocity=residuals.ravel().tolist())
            writer.write(topic, time_ns, data)
    analysis = analyze(load_record(tampered), params)
    difference = analysis.residual_difference
    assert difference[2] == pytest.approx(offset, rel=1e-6)
    assert np.all(np.delete(difference, 2) < 1e-12)


def test_residuals_computed_from_other_inputs_are_noted(closed_loop, tmp_path):
    """The inputs /uio/residuals carries are the bag's own measurement and command (no
    note); a bag where 7 samples carry another y_k gets a note that counts them."""
    path, params, _ = closed_loop
    bag = read_bag(path)
    record = load_record(path)
    assert not any('carry inputs' in note for note in record.notes)
    n_obs, p = record.residuals.shape[1:]
    encoder = contract.residuals_encoder(n_obs, p, record.command.shape[1])
    changed = set(record.time_ns[100:107].tolist())
    other = tmp_path / 'other_inputs'
    with BagWriter(other, bag.types) as writer:
        for time_ns, topic, data in iter_time_ordered(bag):
            if topic == contract.RESIDUALS and time_ns in changed:
                index = int(np.searchsorted(record.time_ns, time_ns))
                data = encoder.encode(time_ns, velocity=[
                    *record.residuals[index].ravel(), *(record.measurement[index] + 1e-9),
                    *record.command[index]])
            writer.write(topic, time_ns, data)
    notes = [note for note in load_record(other).notes if 'carry inputs' in note]
    assert len(notes) == 1 and notes[0].startswith('7 samples of /uio/residuals'), notes


def test_analyze_cli_prints_the_summary(closed_loop, capsys):
    path, _, _ = closed_loop
    assert analyze_main([str(path)]) == 0
    out = capsys.readouterr().out
    assert 'residuals recomputed vs bag' in out and 'sensor_2' in out and 'time:' in out


def test_plot_cli_writes_the_three_figures(closed_loop, tmp_path, capsys):
    path, _, _ = closed_loop
    assert plot_main([str(path), '-o', str(tmp_path)]) == 0
    for kind in ('residuals', 'response', 'banks'):
        image = matplotlib.image.imread(tmp_path / f'closed_loop_{kind}.png')
        assert image.ndim == 3 and image.shape[0] > 300 and image.std() > 0, kind


def test_reading_in_two_processes_gives_the_same_record(closed_loop):
    path, _, _ = closed_loop
    one = load_record(path, response=True)
    two = load_record(path, response=True, workers=2, min_parallel_span_s=0.0)
    for field in ('time_ns', 'measurement', 'command', 'residuals', 'ground_time_ns',
                  'ground_acceleration', 'state_time_ns', 'state_drift'):
        assert np.array_equal(getattr(one, field), getattr(two, field), equal_nan=True), field
    assert [(s, {n: v.level for n, v in d.items()}) for s, d in one.diagnosis] == \
        [(s, {n: v.level for n, v in d.items()}) for s, d in two.diagnosis]
    assert len(one.fault_truth) == len(two.fault_truth)


def test_the_wall_clock_watchdog_s_stale_is_not_compared(closed_loop, tmp_path):
    """A graph stalled under load: the supervisor's watchdog publishes STALE stamped with a
    sample no decision was published at (seen at sample 501 of a loaded MR run). Nothing
    in the bag can reproduce it: counted, not compared as a level mismatch."""
    path, params, _ = closed_loop
    bag = read_bag(path)
    before = analyze(load_record(path), params)
    stamp_ns = 1_234_000_000                    # between two periodic diagnoses
    names = [s.name for s in cdr.decode_diagnostic_array(
        bag.raw(contract.DIAGNOSIS).data[0])[1]]
    stale = cdr.encode_diagnostic_array(stamp_ns, [
        contract.Status(name, contract.STALE,
                        f'{contract.NO_COMPLETE_SAMPLE} for 1.9 s' if name == 'fdi' else 'stale',
                        name, ()) for name in names])
    stalled = tmp_path / 'stalled'
    with BagWriter(stalled, bag.types) as writer:
        for time_ns, topic, data in iter_time_ordered(bag):
            writer.write(topic, time_ns, data)
            if topic == contract.MEASUREMENT and time_ns == stamp_ns:
                writer.write(contract.DIAGNOSIS, stamp_ns, stale)
    analysis = analyze(load_record(stalled), params)
    assert before.watchdog_messages == 0 and analysis.watchdog_messages == 1
    assert analysis.levels_compared == before.levels_compared > 0
    assert analysis.level_mismatches == before.level_mismatches == 0
