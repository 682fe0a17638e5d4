"""Replay node: publish a bag's topics, with /clock, at recorded speed, a rate, or as fast
as the subscribers keep up.

    replay BAG [--topics T ...] [--rate R | --fast] [--pace-topic T [--pace-lag N]]
           [--wait-for T ...] [--no-clock]

``--fast`` publishes without pauses but waits, every ``--window`` samples, until every
reliable subscriber has acknowledged what was sent (so the DDS history, depth 1000, is
never overrun); ``--pace-topic`` also holds sample k back until that topic (e.g. the
monitor's /uio/residual_8) has answered sample k - lag, so a slow node is not overrun
either.
"""

from __future__ import annotations

import argparse
import sys
import time

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from sil_bag.reader import BagError, read_bag
from sil_bag.replay_core import PaceGate, replay_topics, sample_groups, wall_offset_s
from sil_bag.topics import CONTRACT_TYPES, contract_topics, message_class, stamp_ns_of_cdr
from sil_common.contract import CLOCK, ns_to_stamp, sample_time_ns
from sil_common.parameters import get_float
from sil_common.ros import SAMPLE_QOS, node_parameters, run_node

ACK_TIMEOUT = Duration(seconds=10)


class Replay(Node):
    def __init__(self, groups, types: dict[str, str], options):
        super().__init__('replay', automatically_declare_parameters_from_overrides=True)
        self.groups = groups
        self.options = options
        self.topic_publishers = {topic: self.create_publisher(message_class(msgtype), topic,
                                                              SAMPLE_QOS)
                                 for topic, msgtype in types.items()}
        self.clock_publisher = (None if options.no_clock
                                else self.create_publisher(Clock, CLOCK, SAMPLE_QOS))
        self.gate = None
        if options.pace_topic:
            ts_ns = sample_time_ns(get_float(node_parameters(self), 'sample_time_s'))
            self.gate = PaceGate(options.pace_lag, ts_ns)
            msgtype = contract_topics(0).get(options.pace_topic, 'sensor_msgs/msg/JointState')
            self.create_subscription(message_class(msgtype), options.pace_topic,
                                     lambda data: self.gate.answered(stamp_ns_of_cdr(data)),
                                     SAMPLE_QOS, raw=True)

    def subscribers_ready(self) -> bool:
        for topic, count in self.options.wait_counts.items():
            publisher = (self.clock_publisher if topic == CLOCK
                         else self.topic_publishers.get(topic))
            # a replayed topic: subscriptions matched to us; any other (e.g. a topic the
            # monitor publishes): subscriptions seen on the graph, so the downstream
            # nodes are up before the first sample goes out
            seen = (publisher.get_subscription_count() if publisher is not None
                    else self.count_subscribers(topic))
            if seen < count:
                return False
        return True

    def publish_group(self, group) -> None:
        if self.clock_publisher is not None:
            self.clock_publisher.publish(Clock(clock=ns_to_stamp(group.time_ns)))
        for topic, data in group.messages:
            self.topic_publishers[topic].publish(data)

    def wait_acknowledged(self) -> bool:
        publishers = list(self.topic_publishers.values())
        if self.clock_publisher is not None:
            publishers.append(self.clock_publisher)
        return all(p.wait_for_all_acked(ACK_TIMEOUT) for p in publishers)


def replay(node: Replay, executor, stop: list) -> tuple[int, float]:
    """Publish every group on schedule; returns (groups published, wall seconds)."""
    options = node.options
    deadline = time.monotonic() + options.wait_timeout
    while options.wait_for and not node.subscribers_ready() and not stop:
        if time.monotonic() > deadline:
            raise TimeoutError(f'no subscriber on {", ".join(options.wait_for)} after '
                               f'{options.wait_timeout:g} s')
        executor.spin_once(timeout_sec=0.05)
    groups = node.groups
    first_ns = groups[0].time_ns if groups else 0
    start = time.monotonic()
    published = 0
    blocked_since = None
    while published < len(groups) and not stop:
        group = groups[published]
        if not options.fast:
            # sleep to the deadline: timers are too coarse for 1 kHz here
            due = start + wall_offset_s(group.time_ns, first_ns, options.rate)
            pause = due - time.monotonic()
            if pause > 0:
                time.sleep(pause)
        if node.gate is not None and not node.gate.may_publish(group.time_ns, first_ns):
            if blocked_since is None:
                blocked_since = time.monotonic()
            elif time.monotonic() - blocked_since > options.pace_timeout:
                raise TimeoutError(f'{options.pace_topic} has not answered sample '
                                   f'{(group.time_ns - node.gate.lag_ns) / 1e9:.3f} s for '
                                   f'{options.pace_timeout:g} s')
            executor.spin_once(timeout_sec=0.005)
            continue
        blocked_since = None
        node.publish_group(group)
        published += 1
        # acknowledgement windows only without a pace topic: the pace answer is the
        # stronger flow control, and an acknowledgement can take a heartbeat (~3 s here)
        if (options.fast and node.gate is None and published % options.window == 0
                and not node.wait_acknowledged()):
            raise TimeoutError('subscribers stopped acknowledging')
        if node.gate is not None:
            executor.spin_once(timeout_sec=0)
    node.wait_acknowledged()
    return published, time.monotonic() - start


