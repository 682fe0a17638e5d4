"""sil_common.ros.SampleLoop, the nodes' spin loop: every message in order, timers,
services and clients, entities created while spinning, shutdown (launch-free, one process)."""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip('rclpy')

from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from ros_harness import spin_until  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from sil_common import cdr  # noqa: E402
from sil_common.ros import SAMPLE_QOS, SampleLoop, make_executor  # noqa: E402

TOPIC = '/test_sample_loop/measurement'


def make_pair(nodes, received):
    talker = rclpy.create_node('sample_loop_talker')
    listener = rclpy.create_node('sample_loop_listener', parameter_overrides=[
        rclpy.parameter.Parameter('answer', value=42)],
        automatically_declare_parameters_from_overrides=True)
    nodes += [talker, listener]
    publisher = talker.create_publisher(JointState, TOPIC, SAMPLE_QOS)
    listener.create_subscription(JointState, TOPIC, lambda data: received.append(
        cdr.decode_stamp(data)), SAMPLE_QOS, raw=True)
    return talker, listener, publisher


@pytest.mark.parametrize('batch_period_s', [0.0, 0.01])
def test_every_message_arrives_once_in_order_also_in_batches(context, batch_period_s):
    received = []
    talker, listener, publisher = make_pair(context, received)
    loop = SampleLoop(batch_period_s=batch_period_s)
    loop.add_node(talker)
    loop.add_node(listener)
    spin_until(loop, lambda: publisher.get_subscription_count() >= 1)
    encoder = cdr.JointStateEncoder(['story_1'], n_velocity=1)
    stamps = list(range(1, 1501))
    for k in stamps:           # 1500 in a burst, more than one batch and than max_take
        publisher.publish(encoder.encode(k, velocity=[0.0]))
        if k % 300 == 0:
            loop.spin_once(timeout_sec=0)
    spin_until(loop, lambda: len(received) >= len(stamps))
    loop.spin_once(timeout_sec=0.05)
    assert received == stamps
    loop.shutdown()


def test_timers_fire_on_their_period_while_messages_flow(context):
    received, fired = [], []
    talker, listener, publisher = make_pair(context, received)
    created = time.monotonic()
    listener.create_timer(0.02, lambda: fired.append(time.monotonic()),
                          clock=rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME))
    loop = SampleLoop()
    loop.add_node(talker)
    loop.add_node(listener)
    encoder = cdr.JointStateEncoder(['story_1'], n_velocity=1)
    start = time.monotonic()
    spun = [start]
    k = 0
    while time.monotonic() - start < 1.0:
        k += 1
        publisher.publish(encoder.encode(k, velocity=[0.0]))
        loop.spin_once(timeout_sec=0.001)
        spun.append(time.monotonic())
    # load-proof: the timer keeps its schedule (created + n x period, as rclpy's timers
    # do), fires at most once per period, never early, and never later than the longest
    # stretch the test itself did not let the loop run (a loaded machine) allows
    longest_gap = max(b - a for a, b in zip(spun, spun[1:], strict=False))
    slots = [int((t - created) // 0.02) for t in fired]
    late = [(t - created) - n * 0.02 for t, n in zip(fired, slots, strict=True)]
    assert len(fired) >= 5, len(fired)
    assert all(b > a for a, b in zip(slots, slots[1:], strict=False)), slots
    assert min(slots) >= 1
    assert max(late) <= longest_gap + 2e-3, (max(late), longest_gap)
    assert len(received) > 0
    loop.shutdown()


def test_services_clients_and_entities_made_while_spinning(context):
    received = []
    talker, listener, _ = make_pair(context, received)
    loop = SampleLoop()
    loop.add_node(talker)
    loop.add_node(listener)
    loop.spin_once(timeout_sec=0)
    # a subscription made after the loop started is waited on too (the node wakes it)
    late = []
    listener.create_subscription(JointState, TOPIC + '_late', lambda d: late.append(d),
                                 SAMPLE_QOS, raw=True)
    late_publisher = talker.create_publisher(JointState, TOPIC + '_late', SAMPLE_QOS)
    spin_until(loop, lambda: late_publisher.get_subscription_count() >= 1)
    late_publisher.publish(cdr.encode_joint_state(7, ['a'], velocity=[1.0]))
    spin_until(loop, lambda: late)
    assert cdr.decode_stamp(late[0]) == 7
    # the parameter service of one node answers the client of the other, both on the loop
    client = talker.create_client(GetParameters, '/sample_loop_listener/get_parameters')
    spin_until(loop, client.service_is_ready)
    future = client.call_async(GetParameters.Request(names=['answer']))
    spin_until(loop, future.done)
    assert future.result().values[0].integer_value == 42
    loop.shutdown()


def test_context_shutdown_ends_the_loop(context):
    received = []
    talker, listener, _ = make_pair(context, received)
    loop = make_executor('sample_loop')
    loop.add_node(listener)
    loop.spin_once(timeout_sec=0)
    rclpy.shutdown()
    start = time.monotonic()
    with pytest.raises(ExternalShutdownException):
        loop.spin_once(timeout_sec=5.0)
    assert time.monotonic() - start < 1.0      # woken by the shutdown, not the timeout


def test_an_unknown_executor_is_a_one_line_error():
    with pytest.raises(ValueError, match='SIL_EXECUTOR=threads: need one of sample_loop, events'):
        make_executor('threads')


def test_a_polled_subscription_is_left_to_its_node_and_taken_in_order(context):
    """create_sample_subscription(polled=True): the loop neither waits on it nor takes it
    (its callback never runs in spin_once); take_polled hands over, in this thread, every
    message that has arrived, in order, at most max_take at a time. A plain subscription
    of the same node is still the loop's."""
    from sil_common.ros import create_sample_subscription, take_polled
    polled_received, loop_received = [], []
    talker = rclpy.create_node('polled_talker')
    listener = rclpy.create_node('polled_listener')
    context += [talker, listener]
    publisher = talker.create_publisher(JointState, TOPIC, SAMPLE_QOS)
    other = talker.create_publisher(JointState, TOPIC + '_other', SAMPLE_QOS)
    polled = create_sample_subscription(listener, JointState, TOPIC, lambda data:
                                        polled_received.append(cdr.decode_stamp(data)),
                                        raw=True, polled=True)
    create_sample_subscription(listener, JointState, TOPIC + '_other', lambda data:
                               loop_received.append(cdr.decode_stamp(data)), raw=True)
    loop = SampleLoop()
    loop.add_node(talker)
    loop.add_node(listener)
    spin_until(loop, lambda: publisher.get_subscription_count() >= 1
               and other.get_subscription_count() >= 1)
    encoder = cdr.JointStateEncoder(['story_1'], n_velocity=1)
    for k in range(1, 31):
        publisher.publish(encoder.encode(k, velocity=[0.0]))
        other.publish(encoder.encode(k, velocity=[0.0]))
    spin_until(loop, lambda: len(loop_received) >= 30)
    for _ in range(5):
        loop.spin_once(timeout_sec=0.02)
    assert polled_received == []                 # never the loop's
    assert loop_received == list(range(1, 31))
    assert take_polled(polled, max_take=10) == 10
    assert polled_received == list(range(1, 11))
    deadline = time.monotonic() + 10
    while len(polled_received) < 30 and time.monotonic() < deadline:
        take_polled(polled)
        time.sleep(0.01)
    assert polled_received == list(range(1, 31))
    assert take_polled(polled) == 0              # nothing left
    plain = [s for s in listener.subscriptions if s is not polled]
    assert take_polled(plain[0]) == 0            # not polled: the loop's, untouched
    loop.shutdown()
