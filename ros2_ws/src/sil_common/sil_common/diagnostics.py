"""Health of the graph's nodes for ``/diagnostics`` (REP-107), without rclpy.

The shape is that of ROS's ``diagnostic_updater`` (ros/diagnostics, branch ros2-jazzy), so
every task here also runs unchanged under the real updater:

* a *task* has a ``name`` (and ``getName()``) and ``run(stat) -> stat``; it fills ``stat``
  only through ``stat.summary(level, message)``, ``stat.mergeSummary(level, message)`` and
  ``stat.add(key, value)`` with ``value`` a str: the methods of
  ``diagnostic_updater.DiagnosticStatusWrapper``;
* levels are the ``bytes`` constants of ``diagnostic_msgs/DiagnosticStatus``
  (``OK == DiagnosticStatus.OK == b'\\x00'``), as that wrapper stores them.

:class:`StatusWrapper` is the pure stand-in for the wrapper and :func:`run_tasks` the
updater's update step (one status per task, named ``<node>: <task>``, the updater's
hardware_id), used by ``sil_common.ros_diagnostics.Updater`` and by the tests.

REP-107 conventions: status names ``<node name>: <component>``; one hardware_id for the
whole building (:data:`HARDWARE_ID`); every key says its unit, e.g. ``rate (Hz)``.

Inputs are watched by sampling, at each update, a count or stamp the node keeps anyway:
nothing is added to the 1 kHz path. The price is resolution: a silence is seen at update
ticks only, so an input is reported STALE after at least ``stale_after_s`` and at most
``stale_after_s + 2 period`` of silence (:class:`StaleTask`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence

from sil_common.contract import SAMPLE_QOS_DEPTH

# diagnostic_msgs/DiagnosticStatus levels, as bytes like the message and its wrapper hold them
OK, WARN, ERROR, STALE = b'\x00', b'\x01', b'\x02', b'\x03'
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}

DIAGNOSTICS_TOPIC = '/diagnostics'
# QoS the diagnostic_updater publisher offers (reliable, volatile, keep last 1): kept so a
# swap to the real updater changes nothing for subscribers, recorder and bag metadata
DIAGNOSTICS_QOS_DEPTH = 1
DIAGNOSTICS_QOS_DURABILITY = 'VOLATILE'     # member name in rclpy and rosbags alike
HARDWARE_ID = 'sil_building'    # REP-107 hardware_id: the one building the graph simulates
PERIOD_S = 1.0                  # one DiagnosticArray per node per second
STALE_AFTER_S = 2.0             # an input silent this long (steady clock) is STALE
# a node whose output trails its newest input by more than half the per-sample QoS history
# is about to lose samples (the publisher's history is overwritten beyond it)
LAG_WARN_SAMPLES = SAMPLE_QOS_DEPTH // 2


def level_of(value: int | bytes) -> bytes:
    """A level as the message's bytes (the supervisor core uses ints 0..3)."""
    return value if isinstance(value, bytes) else bytes([int(value)])


class StatusWrapper:
    """Pure stand-in for ``diagnostic_updater.DiagnosticStatusWrapper`` (same methods,
    same merge rule); ``values`` is a list of (key, value) strings."""

    def __init__(self, name: str = '', level: bytes = OK, message: str = '',
                 hardware_id: str = ''):
        self.name = name
        self.level = level
        self.message = message
        self.hardware_id = hardware_id
        self.values: list[tuple[str, str]] = []

    def summary(self, *args) -> None:
        """``summary(level, message)`` or ``summary(other_status)``."""
        level, message = (args[0].level, args[0].message) if len(args) == 1 else args
        self.level, self.message = level_of(level), str(message)

    def clearSummary(self) -> None:  # diagnostic_updater's name
        self.summary(OK, '')

    def mergeSummary(self, *args) -> None:  # diagnostic_updater's name
        """The higher level wins; messages of two non-OK (or two OK) summaries are joined
        with '; ', as DiagnosticStatusWrapper.mergeSummary does."""
        level, message = (args[0].level, args[0].message) if len(args) == 1 else args
        level = level_of(level)
        if (level > OK) == (self.level > OK):
            if self.message:
                self.message += '; '
            self.message += message
        elif level > self.level:
            self.message = message
        if level > self.level:
            self.level = level

    def add(self, key: str, value: str) -> None:
        if not isinstance(value, str):   # the real wrapper's KeyValue refuses it
            raise TypeError(f'diagnostic value of {key!r} must be a str, got {value!r}')
        self.values.append((key, value))

    def value(self, key: str) -> str:
        return dict(self.values)[key]


