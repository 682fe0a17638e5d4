"""Stamps a node can trust: one :class:`StampGuard` per input stream (no rclpy).

The nodes of the graph keep the newest stamp they accepted and refuse anything at or
before it. Without more, one message stamped far in the future (a stray publisher, a
second graph on the domain, a corrupt replay) moves that mark so far ahead that every
normal sample after it is refused, for good. The guard decides per stamp:

* ``ACCEPT``: the first stamp, or one after the last accepted and at most
  ``max_jump_ns`` ahead of it;
* ``AHEAD``: more than ``max_jump_ns`` ahead of the last accepted: refused and counted
  (the node warns once, :meth:`StampGuard.warrants_warning`);
* ``BEHIND``: at or before the last accepted (duplicate, out of order): refused, counted;
* ``RESET``: a time reset, the way tf2 clears its buffer on a jump back in time. Either a
  stamp behind the last accepted one that lies within ``restart_window_ns`` of zero (a
  new run or a restarted bag: its first sample must not be lost, a lockstep simulator
  waits for the answer to it), or ``reset_after`` refused stamps in a row that follow one
  another (each after the previous one and at most ``max_jump_ns`` ahead of it): a
  persistent jump, backwards or forwards. The stamp is accepted as the first of the new
  timeline; the node must drop every state built on the old one (estimator, evaluation
  window, pending halves) and warn. The price of the restart rule: one stray stamp near 0
  restarts the node's estimator once (a transient, not a stall).

So one stray stamp costs one refused sample and no output is ever withheld for good: after
a persistent jump normal output resumes at the ``reset_after``-th sample of the new
timeline at the latest, after a restart near zero at its first.
"""

from __future__ import annotations

from dataclasses import dataclass

ACCEPT, AHEAD, BEHIND, RESET = 'accept', 'ahead', 'behind', 'reset'

# Defaults for a 1 kHz graph: a forward step of more than 1 s is not a gap of the graph
# (gaps up to it are bridged by the bank and the supervisor: max_bridged_samples); 10
# samples (10 ms) in a row on another timeline are a reset, not a stray publisher.
MAX_JUMP_S = 1.0
RESET_AFTER_SAMPLES = 10


def max_bridged_samples(sample_time_ns: int) -> int:
    """The longest gap (missing samples) the monitor bridges: the guard's jump. Beyond it
    the pairers start a new timeline, and the bank and the supervisor start from rest."""
    return round(MAX_JUMP_S * 1e9 / sample_time_ns)


@dataclass
class StampCounts:
    accepted: int = 0
    ahead: int = 0         # refused: too far ahead
    behind: int = 0        # refused: at or before the last accepted stamp
    resets: int = 0


class StampGuard:
    """Admits the stamps (int ns) of one stream; see the module docstring for the rules."""

    def __init__(self, sample_time_ns: int, max_jump_ns: int | None = None,
                 reset_after: int = RESET_AFTER_SAMPLES,
                 restart_window_ns: int | None = None):
        if sample_time_ns <= 0 or reset_after < 1:
            raise ValueError('StampGuard: sample_time_ns and reset_after must be positive')
        self.sample_time_ns = int(sample_time_ns)
        self.max_jump_ns = int(round(MAX_JUMP_S * 1e9) if max_jump_ns is None
                               else max_jump_ns)
        if self.max_jump_ns < self.sample_time_ns:
            raise ValueError(f'StampGuard: max_jump_ns {self.max_jump_ns} is less than one '
                             f'sample ({self.sample_time_ns} ns)')
        self.reset_after = int(reset_after)
        # a run starts at stamp 0 (k * Ts); the window tolerates a start a few samples in
        self.restart_window_ns = (self.reset_after * self.sample_time_ns
                                  if restart_window_ns is None else int(restart_window_ns))
        self.last_ns: int | None = None
        self.counts = StampCounts()
        self.last_problem = ''
        self._streak = 0                     # refused stamps in a row on one timeline
        self._streak_last_ns: int | None = None

    def warrants_warning(self, verdict: str) -> bool:
        """Whether a node should WARN about this verdict: every RESET, the first AHEAD
        (later ones are counted; BEHIND is the node's throttled out-of-order warning)."""
        return verdict == RESET or (verdict == AHEAD and self.counts.ahead == 1)

    def admit(self, stamp_ns: int) -> str:
        """ACCEPT, AHEAD, BEHIND or RESET for this stamp (``last_problem`` says why)."""
        last = self.last_ns
        if last is None or last < stamp_ns <= last + self.max_jump_ns:
            return self._accept(stamp_ns, ACCEPT)
        if stamp_ns < last and 0 <= stamp_ns < self.restart_window_ns:
            return self._reset(stamp_ns, f'stamp {stamp_ns} ns is a restart (the last '
                                         f'accepted was {last} ns)')
        follows = (self._streak_last_ns is not None and self._streak_last_ns < stamp_ns
                   <= self._streak_last_ns + self.max_jump_ns)
        self._streak = self._streak + 1 if follows else 1
        self._streak_last_ns = stamp_ns
        if self._streak >= self.reset_after:
            return self._reset(stamp_ns, f'{self._streak} stamps in a row up to {stamp_ns} ns '
                                         f'on another timeline than the last accepted '
                                         f'{last} ns')
        if stamp_ns > last:
            self.counts.ahead += 1
            self.last_problem = (f'stamp {stamp_ns} ns is more than {self.max_jump_ns / 1e9:g} s '
                                 f'ahead of the last accepted {last} ns: refused')
            return AHEAD
        self.counts.behind += 1
        self.last_problem = f'stamp {stamp_ns} ns is not after the last accepted {last} ns'
        return BEHIND

    def _accept(self, stamp_ns: int, verdict: str) -> str:
        self.last_ns = stamp_ns
        self.counts.accepted += 1
        self._streak = 0
        self._streak_last_ns = None
        return verdict

    def _reset(self, stamp_ns: int, reason: str) -> str:
        self.counts.resets += 1
        self.last_problem = f'time reset: {reason}; state cleared'
        return self._accept(stamp_ns, RESET)

    def clear(self) -> None:
        """Forget the timeline (a node that reset for another stream's RESET calls this)."""
        self.last_ns = None
        self._streak = 0
        self._streak_last_ns = None


class StreamGuards:
    """One :class:`StampGuard` per input stream of a node that pairs streams by stamp (the
    bank's pairer, the supervisor's synchroniser).

    ``admit(stream, stamp_ns)`` is the guard of that stream. On a RESET of one stream the
    others forget their timeline, so they take the new one at their next stamp instead of
    resetting the node a second time ``reset_after`` samples later; the node drops its
    pairing and evaluation state once, at the RESET.
    """

    def __init__(self, streams, sample_time_ns: int, **options):
        self.guards = {stream: StampGuard(sample_time_ns, **options) for stream in streams}

    def admit(self, stream, stamp_ns: int) -> str:
        guard = self.guards[stream]
        verdict = guard.admit(stamp_ns)
        if verdict == RESET:
            for other, other_guard in self.guards.items():
                if other != stream:
                    other_guard.clear()
        return verdict

    def warrants_warning(self, stream, verdict: str) -> bool:
        return self.guards[stream].warrants_warning(verdict)

    def problem(self, stream) -> str:
        return self.guards[stream].last_problem
