"""What the Foxglove live view serves, without rclpy: one channel per topic, decimated.

Each topic is a foxglove-sdk channel with the topic's ROS 2 message definition as its
schema (``ros2msg``, the same text the bag's MCAP holds, so one Foxglove layout opens both)
and ``cdr`` messages: the bytes the graph published, forwarded untouched. Per-sample topics
are thinned by stamp to ``rate_hz`` of sim time (a display needs no 1 kHz); DiagnosticArray
topics (decisions on change, fault truth, /diagnostics) are forwarded whole. Log times are
the sample stamps, as in the bag.
"""

from __future__ import annotations

from collections.abc import Mapping

import foxglove

from sil_bag.topics import DIAGNOSTIC_ARRAY, jazzy_typestore
from sil_common import contract
from sil_common.diagnostics import DIAGNOSTICS_TOPIC

DEFAULT_RATE_HZ = 50.0
DEFAULT_PORT = 8765
# what docs/foxglove_layout.json plots; the rest of the contract on request (--topics)
LIVE_TOPICS = (contract.MEASUREMENT, contract.STATE, contract.COMMAND, contract.DIAGNOSIS,
               contract.FAULT_TRUTH, DIAGNOSTICS_TOPIC)


def ros2msg_schema(msgtype: str) -> bytes:
    """The message definition with its dependencies, as rosbag2 stores it in MCAP."""
    text, _ = jazzy_typestore().generate_msgdef(msgtype, ros_version=2)
    return text.encode()


class Decimator:
    """Admits a stamp at least ``period_ns`` after the last admitted one; a stamp before
    it (a new run, a replay from the start) starts over."""

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.last_ns: int | None = None

    def admit(self, stamp_ns: int) -> bool:
        if self.last_ns is None or stamp_ns < self.last_ns or \
                stamp_ns - self.last_ns >= self.period_ns:
            self.last_ns = stamp_ns
            return True
        return False


class LiveView:
    """Channels of ``topics`` ({topic: pkg/msg/Type}) in a foxglove-sdk context."""

    def __init__(self, topics: Mapping[str, str], rate_hz: float = DEFAULT_RATE_HZ,
                 context: foxglove.Context | None = None):
        if not rate_hz > 0:
            raise ValueError(f'display rate must be positive, got {rate_hz!r} Hz')
        period_ns = round(contract.NANOSECONDS_PER_SECOND / rate_hz)
        self.channels = {topic: foxglove.Channel(
            topic, schema=foxglove.Schema(name=msgtype, encoding='ros2msg',
                                          data=ros2msg_schema(msgtype)),
            message_encoding='cdr', context=context) for topic, msgtype in topics.items()}
        self.decimators = {topic: None if msgtype == DIAGNOSTIC_ARRAY else Decimator(period_ns)
                           for topic, msgtype in topics.items()}
        self.received = dict.fromkeys(topics, 0)
        self.forwarded = dict.fromkeys(topics, 0)

    def forward(self, topic: str, data: bytes, log_time_ns: int) -> bool:
        """Log ``data`` (CDR) on the topic's channel unless decimated; True if logged."""
        self.received[topic] += 1
        decimator = self.decimators[topic]
        if decimator is not None and not decimator.admit(log_time_ns):
            return False
        self.channels[topic].log(bytes(data), log_time=log_time_ns)
        self.forwarded[topic] += 1
        return True

    def close(self) -> None:
        for channel in self.channels.values():
            channel.close()
