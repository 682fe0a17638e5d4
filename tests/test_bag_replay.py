"""Replay: a bag replayed (a subprocess) into subscribers of this process arrives whole
and unchanged, with a /clock tick per sample; replayed through the uio_bank and
supervisor nodes, a closed-loop bag's residuals and diagnoses are reproduced sample for
sample."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from functools import partial

import numpy as np
import pytest
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from test_bag_support import (
    N_OBSERVERS,
    SAMPLE_TIME_NS,
    spin_until,
    stop_process,
    write_synthetic_bag,
)

from building_sim.scenario import load_scenario
from fdi_evaluation.bag_analysis import load_record
from fdi_evaluation.simulated_bag import write_simulated_bag
from sil_bag.reader import RawTopic, read_bag, read_diagnostics, read_joint_states
from sil_bag.topics import message_class, per_sample_topics, stamp_ns_of_cdr
from sil_common import contract
from sil_common.parameters import default_parameter_file, load_parameters
from sil_common.ros import make_executor

SAMPLES = range(0, 300)
INSTALL = os.path.join(os.path.dirname(__file__), '..', 'ros2_ws', 'install')


def _env():
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')


def _replay(bag, *options) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-m', 'sil_bag.nodes.replay', str(bag), *options],
                            env=_env(), text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)


# The test process collects 8 residual streams that the monitor produces faster than one
# executor callback at a time takes them: keep everything (depth 1000 would drop).
COLLECT_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


class Collector:
    """Raw subscriptions on the given topics: {topic: [bytes, ...]} in arrival order."""

    def __init__(self, topics: dict[str, str]):
        self.node = rclpy.create_node('bag_test_collector')
        self.received = {topic: [] for topic in topics}
        self.subscriptions = [
            self.node.create_subscription(message_class(msgtype), topic,
                                          partial(self._on, topic), COLLECT_QOS, raw=True)
            for topic, msgtype in topics.items()]
        self.executor = make_executor()
        self.executor.add_node(self.node)

    def _on(self, topic, data):
        self.received[topic].append(data)

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


@pytest.fixture()
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.fixture(scope='module')
def synthetic_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'synthetic'
    write_synthetic_bag(path, SAMPLES)
    return path


@pytest.mark.parametrize('speed', [['--rate', '2'], ['--fast']], ids=['rate', 'fast'])
def test_replay_delivers_every_message_unchanged(ros, synthetic_bag, speed):
    bag = read_bag(synthetic_bag)
    topics = dict(bag.types)
    collector = Collector(topics)
    try:
        replay = _replay(synthetic_bag, *speed, '--wait-for', *topics)
        expected = {t: len(bag.raw(t)) for t in topics}
        spin_until(collector.executor, lambda: all(
            len(collector.received[t]) >= n for t, n in expected.items()))
        output, _ = replay.communicate(timeout=30)
        assert replay.returncode == 0, output
    finally:
        collector.close()
    for topic in topics:
        got = collector.received[topic]
        if topic == contract.CLOCK:  # the replay's own tick per sample, in time order
            assert [stamp_ns_of_cdr(d) for d in got] == [k * SAMPLE_TIME_NS for k in SAMPLES]
        else:
            assert got == bag.raw(topic).data, topic


def test_replay_of_chosen_topics_only(ros, synthetic_bag):
    chosen = [contract.MEASUREMENT, contract.COMMAND]
    bag = read_bag(synthetic_bag)
    collector = Collector(dict(bag.types))
    try:
        replay = _replay(synthetic_bag, '--fast', '--topics', *chosen, '--wait-for', *chosen,
                         contract.CLOCK)
        spin_until(collector.executor, lambda: all(
            len(collector.received[t]) >= len(SAMPLES) for t in chosen))
        output, _ = replay.communicate(timeout=30)
        assert replay.returncode == 0, output
        # drain: nothing else may arrive (bounded spin, then look)
        for _ in range(20):
            collector.executor.spin_once(timeout_sec=0.01)
    finally:
        collector.close()
    for topic in chosen:
        assert collector.received[topic] == bag.raw(topic).data
    assert len(collector.received[contract.CLOCK]) == len(SAMPLES)
    assert all(not collector.received[t] for t in contract.residual_topics(N_OBSERVERS))


def _node(package: str, executable: str) -> subprocess.Popen:
    path = os.path.join(INSTALL, package, 'lib', package, executable)
    return subprocess.Popen([path, '--ros-args', '--params-file', str(default_parameter_file())],
                            env=_env(), text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)




def _diagnoses(received: list[bytes]):
    return read_diagnostics(RawTopic(contract.DIAGNOSIS, 'diagnostic_msgs/msg/DiagnosticArray',
                                     np.zeros(len(received), np.int64), received))


def _watchdog_after_data(received: list[bytes]) -> bool:
    """True once a 'no complete sample' STALE follows decisions on data."""
    if not received or stamp_ns_of_cdr(received[-1]) == 0:
        return False
    return _diagnoses(received[-1:])[0][1]['fdi'].message.startswith(contract.NO_COMPLETE_SAMPLE)


def _decisions(changes) -> list:
    """(stamp, {name: level}) of the decisions on samples: the supervisor's wall-clock
    watchdog messages (waiting for data, no complete sample) are left out."""
    result, last = [], -1
    for stamp, statuses in changes:
        if statuses['fdi'].message.startswith(contract.WATCHDOG_MESSAGES) or stamp <= last:
            continue
        result.append((stamp, {n: s.level for n, s in statuses.items()}))
        last = stamp
    return result


def _replay_through_monitor(bag_path):
    """Replay measurement + command of a bag through uio_bank and supervisor nodes; the
    residual and diagnosis messages they publish."""
    record = load_record(bag_path)
    outputs = {contract.RESIDUALS: 'sensor_msgs/msg/JointState',
               contract.DIAGNOSIS: 'diagnostic_msgs/msg/DiagnosticArray'}
    collector = Collector(outputs)
    nodes = [_node('uio_bank', 'uio_bank'), _node('fdi_supervisor', 'supervisor')]
    try:
        # the monitor's publishers matched to this process before anything is replayed:
        # a sample sent before the match could reach the supervisor but not the collector
        spin_until(collector.executor, lambda: all(
            s.get_publisher_count() >= 1 for s in collector.subscriptions), timeout_s=60)
        # paced by the supervisor's diagnoses (published every 100 samples at least): the
        # replay stays within 300 samples of the last node, so neither queue (depth 1000)
        # can overflow however slow a loaded machine makes that node
        replay = _replay(bag_path, '--fast', '--topics', contract.MEASUREMENT, contract.COMMAND,
                         '--pace-topic', contract.DIAGNOSIS, '--pace-lag', '300',
                         # the bank subscribes to measurement and command; the supervisor
                         # (which reads y_k, u_k in them) and this test to the residuals,
                         # this test to the diagnosis
                         '--wait-for', f'{contract.MEASUREMENT}=1', f'{contract.COMMAND}=1',
                         f'{contract.RESIDUALS}=2', f'{contract.DIAGNOSIS}=1',
                         '--wait-timeout', '60')
        try:
            spin_until(collector.executor, lambda: (
                len(collector.received[contract.RESIDUALS]) >= len(record.time_ns)),
                timeout_s=120)
            # the end: the supervisor's watchdog says no sample came for its stale timeout
            spin_until(collector.executor, lambda: _watchdog_after_data(
                collector.received[contract.DIAGNOSIS]), timeout_s=60)
        except AssertionError as error:
            replay.kill()
            counts = {t: len(r) for t, r in collector.received.items()}
            raise AssertionError(f'{error}; received {counts}; replay: '
                                 f'{replay.communicate()[0]}') from None
        output, _ = replay.communicate(timeout=60)
        assert replay.returncode == 0, output
    finally:
        for node in nodes:
            stop_process(node)
        collector.close()
    return record, collector.received


def _assert_monitor_reproduces(bag_path):
    record, received = _replay_through_monitor(bag_path)
    index = {int(t): k for k, t in enumerate(record.time_ns)}
    topic = contract.RESIDUALS
    stamps = [stamp_ns_of_cdr(d) for d in received[topic]]
    assert stamps == [int(t) for t in record.time_ns], topic
    states = read_joint_states(RawTopic(topic, 'sensor_msgs/msg/JointState',
                                        np.array(stamps), received[topic]))
    n_obs, p, m = contract.residual_layout(states.names)
    assert m == record.command.shape[1]       # the inputs ride after the residuals
    values = states.velocity[:, :n_obs * p].reshape(-1, n_obs, p)
    for o in range(n_obs):
        recorded = record.residuals[[index[s] for s in stamps], o]
        # the node steps one sample at a time, the bag's residuals came from the batch
        # core or another run of the node: equal to rounding, relative to their size
        scale = np.abs(recorded).max()
        np.testing.assert_allclose(values[:, o], recorded, rtol=1e-9, atol=1e-9 * scale,
                                   err_msg=f'observer {o + 1}')
    # diagnoses: every decision the node published equals the bag's decision then
    in_bag = _decisions(record.diagnosis)
    bag_stamps = np.array([s for s, _ in in_bag])
    replayed = _decisions(_diagnoses(received[contract.DIAGNOSIS]))
    for stamp, levels in replayed:
        at = np.searchsorted(bag_stamps, stamp, side='right') - 1
        assert at >= 0 and levels == in_bag[at][1], stamp / 1e9
    assert len(replayed) >= len(record.time_ns) // 100, [
        (s, d['fdi'].message) for s, d in _diagnoses(received[contract.DIAGNOSIS])[:5]]
    return record


def test_replay_through_the_monitor_reproduces_an_offline_closed_loop_bag(ros, tmp_path):
    """A closed-loop bag from the offline cores (El Centro, sensor fault at 1.5 s)."""
    params = load_parameters()
    shipped = load_scenario('elcentro_sensor_fault')
    scenario = dataclasses.replace(shipped, duration_s=3.0, faults=tuple(
        dataclasses.replace(f, start_s=1.5) for f in shipped.faults))
    _assert_monitor_reproduces(write_simulated_bag(tmp_path / 'closed_loop', params, scenario))


SHORT_SCENARIO = """\
description: El Centro with a sensor 2 bias of 0.05 m/s from 1.5 s (bag test)
duration_s: 3.0
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 6}
faults:
  - {component: sensor_2, kind: bias, start_s: 1.5, magnitude: 0.05}
