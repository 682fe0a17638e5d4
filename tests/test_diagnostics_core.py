"""The pure diagnostics core (sil_common.diagnostics): no DDS, fake clocks.

Levels and the wrapper's merge rule are those of diagnostic_msgs / diagnostic_updater; the
stale watchdog's timing bound is checked against the true time of the last message over
random arrival patterns.
"""

import pytest
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from hypothesis import given, settings
from hypothesis import strategies as st

from sil_common import diagnostics as d


class FakeClock:
    def __init__(self, t: float = 0.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


class MessageWrapper(DiagnosticStatus):
    """A wrapper over the real rclpy message, as diagnostic_updater's DiagnosticStatusWrapper
    is: the message's field setters reject a level that is not bytes or a value that is
    not str, so every task here is shown to run under the real updater too."""

    def summary(self, *args):
        level, message = (args[0].level, args[0].message) if len(args) == 1 else args
        self.level, self.message = level, message

    def mergeSummary(self, level, message):
        if (level > DiagnosticStatus.OK) == (self.level > DiagnosticStatus.OK):
            self.message = (self.message + '; ' if self.message else '') + message
        elif level > self.level:
            self.message = message
        if level > self.level:
            self.level = level

    def add(self, key, value):
        self.values.append(KeyValue(key=key, value=value))


def test_levels_are_the_message_constants():
    assert (d.OK, d.WARN, d.ERROR, d.STALE) == (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                                DiagnosticStatus.ERROR, DiagnosticStatus.STALE)
    assert d.level_of(2) == DiagnosticStatus.ERROR and d.level_of(d.STALE) == d.STALE


@pytest.mark.parametrize('first, second, merged', [
    ((d.OK, 'a'), (d.OK, 'b'), (d.OK, 'a; b')),
    ((d.OK, 'a'), (d.WARN, 'w'), (d.WARN, 'w')),
    ((d.WARN, 'w'), (d.OK, 'b'), (d.WARN, 'w')),
    ((d.WARN, 'w'), (d.ERROR, 'e'), (d.ERROR, 'w; e')),
    ((d.OK, ''), (d.STALE, 's'), (d.STALE, 's')),
])
def test_merge_summary_follows_diagnostic_updater(first, second, merged):
    for wrapper in (d.StatusWrapper(), MessageWrapper()):
        wrapper.summary(*first)
        wrapper.mergeSummary(*second)
        assert (wrapper.level, wrapper.message) == merged


def test_wrapper_refuses_a_value_that_is_not_text():
    with pytest.raises(TypeError, match='must be a str'):
        d.StatusWrapper().add('rate (Hz)', 1000.0)


def test_frequency_measured_between_updates_and_checked_against_expected():
    clock, count = FakeClock(), [0]
    task = d.FrequencyTask('x', lambda: count[0], expected_hz=1000.0, clock=clock)
    clock.t, count[0] = 0.5, 500
    stat = task.run(d.StatusWrapper())
    assert stat.level == d.OK and stat.value('rate (Hz)') == '1000.0'
    clock.t, count[0] = 1.5, 1400          # 900 Hz: outside 5 %
    stat = task.run(d.StatusWrapper())
    assert stat.level == d.WARN and stat.value('rate (Hz)') == '900.0'
    assert stat.value('events since start (count)') == '1400'
    free = d.FrequencyTask('y', lambda: count[0], expected_hz=lambda: None, clock=clock)
    clock.t = 2.5      # made at 1.5 s, counting from 0 then: 1400 events in 1 s
    stat = free.run(d.StatusWrapper())
    assert stat.level == d.OK and stat.value('rate (Hz)') == '1400.0'
    assert 'expected rate (Hz)' not in dict(stat.values)


def test_stale_before_the_first_input_then_ok_then_stale():
    clock, count = FakeClock(), [0]
    task = d.StaleTask('x', lambda: count[0], stale_after_s=2.0, clock=clock)
    assert task.run(d.StatusWrapper()).level == d.STALE            # nothing yet
    count[0], clock.t = 5, 1.0
    assert task.run(d.StatusWrapper()).level == d.OK
    for t, level in ((2.0, d.OK), (3.0, d.OK), (3.5, d.STALE)):
        clock.t = t
        stat = task.run(d.StatusWrapper())
        assert stat.level == level, t
    assert stat.value('silent for (s)') == '2.500'
    with pytest.raises(ValueError, match='positive'):
        d.StaleTask('x', lambda: 0, stale_after_s=0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 20.0), min_size=1, max_size=30), st.floats(0.0, 0.999),
       st.sampled_from([0.5, 1.0]), st.sampled_from([1.0, 2.0, 3.5]))
