"""Helpers of the tests/test_bag_*.py files: publish synthetic contract messages to a
recorder subprocess and collect what a subscriber receives."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration

from sil_bag.synthetic import contract_messages
from sil_bag.topics import contract_topics, message_class
from sil_common import contract
from sil_common.ros import SAMPLE_QOS, make_executor

SAMPLE_TIME_NS = 1_000_000
# the shipped building: 3 stories, 3 dampers, a bank of 8 observers
N_OBSERVERS = contract.n_observers(3, 3)
# what the recorder records by default: the contract without /clock, residuals in both forms
RECORDED = contract_topics(N_OBSERVERS)
ACK = Duration(seconds=10)
CONDITION_TIMEOUT_S = 30.0


def recorder_command(output: Path, *extra: str) -> list[str]:
    return [sys.executable, '-m', 'sil_bag.nodes.recorder', '-o', str(output), *extra]


def start_recorder(output: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    return subprocess.Popen(recorder_command(output, *extra), env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def stop_process(process: subprocess.Popen, sig=signal.SIGINT, timeout: float = 30.0) -> str:
    process.send_signal(sig)
    output, _ = process.communicate(timeout=timeout)
    return output


def spin_until(executor, condition, timeout_s: float = CONDITION_TIMEOUT_S) -> None:
    """Spin until condition() holds; a test failure (not a hang) if it never does."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'condition not met within {timeout_s} s')
        executor.spin_once(timeout_sec=0.05)


def publish_samples(samples: range, topics=None, fault_from=None, ack_every: int = 500) -> dict:
    """Publish contract messages of every sample once each topic has a subscriber.

    Returns {topic: {stamp_ns: message}} of what was published. Every ``ack_every``
    samples it waits for the reliable subscribers' acknowledgements (flow control).
    """
    topics = topics or list(RECORDED)
    types = contract_topics(N_OBSERVERS, clock=True)
    node = rclpy.create_node('bag_test_publisher')
    executor = make_executor()
    executor.add_node(node)
    try:
        publishers = {t: node.create_publisher(message_class(types[t]), t, SAMPLE_QOS)
                      for t in topics}
        spin_until(executor, lambda: all(p.get_subscription_count() > 0
                                         for p in publishers.values()))
        published: dict[str, dict[int, object]] = {t: {} for t in topics}
        for count, k in enumerate(samples, start=1):
            for topic, message in contract_messages(k, SAMPLE_TIME_NS,
                                                    fault_from=fault_from).items():
                if topic in publishers:
                    publishers[topic].publish(message)
                    published[topic][k * SAMPLE_TIME_NS] = message
            if count % ack_every == 0:
                assert all(p.wait_for_all_acked(ACK) for p in publishers.values())
        assert all(p.wait_for_all_acked(ACK) for p in publishers.values())
        return published
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()


def stamp_ns(time) -> int:
    return int(time.sec) * 1_000_000_000 + int(time.nanosec)


def fields_of(message) -> dict:
    """The comparable content of a contract message from rclpy, rosbags or mcap_ros2
    (all three expose the same field names; arrays and levels are normalised)."""
    def level(value):
        return value[0] if isinstance(value, (bytes, bytearray)) else int(value)

    if hasattr(message, 'clock'):
        return {'stamp': stamp_ns(message.clock)}
    result = {'stamp': stamp_ns(message.header.stamp), 'frame_id': message.header.frame_id}
    if hasattr(message, 'name'):
        result.update(name=list(message.name), position=[float(v) for v in message.position],
                      velocity=[float(v) for v in message.velocity],
                      effort=[float(v) for v in message.effort])
    elif hasattr(message, 'accel'):
        linear, angular = message.accel.linear, message.accel.angular
        result.update(accel=[linear.x, linear.y, linear.z, angular.x, angular.y, angular.z])
    else:
        result['status'] = [(level(s.level), s.name, s.message, s.hardware_id,
                             [(kv.key, kv.value) for kv in s.values]) for s in message.status]
    return result


def write_synthetic_bag(path: Path, samples: range, overwrite: bool = False) -> dict:
    """A bag written without ROS: per-sample JointState topics (measurement, command,
    residuals) and /clock with values_of(topic, k); returns {topic: {stamp: values}}."""
    from sil_bag.synthetic import values_of
    from sil_bag.writer import BagWriter
    from sil_common import cdr

    joint_topics = ['/building/measurement', '/control/command',
                    *contract.residual_topics(N_OBSERVERS)]
    types = {'/clock': 'rosgraph_msgs/msg/Clock',
             **{t: 'sensor_msgs/msg/JointState' for t in joint_topics}}
    written: dict[str, dict[int, list[float]]] = {t: {} for t in types}
    with BagWriter(path, types, overwrite=overwrite) as writer:
        for k in samples:
            t = k * SAMPLE_TIME_NS
            writer.write('/clock', t, cdr.encode_clock(t))
            written['/clock'][t] = []
            for topic in joint_topics:
                values = values_of(topic, k, 3)
                writer.write(topic, t, cdr.encode_joint_state(
                    t, ['story_1', 'story_2', 'story_3'], velocity=values))
                written[topic][t] = list(values)
    return written
