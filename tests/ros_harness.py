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


def bag_statuses(bag, topic):
    """(stamp, [(name, level, message, hardware_id, values)]) of every DiagnosticArray
    of ``topic`` in ``bag`` (a sil_bag.reader bag)."""
    from sil_common import cdr
    raw = bag.raw(topic)
    return [(stamp, [(s.name, s.level, s.message, s.hardware_id, s.values)
                     for s in cdr.decode_diagnostic_array(data)[1]])
            for stamp, data in zip(raw.log_time_ns, raw.data, strict=True)]


def bag_decisions(recorded) -> list[tuple[bytes, dict]]:
    """The supervisor's decisions in a bag, in order: (bytes, statuses) of every
    /fdi/diagnosis message but its wall-clock watchdog's (STALE while no data comes)."""
    from sil_bag.reader import read_diagnostics
    from sil_common import contract
    raw = recorded.raw(contract.DIAGNOSIS)
    return [(data, statuses) for data, (_, statuses) in zip(raw.data, read_diagnostics(raw),
                                                           strict=True)
            if not statuses['fdi'].message.startswith(contract.WATCHDOG_MESSAGES)]


def assert_same_decisions(first, second) -> int:
    """Two graph runs of one scenario made the same decisions, byte for byte: every
    /fdi/diagnosis message but the wall-clock watchdog's (:func:`bag_decisions`), by stamp.
    A stamp in one run only must be the republish after a watchdog STALE (a loaded machine
    stalled that run longer than the watchdog's timeout): the decision in force at it in
    the other run, level and message per component. Returns the stamps compared."""
    from sil_bag.topics import stamp_ns_of_cdr

    def by_stamp(bag):
        return {stamp_ns_of_cdr(data): (bytes(data), statuses)
                for data, statuses in bag_decisions(bag)}

    def rows(statuses):
        return {name: (s.level, s.message) for name, s in statuses.items()}
    runs = by_stamp(first), by_stamp(second)
    common = runs[0].keys() & runs[1].keys()
    for stamp in sorted(common):
        assert runs[0][stamp][0] == runs[1][stamp][0], stamp
    for one, other in (runs, runs[::-1]):
        for stamp in sorted(one.keys() - other.keys()):
            in_force = max(s for s in other if s < stamp)
            assert rows(one[stamp][1]) == rows(other[in_force][1]), stamp
    return len(common)


def sample_decisions(graph_bag, offline_bag):
    """The /fdi/diagnosis decisions of a graph bag and of the offline bag of the same run,
    as (stamp, [(name, level, message, hardware_id, values)]) lists, the graph's without
    what a loaded machine adds: the wall-clock watchdog's STALE (the graph stalled > its
    timeout) and the decision the node republishes after it (a change for the node),
    which is checked here to be the offline decision in force at that sample."""
    from sil_common import contract

    def decisions(bag):
        return bag_statuses(bag, contract.DIAGNOSIS)

    def watchdog(statuses):
        return dict((n, m) for n, _, m, *_ in statuses)['fdi'].startswith(
            contract.WATCHDOG_MESSAGES)
    offline = [(s, st) for s, st in decisions(offline_bag) if not watchdog(st)]
    offline_stamps = {s for s, _ in offline}
    graph, after_watchdog = [], False
    for stamp, statuses in decisions(graph_bag):
        if watchdog(statuses):
            after_watchdog = True
            continue
        if after_watchdog and stamp not in offline_stamps:
            in_force = [st for s, st in offline if s <= stamp][-1]
            assert [row[:4] for row in statuses] == [row[:4] for row in in_force], stamp
        else:
            graph.append((stamp, statuses))
        after_watchdog = False
    return graph, offline


def damper_fault_scenario(duration_s: float, purpose: str) -> str:
    """The YAML of a short El Centro run (1 m/s^2) with a 20 kN force on damper 2 from 1.2 s:
    what the graph-against-offline comparisons run (``purpose`` goes in its description)."""
    return (f'description: El Centro with a damper 2 force of 20 kN from 1.2 s ({purpose})\n'
            f'duration_s: {duration_s}\n'
            'ground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
            'sensor_noise: {std_m_s: 1.0e-4, seed: 11}\n'
            'faults:\n'
            '  - {component: actuator_2, kind: additive, start_s: 1.2, magnitude: 2.0e+4}\n')
