#!/usr/bin/env python3
"""Print /fdi/diagnosis readably (for machines without the ``ros2`` command).

    python scripts/echo_diagnosis.py [--all] [--values]

By default one line per change of any component's level or message; ``--all`` prints
every message, ``--values`` adds the J_i / Th_i key-values of the summary status. On a
real Jazzy install ``ros2 topic echo /fdi/diagnosis`` shows the same messages in full.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def format_array(msg, with_values: bool) -> str:
    from summary import LEVELS, OK, level_of

    from sil_common import contract
    time_s = contract.stamp_to_ns(msg.header.stamp) / 1e9
    parts = [f'{s.name}={LEVELS.get(level_of(s), level_of(s))}' for s in msg.status]
    lines = [f't={time_s:9.3f} s  ' + ' '.join(parts)]
    for status in msg.status:
        if status.name == 'fdi' or level_of(status) != OK:
            lines.append(f'    {status.name}: {status.message}')
        if with_values and status.name == 'fdi':
            lines.append('    ' + ' '.join(f'{kv.key}={kv.value}' for kv in status.values))
    return '\n'.join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--all', action='store_true', help='print every message')
    parser.add_argument('--values', action='store_true', help='print J_i and Th_i')
    args = parser.parse_args()

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from summary import level_of

    from sil_common import contract
    from sil_common.ros import SAMPLE_QOS, make_executor

    # Ctrl-C ends the loop from here, in the main thread between two spins: with rclpy's
    # own handler the context was shut down while a take was under way, and one test run
    # ended in a traceback from take_message instead of a clean exit
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop: list[bool] = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    node = Node('echo_diagnosis')
    last: list = [None]

    def on_diagnosis(msg: DiagnosticArray) -> None:
        key = tuple((s.name, level_of(s), s.message if s.name != 'fdi' else '')
                    for s in msg.status)
        if args.all or key != last[0]:
            print(format_array(msg, args.values), flush=True)
            last[0] = key

    node.create_subscription(DiagnosticArray, contract.DIAGNOSIS, on_diagnosis, SAMPLE_QOS)
    executor = make_executor()
    executor.add_node(node)
    print(f'listening on {contract.DIAGNOSIS} (domain {os.environ.get("ROS_DOMAIN_ID", "0")}),'
          ' Ctrl-C to stop', file=sys.stderr)
    try:
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):   # Ctrl-C, either way rclpy takes it
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    sys.exit(main())