class DiagnosticTask:
    """diagnostic_updater.DiagnosticTask: a name and ``run(stat) -> stat``."""

    def __init__(self, name: str):
        self.name = name

    def getName(self) -> str:  # diagnostic_updater's name
        return self.name

    def run(self, stat):
        return stat


class FunctionTask(DiagnosticTask):
    """diagnostic_updater.FunctionDiagnosticTask: ``fn(stat) -> stat``."""

    def __init__(self, name: str, fn: Callable):
        super().__init__(name)
        self.fn = fn

    def run(self, stat):
        return self.fn(stat)


class CompositeTask(DiagnosticTask):
    """diagnostic_updater.CompositeDiagnosticTask: the children's key/values in one status,
    their summaries merged (highest level; non-OK messages joined)."""

    def __init__(self, name: str, tasks: Sequence[DiagnosticTask] = ()):
        super().__init__(name)
        self.tasks = list(tasks)

    def addTask(self, task: DiagnosticTask) -> None:  # diagnostic_updater's name
        self.tasks.append(task)

    def run(self, stat):
        combined = StatusWrapper()
        original = (stat.level, stat.message)
        for task in self.tasks:
            stat.summary(*original)
            stat = task.run(stat)
            combined.mergeSummary(stat.level, stat.message)
        stat.summary(combined.level, combined.message)
        return stat


def _seconds(value: float) -> str:
    return f'{value:.3f}'


class FrequencyTask(DiagnosticTask):
    """Rate of a monotonically counted event (messages, samples), measured between updates.

    ``count()`` is sampled at each run; the counts are taken to start at 0 when the task
    is made. With ``expected_hz`` (a number, or a callable giving one or None when no
    rate is expected just now) the level is WARN outside ``expected_hz (1 +- tolerance)``.
    """

    def __init__(self, name: str, count: Callable[[], int], *,
                 expected_hz: float | Callable[[], float | None] | None = None,
                 tolerance: float = 0.05, clock: Callable[[], float] = time.monotonic):
        super().__init__(name)
        self.count, self.expected_hz, self.tolerance, self.clock = (count, expected_hz,
                                                                    tolerance, clock)
        self._previous = (clock(), 0)

    def run(self, stat):
        now, count = self.clock(), int(self.count())
        then, before = self._previous
        self._previous = (now, count)
        rate_hz = (count - before) / (now - then) if now > then else 0.0
        stat.add('rate (Hz)', f'{rate_hz:.1f}')
        stat.add('events since start (count)', str(count))
        expected = self.expected_hz() if callable(self.expected_hz) else self.expected_hz
        if expected is None:
            stat.summary(OK, f'{rate_hz:.1f} Hz')
            return stat
        stat.add('expected rate (Hz)', f'{expected:g}')
        if expected * (1 - self.tolerance) <= rate_hz <= expected * (1 + self.tolerance):
            stat.summary(OK, f'{rate_hz:.1f} Hz')
        else:
            stat.summary(WARN, f'rate {rate_hz:.1f} Hz, expected {expected:g} Hz')
        return stat


