"""Fault-injection campaigns: spec expansion, the run engine, the Dask execution (local
cluster on loopback), the journal surviving a killed worker and Ctrl-C, the summary, and
the csv ground-motion records the specs may name. Runs are 2 s long to keep this short."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import psutil
import pyarrow.parquet as pq
import pytest

from building_sim.ground_motion import GroundMotion, elcentro_record, read_record_csv
from building_sim.scenario import ScenarioError, load_scenario, parse_scenario
from fdi_evaluation.campaign import command
from fdi_evaluation.campaign.engine import SCORE_COLUMNS, TIMING_COLUMNS, run_one
from fdi_evaluation.campaign.spec import load_spec, parse_spec, run_id, scenario_of
from fdi_evaluation.campaign.store import JOURNAL, read_journal, read_table
from fdi_evaluation.campaign.summary import in_time, summarise
from fdi_evaluation.scoring import score_diagnosis
from fdi_supervisor.supervisor import ERROR, OK, STALE, WARN, DiagnosisRecord

INSTALL = Path(__file__).resolve().parents[1] / 'ros2_ws' / 'install'
CAMPAIGN = INSTALL / 'fdi_evaluation' / 'lib' / 'fdi_evaluation' / 'campaign'
TS = 0.001


def _write_csv(path: Path, values, header: str = 'accel_m_s2') -> Path:
    path.write_text(header + '\n' + '\n'.join(str(v) for v in values) + '\n')
    return path


# -- csv ground-motion records ----------------------------------------------------------

def test_csv_record_as_recorded_and_scaled_matches_interpolation(tmp_path):
    values = [0.0, 0.3, -0.5, 0.2, 0.1]
    csv = _write_csv(tmp_path / 'quake.csv', values)
    t = np.arange(0, 0.7, TS)
    raw = GroundMotion(kind='csv', file=str(csv), dt_s=0.1, peak_m_s2=None, start_s=0.1)
    expected = np.interp(t - 0.1, np.arange(5) * 0.1, values, left=0.0, right=0.0)
    expected[t < 0.1] = 0.0
    np.testing.assert_array_equal(raw.acceleration(t), expected)
    scaled = GroundMotion(kind='csv', file=str(csv), dt_s=0.1, peak_m_s2=2.0, start_s=0.1)
    np.testing.assert_allclose(scaled.acceleration(t), expected * 2.0 / 0.5, rtol=1e-15)
    active = raw.active(t)
    assert not active[t < 0.1 - 1e-12].any() and active[(t > 0.1) & (t < 0.5)].all()
    assert not active[t > 0.5 + 1e-12].any()     # the record ends at 0.1 + 4 * 0.1 s


def test_csv_of_the_elcentro_record_is_the_elcentro_motion(tmp_path):
    """The shipped record written as a user's csv (10 ms samples) gives the same ground
    acceleration as the elcentro kind, sample by sample, within 1e-12 m/s^2 of a 1 m/s^2
    peak (the time bases differ in the last bits: k*dt against the file's printed times)."""
    _, accel = elcentro_record()
    csv = _write_csv(tmp_path / 'elcentro.csv', [repr(float(v)) for v in accel])
    scenario_file = tmp_path / 'quake.yaml'
    scenario_file.write_text('duration_s: 10.0\nground_motion: {kind: csv, file: elcentro.csv, '
                             'dt_s: 0.01, peak_m_s2: 1.0}\n')
    motion = load_scenario(scenario_file).ground_motion      # file relative to the scenario
    assert motion.file == str(csv)
    t = np.arange(0, 10, TS)
    reference = GroundMotion(kind='elcentro', peak_m_s2=1.0).acceleration(t)
    np.testing.assert_allclose(motion.acceleration(t), reference, rtol=0, atol=1e-12)


@pytest.mark.parametrize('content, fragment', [
    ('a\n0.1\n0.2,0.3\n', 'quake.csv:3: expected one acceleration'),
    ('0.1\n', 'at least 2 accelerations'),
    ('0.1\nnan\n', 'quake.csv:2: acceleration must be finite'),
])
def test_bad_csv_record_is_one_line_naming_scenario_and_record_lines(tmp_path, content,
                                                                      fragment):
    (tmp_path / 'quake.csv').write_text(content)
    text = 'duration_s: 5\nground_motion:\n  kind: csv\n  file: quake.csv\n  dt_s: 0.01\n'
    with pytest.raises(ScenarioError) as error:
        parse_scenario(text, str(tmp_path / 'bad.yaml'))
    message = str(error.value)
    assert message.startswith(f'{tmp_path / "bad.yaml"}:4: ground_motion.file: '), message
    assert fragment in message and '\n' not in message


def test_csv_kind_needs_file_and_dt_and_they_need_it():
    with pytest.raises(ScenarioError, match='bad.yaml:2: file and dt_s'):
        parse_scenario('duration_s: 5\nground_motion: {kind: csv, file: x.csv}\n', 'bad.yaml')
    with pytest.raises(ScenarioError, match='bad.yaml:2: file and dt_s'):
        parse_scenario('duration_s: 5\nground_motion: {kind: none, dt_s: 0.01}\n', 'bad.yaml')
    assert read_record_csv.__doc__


# -- scoring ----------------------------------------------------------------------------

def _record(levels_by_name: dict[str, list[int]]) -> DiagnosisRecord:
    names = ['actuator_1', 'sensor_1', 'ground_motion', 'fdi']
    n = len(next(iter(levels_by_name.values())))
    levels = np.zeros((n, len(names)), dtype=np.int64)
    for name, column in levels_by_name.items():
        levels[:, names.index(name)] = column
    empty = np.zeros((n, 1))
    return DiagnosisRecord(np.arange(n, dtype=np.int64) * 10_000_000, names, levels, empty,
                           empty, empty.astype(bool), [])


def test_score_against_hand_counted_levels():
    # samples every 10 ms; fault of sensor_1 from 0.03 s
    record = _record({'fdi': [STALE, OK, WARN, OK, ERROR, ERROR, ERROR],
                      'sensor_1': [OK, OK, OK, OK, WARN, ERROR, ERROR],
                      'actuator_1': [OK, OK, OK, OK, ERROR, OK, OK]})
    score = score_diagnosis(record, 'sensor_1', 0.03)
    assert score.false_alarm                          # WARN at 0.02 s, before the onset
    assert score.first_alarm_s == pytest.approx(0.02)
    assert score.detection_time_s == pytest.approx(0.04)    # first alarm at/after 0.03 s
    assert score.detection_delay_s == pytest.approx(0.01)
    assert score.isolation_time_s == pytest.approx(0.05)
    assert score.wrong_components == ('actuator_1',) and score.wrong_isolation
    assert score.isolated_component == 'actuator_1'          # ERROR at 0.04 s, before sensor_1
    free = score_diagnosis(record)
    assert free.false_alarm and not free.detected and free.detection_time_s is None
    assert free.wrong_components == ('actuator_1', 'sensor_1')
    quiet = score_diagnosis(_record({'fdi': [STALE, OK, OK], 'sensor_1': [OK, OK, OK]}))
    assert not quiet.false_alarm and quiet.isolated_component is None
    with pytest.raises(ValueError, match='neither'):
        score_diagnosis(record, 'sensor_1')


# -- specs ------------------------------------------------------------------------------

SPEC = """\
name: small
scenario: elcentro
duration_s: 2.0
bank: robust
sensor_noise: {seed: [1, 2]}
faults:
  - {component: [sensor_2, actuator_2], kind: [bias, additive], magnitude: [0.01, 50.0],
     start_s: 1.0}
  - {component: actuator_3, kind: stuck, magnitude: [1, 2], start_s: 1.0}
fault_free: true
"""


def test_spec_expands_to_the_grid_with_stable_content_ids(tmp_path):
    campaign = parse_spec(SPEC, 'small.yaml', tmp_path)
    runs = campaign.runs
    # per seed: fault-free + 2 components x their kind x 2 sizes + one stuck (no size)
    assert len(runs) == 2 * (1 + 2 * 2 + 1)
    faults = {(r['fault_component'], r['fault_kind'], r['fault_magnitude']) for r in runs}
    assert faults == {(None, None, None), ('sensor_2', 'bias', 0.01),
                      ('sensor_2', 'bias', 50.0), ('actuator_2', 'additive', 0.01),
                      ('actuator_2', 'additive', 50.0), ('actuator_3', 'stuck', None)}
    assert {r['noise_seed'] for r in runs} == {1, 2}
    assert all(r['run_id'] == run_id(r) for r in runs) and len({r['run_id'] for r in runs}) \
        == len(runs)
    again = parse_spec(SPEC, 'elsewhere/other.yaml', tmp_path / 'x')
    assert [r['run_id'] for r in again.runs] == [r['run_id'] for r in runs]
    changed = parse_spec(SPEC.replace('[1, 2]', '[1, 3]'), 'small.yaml', tmp_path)
    same = {r['run_id'] for r in runs} & {r['run_id'] for r in changed.runs}
    assert same == {r['run_id'] for r in runs if r['noise_seed'] == 1}
    scenario = scenario_of(runs[1])
    assert scenario.duration_s == 2.0 and scenario.ground_motion.kind == 'elcentro'
    assert scenario.faults[0].component == runs[1]['fault_component']


def test_run_id_follows_file_content_not_path(tmp_path):
    for folder in ('a', 'b'):
        (tmp_path / folder).mkdir()
        _write_csv(tmp_path / folder / 'q.csv', [0.0, 1.0, 0.0])
    text = ('scenario: fault_free\nduration_s: 1.0\nground_motion: {kind: csv, file: q.csv, '
            'dt_s: 0.01}\n')
    a = parse_spec(text, 'a.yaml', tmp_path / 'a').runs[0]
    b = parse_spec(text, 'b.yaml', tmp_path / 'b').runs[0]
    assert a['ground_motion_file'] != b['ground_motion_file'] and a['run_id'] == b['run_id']
    _write_csv(tmp_path / 'b' / 'q.csv', [0.0, 2.0, 0.0])
    assert parse_spec(text, 'b.yaml', tmp_path / 'b').runs[0]['run_id'] != a['run_id']


def test_shipped_specs_expand():
    quick = load_spec('quick')
    assert len(quick.runs) >= 10
    assert {r['fault_component'] for r in quick.runs} == {
        None, 'sensor_1', 'sensor_2', 'sensor_3', 'actuator_1', 'actuator_2', 'actuator_3'}
    evaluation = load_spec('evaluation.yaml')
    groups = {r['group'] for r in evaluation.runs}
    assert {'shipped', 'in_elcentro', 'quiet', 'ladder', 'fault_free_elcentro'} <= groups
    assert evaluation.metrics['isolation_deadline_s'] == 0.5


@pytest.mark.parametrize('text, line, fragment', [
    ('scenario: elcentro\nseeds: [1, 2]\n', 2, "unknown key 'seeds'"),
    ('scenario: elcentro\nfaults:\n  - {component: sensor_1, kind: bais, magnitude: 1, '
     'start_s: 1}\n', 3, "faults[1].kind: unknown 'bais'"),
    ('scenario: elcentro\nfaults:\n  - {component: actuators, kind: loss_of_effectiveness,\n'
     '     magnitude: [0.5, 1.5], start_s: 1}\n', 4,
     'faults[1].magnitude of a loss of effectiveness'),
    ('scenario: elcentro\nduration_s: 2\nfaults:\n  - {component: sensor_1, kind: bias, '
     'magnitude: 1,\n     start_s: [1, 3]}\n', 5, 'faults[1].start_s is not before'),
    ('scenario: elcentro\nbank: [robust, fancy]\n', 2, "bank: unknown 'fancy'"),
    ('duration_s: 2\nfault_free: true\n', 1, "missing 'scenario'"),
    ('scenario: elcentro\nsensor_noise: {seed: [1, 1.5]}\n', 2,
     'sensor_noise.seed must be a non-negative integer'),
    ('scenario: elcentro\nmodel_mismatch:\n  stiffness_scale: [1.0, 0]\n', 3,
     'model_mismatch.stiffness_scale must be positive'),
    ('scenario: elcentro\nground_motion: {kind: csv, file: none.csv, dt_s: 0.01}\n', 2,
     'ground_motion.file:'),
    ('scenario: no_such_place\n', 1, 'scenario: no_such_place: no such file'),
    ('scenario: elcentro\ngroups:\n  - {name: a}\n  - {name: b, duration_s: x}\n', 4,
     'groups[2].duration_s must be a number'),
    ('scenario: elcentro\nfaults:\n  - {component: sensors, kind: additive, magnitude: 1, '
     'start_s: 1}\n', 3, "faults[1].kind: 'additive' fits none"),
    ('scenario: elcentro\nfaults:\n  - {component: sensor_1, kind: bias,\n'
     '     magnitude: [0.1, 0.1], start_s: 1}\n', 4, 'faults[1].magnitude: 0.1 is listed twice'),
    ('scenario: elcentro\nmetrics: {probability: 1.5}\n', 2, 'metrics.probability'),
    ('scenario: elcentro\nfaults: all\n', 2, 'faults must be a list'),
    ('scenario: [elcentro\n', 2, 'not valid YAML'),
])
def test_malformed_spec_is_one_line_naming_line_and_key(tmp_path, capsys, text, line,
                                                        fragment):
    spec = tmp_path / 'bad.yaml'
    spec.write_text(text)
    assert command.main([str(spec), '-o', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1, err
    assert err.startswith(f'error: {spec}:{line}: '), err
    assert fragment in err, err
    assert not (tmp_path / 'out' / JOURNAL).exists()


def test_bad_command_lines_are_one_line_errors(tmp_path, capsys):
    assert command.main(['quick']) == 2
    assert command.main(['quick', '-o', str(tmp_path), '--workers', '0']) == 2
    assert command.main(['--summarise', str(tmp_path)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == ['error: give SPEC.yaml -o DIR (or --summarise DIR)',
                     'error: --workers 0: need at least 1',
                     f'error: {tmp_path / "runs.parquet"}: no results table (run the campaign '
                     'first)']


# -- the engine -------------------------------------------------------------------------

def test_a_run_that_raises_is_a_row_with_its_error(tmp_path):
    spec = ('scenario: fault_free\nduration_s: 0.5\nfaults:\n  - {component: sensor_1, '
            'kind: bias, magnitude: 1.0, start_s: 0.1}\n')
    # a spec cannot ask for more than the scenario schema's bounds (100 m/s); a run spec
    # handed to the engine directly can: the LQR forces overflow
    run = dict(parse_spec(spec, 'diverging.yaml', tmp_path).runs[0], fault_magnitude=1.0e308)
    row = run_one(run)
    assert row['error'].startswith('PlantDivergedError: the plant state is not finite')
    assert all(row[c] is None for c in SCORE_COLUMNS if c not in ('error', 'elapsed_s'))
    assert {k: row[k] for k in run} == run            # the run's parameters are kept
    params = tmp_path / 'params.yaml'
    params.write_text((Path(__file__).resolve().parents[1] / 'ros2_ws/src/sil_common/'
                       'sil_common/config/sil_params.yaml').read_text())
    planned = parse_spec(f'parameters: {params}\nscenario: fault_free\nduration_s: 0.2\n',
                         'p.yaml', tmp_path).runs[0]
    params.write_text(params.read_text() + '\n# edited\n')
    assert run_one(planned)['error'].startswith('FileChangedError: ')


def _comparable(row: dict) -> dict:
    return {k: ('nan' if isinstance(v, float) and math.isnan(v) else v)
            for k, v in row.items() if k not in TIMING_COLUMNS}


@pytest.fixture(scope='module')
def cluster():
    before = _listening(psutil.Process())
    with command.local_cluster(2) as local:
        from distributed import Client
        with Client(local) as client:
            client.wait_for_workers(2, timeout=60)
            yield local, client, before


def _listening(process: psutil.Process) -> set:
    return {c.laddr for c in process.net_connections(kind='inet')
            if c.status == psutil.CONN_LISTEN}


def test_local_cluster_listens_on_loopback_only(cluster):
    local, client, before = cluster
    assert local.scheduler_address.startswith('tcp://127.0.0.1:')
    workers = client.scheduler_info()['workers']
    assert len(workers) == 2 and all(a.startswith('tcp://127.0.0.1:') for a in workers)
    assert urlparse(local.dashboard_link).hostname == '127.0.0.1'   # its HTTP server
    me = psutil.Process()
    opened = _listening(me) - before
    assert opened, 'the scheduler listens in this process: its socket should be seen'
    children = me.children(recursive=True)
    assert len(children) >= 2
    child_sockets = [c.laddr for p in children for c in p.net_connections(kind='inet')]
    assert child_sockets, 'the workers listen and connect: their sockets should be seen'
    assert {a.ip for a in opened} | {a.ip for a in child_sockets} == {'127.0.0.1'}


def test_campaign_on_the_cluster_equals_the_runs_one_by_one(cluster, tmp_path, capsys):
    _, client, _ = cluster
    _write_csv(tmp_path / 'pulse.csv', [0.0, 0.5, -1.0, 0.8, -0.3, 0.0])
    spec = tmp_path / 'small.yaml'
    spec.write_text(SPEC.replace('[1, 2]', '[1]')
                    + 'ground_motion:\n  - scenario\n  - {kind: csv, file: pulse.csv, '
                    'dt_s: 0.2, peak_m_s2: 2.0}\ngroups:\n  - {name: grid}\n')
    out = tmp_path / 'out'
    assert command.run_campaign(spec, out, resume=False, client=client, progress=False) == 0
    rows, metadata = read_table(out)
    plan = load_spec(spec).runs
    assert len(plan) == 2 * 6         # 2 motions x (fault-free + 5 faults)
    serial = {run['run_id']: _comparable(run_one(run)) for run in plan}
    assert sorted(r['run_id'] for r in rows) == sorted(serial)
    for row in rows:
        assert _comparable(row) == serial[row['run_id']], row['run_id']
    assert [r for r in rows if r['error']] == []
    assert metadata['planned'] == len(plan)
    # the summary from the table alone: rebuilt identically, and its numbers by hand
    summary = (out / 'summary.md').read_text()
    (out / 'summary.md').unlink()
    capsys.readouterr()
    assert command.main(['--summarise', str(out)]) == 0
    assert (out / 'summary.md').read_text() == summary
    assert (out / 'probability_grid.png').stat().st_size > 0
    cell = [r for r in rows if r['group'] == 'grid' and r['fault_component'] == 'sensor_2'
            and r['fault_magnitude'] == 50.0]
    isolated = sum(bool(r['isolated']) for r in cell) / len(cell)
    line = next(t for t in summary.splitlines()
                if t.startswith('| robust | sensor_2 | bias | 50 m/s |'))
    assert line.split(' | ')[4:7] == [str(len(cell)),
                                      f'{sum(bool(r["detected"]) for r in cell) / len(cell):.2f}',
                                      f'{isolated:.2f}']
    text, _ = summarise(rows, metadata)
    assert text + '\n' in summary
    assert all(in_time(r, 1.0) == (r['isolated'] and r['isolation_delay_s'] <= 1.0
                                   and not r['wrong_isolation'])
               for r in rows if not r['error'] and r['fault_component'])


# -- interrupted campaigns (the command in a subprocess) --------------------------------

# 96 runs: at the 20-25 runs/s two workers reach here, 48 runs were once all done before
# the test's Ctrl-C arrived (a fresh-clone CI run under load)
INTERRUPT_SPEC = """\
name: interrupt
scenario: elcentro
duration_s: 2.0
bank: robust
sensor_noise: {seed: {first: 1, count: 24}}
faults:
  - {component: [sensor_2, actuator_2], kind: [bias, additive], magnitude: [0.01, 50.0],
     start_s: 1.0}
"""


def _start(spec: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([str(CAMPAIGN), str(spec), '-o', str(out), '--workers', '2',
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _wait_for_rows(process: subprocess.Popen, journal: Path, count: int) -> None:
    deadline = time.monotonic() + 90
    while len(read_journal(journal)) < count:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, 'no rows from the campaign'
        time.sleep(0.05)


def _finish(process: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = process.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        raise
    return process.returncode, err


def _assert_complete(out: Path, plan: list[dict]) -> None:
    journal = read_journal(out / JOURNAL)
    ids = [r['run_id'] for r in journal]
    assert len(ids) == len(set(ids)), 'a run in the journal twice'
    table = pq.read_table(out / 'runs.parquet').column('run_id').to_pylist()
    assert sorted(table) == sorted(ids) == sorted(r['run_id'] for r in plan)
    assert not any(r['error'] for r in journal)


def test_killed_worker_then_ctrl_c_then_resume_has_every_run_once(cluster, tmp_path, capsys):
    """The command (a subprocess) loses a worker (SIGKILL) and goes on, and is then
    interrupted as a terminal's Ctrl-C does (SIGINT to its process group); the resume
    (in this process, on the test cluster) runs only what the journal lacks, and the table
    ends with every planned run exactly once."""
    _, client, _ = cluster
    spec = tmp_path / 'interrupt.yaml'
    spec.write_text(INTERRUPT_SPEC)
    out = tmp_path / 'out'
    plan = load_spec(spec).runs
    process = _start(spec, out)
    _wait_for_rows(process, out / JOURNAL, 2)
    workers = [p for p in psutil.Process(process.pid).children(recursive=True)
               if 'resource_tracker' not in ' '.join(p.cmdline())]
    assert len(workers) == 2, workers
    workers[0].kill()
    workers[0].wait(timeout=10)
    at_kill = len(read_journal(out / JOURNAL))
    _wait_for_rows(process, out / JOURNAL, at_kill + 2)      # the campaign goes on
    os.killpg(process.pid, signal.SIGINT)
    code, err = _finish(process)
    assert code == command.EXIT_INTERRUPTED, err
    assert 'rerun with --resume' in err and 'Traceback' not in err, err
    done = read_journal(out / JOURNAL)
    assert at_kill + 2 <= len(done) < len(plan)
    assert len(pq.read_table(out / 'runs.parquet')) == len(done)   # the partial table
    assert command.main([str(spec), '-o', str(out)]) == 2            # without --resume
    assert capsys.readouterr().err.startswith(f'error: {out}: holds a campaign')
    assert command.run_campaign(spec, out, resume=True, client=client, progress=False) == 0
    assert f'{len(done)} already done, {len(plan) - len(done)} to run' in capsys.readouterr().err
    _assert_complete(out, plan)
    assert [r['run_id'] for r in read_journal(out / JOURNAL)][:len(done)] == \
        [r['run_id'] for r in done]


def test_resume_refuses_a_folder_of_another_spec(tmp_path, capsys):
    spec = tmp_path / 'one.yaml'
    spec.write_text('scenario: fault_free\nduration_s: 0.2\n')
    out = tmp_path / 'out'
    out.mkdir()
    row = run_one(load_spec(spec).runs[0])
    (out / JOURNAL).write_text(json.dumps(row) + '\n' + '{"run_id": "torn')   # torn last line
    other = tmp_path / 'two.yaml'
    other.write_text('scenario: fault_free\nduration_s: 0.3\n')
    assert command.main([str(other), '-o', str(out), '--resume']) == 2
    assert 'runs done there are not in' in capsys.readouterr().err
    assert command.main([str(spec), '-o', str(out), '--resume']) == 0     # nothing to run
    assert (out / JOURNAL).read_text() == json.dumps(row) + '\n'          # torn line cut
    assert [r['run_id'] for r in read_table(out)[0]] == [row['run_id']]


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-v']))


def test_smallest_gain_fault_is_the_one_closest_to_one():
    """A gain of 0.95 is a smaller fault than 0.5: the summary's smallest size isolated
    follows |1 - gain|, not the magnitude's order (a sorted-by-value search would name 0.5)."""
    def row(gain, isolated):
        return {'group': 'g', 'bank': 'robust', 'scenario': 'elcentro', 'error': None,
                'fault_component': 'sensor_2', 'fault_kind': 'gain', 'fault_magnitude': gain,
                'detected': True, 'detection_delay_s': 0.01, 'isolated': isolated,
                'isolation_delay_s': 0.05 if isolated else None, 'wrong_isolation': False,
                'false_alarm': False}
    rows = [row(0.5, True), row(0.8, True), row(0.95, True), row(0.98, False)]
    metadata = {'metrics': {'isolation_deadline_s': 1.0, 'probability': 0.95,
                            'delay_percentiles': [50, 95]}}
    text, _ = summarise(rows, metadata)
    line = next(t for t in text.splitlines() if t.startswith('| robust | sensor_2 | gain | ')
                and 'largest' not in t and t.count('|') == 6)
    assert line == '| robust | sensor_2 | gain | 0.95 x reading | 0.5 x reading |'