"""


def test_a_bag_recorded_from_the_graph_is_complete_and_replays_through_the_monitor(
        ros, tmp_path):
    """scripts/run_sil.py runs the node graph (simulator, controller, uio_bank,
    supervisor, recorder as processes) on a short scenario; the recorded bag has every
    sample of every per-sample topic, and replaying it reproduces residuals and
    diagnoses."""
    root = os.path.join(os.path.dirname(__file__), '..')
    (tmp_path / 'short.yaml').write_text(SHORT_SCENARIO)
    bag_path = tmp_path / 'graph'
    run = subprocess.run([sys.executable, os.path.join(root, 'scripts', 'run_sil.py'),
                          '--scenario', str(tmp_path / 'short.yaml'), '--bag', str(bag_path)],
                         env=_env(), text=True, capture_output=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    bag = read_bag(bag_path)
    # the one-node bank's form, without /clock (a replay makes the clock again)
    assert contract.RESIDUALS in bag.types and contract.CLOCK not in bag.types
    assert not set(contract.residual_topics(N_OBSERVERS)) & set(bag.types)
    for topic in per_sample_topics(N_OBSERVERS) & set(bag.types):
        stamps = sorted(stamp_ns_of_cdr(d) for d in bag.raw(topic).data)
        assert stamps == [k * SAMPLE_TIME_NS for k in range(3000)], topic
    record = _assert_monitor_reproduces(bag_path)
    assert record.fault_truth and record.diagnosis
