"""The one-process graph's local bus (sil_common.local_bus, sil_common.ros): the core without
DDS (order, no recursion, bounded drain and queue, a subscriber that raises, unknown
topics), the rclpy glue (entities through the bus only where the context has one, the
DDS path kept, a wait ended by another thread's publish), and run_sil.py --single-process
with the bus (its default) against the same run without it (--no-local-bus), sample by sample."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sil_common.local_bus import LocalBus

ROOT = Path(__file__).resolve().parent.parent
RUN = ROOT / 'scripts' / 'run_sil.py'


def frame_depth() -> int:
    frame, depth = sys._getframe(1), 0
    while frame is not None:
        frame, depth = frame.f_back, depth + 1
    return depth


# -- the core, no DDS -------------------------------------------------------------------
def test_deliveries_run_in_publication_order_one_per_subscriber():
    topics = ['/a', '/b', '/c']
    bus = LocalBus(topics, depth=1000)
    received = []
    subscribers = {'/a': ['a1', 'a2'], '/b': ['b1'], '/c': []}
    for topic, names in subscribers.items():
        for name in names:
            bus.subscribe(topic, lambda data, name=name: received.append((name, data)))
    rng = random.Random(7)
    published = [(rng.choice(topics), bytes([i % 256, i // 256])) for i in range(500)]
    queued = sum(bus.publish(topic, data) for topic, data in published)
    # the second path: every publication, then its topic's subscribers in subscription order
    expected = [(name, data) for topic, data in published for name in subscribers[topic]]
    assert queued == len(expected) == bus.pending
    assert received == []                     # publish only queues
    assert bus.drain(10_000) == len(expected)
    assert received == expected
    assert bus.pending == 0 and bus.delivered == len(expected)


def test_a_ping_pong_does_not_recurse():
    """Lockstep's shape: each delivery publishes the answer; the stack stays flat."""
    bus = LocalBus(['/measurement', '/command'], depth=1000)
    rounds = 5000
    depths, order = [], []

    def controller(data: bytes) -> None:
        depths.append(frame_depth())
        order.append(('controller', int(data)))
        bus.publish('/command', data)

    def plant(data: bytes) -> None:
        depths.append(frame_depth())
        order.append(('plant', int(data)))
        if int(data) + 1 < rounds:
            bus.publish('/measurement', str(int(data) + 1).encode())
    bus.subscribe('/measurement', controller)
    bus.subscribe('/command', plant)
    bus.publish('/measurement', b'0')
    assert bus.drain(10 * rounds) == 2 * rounds
    assert order == [(who, k) for k in range(rounds) for who in ('controller', 'plant')]
    assert len(set(depths)) == 1              # every delivery at the same stack depth


def test_a_drain_from_a_delivery_is_refused():
    bus = LocalBus(['/a'], depth=10)
    errors = []

    def nested(data: bytes) -> None:
        try:
            bus.drain(1)
        except RuntimeError as error:
            errors.append(str(error))
    bus.subscribe('/a', nested)
    bus.publish('/a', b'x')
    bus.drain(5)
    assert len(errors) == 1 and 'recurse' in errors[0] and '\n' not in errors[0]


