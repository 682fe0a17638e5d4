"""The run script as a user runs it: every node its own process, diagnosis, the same bytes
in every layout (its clean stops: tests/test_run_stops.py)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from ros_harness import assert_same_decisions
from run_script_support import ROOT, RUN, make_run_files, processes_using

from sil_common import contract


@pytest.fixture
def run_files(tmp_path):
    return make_run_files(tmp_path)


def test_run_script_diagnoses_records_and_leaves_nothing_behind(run_files):
    params, scenario, bag = run_files(2.5)
    result = subprocess.run([sys.executable, str(RUN), '--scenario', str(scenario),
                             '--params', str(params), '--bag', str(bag)],
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    rows = [line for line in result.stdout.splitlines() if line.startswith('sensor_2')]
    assert rows and rows[0].split()[-1] == 'isolated', result.stdout[-2000:]
    injected, isolated = float(rows[0].split()[1]), float(rows[0].split()[2])
    assert injected == 1.0 and 1.0 <= isolated < 1.1
    assert 'FALSE ALARM' not in result.stdout
    assert (bag / 'metadata.yaml').is_file()
    assert f'bag: {bag}' in result.stdout
    assert processes_using(str(params)) == []

    from sil_bag.reader import read_bag, read_diagnostics
    recorded = read_bag(bag)
    assert len(recorded.raw('/building/measurement')) == 2500
    diagnoses = read_diagnostics(recorded.raw('/fdi/diagnosis'))
    levels = [statuses['sensor_2'].level for _, statuses in diagnoses if 'sensor_2' in statuses]
    assert 2 in levels                                     # ERROR on sensor_2 is in the bag


def test_single_process_run_gives_the_same_samples_as_separate_processes(run_files, tmp_path):
    """--single-process and the default (the monitor process and the control loop
    process), and realtime with the control loop process: same topics, same results - the
    recorded per-sample streams and decisions of a lockstep run are byte-identical to those
    of the run with one process per node (--no-monitor-process --no-loop-process); so are
    the realtime run's, whose controller answers every sample before its deadline, on the
    deadlines' own thread (no command late: the plant steps with the very commands of
    lockstep)."""
    params, scenario, _ = run_files(1.5)
    bags = {}
    for name, options in (('separate', ['--no-monitor-process', '--no-loop-process']),
                          ('single', ['--single-process']), ('monitor', []),
                          ('realtime', ['--mode', 'realtime'])):
        bags[name] = tmp_path / f'bag_{name}'
        result = subprocess.run([sys.executable, str(RUN), '--scenario', str(scenario),
                                 '--params', str(params), '--bag', str(bags[name]), *options],
                                capture_output=True, text=True, timeout=240)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        rows = [line for line in result.stdout.splitlines() if line.startswith('sensor_2')]
        assert rows and rows[0].split()[-1] == 'isolated', (name, result.stdout[-2000:])
    assert processes_using(str(params)) == []

    from sil_bag.reader import read_bag
    from sil_bag.topics import per_sample_topics, stamp_ns_of_cdr
    recorded = {name: read_bag(bag) for name, bag in bags.items()}
    separate = recorded['separate']
    for name in ('single', 'monitor', 'realtime'):
        assert set(recorded[name].types) == set(separate.types), name
        for topic in per_sample_topics(8) & set(separate.types):
            by_stamp = [{stamp_ns_of_cdr(d): d for d in bag.raw(topic).data}
                        for bag in (separate, recorded[name])]
            assert len(by_stamp[0]) == 1500, topic
            assert by_stamp[0] == by_stamp[1], (name, topic)
        compared = assert_same_decisions(separate, recorded[name])
        assert compared >= 1500 // contract.DIAGNOSIS_PERIOD_SAMPLES, name


def test_echo_diagnosis_prints_changes_and_stops_cleanly():
    """scripts/echo_diagnosis.py (ros2 topic echo where there is no ros2 command): one
    line per change of decision, a clean exit on Ctrl-C."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from sil_common import contract
    from sil_common.ros import SAMPLE_QOS, make_executor
    echo = subprocess.Popen([sys.executable, str(ROOT / 'scripts' / 'echo_diagnosis.py')],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node('echo_test_publisher')
    publisher = node.create_publisher(DiagnosticArray, contract.DIAGNOSIS, SAMPLE_QOS)
    executor = make_executor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60
        while publisher.get_subscription_count() == 0:
            assert time.monotonic() < deadline, 'echo_diagnosis never subscribed'
            executor.spin_once(timeout_sec=0.05)
        for k, level in enumerate([0, 0, 2, 2]):       # OK, OK, ERROR, ERROR: two changes
            message = DiagnosticArray()
            message.header.stamp = contract.ns_to_stamp(k * 1_000_000)
            message.status = [
                DiagnosticStatus(name='fdi', level=bytes([level]),
                                 message='sensor_1 isolated' if level else 'no fault'),
                DiagnosticStatus(name='sensor_1', level=bytes([level]),
                                 message='bias from 0.002 s' if level else '')]
            publisher.publish(message)
        lines = []
        while not any('bias from' in line for line in lines):
            line = echo.stdout.readline()
            assert line, echo.stderr.read()
            lines.append(line.rstrip())
    finally:
        echo.send_signal(signal.SIGINT)
        try:
            rest, stderr = echo.communicate(timeout=20)
        finally:
            if echo.poll() is None:
                echo.kill()
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    lines += rest.splitlines()
    headers = [line.split() for line in lines if line.startswith('t=')]
    assert headers == [['t=', '0.000', 's', 'fdi=OK', 'sensor_1=OK'],
                       ['t=', '0.002', 's', 'fdi=ERROR', 'sensor_1=ERROR']], lines
    assert '    sensor_1: bias from 0.002 s' in lines, lines
    assert echo.returncode == 0 and 'Traceback' not in stderr, stderr


@pytest.mark.parametrize('option', [['--single-process'], ['--bank', 'eight']])
def test_the_monitor_process_with_another_layout_is_a_one_line_error(option):
    result = subprocess.run([sys.executable, str(RUN), '--monitor-process', *option,
                             '--no-record'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        'error: --monitor-process: the one-node bank with separate processes only (not with '
        '--single-process or --bank eight)']


def test_the_loop_process_with_one_process_is_a_one_line_error():
    result = subprocess.run([sys.executable, str(RUN), '--loop-process', '--single-process',
                             '--no-record'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        'error: --loop-process: with separate processes only (--single-process holds the '
        'simulator and the controller already)']
