"""sil_common.ros.HeldPublisher: the first messages wait for the expected subscribers,
then go out in order; a timeout or a message limit ends the wait (no DDS: a stand-in
publisher whose matched count the test sets, and a clock the test moves)."""

from __future__ import annotations

import pytest

pytest.importorskip('rclpy')

from sil_common.ros import HeldPublisher  # noqa: E402


class StandIn:
    def __init__(self):
        self.sent, self.matched = [], 0

    def publish(self, message):
        self.sent.append(message)

    def get_subscription_count(self):
        return self.matched


class Clock:
    def __init__(self):
        self.s = 100.0

    def __call__(self):
        return self.s


def test_held_until_the_subscribers_match_then_in_order_then_at_once():
    inner, released = StandIn(), []
    held = HeldPublisher(inner, 2, now=Clock(), on_release=lambda *a: released.append(a))
    for k in range(5):
        held.publish(k)
    inner.matched = 1
    held.publish(5)
    assert inner.sent == [] and released == []
    inner.matched = 2
    held.publish(6)
    assert inner.sent == list(range(7))
    assert released == [('subscribers', 7)] and held.released_by == 'subscribers'
    held.publish(7)
    inner.matched = 0                       # a reader leaving later changes nothing
    held.publish(8)
    assert inner.sent == list(range(9)) and len(released) == 1


def test_a_missing_subscriber_ends_the_hold_after_the_timeout():
    inner, clock = StandIn(), Clock()
    held = HeldPublisher(inner, 3, timeout_s=2.0, now=clock)
    held.publish('a')
    clock.s += 2.0
    held.publish('b')
    assert inner.sent == []                 # 2.0 s is not more than the timeout
    clock.s += 0.001
    held.publish('c')
    assert inner.sent == ['a', 'b', 'c'] and held.released_by == 'timeout'


def test_the_limit_ends_the_hold():
    inner = StandIn()
    held = HeldPublisher(inner, 1, limit=4, now=Clock())
    for k in range(3):
        held.publish(k)
    assert inner.sent == []
    held.publish(3)
    assert inner.sent == [0, 1, 2, 3] and held.released_by == 'limit'


def test_expecting_no_subscriber_publishes_at_once():
    inner = StandIn()
    held = HeldPublisher(inner, 0, now=Clock())
    held.publish('x')
    assert inner.sent == ['x'] and held.released_by is None
    assert held.get_subscription_count() == 0          # the rest is the publisher's


def test_the_bank_refuses_a_negative_hold_in_one_line():
    import subprocess
    from pathlib import Path
    bank = (Path(__file__).resolve().parent.parent / 'ros2_ws' / 'install' / 'uio_bank' / 'lib'
            / 'uio_bank' / 'uio_bank')
    result = subprocess.run([str(bank), '--ros-args', '-p', 'hold_until_subscribers:=-1'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        'error: hold_until_subscribers must be >= 0, got -1']


def test_poll_releases_when_the_readers_match_with_nothing_published_meanwhile():
    inner, clock = StandIn(), Clock()
    held = HeldPublisher(inner, 2, timeout_s=2.0, now=clock)
    assert held.poll() is False              # nothing held yet, nobody matched
    held.publish('a')
    assert held.poll() is False and inner.sent == []
    inner.matched = 2
    assert held.poll() is True and inner.sent == ['a']
    assert held.released_by == 'subscribers'


def test_poll_ends_the_hold_at_the_timeout():
    inner, clock = StandIn(), Clock()
    held = HeldPublisher(inner, 2, timeout_s=2.0, now=clock)
    held.publish('a')
    clock.s += 2.5
    assert held.poll() is True and inner.sent == ['a'] and held.released_by == 'timeout'
