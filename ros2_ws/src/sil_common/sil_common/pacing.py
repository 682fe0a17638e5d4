"""Flow control by a downstream topic's stamps, shared by the simulator and replay.

A publisher of samples (the simulator in lockstep, replay with ``--pace-topic``) holds
its next sample back while a subscriber's answers lag too far behind, so that a slow node's
queue (depth 1000) is never overrun and nothing is lost. Pure: stamps in, a yes/no out.
"""

from __future__ import annotations


class PaceGate:
    """The latest stamp a topic answered, and whether it is at most ``lag_samples`` behind.

    Replay asks ``may_publish(t_k, t_0)`` before publishing sample k; the simulator asks
    ``may_publish(t_k, 0)`` before computing sample k + 1 from sample k.
    """

    def __init__(self, lag_samples: int, sample_time_ns: int):
        self.lag_ns = lag_samples * sample_time_ns
        self.answered_ns: int | None = None     # latest stamp seen, ns (stamps out of order kept)

    def answered(self, stamp_ns: int) -> None:
        if self.answered_ns is None or stamp_ns > self.answered_ns:
            self.answered_ns = stamp_ns

    def may_publish(self, time_ns: int, first_ns: int) -> bool:
        """True once the latest answer is at most the lag behind ``time_ns``."""
        if time_ns - first_ns < self.lag_ns:
            return True  # the first lag samples go out before any answer can exist
        return self.answered_ns is not None and self.answered_ns >= time_ns - self.lag_ns
