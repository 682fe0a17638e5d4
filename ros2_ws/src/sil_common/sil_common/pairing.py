"""Pairing of per-sample streams by exact stamp (no rclpy).

A sample k is complete when every named stream has delivered its message stamped t_k;
it is released at once, as ``(t_k, {stream: values})``, and samples k and k-1 are never
mixed. Every pending message older than a released stamp can no longer complete (reliable
QoS delivers in order per topic): it is dropped and counted as unpaired. Stamps at or
before the last released one and a second message of a stream for a pending stamp are
rejected and counted as out of order. A stream declared with a size has its values
checked (that many finite floats) and bad ones rejected as invalid; a stream without one
passes its values on as they are, for the consumer to judge (the supervisor turns them
into a STALE diagnosis of that sample).

With ``sample_time_ns`` every stream's stamps also pass a ``sil_common.stamps`` guard: a
stamp far ahead of the stream's last one is refused (counted ``ahead``) instead of
moving the mark past every normal sample, and a time reset (a new run, a restarted bag)
clears the pending samples and the last released stamp; ``resets`` counts them, and the
node that owns the pairer drops the state it built on the old timeline when it grows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sil_common.arrays import all_finite
from sil_common.stamps import AHEAD, BEHIND, RESET, StreamGuards

# Incomplete samples kept at most (1 s at 1 kHz): beyond that the oldest is dropped.
MAX_PENDING = 1000


@dataclass
class PairingCounters:
    unpaired: int = 0        # messages dropped because a partner of their stamp never came
    out_of_order: int = 0    # stamp at or before the last released one, or received twice
    invalid: int = 0         # wrong length or NaN/inf (streams with a size), or no stamp
    ahead: int = 0           # stamp too far ahead of its stream's last one (stamp guard)
    released: int = 0        # complete samples handed on

    @property
    def skipped(self) -> int:
        """Messages that were not handed on (unpaired, out of order, invalid or ahead)."""
        return self.unpaired + self.out_of_order + self.invalid + self.ahead


class StampPairer:
    """Buffers the messages of named streams by stamp (int ns), releases complete samples.

    ``streams``: names, or a mapping name -> number of values (checked) or None.
    """

    def __init__(self, streams: Sequence[str] | Mapping[str, int | None],
                 max_pending: int = MAX_PENDING, sample_time_ns: int | None = None):
        sizes = streams if isinstance(streams, Mapping) else dict.fromkeys(streams)
        self.sizes: dict[str, int | None] = dict(sizes)
        self.streams = tuple(self.sizes)
        self.max_pending = max_pending
        self.pending: dict[int, dict[str, Any]] = {}     # stamp -> {stream: values}
        self.last_released_ns: int | None = None
        self.counters = PairingCounters()
        self.last_problem = ''
        self.guards = (None if sample_time_ns is None
                       else StreamGuards(self.streams, sample_time_ns))
        self.resets = 0              # time resets seen: the owner clears its state

    def add(self, stream: str, stamp_ns: int, values) -> list[tuple[int, dict[str, Any]]]:
        """Store one message; the samples it completes (at most one), oldest first."""
        values, problem = self._accept(stream, stamp_ns, values)
        if problem is not None:
            return []
        parts = self.pending.setdefault(stamp_ns, {})
        parts[stream] = values
        if len(parts) < len(self.streams):
            if len(self.pending) > self.max_pending:
                lost = self._drop([min(self.pending)])
                self.last_problem = (f'more than {self.max_pending} incomplete samples: '
                                     f'{lost} message(s) of the oldest dropped')
            return []
        del self.pending[stamp_ns]
        lost = self._drop([s for s in self.pending if s < stamp_ns])
        if lost:
            self.last_problem = f'{lost} message(s) before {stamp_ns} ns lost their partner'
        self.last_released_ns = stamp_ns
        self.counters.released += 1
        return [(stamp_ns, parts)]

    def _accept(self, stream: str, stamp_ns: int, values) -> tuple[Any, str | None]:
        """(values to store, None), or (None, problem) for a message to reject, counted.

        The one place that decides whether a message may join the pending samples.
        """
        size = self.sizes[stream]
        if size is not None:
            vector = np.asarray(values, dtype=float)
            if vector.shape != (size,) or not all_finite(vector):
                return None, self.reject('invalid', f'{stream} stamped {stamp_ns} ns has '
                                         f'{vector.size} values (need {size} finite)')
            values = vector
        # the stamp guard sees only messages whose values are usable: a bad message must
        # not move a stream's timeline
        if self.guards is not None:
            verdict = self.guards.admit(stream, stamp_ns)
            if verdict == RESET:           # a new timeline: nothing pending can complete
                self.pending.clear()
                self.last_released_ns = None
                self.resets += 1
                self.last_problem = f'{stream}: {self.guards.problem(stream)}'
            elif verdict == AHEAD:
                return None, self.reject('ahead', f'{stream}: {self.guards.problem(stream)}')
            elif verdict == BEHIND:
                return None, self.reject('out_of_order',
                                         f'{stream}: {self.guards.problem(stream)}')
        if self.last_released_ns is not None and stamp_ns <= self.last_released_ns:
            return None, self.reject('out_of_order', f'{stream} stamped {stamp_ns} ns is at '
                                     f'or before the last paired sample '
                                     f'{self.last_released_ns} ns')
        if stream in self.pending.get(stamp_ns, ()):   # a second message: keep the first
            return None, self.reject('out_of_order', f'{stream} stamped {stamp_ns} ns '
                                     f'received twice')
        return values, None

    def reject(self, counter: str, problem: str) -> str:
        """Count a rejected message (``counter``: 'invalid' or 'out_of_order'); the node
        calls it too for a message without a readable stamp. Returns ``problem``."""
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
        self.last_problem = problem
        return problem

    def _drop(self, stamps: list[int]) -> int:
        """Drop the pending samples ``stamps``; the number of messages lost (unpaired)."""
        lost = sum(len(self.pending.pop(s)) for s in stamps)
        self.counters.unpaired += lost
        return lost

    def pending_streams(self) -> list[str]:
        """Streams missing from the oldest pending sample (for a STALE message)."""
        if not self.pending:
            return []
        parts = self.pending[min(self.pending)]
        return [s for s in self.streams if s not in parts]

    def newest_pending_ns(self) -> int | None:
        """Stamp of the newest incomplete sample, None if none is pending (for the lag)."""
        return max(self.pending, default=None)