class StaleTask(DiagnosticTask):
    """STALE when ``progress()`` (a count or the newest stamp seen) has not changed for
    longer than ``stale_after_s`` on the steady clock, or never changed.

    A change is seen at the update that follows it, so the silence reported is a lower
    bound: STALE comes at least ``stale_after_s`` and at most ``stale_after_s + 2 period``
    after the input's last message.
    """

    def __init__(self, name: str, progress: Callable[[], object], *,
                 stale_after_s: float = STALE_AFTER_S, what: str = 'input',
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(name)
        if not stale_after_s > 0:
            raise ValueError(f'stale_after_s must be positive, got {stale_after_s!r}')
        self.progress, self.stale_after_s, self.what, self.clock = (progress, stale_after_s,
                                                                    what, clock)
        self._last = progress()
        self._changed_at: float | None = None

    def run(self, stat):
        now, value = self.clock(), self.progress()
        if value != self._last:
            self._last, self._changed_at = value, now
        stat.add('stale after (s)', _seconds(self.stale_after_s))
        if self._changed_at is None:
            stat.add('silent for (s)', 'never received')
            stat.summary(STALE, f'no {self.what} yet')
            return stat
        silent_s = now - self._changed_at
        stat.add('silent for (s)', _seconds(silent_s))
        if silent_s > self.stale_after_s:
            stat.summary(STALE, f'no {self.what} for {silent_s:.1f} s')
        else:
            stat.summary(OK, f'{self.what} arriving')
        return stat


def input_task(name: str, count: Callable[[], int], *, stale_after_s: float = STALE_AFTER_S,
               expected_hz: float | None = None, what: str = 'input',
               clock: Callable[[], float] = time.monotonic) -> CompositeTask:
    """One status per input: its rate and the stale watchdog on the same count."""
    return CompositeTask(name, [
        FrequencyTask(name, count, expected_hz=expected_hz, clock=clock),
        StaleTask(name, count, stale_after_s=stale_after_s, what=what, clock=clock)])


class CounterTask(DiagnosticTask):
    """Problem counters (missing, out of order, NaN dropped, late...): their totals as
    values, WARN while any of them grew since the previous update.

    ``counters()`` maps keys with their unit (``'late commands (samples)'``) to totals.
    """

    def __init__(self, name: str, counters: Callable[[], Mapping[str, int]]):
        super().__init__(name)
        self.counters = counters
        self._previous: dict[str, int] = {}

    def run(self, stat):
        totals = {key: int(value) for key, value in self.counters().items()}
        grown = {key: value - self._previous.get(key, 0) for key, value in totals.items()
                 if value > self._previous.get(key, 0)}
        self._previous = totals
        for key, value in totals.items():
            stat.add(key, str(value))
        if grown:
            stat.summary(WARN, 'new since the last report: '
                         + ', '.join(f'{n} {key}' for key, n in grown.items()))
        else:
            stat.summary(OK, 'nothing new to report' if any(totals.values()) else 'none')
        return stat


class LagTask(DiagnosticTask):
    """How far a node's output trails (samples and seconds of sim time): WARN beyond
    ``warn_samples``; ``lag_samples()`` None means nothing to compare yet."""

    def __init__(self, name: str, lag_samples: Callable[[], int | None], sample_time_s: float,
                 *, behind: str = 'newest input', warn_samples: int = LAG_WARN_SAMPLES):
        super().__init__(name)
        self.lag_samples, self.sample_time_s, self.behind, self.warn_samples = (
            lag_samples, sample_time_s, behind, warn_samples)

    def run(self, stat):
        lag = self.lag_samples()
        stat.add('lag warning above (samples)', str(self.warn_samples))
        if lag is None:
            stat.add('lag (samples)', 'n/a')
            stat.summary(OK, 'no sample yet')
            return stat
        stat.add('lag (samples)', str(int(lag)))
        stat.add('lag (s of sim time)', _seconds(lag * self.sample_time_s))
        text = f'{int(lag)} samples behind {self.behind}'
        stat.summary(WARN if lag > self.warn_samples else OK, text)
        return stat


class QueueTask(DiagnosticTask):
    """A queue's depth (items): WARN above ``warn_depth``."""

    def __init__(self, name: str, depth: Callable[[], int], warn_depth: int,
                 *, key: str = 'queue depth (messages)'):
        super().__init__(name)
        self.depth, self.warn_depth, self.key = depth, warn_depth, key

    def run(self, stat):
        depth = int(self.depth())
        stat.add(self.key, str(depth))
        stat.add('queue warning above (messages)', str(self.warn_depth))
        stat.summary(WARN if depth > self.warn_depth else OK, f'{depth} queued')
        return stat


class MirrorTask(DiagnosticTask):
    """Republishes a status computed elsewhere (the supervisor's decision per component):
    ``source()`` gives (level, message, ((key, value), ...)) or None (STALE, ``missing``)."""

    def __init__(self, name: str, source: Callable[[], tuple | None], missing: str = 'no data yet'):
        super().__init__(name)
        self.source, self.missing = source, missing

    def run(self, stat):
        found = self.source()
        if found is None:
            stat.summary(STALE, self.missing)
            return stat
        level, message, values = found
        for key, value in values:
            stat.add(key, value)
        stat.summary(level_of(level), message)
        return stat


def run_tasks(tasks: Sequence[DiagnosticTask], node_name: str,
              hardware_id: str = HARDWARE_ID) -> list[StatusWrapper]:
    """The update step of diagnostic_updater.Updater: one status per task, named
    ``<node>: <task>``, starting as ERROR 'No message was set' as the real one does.

    A task that raises gives an ERROR status saying so (the real updater would let the
    exception stop the node's timer; here one bad task must not silence the others).
    """
    statuses = []
    for task in tasks:
        stat = StatusWrapper(task.name, ERROR, 'No message was set', hardware_id)
        try:
            stat = task.run(stat)
        except Exception as error:  # noqa: BLE001 - reported on /diagnostics instead
            stat = StatusWrapper(task.name, ERROR, f'diagnostic task failed: '
                                 f'{type(error).__name__}: {error}', hardware_id)
        stat.name = f'{node_name}: {task.name}'
        statuses.append(stat)
    return statuses