def contract_typed(types: dict[str, str], topics: list[str]) -> tuple[list[str], list[str]]:
    """(topics replayed, problems of the others): a contract topic must have its contract
    type; any other topic a type of the contract (no other message class is loaded)."""
    contract = contract_topics(64, clock=True)   # either residual form, any bank size
    kept, problems = [], []
    for topic in topics:
        msgtype = types[topic]
        if topic in contract and msgtype != contract[topic]:
            problems.append(f'{topic} has type {msgtype}, the contract says {contract[topic]}')
        elif msgtype not in CONTRACT_TYPES:
            problems.append(f'{topic} has type {msgtype}, not a type of the contract')
        else:
            kept.append(topic)
    return kept, problems


def parse_arguments(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='replay', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--topics', nargs='+', default=None, help='replay only these topics')
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument('--rate', type=float, default=1.0, help='multiple of recorded speed')
    speed.add_argument('--fast', action='store_true',
                       help='as fast as the reliable subscribers acknowledge')
    parser.add_argument('--window', type=int, default=500,
                        help='--fast: samples between acknowledgement waits (< QoS depth)')
    parser.add_argument('--pace-topic', default=None,
                        help='hold sample k until this topic has answered sample k - lag')
    parser.add_argument('--pace-lag', type=int, default=20, help='samples (see --pace-topic)')
    parser.add_argument('--pace-timeout', type=float, default=10.0,
                        help='seconds without an answer on --pace-topic before giving up')
    parser.add_argument('--wait-for', nargs='+', default=[], metavar='TOPIC[=N]',
                        help='wait until these topics have a subscriber (N of them; matched '
                             'to the replay for a replayed topic, on the graph otherwise)')
    parser.add_argument('--wait-timeout', type=float, default=30.0, help='seconds')
    parser.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    options = parser.parse_args(argv)
    if not 1e-3 <= options.rate <= 1e6:     # also refuses nan
        parser.error(f'--rate {options.rate}: give a multiple of recorded speed in [1e-3, 1e6]')
    if options.window < 1:
        parser.error('--window must be at least 1')
    options.wait_counts = {}
    for entry in options.wait_for:
        topic, _, count = entry.partition('=')
        if count and not (count.isdigit() and int(count) > 0):
            parser.error(f'--wait-for {entry}: the count must be a positive integer')
        options.wait_counts[topic] = int(count or 1)
    options.wait_for = list(options.wait_counts)
    return options


def main(args=None):
    argv = sys.argv if args is None else args
    options = parse_arguments(remove_ros_args(argv)[1:])
    try:
        bag = read_bag(options.bag)
        topics, skipped = contract_typed(bag.types, replay_topics(bag, options.topics))
        for problem in skipped:
            print(f'warning: {bag.path}: {problem}: not replayed', file=sys.stderr)
        if not topics:
            raise ValueError(f'{bag.path}: no topic of a contract type to replay')
        groups = list(sample_groups(bag, topics))
    except (BagError, ValueError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    for note in bag.notes:
        print(f'warning: {note}', file=sys.stderr)
    def spin(node, executor, stop) -> int:
        try:
            published, seconds = replay(node, executor, stop)
        except TimeoutError as error:
            print(f'error: {error}', file=sys.stderr)
            return 1
        count = sum(len(g.messages) for g in groups[:published])
        print(f'replayed {published} samples ({count} messages) of {bag.path} '
              f'in {seconds:.2f} s', flush=True)
        return 0
    return run_node(lambda: Replay(groups, {t: bag.types[t] for t in topics}, options), argv,
                    spin=spin)

if __name__ == '__main__':
    sys.exit(main())
