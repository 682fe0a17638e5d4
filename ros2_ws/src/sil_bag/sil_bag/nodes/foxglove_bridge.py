"""Foxglove live view: the graph's topics over the Foxglove WebSocket protocol.

    foxglove [--host 127.0.0.1] [--port 8765] [--rate-hz 50] [--topics T ...]
             [--ros-args --params-file FILE]

Open ``ws://127.0.0.1:8765`` in Foxglove (Open connection > Foxglove WebSocket) and load
docs/foxglove_layout.json. The messages are forwarded as received (raw CDR, no rclpy
conversion), per-sample topics thinned to ``--rate-hz`` of sim time (sil_bag.live_view).
Per-sample streams are subscribed best effort and volatile: the bridge never asks a 1 kHz
publisher for a retransmission or a history; the DiagnosticArray topics reliably, so no
decision is missed. Log time is the sample stamp; /diagnostics (wall-stamped) is logged at
the newest sample time seen, as the recorder does.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial

import foxglove
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from sil_bag.live_view import DEFAULT_PORT, DEFAULT_RATE_HZ, LIVE_TOPICS, LiveView
from sil_bag.topics import DIAGNOSTIC_ARRAY, contract_topics, message_class, stamp_ns_of_cdr
from sil_common.diagnostics import DIAGNOSTICS_TOPIC
from sil_common.ros import SAMPLE_QOS, run_node
from sil_common.ros_diagnostics import DIAGNOSTICS_READER_QOS

DISPLAY_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)


class FoxgloveBridge(Node):
    def __init__(self, topics: dict[str, str], host: str = '127.0.0.1', port: int = DEFAULT_PORT,
                 rate_hz: float = DEFAULT_RATE_HZ):
        super().__init__('foxglove_bridge', automatically_declare_parameters_from_overrides=True)
        self.foxglove_context = foxglove.Context()
        self.view = LiveView(topics, rate_hz, context=self.foxglove_context)
        self.server = foxglove.start_server(name='sil_building', host=host, port=port,
                                            context=self.foxglove_context)
        self.newest_ns = 0
        for topic, msgtype in topics.items():
            qos = (DIAGNOSTICS_READER_QOS if topic == DIAGNOSTICS_TOPIC else
                   SAMPLE_QOS if msgtype == DIAGNOSTIC_ARRAY else DISPLAY_QOS)
            self.create_subscription(message_class(msgtype), topic,
                                     partial(self.on_message, topic), qos, raw=True)
        print(f'foxglove: ws://{host}:{self.server.port} serving {len(topics)} topics at '
              f'{rate_hz:g} Hz per per-sample topic', flush=True)

    def on_message(self, topic: str, data: bytes) -> None:
        if topic == DIAGNOSTICS_TOPIC:
            self.view.forward(topic, data, self.newest_ns)
            return
        try:
            stamp_ns = stamp_ns_of_cdr(data)
        except (IndexError, ValueError):     # shorter than a stamp: nothing to show
            return
        self.newest_ns = max(self.newest_ns, stamp_ns)
        self.view.forward(topic, data, stamp_ns)

    def close(self) -> None:
        self.server.stop()
        self.view.close()


def parse_arguments(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='foxglove', description=__doc__.splitlines()[0])
    parser.add_argument('--host', default='127.0.0.1', help='address to serve on (127.0.0.1)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT,
                        help=f'WebSocket port ({DEFAULT_PORT}; 0: any free port)')
    parser.add_argument('--rate-hz', type=float, default=DEFAULT_RATE_HZ,
                        help='messages per second of sim time per per-sample topic (50)')
    parser.add_argument('--topics', nargs='+', default=None,
                        help=f'contract topics to serve (default: {" ".join(LIVE_TOPICS)})')
    return parser.parse_args(argv)


def main(args=None):
    argv = sys.argv if args is None else args
    options = parse_arguments(remove_ros_args(argv)[1:])
    available = contract_topics(64, clock=True)   # either residual form, any bank size
    chosen = options.topics or list(LIVE_TOPICS)
    unknown = [t for t in chosen if t not in available]
    if unknown:
        print(f'error: not contract topics: {", ".join(unknown)}', file=sys.stderr)
        return 2
    if not options.rate_hz > 0 or not 0 <= options.port < 65536:
        print('error: --rate-hz must be positive and --port in 0..65535', file=sys.stderr)
        return 2
    topics = {t: available[t] for t in chosen}
    try:
        return run_node(lambda: FoxgloveBridge(topics, options.host, options.port,
                                               options.rate_hz), args=argv)
    except RuntimeError as error:      # foxglove-sdk: address in use, bad host
        print(f'error: foxglove server on {options.host}:{options.port}: '
              f'{str(error).splitlines()[0]}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
