"""What replay publishes and when: the schedule of a bag, without rclpy.

Messages are grouped by bag time stamp (one group per sample k); each group is preceded
by a /clock tick of that time. The recorded /clock topic is not replayed as such: the
replay's own tick per group takes its place, so a subset of topics still has a clock.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from sil_bag.reader import Bag, iter_time_ordered
from sil_common.contract import CLOCK
from sil_common.pacing import PaceGate  # the replay's --pace-topic gate, shared with the simulator

__all__ = ['PaceGate', 'SampleGroup', 'replay_topics', 'sample_groups', 'wall_offset_s']


@dataclass
class SampleGroup:
    time_ns: int                      # bag time stamp of the group
    messages: list[tuple[str, bytes]]  # (topic, serialised message), in bag order


def replay_topics(bag: Bag, chosen: Iterable[str] | None) -> list[str]:
    """The topics to publish: all of the bag's but /clock, or the chosen ones it has."""
    available = [t for t in bag.types if t != CLOCK]
    if chosen is None:
        if not available:
            raise ValueError(f'{bag.path}: nothing to replay (the bag has only '
                             f'{", ".join(sorted(bag.types)) or "no topics"})')
        return available
    if CLOCK in chosen and len(set(chosen)) == 1:
        raise ValueError(f'--topics {CLOCK}: /clock is published with every sample anyway; '
                         'choose topics to replay')
    chosen = [t for t in chosen if t != CLOCK]
    missing = [t for t in chosen if t not in bag.types]
    if missing:
        raise ValueError(f'{bag.path}: no topic {", ".join(missing)} in the bag '
                         f'(it has {", ".join(sorted(bag.types))})')
    return chosen


def sample_groups(bag: Bag, topics: list[str]) -> Iterator[SampleGroup]:
    group: SampleGroup | None = None
    for time_ns, topic, data in iter_time_ordered(bag, topics):
        if group is None or time_ns != group.time_ns:
            if group is not None:
                yield group
            group = SampleGroup(time_ns, [])
        group.messages.append((topic, data))
    if group is not None:
        yield group


def wall_offset_s(time_ns: int, start_ns: int, rate: float) -> float:
    """Seconds after the start of the replay at which bag time ``time_ns`` is due."""
    return (time_ns - start_ns) / 1e9 / rate
