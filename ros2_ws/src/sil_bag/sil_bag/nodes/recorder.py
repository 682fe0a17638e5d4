"""Recorder node: every contract topic, as received (raw CDR), into a rosbag2 MCAP bag.

    recorder [-o DIR] [--overwrite] [--topics T ...] [--ros-args --params-file FILE]

Bag time stamps are the messages' sample times (header.stamp), like ``ros2 bag record
--use-sim-time``. By default every contract topic but ``/clock`` (a replay publishes the
clock again, as ``ros2 bag play --clock`` does), with the residuals in both forms (the
one-node bank's /uio/residuals and the eight-node /uio/residual_1..N): a form nobody
publishes costs nothing. At exit it reports per-sample topics' counts and gaps.

It never fails silently: the first write error (a full disk) stops it with one line naming
the bag, the cause and what the bag still holds (cut to its last complete record, readable),
exit status 1; messages its bounded queue had to drop are counted, reported, exit status 1.
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import sys
import time
from functools import partial
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState

from sil_bag.topics import (
    contract_topics,
    message_class,
    observer_of_topic,
    per_sample_topics,
    stamp_ns_of_cdr,
)
from sil_bag.writer import BagWriteError, BagWriter, GapCounter
from sil_common import contract
from sil_common import diagnostics as health
from sil_common.contract import SAMPLE_QOS_DEPTH, sample_time_ns
from sil_common.parameters import get_float
from sil_common.ros import (
    SAMPLE_QOS,
    create_sample_publisher,
    create_sample_subscription,
    node_parameters,
    run_node,
)
from sil_common.ros_diagnostics import DIAGNOSTICS_READER_QOS, node_updater

DRAIN_IDLE_S = 0.3   # stop this long after the last message of a new sample once asked to
DRAIN_MAX_S = 5.0    # ...but never later than this
WAIT_REPORT_S = 5.0  # --await-publishers: say which topics still lack one this often
# At most one wait for messages per BATCH_PERIOD_S (sil_common.ros.SampleLoop): the ~12
# messages of each sample arriving meanwhile are taken in one go, and a timer of that
# period hands them to the writing thread as one batch (one wake-up of that thread, not
# one per message). The bag's latency does not matter; each wake-up costs ~50 us here.
BATCH_PERIOD_S = 0.01


class Recorder(Node):
    # what it publishes (its progress, its health) nobody needs after a stop: no wait for
    # acknowledgements at exit (sil_common.ros.run_nodes), which a dead reader never gives
    # - after the control loop process died, 5 s for the simulator's progress reader
    flush_on_stop = False

    def __init__(self, output: Path, topics: list[str] | None, overwrite: bool,
                 await_publishers: bool = False):
        """``topics``: contract topic names to record, None for every one but /clock.

        ``await_publishers``: announce progress (create the /recorder/progress publisher,
        which a lockstep or realtime plant of run_sil.py waits for before its first sample)
        only once every recorded topic has a publisher matched to this recorder's reader.
        The plant's own count of its readers is not enough: it is the writer's side of the
        match, and a reader that has not yet matched the writer drops what it is sent
        (seen: the first 51 ground accelerations of a lockstep test run lost, its reader
        matched 1 000 samples late under load, after the writer's history had moved on)."""
        super().__init__('recorder', automatically_declare_parameters_from_overrides=True)
        params = node_parameters(self)
        n_observers = contract.bank_size(params)
        topics = chosen_topics(topics, n_observers)
        self.gaps = GapCounter(sample_time_ns(get_float(params, 'sample_time_s')),
                               per_sample_topics(n_observers) & set(topics))
        # the streams the progress follows (progress_stamp_ns), fixed with the topics
        self.paced_streams = [gaps for topic, gaps in self.gaps.topics.items()
                              if topic == contract.MEASUREMENT or is_residual_topic(topic)]
        # live: what the full queue cannot take is dropped and counted (the exit status
        # and a line say so), never a callback blocked behind the disk
        self.writer = BagWriter(output, topics, overwrite=overwrite,
                                qos_depth=SAMPLE_QOS.depth, wait_when_full=False)
        self.readers = {}
        for topic, msgtype in topics.items():
            qos = DIAGNOSTICS_READER_QOS if topic == health.DIAGNOSTICS_TOPIC else SAMPLE_QOS
            self.readers[topic] = create_sample_subscription(
                self, message_class(msgtype), topic, partial(self.on_message, topic), qos,
                raw=True)
        self.batch: list[tuple[str, int, bytes]] = []   # received, not yet handed to the writer
        # how far the bag has got, for a plant to wait on (never recorded itself): the
        # measurement's latest stamp, else the latest of any per-sample stream; the
        # publisher exists once the readers are matched (await_publishers)
        self.progress = None
        self.progress_ns: int | None = None
        self.last_wait_report = time.monotonic()
        if not await_publishers:
            self.announce()
        self.create_timer(BATCH_PERIOD_S, self.write_batch,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.stop_requested_at: float | None = None
        self.drain_cut = False      # the stop's drain ended at DRAIN_MAX_S, samples still coming
        self.last_message_at = time.monotonic()
        self.latest_stamp_ns: dict[str, int] = {}
        self.undecodable = 0
        streams = self.gaps.topics.values()
        self.health = node_updater(
            self, health.input_task('inputs', lambda: sum(g.count for g in streams),
                                    what='per-sample message'),
            health.CounterTask('gaps', lambda: {
                'missing samples (samples)': sum(g.missing for g in streams),
                'out of order (messages)': sum(g.out_of_order for g in streams)}),
            health.CompositeTask('bag', [
                health.FunctionTask('bag', self.bag_health),
                health.QueueTask('bag', self.writer.backlog, warn_depth=SAMPLE_QOS_DEPTH)]))
        print(f'recording {len(topics)} topics to {output}', flush=True)

    def request_stop(self, *_) -> None:
        if self.stop_requested_at is None:
            self.stop_requested_at = time.monotonic()

    def drained(self) -> bool:
        if self.writer.failure is not None:
            return True               # writing failed: stop now, close() says why
        if self.stop_requested_at is None:
            return False
        now = time.monotonic()
        if now - self.last_message_at > DRAIN_IDLE_S:
            return True
        # new samples still coming (the plant runs on): the bag ends here anyway
        self.drain_cut = now - self.stop_requested_at > DRAIN_MAX_S
        return self.drain_cut

    def bag_health(self, stat):
        written_bytes = sum(p.stat().st_size for p in self.writer.path.glob('*.mcap'))
        stat.add('bytes written (B)', str(written_bytes))
        stat.add('messages written (messages)', str(self.writer.written))
        stat.summary(health.OK, f'{written_bytes / 1e6:.1f} MB in {self.writer.path}')
        return stat

    def on_message(self, topic: str, data: bytes) -> None:
        if topic == health.DIAGNOSTICS_TOPIC:
            # stamped on the nodes' wall clock, about 1 Hz each: logged at the sample time
            # reached (as `ros2 bag record --use-sim-time` would) and not counted as the
            # traffic a stop waits to drain
            reached = [g.last_ns for g in self.gaps.topics.values() if g.last_ns is not None]
            self.batch.append((topic, max(reached, default=0), data))
            return
        try:
            stamp_ns = stamp_ns_of_cdr(data)
        except (struct.error, IndexError):
            self.undecodable += 1
            self.get_logger().warning(f'{topic}: {len(data)} bytes without a stamp, not '
                                      f'recorded ({self.undecodable} so far)',
                                      throttle_duration_sec=1.0)
            return
        # traffic a stop waits to drain: a message of a new sample; not the supervisor's
        # watchdog repeating its last diagnosis (STALE, the same stamp, every 0.1 s once
        # data stops: it held every stop to DRAIN_MAX_S)
        if stamp_ns > self.latest_stamp_ns.get(topic, -1):
            self.latest_stamp_ns[topic] = stamp_ns
            self.last_message_at = time.monotonic()
        self.gaps.add(topic, stamp_ns)
        self.batch.append((topic, stamp_ns, data))

    def unmatched_topics(self) -> list[str]:
        """Recorded topics whose reader has no publisher matched yet (a local-bus
        subscription, in-process and synchronous, counts as matched)."""
        return [topic for topic, reader in self.readers.items()
                if getattr(reader, 'get_publisher_count', lambda: 1)() < 1]

    def announce(self) -> None:
        self.progress = create_sample_publisher(self, JointState, contract.RECORDER_PROGRESS)

    def check_publishers(self) -> None:
        unmatched = self.unmatched_topics()
        if not unmatched:
            self.get_logger().info(f'every one of the {len(self.readers)} topics has a '
                                   f'publisher: announcing {contract.RECORDER_PROGRESS}')
            self.announce()
        elif time.monotonic() - self.last_wait_report > WAIT_REPORT_S:
            self.last_wait_report = time.monotonic()
            self.get_logger().info(f'still waiting for a publisher on {", ".join(unmatched)}')

    def write_batch(self) -> None:
        """Hand the messages received since the last call to the writer, in one go (every
        BATCH_PERIOD_S, and at close)."""
        if self.progress is None:        # await_publishers, not announced yet
            self.check_publishers()
        if not self.batch:
            return
        batch, self.batch = self.batch, []
        dropped_before = sum(self.writer.dropped.values())
        if self.writer.write_many(batch) < len(batch) and self.writer.failure is None \
                and dropped_before == 0:
            self.get_logger().error(f'the writer is {self.writer.max_queue} messages behind: '
                                    'dropping messages (counted, reported at the end)')
        self.publish_progress()

    def progress_stamp_ns(self) -> int | None:
        """How far the bag has got: the latest stamp up to which the measurement and every
        residual stream that has begun are handed to the writer (the residuals follow the
        measurement by the bank's batch). A lockstep plant that ends once this reaches its
        last sample knows the bag holds that sample's residuals too, so it need not read
        every residual itself (docs/performance.md "The lag gate without the residuals").
        Without those streams recorded: the latest stamp of any per-sample stream."""
        streams = self.gaps.topics
        paced = [g.last_ns for g in self.paced_streams if g.last_ns is not None]
        if contract.MEASUREMENT in streams and streams[contract.MEASUREMENT].last_ns is not None:
            return min(paced)
        return max((g.last_ns for g in streams.values() if g.last_ns is not None), default=None)

    def publish_progress(self) -> None:
        latest = self.progress_stamp_ns()
        # never backwards (a residual stream beginning after the measurement)
        if latest is not None and self.progress is not None and (
                self.progress_ns is None or latest > self.progress_ns):
            self.progress_ns = latest
            self.progress.publish(contract.joint_state(latest, []))

    def close(self) -> int:
        """Close the bag and report; the exit status (1: the bag lacks data it was sent)."""
        status = 0
        self.write_batch()
        try:
            self.writer.close()
            print(f'bag closed: {self.writer.path} ({self.writer.written} messages)')
        except BagWriteError as error:
            print(f'error: recorder: {error}', file=sys.stderr, flush=True)
            status = 1
        for line in self.gaps.report():
            print('  ' + line)
        if self.drain_cut:
            print(f'note: recorder: new samples still came {DRAIN_MAX_S:g} s after the stop '
                  'was asked; the bag ends there (stop the plant first for a bag that ends '
                  'with the run)', flush=True)
        missing = self.gaps.total_missing()
        if not any(g.count for g in self.gaps.topics.values()):
            print('gaps: no per-sample message received', flush=True)
        else:
            print(f'gaps: {missing} samples missing' if missing else 'gaps: none', flush=True)
        dropped = self.writer.dropped
        if dropped:
            print(f'error: recorder: dropped {sum(dropped.values())} messages the writer could '
                  f'not keep up with (queue of {self.writer.max_queue}): '
                  + ', '.join(f'{t} {n}' for t, n in sorted(dropped.items())),
                  file=sys.stderr, flush=True)
            status = 1
        if self.undecodable:
            print(f'warning: recorder: {self.undecodable} messages without a stamp not '
                  'recorded', file=sys.stderr, flush=True)
        return status


def is_residual_topic(topic: str) -> bool:
    """/uio/residuals or one of /uio/residual_1..N."""
    return topic == contract.RESIDUALS or observer_of_topic(topic) is not None


def default_bag_path() -> Path:
    root = Path(os.environ.get('SIL_ROOT', '.'))
    return root / 'bags' / time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def parse_arguments(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='recorder', description=__doc__.splitlines()[0])
    parser.add_argument('-o', '--output', type=Path, default=None,
                        help='bag directory (default bags/rosbag2_<date-time>)')
    parser.add_argument('--overwrite', action='store_true', help='replace an existing bag')
    parser.add_argument('--topics', nargs='+', default=None,
                        help='record only these contract topics (default: all)')
    parser.add_argument('--await-publishers', action='store_true',
                        help=f'publish {contract.RECORDER_PROGRESS} (what run_sil.py\'s plant '
                             'waits for before its first sample) only once every recorded '
                             'topic has a publisher matched to its reader')
    return parser.parse_args(argv)


def chosen_topics(names: list[str] | None, n_observers: int) -> dict[str, str]:
    """Topic -> type of the topics to record; ValueError naming any that is not in the
    contract."""
    available = contract_topics(n_observers, clock=True)
    names = names or [t for t in available if t != contract.CLOCK]
    unknown = [t for t in names if t not in available]
    if unknown:
        raise ValueError(f'not contract topics: {", ".join(unknown)}')
    return {t: available[t] for t in names}


def main(args=None):
    argv = sys.argv if args is None else args
    options = parse_arguments(remove_ros_args(argv)[1:])
    output = options.output or default_bag_path()
    if output.exists() and not options.overwrite:
        print(f'error: {output}: exists already; give --overwrite to replace it',
              file=sys.stderr)
        return 2

    def make_recorder() -> Recorder:
        recorder = Recorder(output, options.topics, options.overwrite,
                            await_publishers=options.await_publishers)
        # On SIGINT/SIGTERM keep spinning until the DDS queues are drained (no message
        # for DRAIN_IDLE_S), so samples already acknowledged to publishers are not lost;
        # these replace run_node's handlers, which would stop the executor at once.
        signal.signal(signal.SIGINT, recorder.request_stop)
        signal.signal(signal.SIGTERM, recorder.request_stop)
        return recorder

    return run_node(make_recorder, args=argv, done=Recorder.drained,
                    batch_period_s=BATCH_PERIOD_S)


if __name__ == '__main__':
    sys.exit(main())
