"""When the simulator computes its next sample: the lockstep gate and the realtime deadlines.

Pure (no rclpy): stamps and commands in, the command to step the plant with out, the
clock injected (``now`` returns steady seconds, ``sleep`` waits seconds), so tests drive
time without DDS. The simulator node only forwards its topics here.

- **Lockstep** (:class:`LockstepGate`). Publishing sample k opens the gate for its
  answers (``wait_for(k)``). Sample k+1 is computed when the command stamped t_k has
  arrived, every ``lockstep_topics`` stream delivered its message stamped t_k, and every
  ``lockstep_max_lag`` stream's latest stamp is at most its lag behind t_k (a
  :class:`sil_common.pacing.PaceGate`, the one replay's ``--pace-topic`` uses). The message
  that completes the set returns the command, and the gate stays closed until the next
  sample is published. The last sample also waits for every ``lockstep_final_topics``
  stream to reach it (``topic=samples``: to within that many samples, for a stream not
  published every sample): the run ends with nothing of theirs still in flight, however
  far they were allowed to lag.
  The run is bit-identical whatever the load: the plant sees exactly
  the answer to each sample. The stall clock starts when the wait for sample k starts;
  ``stalled()`` says it ran longer than ``lockstep_timeout_s``.
- **Realtime** (:class:`RealtimeDeadlines`). Deadline k = start + k Ts on the steady
  clock, k = 1..n; the loop sleeps to each deadline and steps with the latest command
  received (``hold``, from the subscription's thread). A *late command*: at deadline k the
  latest command is not the answer to sample k-1 (the older one is held). An *overrun*:
  the loop reached deadline k more than one period after it (stepping and publishing took
  too long, or a sleep overslept); it then runs the missed deadlines back to back, never
  skipping a sample. How late each deadline is reached is kept as a histogram
  (``lateness_counts``, ``lateness_percentile_s``): the loop's jitter, the one timing
  figure left when the controller answers on the loop's own thread (``sleep`` and
  ``poll`` then spin that thread's executor: the simulator node's ``spin_here``).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sil_common import contract
from sil_common.pacing import PaceGate
from sil_common.parameters import ParameterError, get_float, get_str


@dataclass(frozen=True)
class PacingSettings:
    """The ``simulator.*`` pacing parameters (see the simulator node's docstring)."""

    mode: str                               # 'lockstep' | 'realtime'
    lockstep_topics: tuple[str, ...]        # stamps t_k to wait for before sample k+1
    lockstep_timeout_s: float               # wall seconds without progress before stopping
    lockstep_max_lag: Mapping[str, int]     # topic -> samples its latest stamp may lag t_k
    required_subscribers: Mapping[str, int]  # topic -> count to wait for before sample 0
    # lag streams the last sample waits for -> samples their latest stamp may still lag it
    lockstep_final_topics: Mapping[str, int] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_parameters(cls, params: Mapping) -> PacingSettings:
        mode = get_str(params, 'simulator.mode', ('lockstep', 'realtime'))
        topics = tuple(_string_list(params.get('simulator.lockstep_topics', [contract.COMMAND])))
        timeout_s = get_float(params, 'simulator.lockstep_timeout_s')
        if not timeout_s > 0:
            raise ParameterError('simulator.lockstep_timeout_s must be positive, got '
                                 f'{timeout_s:g}')
        required = _parse_counts(params.get('simulator.required_subscribers', []),
                                 'simulator.required_subscribers')
        max_lag = _parse_counts(params.get('simulator.lockstep_max_lag', []),
                                'simulator.lockstep_max_lag')
        final = _parse_counts(params.get('simulator.lockstep_final_topics', []),
                              'simulator.lockstep_final_topics', bare=0)
        unknown = [topic for topic in final if topic not in max_lag]
        if unknown:
            raise ParameterError(f'simulator.lockstep_final_topics: {unknown[0]} is not a '
                                 f'simulator.lockstep_max_lag stream')
        return cls(mode, topics, timeout_s, max_lag, required, final)


class LockstepGate:
    """Sample k+1 only once every answer to sample k is in (see the module docstring).

    ``command``, ``stamp`` and ``lag`` take one message each and return the command to
    compute sample k+1 with when that message completed the answers to sample k, else
    None. While the gate is closed (before the start, between a release and the next
    ``wait_for``, after ``close``) lockstep messages are dropped uncounted; while it waits,
    one stamped other than t_k is dropped and counted in ``ignored``.
    """

    def __init__(self, sample_time_ns: int, topics: Sequence[str],
                 max_lag_samples: Mapping[str, int], timeout_s: float,
                 now: Callable[[], float] = time.monotonic,
                 final_topics: Mapping[str, int] | Sequence[str] = ()):
        self.sample_time_ns = sample_time_ns
        # the command is always awaited (it is what the plant steps with); the other
        # topics' stamps are only compared
        self.topics = tuple(topics)
        self.lag_gates = {topic: PaceGate(samples, sample_time_ns)
                          for topic, samples in max_lag_samples.items()}
        self.timeout_s = timeout_s
        self.now = now
        # lag streams the last sample waits for -> samples they may still lag it (0: its own)
        self.final_topics = (dict(final_topics) if isinstance(final_topics, Mapping)
                             else dict.fromkeys(final_topics, 0))
        self.final = False                     # the awaited sample is the last one
        self.index: int | None = None          # sample whose answers are awaited; None: closed
        self.wait_started_s = 0.0              # now() when that wait started
        self.arrived: dict[str, int] = {}      # lockstep topic -> latest stamp accepted, ns
        self.pending: np.ndarray | None = None  # the command answering sample index
        self.ignored = 0

    @property
    def waiting(self) -> bool:
        return self.index is not None

    def wait_for(self, index: int, final: bool = False) -> None:
        """Sample ``index`` is being published: await its answers (``final``: it is the
        run's last, also await ``final_topics`` at its stamp); the stall clock restarts."""
        self.index = index
        self.final = final
        self.wait_started_s = self.now()
        self.pending = None

    def close(self) -> None:
        """The run has ended: nothing more is awaited."""
        self.index = None

    def command(self, stamp_ns: int, command: np.ndarray) -> np.ndarray | None:
        if self._accept(contract.COMMAND, stamp_ns):
            self.pending = command
        return self._release()

    def stamp(self, topic: str, stamp_ns: int) -> np.ndarray | None:
        """A message of a ``lockstep_topics`` stream other than the command."""
        self._accept(topic, stamp_ns)
        return self._release()

    def lag(self, topic: str, stamp_ns: int) -> np.ndarray | None:
        """A message of a ``lockstep_max_lag`` stream (its stamp is kept even while closed)."""
        self.lag_gates[topic].answered(stamp_ns)
        return self._release()

    def stalled(self) -> bool:
        """Waiting for sample k's answers for longer than the timeout."""
        return self.waiting and self.now() - self.wait_started_s > self.timeout_s

    def missing(self) -> list[str]:
        """What sample k still waits for: lockstep topics without t_k, then any lag stream
        too far behind (as 'topic (latest stamp <= t_k - lag)')."""
        if not self.waiting:
            return []
        expected = self.index * self.sample_time_ns
        missing = [t for t in self.topics if not self._arrived(t, expected)]
        if self.pending is None and contract.COMMAND not in self.topics:
            missing.append(contract.COMMAND)
        for topic, gate in self.lag_gates.items():
            if not gate.may_publish(expected, 0):
                latest = 'none' if gate.answered_ns is None else f'{gate.answered_ns / 1e9:.3f} s'
                missing.append(f'{topic} (latest {latest}, needs '
                               f'{(expected - gate.lag_ns) / 1e9:.3f} s)')
        if self.final:
            missing += [f'{topic} (the last sample, {expected / 1e9:.3f} s)'
                        for topic in self.final_topics if not self._caught_up(topic, expected)]
        return missing

    def _caught_up(self, topic: str, expected_ns: int) -> bool:
        answered = self.lag_gates[topic].answered_ns
        allowed_ns = self.final_topics[topic] * self.sample_time_ns
        return answered is not None and answered >= expected_ns - allowed_ns

    def _accept(self, topic: str, stamp_ns: int) -> bool:
        if not self.waiting:
            return False
        if stamp_ns != self.index * self.sample_time_ns:
            self.ignored += 1
            return False
        self.arrived[topic] = stamp_ns
        return True

    def _arrived(self, topic: str, expected_ns: int) -> bool:
        if topic == contract.COMMAND:
            return self.pending is not None
        return self.arrived.get(topic) == expected_ns

    def _release(self) -> np.ndarray | None:
        if not self.waiting or self.pending is None:
            return None
        expected = self.index * self.sample_time_ns
        if not all(self._arrived(t, expected) for t in self.topics):
            return None
        if not all(gate.may_publish(expected, 0) for gate in self.lag_gates.values()):
            return None
        if self.final and not all(self._caught_up(t, expected) for t in self.final_topics):
            return None
        command, self.pending, self.index = self.pending, None, None
        return command


# the realtime deadlines' lateness histogram: 50 us bins up to 0.1 s
LATENESS_BIN_S = 50e-6
LATENESS_BINS = 2001


class RealtimeDeadlines:
    """Sleep-to-deadline at one sample per Ts, the latest command held (module docstring).

    ``late_commands`` and ``overruns`` count over the deadlines run so far.
    """

    def __init__(self, sample_time_s: float, n_dampers: int,
                 now: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 poll: Callable[[], object] | None = None):
        """``poll``: called at each deadline before the held command is read, in the
        deadline thread (the plant takes the commands that have arrived: one wake-up of
        another thread less between a command's arrival and its use)."""
        self.poll = poll
        self.period_s = sample_time_s
        self.sample_time_ns = contract.sample_time_ns(sample_time_s)
        self.now = now
        self.sleep = sleep
        self.lock = threading.Lock()            # hold() runs on the subscription's thread
        self.command = np.zeros(n_dampers)      # latest command, N
        self.command_ns = -1                    # its stamp (-1: none yet)
        self.late_commands = 0
        self.overruns = 0
        # how late each deadline was reached (wake-up and scheduling): a histogram of
        # LATENESS_BIN_S bins, the last one open-ended (memory flat however long the run)
        self.lateness_counts = [0] * LATENESS_BINS

    def hold(self, stamp_ns: int, command: np.ndarray) -> None:
        """A command arrived; kept if newer than the one held (stamps out of order dropped)."""
        with self.lock:
            if stamp_ns > self.command_ns:
                self.command, self.command_ns = command, stamp_ns

    def commands(self, n_steps: int) -> Iterator[np.ndarray]:
        """The clock starts now; yields, at deadline k = 1..n_steps, the command to step
        from sample k-1 to sample k with."""
        return self._commands(self.now(), n_steps)

    def _commands(self, origin_s: float, n_steps: int) -> Iterator[np.ndarray]:
        for k in range(1, n_steps + 1):
            deadline = origin_s + k * self.period_s
            delay = deadline - self.now()
            if delay > 0:
                self.sleep(delay)
                delay = deadline - self.now()
            if delay < -self.period_s:
                self.overruns += 1                # more than a period behind the wall clock
            self.lateness_counts[min(int(-delay / LATENESS_BIN_S), LATENESS_BINS - 1)
                                 if delay < 0 else 0] += 1
            if self.poll is not None:
                self.poll()
            with self.lock:
                command, stamp = self.command, self.command_ns
            if stamp != (k - 1) * self.sample_time_ns:
                self.late_commands += 1           # the answer to k-1 is not here: hold the last
            yield command

    def lateness_percentile_s(self, q: float) -> float | None:
        """The q-th percentile (0..100) of how late the deadlines were reached, s (the upper
        edge of its LATENESS_BIN_S bin; the open last bin: its lower edge); None before
        the first deadline."""
        total = sum(self.lateness_counts)
        if not total:
            return None
        rank, seen = q / 100.0 * total, 0
        for index, count in enumerate(self.lateness_counts):
            seen += count
            if seen >= rank and count:
                return min(index + 1, LATENESS_BINS - 1) * LATENESS_BIN_S
        return (LATENESS_BINS - 1) * LATENESS_BIN_S


def _string_list(value) -> list[str]:
    """A list parameter; one string given where a list is expected is a list of one."""
    return [value] if isinstance(value, str) else [str(v) for v in value]


def _parse_counts(entries, key: str, bare: int = 1) -> dict[str, int]:
    """``['topic=3', ...]`` -> ``{'topic': 3}`` (a bare topic counts ``bare``)."""
    counts: dict[str, int] = {}
    for entry in _string_list(entries):
        if not entry.strip():
            continue
        topic, _, count = entry.partition('=')
        try:
            counts[topic] = int(count) if count else bare
        except ValueError:
            raise ParameterError(f'{key}: {entry!r} is not topic=count') from None
    return counts