def test_the_drain_is_bounded_and_goes_on_in_order():
    """An endless ping-pong: each drain runs at most its budget, the next one continues."""
    bus = LocalBus(['/ping', '/pong'], depth=1000)
    order = []
    bus.subscribe('/ping', lambda d: (order.append(int(d)), bus.publish('/pong', d)))
    bus.subscribe('/pong', lambda d: (order.append(int(d)),
                                      bus.publish('/ping', str(int(d) + 1).encode())))
    bus.publish('/ping', b'0')
    budgets = [7, 1, 13, 100, 3]
    for budget in budgets:
        assert bus.drain(budget) == budget
        assert bus.pending == 1               # the next delivery, queued by the last one
    assert order == [k // 2 for k in range(sum(budgets))]


def test_a_subscriber_that_raises_loses_only_its_delivery():
    bus = LocalBus(['/a'], depth=100)
    received = []
    bus.subscribe('/a', lambda d: received.append(('first', d)))

    def fragile(data: bytes) -> None:
        if data == b'2':
            raise ValueError('cannot take 2')
        received.append(('fragile', data))
    bus.subscribe('/a', fragile)
    bus.subscribe('/a', lambda d: received.append(('last', d)))
    messages = [str(k).encode() for k in range(5)]
    for data in messages:
        bus.publish('/a', data)
    with pytest.raises(ValueError, match='cannot take 2'):
        bus.drain(100)
    delivered_before = len(received)
    assert bus.pending == 3 * len(messages) - delivered_before - 1
    bus.drain(100)
    expected = [(who, d) for d in messages for who in ('first', 'fragile', 'last')
                if (who, d) != ('fragile', b'2')]
    assert received == expected


def test_unknown_topics_and_bad_input_are_one_line_errors():
    bus = LocalBus(['/a'], depth=10)
    failures = [(ValueError, lambda: bus.subscribe('/b', print)),
                (ValueError, lambda: bus.publish('/b', b'x')),
                (TypeError, lambda: bus.publish('/a', 'not bytes')),
                (ValueError, lambda: bus.subscribe('/a', 'not callable')),
                (ValueError, lambda: LocalBus(['relative'], depth=10)),
                (ValueError, lambda: LocalBus(['/a'], depth=0))]
    for kind, action in failures:
        with pytest.raises(kind) as error:
            action()
        assert str(error.value).startswith('local bus') and '\n' not in str(error.value)
    assert bus.publish('/a', b'x') == 0 and bus.pending == 0   # carried, nobody listens
    bus.close()
    with pytest.raises(ValueError, match='closed'):
        bus.subscribe('/a', print)


def test_the_queue_keeps_the_newest_and_counts_what_it_drops():
    depth = 3
    bus = LocalBus(['/a'], depth=depth)
    received = []
    for name in ('x', 'y'):
        bus.subscribe('/a', lambda d, name=name: received.append((name, d)))
    entries = [(name, bytes([k])) for k in range(5) for name in ('x', 'y')]
    for k in range(5):
        bus.publish('/a', bytes([k]))
    limit = depth * 2                          # depth per subscription, shared
    assert bus.dropped == len(entries) - limit
    bus.drain(100)
    assert received == entries[-limit:]


def test_unsubscribe_stops_queued_deliveries_too():
    bus = LocalBus(['/a'], depth=10)
    received = []
    keep = bus.subscribe('/a', lambda d: received.append(('keep', d)))
    gone = bus.subscribe('/a', lambda d: received.append(('gone', d)))
    bus.publish('/a', b'1')
    gone.destroy()
    gone.destroy()                             # twice: nothing
    bus.publish('/a', b'2')
    assert bus.subscriber_count('/a') == 1
    bus.drain(10)
    assert received == [('keep', b'1'), ('keep', b'2')]
    keep.destroy()
    assert bus.publish('/a', b'3') == 0


def test_a_publish_while_the_drainer_waits_wakes_it_once():
    bus = LocalBus(['/a'], depth=10)
    bus.subscribe('/a', lambda d: None)
    woken = []
    bus.waker = lambda: woken.append(True)
    bus.publish('/a', b'1')
    assert woken == []                         # not waiting: no wake-up to pay for
    bus.sleeping = True
    bus.publish('/a', b'2')
    bus.publish('/a', b'3')
    assert woken == [True] and not bus.sleeping
    assert bus.drain(10) == 3


def test_a_fed_topic_reaches_every_subscriber_in_order_with_the_carried_ones():
    """The monitor process's shape: the measurement fed from DDS to two nodes, the
    residuals published by one of them to the other."""
    bus = LocalBus(['/residuals'], depth=1000, fed=['/measurement'])
    assert bus.feeds('/measurement') and not bus.carries('/measurement')
    assert bus.carries('/residuals') and not bus.feeds('/residuals')
    assert bus.topics == ('/residuals',) and bus.fed_topics == ('/measurement',)
    received = []
    bus.subscribe('/measurement', lambda d: (received.append(('bank', d)),
                                             bus.publish('/residuals', b'r' + d)))
    bus.subscribe('/measurement', lambda d: received.append(('supervisor', d)))
    bus.subscribe('/residuals', lambda d: received.append(('supervisor', d)))
    taken = [bytes([k]) for k in range(50)]
    for k, data in enumerate(taken):
        # what rclpy may hand a raw subscription: a memoryview, or bytes
        assert bus.feed('/measurement', memoryview(data) if k % 2 else data) == 2
    bus.drain(10_000)
    # the second path: per message the bank, then the supervisor; the residuals the
    # bank's callbacks publish queue behind every measurement fed before the drain
    expected = ([e for d in taken for e in (('bank', d), ('supervisor', d))]
                + [('supervisor', b'r' + d) for d in taken])
    assert received == expected
    assert all(type(d) is bytes for _, d in received)


def test_a_fed_topic_is_not_published_and_a_carried_one_is_not_fed():
    bus = LocalBus(['/a'], depth=10, fed=['/f'])
    failures = [(lambda: bus.publish('/f', b'x'), 'fed from another process'),
                (lambda: bus.feed('/a', b'x'), 'not fed'),
                (lambda: bus.feed('/nowhere', b'x'), 'not one of its topics'),
                (lambda: LocalBus(['/a'], depth=10, fed=['/a']), 'both published'),
                (lambda: LocalBus([], depth=10, fed=['f']), 'not an absolute')]
    for action, says in failures:
        with pytest.raises(ValueError, match=says) as error:
            action()
        assert str(error.value).startswith('local bus') and '\n' not in str(error.value)
    assert bus.feed('/f', b'x') == 0 and bus.pending == 0     # fed, nobody listens here


# -- the rclpy glue ---------------------------------------------------------------------
rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.subscription import Subscription  # noqa: E402
from ros_harness import assert_same_decisions, bag_decisions, spin_until  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from sil_common import cdr, contract  # noqa: E402
from sil_common.ros import (  # noqa: E402
    SAMPLE_QOS,
    LocalBusPublisher,
    SampleLoop,
    attach_local_bus,
    create_sample_publisher,
    create_sample_subscription,
    local_bus_of,
    make_executor,
)

TOPIC = '/test_local_bus/measurement'
DIAGNOSIS_TOPIC = '/test_local_bus/diagnosis'


def test_without_a_bus_the_helpers_make_plain_rclpy_entities(context):
    node = rclpy.create_node('local_bus_plain')
    context.append(node)
    assert local_bus_of() is None
    publisher = create_sample_publisher(node, JointState, TOPIC)
    subscription = create_sample_subscription(node, JointState, TOPIC, print, raw=True)
    assert not isinstance(publisher, LocalBusPublisher)
    assert isinstance(subscription, Subscription) and subscription in node.subscriptions


def test_in_process_subscribers_get_the_bytes_by_the_bus_and_dds_still_carries_them(context):
    bus = attach_local_bus([TOPIC, DIAGNOSIS_TOPIC])
    with pytest.raises(ValueError, match='has one already'):
        attach_local_bus([TOPIC])
    with pytest.raises(ValueError, match='SampleLoop'):
        make_executor('events')
    talker, listener, outsider = (rclpy.create_node(f'local_bus_{n}')
                                  for n in ('talker', 'listener', 'outsider'))
    context += [talker, listener, outsider]
    local, typed, over_dds = [], [], []
    publisher = create_sample_publisher(talker, JointState, TOPIC)
    diagnosis_publisher = create_sample_publisher(talker, DiagnosticArray, DIAGNOSIS_TOPIC)
    subscription = create_sample_subscription(listener, JointState, TOPIC, local.append,
                                              raw=True)
    create_sample_subscription(listener, DiagnosticArray, DIAGNOSIS_TOPIC, typed.append)
    # a plain DDS reader: what another process sees (the bytes still go out by DDS)
    outsider.create_subscription(JointState, TOPIC, over_dds.append, SAMPLE_QOS, raw=True)
    assert isinstance(publisher, LocalBusPublisher)
    assert list(listener.subscriptions) == []     # no DDS reader for the bus's topics
    assert subscription.topic_name == TOPIC
    loop = SampleLoop()
    for node in (talker, listener, outsider):
        loop.add_node(node)
    spin_until(loop, lambda: publisher.publisher.get_subscription_count() == 1)
    assert publisher.get_subscription_count() == 2   # the DDS reader + the local one
    encoder = cdr.JointStateEncoder(['story_1', 'story_2'], n_velocity=2)
    sent = [encoder.encode(k, velocity=[k * 0.5, -k * 0.25]) for k in range(1, 301)]
    for data in sent:
        publisher.publish(data)
    statuses = [contract.Status('fdi', 2, 'fault isolated: sensor_2', 'fdi', (('k', 'v'),))]
    diagnosis_bytes = cdr.encode_diagnostic_array(7_000_000, statuses)
    diagnosis_publisher.publish(diagnosis_bytes)
    spin_until(loop, lambda: len(over_dds) >= len(sent) and len(typed) == 1)
    loop.spin_once(timeout_sec=0.05)
    assert local == sent                          # once each, in order, the same bytes
    assert [bytes(d) for d in over_dds] == sent   # and every one over DDS
    # the typed subscriber gets what rclpy would have made of the bytes
    from rclpy.serialization import deserialize_message
    assert typed == [deserialize_message(diagnosis_bytes, DiagnosticArray)]
    assert typed[0].status[0].message == 'fault isolated: sensor_2'
    loop.shutdown()
    rclpy.try_shutdown()
    assert local_bus_of() is None and bus.closed  # the next rclpy.init starts without one


def test_nodes_of_a_process_share_one_dds_reader_of_a_fed_topic(context):
    """The monitor process (fdi_supervisor monitor): two nodes take the measurement of
    another process by one DDS reader; each gets every message once, in order, and the
    publisher sees one reader."""
    bus = attach_local_bus([DIAGNOSIS_TOPIC], fed=[TOPIC])
    bank, supervisor, plant = (rclpy.create_node(f'local_bus_{n}')
                               for n in ('bank', 'supervisor', 'plant'))
    context += [bank, supervisor, plant]
    got = {'bank': [], 'supervisor': []}
    create_sample_subscription(bank, JointState, TOPIC, got['bank'].append, raw=True)
    create_sample_subscription(supervisor, JointState, TOPIC, got['supervisor'].append,
                               raw=True)
    # one reader, on the first subscriber's node; none on the second
    assert len(list(bank.subscriptions)) == 1 and list(supervisor.subscriptions) == []
    assert bus.feeders[TOPIC] is list(bank.subscriptions)[0]
    # the plant: as if another process (the bus does not carry what it publishes)
    publisher = create_sample_publisher(plant, JointState, TOPIC)
    assert not isinstance(publisher, LocalBusPublisher)
    loop = SampleLoop()
    for node in (bank, supervisor, plant):
        loop.add_node(node)
    spin_until(loop, lambda: publisher.get_subscription_count() == 1)
    encoder = cdr.JointStateEncoder(['story_1', 'story_2'], n_velocity=2)
    sent = [encoder.encode(k, velocity=[k * 0.5, -k * 0.25]) for k in range(1, 301)]
    for data in sent:
        publisher.publish(data)
    spin_until(loop, lambda: len(got['supervisor']) >= len(sent))
    loop.spin_once(timeout_sec=0.05)
    assert got['bank'] == got['supervisor'] == sent
    assert publisher.get_subscription_count() == 1
    loop.shutdown()


def test_a_publish_from_another_thread_ends_the_loops_wait(context):
    """The realtime simulator publishes from its own thread: the delivery must not wait
    for the loop's timeout."""
    attach_local_bus([TOPIC])
    talker, listener = rclpy.create_node('local_bus_thread'), rclpy.create_node('local_bus_in')
    context += [talker, listener]
    received = []
    publisher = create_sample_publisher(talker, JointState, TOPIC)
    create_sample_subscription(listener, JointState, TOPIC, received.append, raw=True)
    loop = SampleLoop()
    loop.add_node(talker)
    loop.add_node(listener)
    loop.spin_once(timeout_sec=0)                 # collect: the loop has the bus now
    data = cdr.encode_joint_state(1, ['story_1'], velocity=[1.0])
    delays = []
    for _ in range(3):
        timer = threading.Timer(0.2, publisher.publish, args=(data,))
        timer.start()
        started = time.monotonic()
        count = len(received)
        while len(received) == count and time.monotonic() - started < 10:
            loop.spin_once(timeout_sec=5.0)
        delays.append(time.monotonic() - started)
        timer.join()
    assert len(received) == 3
    assert max(delays) < 2.0, delays              # woken, not the 5 s timeout
    loop.shutdown()


# -- the one-process graph, with the bus and without --------------------------------------
SCENARIO = """\
description: short El Centro run with a sensor fault
duration_s: {duration}
ground_motion: {{kind: elcentro, peak_m_s2: 1.0}}
sensor_noise: {{std_m_s: 1.0e-4, seed: 5}}
faults:
  - {{component: sensor_2, kind: bias, start_s: 0.5, magnitude: 4.0}}
"""


def test_one_process_with_the_bus_equals_the_run_without_and_the_recorder_gets_it_all(
        tmp_path):
    """The one-process graph (the bus by default), the same without the bus, and in
    realtime: the same bytes on every per-sample topic, the same decisions."""
    from sil_bag.reader import read_bag
    from sil_bag.topics import per_sample_topics, stamp_ns_of_cdr
    duration_s, sample_ns = 1.2, 1_000_000
    samples = round(duration_s * 1e9 / sample_ns)
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(SCENARIO.format(duration=duration_s))
    bags, stats = {}, {}
    # the bus is the one-process graph's default; --no-local-bus: every delivery by DDS.
    # Realtime too: its deadlines run on the process's thread, where the controller
    # answers by the bus before the next one, so no command is late and the plant steps
    # with the very commands of lockstep: the same bytes
    runs = (('bus', []), ('dds', ['--no-local-bus']), ('realtime', ['--mode', 'realtime']))
    names = [name for name, _ in runs]
    for name, options in runs:
        bags[name], stats[name] = tmp_path / f'bag_{name}', tmp_path / f'{name}.json'
        result = subprocess.run(
            [sys.executable, str(RUN), '--single-process', '--scenario', str(scenario),
             '--bag', str(bags[name]), '--stats', str(stats[name]), *options],
            capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        said = 'DDS' if name == 'dds' else 'the local bus'
        assert f'in-process deliveries by {said}' in result.stdout
    recorded = {name: read_bag(bag) for name, bag in bags.items()}
    for name in ('dds', 'realtime'):
        assert set(recorded[name].types) == set(recorded['bus'].types), name
    expected_stamps = [k * sample_ns for k in range(samples)]
    sample_streams = (per_sample_topics(8) | {contract.FAULT_TRUTH}) & set(recorded['bus'].types)
    assert contract.MEASUREMENT in sample_streams and contract.RESIDUALS in sample_streams
    for topic in sorted(sample_streams):
        streams = {name: recorded[name].raw(topic).data for name in names}
        if topic != contract.FAULT_TRUTH:      # published on change and every 100th
            # the recorder, another process, got every sample once over DDS
            assert sorted(stamp_ns_of_cdr(d) for d in streams['bus']) == expected_stamps, topic
        by_stamp = {name: {stamp_ns_of_cdr(d): bytes(d) for d in s}
                    for name, s in streams.items()}
        assert len(by_stamp['bus']) == len(streams['bus']), topic
        for name in ('dds', 'realtime'):
            assert by_stamp[name] == by_stamp['bus'], (name, topic)
    # the diagnosis: the same decisions, byte for byte and in order
    decided = {name: bag_decisions(bag) for name, bag in recorded.items()}
    for name in ('dds', 'realtime'):
        assert assert_same_decisions(recorded['bus'], recorded[name]) >= (
            samples // contract.DIAGNOSIS_PERIOD_SAMPLES), name
    # the watcher, its diagnosis by the bus: the first ERROR per component that the bag has
    first_error = {}
    for data, statuses in decided['bus']:
        for component, status in statuses.items():
            if component != 'fdi' and status.level == 2 and component not in first_error:
                first_error[component] = stamp_ns_of_cdr(data) / 1e9
    figures = {name: json.loads(path.read_text()) for name, path in stats.items()}
    assert 'sensor_2' in first_error
    for name in names:
        assert figures[name]['isolated'] == first_error, name
        assert figures[name]['samples'] == samples, name
    assert figures['realtime']['late_commands'] == 0


@pytest.mark.parametrize('option', ['--local-bus', '--no-local-bus'])
def test_local_bus_without_single_process_is_a_one_line_error(option):
    result = subprocess.run([sys.executable, str(RUN), option, '--no-record'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f'error: {option}: only with --single-process (separate processes have no '
        'local bus)']
