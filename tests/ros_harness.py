"""Launch-free harness: nodes in this process, an executor spun by the test.

No sleeps as synchronisation: the test spins until a condition over received messages
holds; the wall-clock limit only turns a hang into a failure.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.node import Node

from sil_common.parameters import default_parameter_file
from sil_common.ros import SAMPLE_QOS, make_executor


@contextmanager
def ros_graph(*parameter_args: str) -> Iterator[object]:
    """rclpy initialised with the shipped parameter file plus ``-p key:=value`` args;
    yields an EventsExecutor to add nodes to."""
    args = ['--ros-args', '--params-file', str(default_parameter_file())]
    for item in parameter_args:
        args += ['-p', item]
    rclpy.init(args=args)
    executor = make_executor()
    try:
        yield executor
    finally:
        # destroy every node even when the test failed: a node kept alive by a traceback
        # would keep publishing its transient-local history into the next tests' graphs
        for node in executor.get_nodes():
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()


def spin_until(executor, condition: Callable[[], bool], timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f'condition not reached within {timeout_s} s')
        executor.spin_once(timeout_sec=0.05)


class Collector(Node):
    """Subscribes to topics and keeps every message received, in order."""

    def __init__(self, topics: dict[str, type], name: str = 'collector'):
        super().__init__(name)
        self.messages: dict[str, list] = {topic: [] for topic in topics}
        for topic, msg_type in topics.items():
            self.create_subscription(msg_type, topic, self.messages[topic].append, SAMPLE_QOS)


RUN_SIL = Path(__file__).resolve().parent.parent / 'scripts' / 'run_sil.py'


def record_graph(bag: Path, *options: str, timeout_s: float = 300.0):
    """Run the node graph (scripts/run_sil.py, its processes on loopback) into ``bag``
    with ``options`` (``--params``, ``--scenario``...); fails the test with the run's
    output unless it exits 0. Returns the finished process (stdout: the run summary)."""
    run = subprocess.run([sys.executable, str(RUN_SIL), *options, '--bag', str(bag)],
                         env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'),
                         text=True, capture_output=True, timeout=timeout_s)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run
