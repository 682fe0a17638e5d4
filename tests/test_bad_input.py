"""Bad input found by a review: each gets a clear one-line error (exit 2) or a stated note,
never a traceback or a silent wrong answer."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_bag_support import write_synthetic_bag

from building_sim.scenario import parse_scenario
from building_sim.simulation import BuildingSimulator, PlantDivergedError
from sil_common.parameters import load_parameters, unknown_parameters

ROOT = Path(__file__).resolve().parent.parent
INSTALL = ROOT / 'ros2_ws' / 'install'


def _env():
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def test_duration_shorter_than_a_sample_or_too_long_is_a_value_error():
    params = load_parameters()
    with pytest.raises(ValueError, match='shorter than one sample'):
        BuildingSimulator(params, parse_scenario('duration_s: 0.0001\n'))
    from building_sim.scenario import Scenario
    with pytest.raises(ValueError, match='does not fit in memory'):   # the schema bounds it
        BuildingSimulator(params, Scenario(duration_s=1.0e12))


def test_a_diverging_plant_stops_with_an_error():
    simulator = BuildingSimulator(load_parameters(), parse_scenario('duration_s: 0.01\n'))
    simulator.sample()
    simulator.state[0] = np.inf                  # what an overflowing run comes to
    with pytest.raises(PlantDivergedError, match='not finite after t = 0.000 s'):
        simulator.advance(np.zeros(3))


def test_misspelt_parameters_are_reported():
    params = load_parameters()
    assert unknown_parameters(params) == []
    assert unknown_parameters({**params, 'controler.input_weight': 1.0, 'observer': 2}) == [
        'controler.input_weight']


def test_node_with_an_unparsable_params_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    building: [1, "a"\n')
    controller = INSTALL / 'lqr_controller' / 'lib' / 'lqr_controller' / 'controller'
    result = subprocess.run([str(controller), '--ros-args', '--params-file', str(bad)],
                            capture_output=True, text=True, timeout=60, env=_env())
    assert result.returncode == 2, result.stderr
    assert 'Traceback' not in result.stderr and 'error: ' in result.stderr, result.stderr


def test_replay_of_a_bag_with_nothing_to_replay_is_a_one_line_error(tmp_path, capsys):
    from sil_bag.nodes import replay
    from sil_bag.writer import BagWriter
    from sil_common import cdr
    with BagWriter(tmp_path / 'clock_only', {'/clock': 'rosgraph_msgs/msg/Clock'}) as writer:
        writer.write('/clock', 0, cdr.encode_clock(0))
    assert replay.main(['replay', str(tmp_path / 'clock_only')]) == 2
    assert 'nothing to replay' in capsys.readouterr().err
    write_synthetic_bag(tmp_path / 'good', range(10))
    with pytest.raises(SystemExit) as stop:                  # argparse: usage, exit 2
        replay.main(['replay', str(tmp_path / 'good'), '--rate', '1e-300'])
    assert stop.value.code == 2
    assert replay.main(['replay', str(tmp_path / 'good'), '--topics', '/clock']) == 2


def test_recover_refuses_to_write_over_its_input(tmp_path, capsys):
    from sil_bag.cli import recover_main
    write_synthetic_bag(tmp_path / 'bag', range(10))
    before = sorted(p.name for p in (tmp_path / 'bag').iterdir())
    assert recover_main([str(tmp_path / 'bag'), '-o', str(tmp_path / 'bag'), '--overwrite']) == 2
    assert 'is the bag being recovered' in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / 'bag').iterdir()) == before


def _closed_loop_bag_copy(tmp_path, keep) -> Path:
    """A 1 s closed-loop bag (the paper's sensor fault at 0.5 s, on sensor 2: the robust bank
    does not tell sensor_1 from actuator_1) copied with only the messages
    ``keep(topic, log_time_ns)`` accepts."""
    from building_sim.scenario import load_scenario
    from fdi_evaluation.simulated_bag import write_simulated_bag
    from sil_bag.reader import iter_time_ordered, read_bag
    from sil_bag.writer import BagWriter
    shipped = load_scenario('paper_sensor_fault')
    scenario = shipped.replace(duration_s=1.0, faults=tuple(
        dataclasses.replace(f, start_s=0.5, component='sensor_2') for f in shipped.faults))
    full = read_bag(write_simulated_bag(tmp_path / 'full', load_parameters(), scenario))
    with BagWriter(tmp_path / 'copy', full.types) as writer:
        for log_time_ns, topic, data in iter_time_ordered(full):
            if keep(topic, log_time_ns):
                writer.write(topic, log_time_ns, data)
    return tmp_path / 'copy'


def test_analysis_without_fault_truth_does_not_claim_false_isolations(tmp_path):
    from fdi_evaluation.bag_analysis import analyze_bag, summary_lines
    bag = _closed_loop_bag_copy(tmp_path, lambda topic, t: topic != '/building/fault_truth')
    analysis, _ = analyze_bag(bag, load_parameters())
    lines = summary_lines(analysis)
    assert analysis.diagnosed, lines                       # the fault is diagnosed...
    assert any('no /building/fault_truth' in line for line in lines), lines
    assert not any('FALSE ISOLATION' in line for line in lines), lines   # ...not called false


def test_analysis_notes_a_gap(tmp_path):
    from fdi_evaluation.bag_analysis import analyze_bag, summary_lines
    bag = _closed_loop_bag_copy(tmp_path, lambda topic, t: not 300e6 <= t < 400e6)
    analysis, _ = analyze_bag(bag, load_parameters())
    lines = summary_lines(analysis)
    assert any('100 samples missing in 1 gap(s), the first after 0.299 s' in line
               for line in lines), lines


@pytest.mark.parametrize('options, problem', [
    (['--bag', '/proc/no_such_dir/x', '--no-record'], 'cannot create the log directory'),
    (['--stats', '/proc/no_such_dir/s.json'], 'no such directory'),
    (['--scenario', ''], 'empty name'),
])
def test_run_script_refuses_before_starting_a_node(options, problem, tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), *options],
                            capture_output=True, text=True, timeout=60, env=_env())
    assert result.returncode == 2, result.stdout + result.stderr
    assert problem in result.stderr and 'Traceback' not in result.stderr, result.stderr
    assert '[run] scenario' not in result.stdout          # nothing was started


def test_run_script_refuses_an_existing_bag(tmp_path):
    (tmp_path / 'old_bag').mkdir()
    result = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), '--bag',
                             str(tmp_path / 'old_bag')], capture_output=True, text=True,
                            timeout=60, env=_env())
    assert result.returncode == 2 and 'exists already' in result.stderr, result.stderr
    assert not (tmp_path / 'old_bag_logs').exists()



@pytest.mark.parametrize('key, value', [('window_s', 0.02), ('false_alarm_probability', 1e-6),
                                        ('excitation_safety_factor', 2.0)])
def test_supervisor_refuses_constants_calibrated_with_other_settings(key, value):
    from fdi_evaluation.closed_loop import design, supervisor_config
    from sil_common.parameters import ParameterError
    params = load_parameters()
    bank = design(params)
    supervisor_config(params, bank)                       # the shipped file is consistent
    with pytest.raises(ParameterError, match=f'supervisor.{key} = {value:g}.*calibrate'):
        supervisor_config({**params, f'supervisor.{key}': value}, bank)


@pytest.mark.parametrize('key, values, problem', [
    ('building.stiffness_N_per_m', [0.0] * 9, 'not positive definite'),
    ('building.damping_N_s_per_m', [-1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], 'has a negative eigenvalue'),
])
def test_a_building_that_cannot_stand_is_refused_naming_the_parameter(key, values, problem):
    from sil_common.model import load_model
    from sil_common.parameters import ParameterError
    with pytest.raises(ParameterError, match=f'{key}: {problem}'):
        load_model({**load_parameters(), key: values})


def test_a_structure_band_above_nyquist_is_refused():
    from sil_common.parameters import ParameterError
    from uio_bank.bank import DesignSettings
    with pytest.raises(ParameterError, match=r'uio.band_hz: .*<= 500 Hz \(Nyquist\)'):
        DesignSettings.from_parameters({**load_parameters(), 'uio.band_hz': [0.1, 2000.0]})


# ---- issue 14 ----------------------------------------------------------------------------

def _truncated_closed_loop_bag(tmp_path) -> Path:
    """A 3 s closed-loop bag whose recorder was 'killed': no metadata.yaml, the .mcap cut in
    its third chunk."""
    from building_sim.scenario import load_scenario
    from fdi_evaluation.simulated_bag import write_simulated_bag
    path = Path(write_simulated_bag(tmp_path / 'cut', load_parameters(),
                                    load_scenario('elcentro').replace(duration_s=3.0)))
    mcap = next(path.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) * 2 // 3])
    (path / 'metadata.yaml').unlink()
    return path


def test_plot_prints_the_truncation_notes_of_a_half_bag(tmp_path, capsys):
    from fdi_evaluation.cli import plot_main
    bag = _truncated_closed_loop_bag(tmp_path)
    assert plot_main([str(bag), '-o', str(tmp_path / 'figures')]) == 0   # nothing corrupt
    out = capsys.readouterr().out
    assert 'note: ' in out and 'not closed properly' in out and 'no metadata.yaml' in out, out
    assert len(list((tmp_path / 'figures').glob('*.png'))) == 3


@pytest.mark.parametrize('output', ['nonexistent/dir/x.png', 'x.png', 'nonexistent/dir'])
def test_plot_output_must_be_a_directory_whose_parent_exists(output, tmp_path, capsys):
    from fdi_evaluation.cli import plot_main
    write_synthetic_bag(tmp_path / 'bag', range(10))
    status = plot_main([str(tmp_path / 'bag'), '-o', str(tmp_path / output)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and str(tmp_path / output) in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']          # nothing created


def test_message_classes_are_only_the_contract_types():
    from sil_bag.topics import CONTRACT_TYPES, message_class
    for msgtype in CONTRACT_TYPES:
        assert message_class(msgtype).__name__ == msgtype.rsplit('/', 1)[1]
    before = set(sys.modules)
    for foreign in ('json/msg/Thing', 'os/msg/path', 'sensor_msgs/msg/Image', 'a/b'):
        with pytest.raises(ValueError, match='is not one of the contract'):
            message_class(foreign)
    assert set(sys.modules) == before                  # nothing was imported on its say-so


def _mcap_with_type(path: Path, topic: str, msgtype: str) -> Path:
    """A closed .mcap (mcap library) with one CDR channel of the given type name."""
    from mcap.writer import Writer

    from sil_common import cdr
    data = cdr.encode_joint_state(0, ['story_1'], velocity=[0.0])
    with path.open('wb') as stream:
        writer = Writer(stream)
        writer.start('ros2', 'test')
        schema = writer.register_schema(msgtype, 'ros2msg', b'float64 x')
        channel = writer.register_channel(topic, 'cdr', schema)
        for k in range(3):
            writer.add_message(channel, k * 1_000_000, data, k * 1_000_000)
        writer.finish()
    return path


@pytest.mark.parametrize('topic, msgtype, problem', [
    ('/foreign', 'json/msg/Thing', 'not a type of the contract'),
    ('/building/measurement', 'geometry_msgs/msg/AccelStamped',
     'the contract says sensor_msgs/msg/JointState'),
])
def test_replay_skips_topics_of_foreign_or_wrong_types_with_a_warning(topic, msgtype, problem,
                                                                      tmp_path, capsys):
    from sil_bag.nodes import replay
    bag = _mcap_with_type(tmp_path / 'foreign.mcap', topic, msgtype)
    assert replay.main(['replay', str(bag)]) == 2
    err = capsys.readouterr().err
    assert f'warning: {bag}: {topic} has type {msgtype}' in err and problem in err, err
    assert 'no topic of a contract type to replay' in err and 'Traceback' not in err, err


@pytest.mark.parametrize('text, message', [
    ('duration_s: 1.0e+9', 'duration_s = 1e+09 is beyond the limit of 3600 s'),
    ('duration_s: 10\nfaults:\n  - {component: actuator_1, kind: additive, start_s: 1, '
     'magnitude: 1.0e+300}', 'faults[1].magnitude = 1e+300 is beyond the limit of 1e+08 N'),
    ('duration_s: 10\nfaults:\n  - {component: sensor_1, kind: bias, start_s: 1, '
     'magnitude: -1.0e+3}', 'faults[1].magnitude = -1000 is beyond the limit of 100 m/s'),
    ('duration_s: 10\nfaults:\n  - {component: sensor_1, kind: drift, start_s: 1, '
     'magnitude: 1.0e+5}', 'beyond the limit of 100 m/s per s'),
    ('duration_s: 10\nfaults:\n  - {component: sensor_1, kind: gain, start_s: 1, '
     'magnitude: 1.0e+6}', 'faults[1].magnitude = 1e+06 is beyond the limit of 100'),
    ('duration_s: 10\nground_motion: {kind: sinusoid, amplitude: 1, frequency_hz: 1.0e+4}',
     'ground_motion.frequency_hz = 10000 is beyond the limit of 100 Hz'),
    ('duration_s: 10\nground_motion: {kind: elcentro, peak_m_s2: 1.0e+3}',
     'ground_motion.peak_m_s2 = 1000 is beyond the limit of 100 m/s^2'),
    ('duration_s: 10\nsensor_noise: {std_m_s: 1.0e+3}', 'beyond the limit of 100 m/s'),
    ('duration_s: 10\nmodel_mismatch: {stiffness_scale: 1.0e+9}', 'beyond the limit of 100'),
])
def test_scenario_values_beyond_their_physical_bound_are_refused(text, message):
    from building_sim.scenario import ScenarioError
    with pytest.raises(ScenarioError, match=re.escape(message)):
        parse_scenario(text)


def test_shipped_scenarios_are_within_the_bounds():
    from building_sim.scenario import load_scenario, shipped_scenarios
    assert all(load_scenario(name) for name in shipped_scenarios())


@pytest.mark.parametrize('text, problem', [
    ('duration_s: 1.0e+9\n', 'beyond the limit of 3600 s'),
    ('duration_s: 0.0001\n', 'shorter than one sample'),
])
def test_run_script_validates_the_scenario_before_starting_a_node(text, problem, tmp_path):
    scenario = tmp_path / 'bad.yaml'
    scenario.write_text(text)
    result = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_sil.py'),
                             '--scenario', str(scenario), '--no-record'],
                            capture_output=True, text=True, timeout=120, env=_env())
    assert result.returncode == 2, result.stdout + result.stderr
    assert problem in result.stderr and 'Traceback' not in result.stderr, result.stderr
    assert '[run] scenario' not in result.stdout


def test_summary_says_not_reached_for_faults_after_an_early_stop(capsys):
    from types import SimpleNamespace

    from building_sim.faults import Fault
    from building_sim.scenario import Scenario
    sys.path.insert(0, str(ROOT / 'scripts'))
    try:
        from summary import print_summary
    finally:
        sys.path.remove(str(ROOT / 'scripts'))
    scenario = Scenario(duration_s=20.0, faults=(Fault('sensor_1', 'bias', 2.0, 0.1),
                                                 Fault('sensor_2', 'bias', 12.0, 0.1)))
    watcher = SimpleNamespace(count=10, isolated={}, last_decision=None, last_time_s=3.5,
                              latency_percentiles_ms=lambda: None)
    print_summary(scenario, watcher, None)
    rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()
            if line.startswith('sensor_')}
    assert rows['sensor_1'].endswith('MISSED')                   # reached, not isolated
    assert rows['sensor_2'].endswith('not reached (run ended at 3.500 s)')


@pytest.mark.parametrize('package, node', [('fdi_supervisor', 'supervisor'),
                                           ('lqr_controller', 'controller')])
def test_a_parameter_value_ros_drops_is_a_one_line_error(package, node):
    from sil_common.parameters import default_parameter_file
    executable = INSTALL / package / 'lib' / package / node
    result = subprocess.run([str(executable), '--ros-args', '--params-file',
                             str(default_parameter_file()), '-p',
                             'supervisor.stale_timeout_s:=abc'],
                            capture_output=True, text=True, timeout=90, env=_env())
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert lines == ["error: parameter supervisor.stale_timeout_s: -p value 'abc' was not "
                     "applied by ROS (it kept 0.5 of the parameter file: give a float)"], lines
