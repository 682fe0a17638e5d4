"""What every node shell of the graph shares: QoS, parameters, and a clean main()."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, MutableMapping
from pathlib import Path
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sil_common.contract import SAMPLE_QOS_DEPTH, SAMPLE_QOS_DURABILITY
from sil_common.parameters import ParameterError, load_parameters, unknown_parameters

# The Fast DDS profile scripts/env.sh loads (sil_common/config): every socket on loopback.
LOOPBACK_PROFILE = 'fastdds_loopback.xml'
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def confine_dds_to_loopback_profile(environ: MutableMapping[str, str] = os.environ) -> bool:
    """With the loopback profile loaded, leave discovery to it: ROS_AUTOMATIC_DISCOVERY_RANGE
    becomes SYSTEM_DEFAULT. True if the profile is loaded.

    rmw_fastrtps of Jazzy adds an unrestricted UDP transport of its own in LOCALHOST mode,
    which binds sockets to every interface whatever the profile says; the profile itself
    discovers as LOCALHOST does. Runs on import (before any rclpy.init of the project), so
    a LOCALHOST exported by hand, by a test or by a script does not undo the profile.
    """
    loaded = any(Path(environ.get(name, '')).name == LOOPBACK_PROFILE
                 for name in PROFILE_VARIABLES)
    if loaded:
        environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    return loaded


confine_dds_to_loopback_profile()

# Per-sample streams at 1 kHz: reliable and deep enough for a second of backlog, so a
# slow subscriber delays the graph instead of losing samples. Transient local: discovery
# is not symmetric, a publisher may count a subscriber as matched before that subscriber
# accepts its data (the recorder lost the first ~80 samples so); a late-joining reader
# then still gets the samples it missed from the writer's history.
SAMPLE_QOS = QoSProfile(depth=SAMPLE_QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST,
                        durability=DurabilityPolicy[SAMPLE_QOS_DURABILITY])
# How long an EventsExecutor spin may block: it must have a finite timeout, else its
# timers never fire and it ignores SIGTERM.
SPIN_TIMEOUT_S = 0.1
# How long a node that stops waits for its subscribers' acknowledgements (flush_publishers).
ACK_TIMEOUT_S = 5.0


def node_parameters(node: Node) -> dict[str, Any]:
    """The node's parameters from ``--params-file`` as the flat mapping of the cores.

    Nodes are created with ``automatically_declare_parameters_from_overrides=True``; keys
    the file lacks take the shipped defaults (:func:`load_parameters`).
    """
    parameters = node.get_parameters_by_prefix('')
    overrides = {name: p.value for name, p in parameters.items() if name != 'use_sim_time'}
    unknown = unknown_parameters(overrides)
    if unknown:
        node.get_logger().warning(f'unknown parameters, not used (misspelt?): {", ".join(unknown)}')
    return load_parameters(None, overrides)


def command_line_overrides(args: list[str]) -> dict[str, str]:
    """``name -> value text`` of every ``-p/--param name:=value`` after ``--ros-args``."""
    overrides, in_ros_args, tokens = {}, False, iter(args)
    for token in tokens:
        if token == '--ros-args':
            in_ros_args = True
        elif token == '--':
            in_ros_args = False
        elif in_ros_args and token in ('-p', '--param'):
            name, separator, value = next(tokens, '').partition(':=')
            if separator:
                overrides[name] = value
    return overrides


def check_overrides_applied(node: Node, overrides: dict[str, str]) -> None:
    """A ParameterError for a ``-p`` value ROS did not apply.

    rcl silently drops a ``-p`` value of another type than the params file's, e.g.
    ``-p supervisor.stale_timeout_s:=abc`` over the file's 0.5: the node ran on 0.5,
    printing nothing.
    """
    import yaml
    for name, text in overrides.items():
        if not node.has_parameter(name):
            continue
        try:
            wanted = yaml.safe_load(text)
        except yaml.YAMLError:
            wanted = text
        actual = node.get_parameter(name).value
        if isinstance(actual, (list, tuple)) or hasattr(actual, 'tolist'):
            actual = list(actual)
        if type(wanted) is not type(actual) or wanted != actual:
            raise ParameterError(
                f'parameter {name}: -p value {text!r} was not applied by ROS (it kept '
                f'{actual!r} of the parameter file: give a {type(actual).__name__})')


def make_executor():
    """The executor of every node: EventsExecutor keeps up with 1 kHz where others did not."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def flush_publishers(node: Node, timeout_s: float = ACK_TIMEOUT_S) -> list[str]:
    """Wait until every matched subscriber acknowledged every sample the node published
    (at most ``timeout_s`` in all); the topics still unacknowledged then.

    A reliable sample still in flight when its publisher is destroyed is lost: a recorder
    starved of CPU lost the last 4 samples of a run so.
    """
    deadline = time.monotonic() + timeout_s
    late = []
    for publisher in node.publishers:
        left = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(publisher.topic_name)
    return late


def run_node(factory: Callable[[], Node], args: list[str] | None = None,
             done: Callable[[Node], bool] | None = None,
             spin: Callable[[Node, Any, list], int] | None = None) -> int:
    """Create the node, spin it until shutdown or ``done(node)``, and exit cleanly.

    Ctrl-C and SIGTERM are a normal stop; a bad parameter, or a file the node cannot
    open, is a one-line error, exit 2. ``spin(node, executor, stop)`` replaces the spin
    loop (``stop`` becomes non-empty on a signal) and returns the exit status. At the end
    the node's ``close()`` runs if it has one (a non-zero int it returns is the exit
    status), and its publishers are flushed (:func:`flush_publishers`).
    """
    try:
        rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except RuntimeError as error:     # rclpy's RCLError: e.g. a params file rcl cannot parse
        print(f'error: {str(error).splitlines()[0]}', file=sys.stderr)
        return 2
    status = 0
    try:
        stop = []
        signal.signal(signal.SIGINT, lambda *_: stop.append(True))
        signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
        try:
            node = factory()
            check_overrides_applied(node, command_line_overrides(
                list(sys.argv if args is None else args)))
        except (ParameterError, ValueError, OSError) as error:
            print(f'error: {error}', file=sys.stderr)
            return 2
        executor = make_executor()
        executor.add_node(node)
        try:
            if spin is not None:
                status = spin(node, executor, stop)
            else:
                while rclpy.ok() and not stop and not (done and done(node)):
                    executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            close = getattr(node, 'close', None)
            if close is not None:
                status = close() or status
            late = flush_publishers(node)
            if late:
                print(f'warning: {node.get_name()}: not every subscriber acknowledged the last '
                      f'samples of {", ".join(late)} within {ACK_TIMEOUT_S:g} s', file=sys.stderr)
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return status
