"""Pairing y_k and u_k by stamp before a UIO update (no rclpy).

The residual at k needs y_k and the commanded u_k of the same stamp: samples k and k-1
are never mixed. A stamp completed by both halves is released at once; every pending
half-sample older than it can no longer be paired and is dropped and counted. Stamps at
or before the last released one (duplicates, out of order) and non-finite or wrongly
sized vectors are rejected and counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PairingCounters:
    unpaired: int = 0        # half-samples dropped because their partner never came
    out_of_order: int = 0    # stamp at or before the last released stamp
    invalid: int = 0         # wrong length or NaN/inf
    released: int = 0        # complete pairs handed to the bank


class StampPairer:
    """Buffers measurements and commands by stamp (int ns) and releases complete pairs."""

    def __init__(self, n_outputs: int, n_inputs: int, max_pending: int = 1000):
        self.sizes = {'measurement': n_outputs, 'command': n_inputs}
        self.max_pending = max_pending
        self.pending: dict[str, dict[int, np.ndarray]] = {'measurement': {}, 'command': {}}
        self.last_released_ns: int | None = None
        self.counters = PairingCounters()
        self.last_problem = ''

    def add_measurement(self, stamp_ns: int, y) -> list[tuple[int, np.ndarray, np.ndarray]]:
        return self._add('measurement', stamp_ns, y)

    def add_command(self, stamp_ns: int, u) -> list[tuple[int, np.ndarray, np.ndarray]]:
        return self._add('command', stamp_ns, u)

    def _add(self, kind: str, stamp_ns: int, values) -> list[tuple[int, np.ndarray, np.ndarray]]:
        vector = np.asarray(values, dtype=float)
        if vector.shape != (self.sizes[kind],) or not np.all(np.isfinite(vector)):
            self.counters.invalid += 1
            self.last_problem = (f'{kind} stamped {stamp_ns} ns has {vector.size} values '
                                 f'(need {self.sizes[kind]} finite)')
            return []
        if self.last_released_ns is not None and stamp_ns <= self.last_released_ns:
            self.counters.out_of_order += 1
            self.last_problem = (f'{kind} stamped {stamp_ns} ns is at or before the last '
                                 f'paired sample {self.last_released_ns} ns')
            return []
        own = self.pending[kind]
        other = self.pending['command' if kind == 'measurement' else 'measurement']
        if stamp_ns in own:  # a second message with the same stamp: keep the first
            self.counters.out_of_order += 1
            self.last_problem = f'{kind} stamped {stamp_ns} ns received twice'
            return []
        if stamp_ns not in other:
            own[stamp_ns] = vector
            if len(own) > self.max_pending:
                del own[min(own)]
                self.counters.unpaired += 1
                self.last_problem = f'more than {self.max_pending} unpaired {kind} samples'
            return []
        partner = other.pop(stamp_ns)
        for queue in self.pending.values():  # older halves can never be paired now
            stale = [s for s in queue if s < stamp_ns]
            for s in stale:
                del queue[s]
            if stale:
                self.counters.unpaired += len(stale)
                self.last_problem = (f'{len(stale)} sample(s) before {stamp_ns} ns lost '
                                     f'their partner')
        self.last_released_ns = stamp_ns
        self.counters.released += 1
        y, u = (vector, partner) if kind == 'measurement' else (partner, vector)
        return [(stamp_ns, y, u)]