def test_stale_reported_between_stale_after_and_two_periods_more(arrivals, phase, period,
                                                                  stale_after):
    """Messages at random times, updates every ``period``: the first STALE after the last
    message comes after >= stale_after and <= stale_after + 2 period of true silence."""
    arrivals = sorted(arrivals)
    last = arrivals[-1]
    clock, seen = FakeClock(), [0]
    task = d.StaleTask('x', lambda: seen[0], stale_after_s=stale_after, clock=clock)
    first_stale = None
    k = 0
    while first_stale is None:
        clock.t = phase * period + k * period
        seen[0] = sum(1 for a in arrivals if a <= clock.t)
        level = task.run(d.StatusWrapper()).level
        if clock.t >= last and seen[0] == len(arrivals) and level == d.STALE:
            first_stale = clock.t
        k += 1
    assert stale_after <= first_stale - last <= stale_after + 2 * period + 1e-9


def test_input_task_merges_rate_and_watchdog():
    clock, count = FakeClock(), [0]
    task = d.input_task('measurement input', lambda: count[0], stale_after_s=2.0, clock=clock)
    clock.t, count[0] = 1.0, 1000
    stat = task.run(d.StatusWrapper())
    assert stat.level == d.OK and stat.message == '1000.0 Hz; input arriving'
    assert [k for k, _ in stat.values] == ['rate (Hz)', 'events since start (count)',
                                          'stale after (s)', 'silent for (s)']
    clock.t = 4.0
    stat = task.run(d.StatusWrapper())
    assert stat.level == d.STALE and stat.message == 'no input for 3.0 s'


def test_counters_warn_only_while_they_grow():
    counts = {'late commands (samples)': 0, 'overruns (samples)': 0}
    task = d.CounterTask('x', lambda: counts)
    assert task.run(d.StatusWrapper()).message == 'none'
    counts['late commands (samples)'] = 3
    stat = task.run(d.StatusWrapper())
    assert stat.level == d.WARN and stat.message == \
        'new since the last report: 3 late commands (samples)'
    stat = task.run(d.StatusWrapper())
    assert stat.level == d.OK and stat.value('late commands (samples)') == '3'


def test_lag_queue_and_mirror():
    lag = [None]
    task = d.LagTask('x', lambda: lag[0], 0.001, warn_samples=500)
    assert task.run(d.StatusWrapper()).value('lag (samples)') == 'n/a'
    lag[0] = 501
    stat = task.run(d.StatusWrapper())
    assert stat.level == d.WARN and stat.value('lag (s of sim time)') == '0.501'
    depth = [10]
    queue = d.QueueTask('q', lambda: depth[0], warn_depth=10)
    assert queue.run(d.StatusWrapper()).level == d.OK
    depth[0] = 11
    assert queue.run(d.StatusWrapper()).level == d.WARN
    source = [None]
    mirror = d.MirrorTask('m', lambda: source[0])
    assert mirror.run(d.StatusWrapper()).level == d.STALE
    source[0] = (2, 'fault isolated: sensor_1', (('onset_time', '1.000'),))
    stat = mirror.run(d.StatusWrapper())
    assert (stat.level, stat.message, stat.values) == (d.ERROR, 'fault isolated: sensor_1',
                                                        [('onset_time', '1.000')])


def test_run_tasks_names_per_rep107_and_survives_a_failing_task():
    def broken(stat):
        raise ZeroDivisionError('division by zero')

    tasks = [d.FunctionTask('ok', lambda s: (s.summary(d.OK, 'fine'), s)[1]),
             d.FunctionTask('broken', broken), d.FunctionTask('silent', lambda s: s)]
    statuses = d.run_tasks(tasks, 'controller')
    assert [s.name for s in statuses] == ['controller: ok', 'controller: broken',
                                          'controller: silent']
    assert {s.hardware_id for s in statuses} == {d.HARDWARE_ID}
    assert [s.level for s in statuses] == [d.OK, d.ERROR, d.ERROR]
    assert statuses[1].message == 'diagnostic task failed: ZeroDivisionError: division by zero'
    assert statuses[2].message == 'No message was set'


def test_every_task_runs_on_the_real_message_wrapper():
    clock = FakeClock(1.0)
    tasks = [d.input_task('i', lambda: 10, clock=clock), d.CounterTask('c', lambda: {'n (x)': 1}),
             d.LagTask('l', lambda: 3, 0.001), d.QueueTask('q', lambda: 0, 5),
             d.MirrorTask('m', lambda: (1, 'w', (('k', 'v'),)))]
    for task in tasks:
        stat = task.run(MessageWrapper(level=DiagnosticStatus.ERROR))
        assert isinstance(stat.level, bytes) and stat.message
        assert all(isinstance(kv.value, str) for kv in stat.values)
