"""Pairing of the per-sample streams by stamp (no rclpy).

A sample k is complete when every stream has delivered its message stamped t_k. It is
released together with the older samples that can no longer complete: a newer complete
sample means their missing parts were lost (reliable QoS delivers in order per topic), so
they are dropped and counted, never mixed with a neighbour.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

# Incomplete samples kept at most (1 s at 1 kHz): beyond that the oldest are dropped.
MAX_PENDING = 1000


class Synchroniser:
    """Collects ``add(stream, stamp_ns, value)``; returns completed samples in stamp order."""

    def __init__(self, streams: Sequence[Hashable]):
        self.streams = tuple(streams)
        self._pending: dict[int, dict[Hashable, Any]] = {}
        self.dropped = 0

    def add(self, stream: Hashable, stamp_ns: int, value: Any) -> list[tuple[int, dict]]:
        """Store one message; the samples this completes (oldest first), maybe none."""
        parts = self._pending.setdefault(stamp_ns, {})
        parts[stream] = value
        if len(parts) < len(self.streams):
            if len(self._pending) > MAX_PENDING:
                oldest = min(self._pending)
                del self._pending[oldest]
                self.dropped += 1
            return []
        older = [s for s in self._pending if s < stamp_ns]
        for s in older:
            del self._pending[s]
        self.dropped += len(older)
        del self._pending[stamp_ns]
        return [(stamp_ns, parts)]

    def pending_streams(self) -> list[Hashable]:
        """Streams missing from the oldest pending sample (for a STALE message)."""
        if not self._pending:
            return []
        parts = self._pending[min(self._pending)]
        return [s for s in self.streams if s not in parts]

    def newest_pending_ns(self) -> int | None:
        """Stamp of the newest incomplete sample, None if none is pending (for the lag)."""
        return max(self._pending, default=None)
