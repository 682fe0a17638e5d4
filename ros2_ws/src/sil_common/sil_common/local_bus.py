"""In-process delivery of the per-sample streams: the one-process graph's "local bus".

Pure Python (no rclpy): topics are names, messages are the CDR bytes the nodes publish,
subscribers are callables taking those bytes. ``sil_common.ros`` attaches a bus to an
rclpy context (``attach_local_bus``), makes the nodes' per-sample publishers and
subscriptions go through it (``create_sample_publisher``, ``create_sample_subscription``)
and drains it from ``SampleLoop.spin_once``; this module knows nothing of that.

Why: in ``run_sil.py --single-process`` every delivery between two nodes of the same
process still went through Fast DDS and rclpy, ~25-30 us each whatever its size, ~8 of
them per sample. Handing the publisher's bytes to the subscriber's callback costs ~1 us.

Decisions (the "why" of each behaviour below):

- **Queued, never recursive.** ``publish`` only appends ``(subscription, bytes)`` to one
  FIFO, one entry per subscriber of the topic in subscription order; ``drain`` runs them.
  Lockstep is a ping-pong (the simulator's command callback steps the plant and publishes
  the next measurement, whose delivery runs the controller, which publishes the
  command...): called directly, 40 000 samples would be 40 000 nested calls. Queued, the
  stack depth stays that of one callback, and deliveries run in publication order, as a
  single DDS reader sees them.
- **Bounded drain.** ``drain(max_deliveries)`` stops after that many (``SampleLoop`` gives
  its ``max_take``) so that the loop's timers, watchdogs and services still run while the
  ping-pong would go on forever; what is left stays queued, in order, for the next drain.
- **Bounded queue.** At most ``depth`` (the per-sample QoS depth) entries per subscription
  in all: beyond that the oldest entry is dropped and counted in ``dropped``, as a
  KEEP_LAST reader of that depth drops (approximately: the bound is shared). In lockstep
  the simulator's lag gate keeps every consumer within 500 samples, so this never happens
  there; it bounds memory in an overloaded realtime run.
- **A subscriber that raises**: the exception propagates out of ``drain`` (as an rclpy
  executor re-raises a callback's), that delivery is consumed, every other delivery stays
  queued in order and goes on at the next ``drain``. Nothing is swallowed silently.
- **Topics are declared.** The bus carries the topics given at creation, those whose every
  publisher is in this process (the one who puts the nodes in one process knows which).
  Subscribing to or publishing on another topic is a programming error: ``ValueError``
  in one line. A carried topic without subscribers: ``publish`` queues nothing.
- **No history.** A subscription gets what is published after it subscribed (no
  transient-local replay): in the graph every subscriber exists before the simulator,
  created last, publishes sample 0, and the others only publish in answer to it.
- **Fed topics: one DDS reader per process.** A topic published in another process (the
  measurement and the command, for the monitor process of the bank and the supervisor)
  can be *fed*: the process keeps one DDS reader of it (``sil_common.ros`` makes it for
  the first subscriber and ``feed`` publishes what it takes onto the bus), and every
  subscriber of the process gets the bytes by the bus. Two nodes taking the same topic
  cost one DDS delivery instead of two (~25-30 us each). Publishing a fed topic from this
  process is not the bus's business: such a publisher is plain DDS, and the process's own
  reader takes what it sends like any other.
- **Threads.** ``publish`` may be called from another thread (the realtime simulator's
  sleep-to-deadline loop): deque appends are atomic. The draining thread sets
  ``sleeping`` before it blocks in a wait and gives a ``waker``; a publish that queues a
  delivery while it is set calls the waker once (a guard condition), so a queued delivery
  never waits for the wait's timeout.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable


class LocalSubscription:
    """One subscriber of a bus topic; ``destroy()`` ends its deliveries (queued ones too)."""

    __slots__ = ('bus', 'topic', 'callback')

    def __init__(self, bus: LocalBus, topic: str, callback: Callable[[bytes], object]):
        self.bus = bus
        self.topic = topic
        self.callback = callback

    @property
    def topic_name(self) -> str:       # rclpy's Subscription attribute of the same meaning
        return self.topic

    def destroy(self) -> None:
        self.bus.unsubscribe(self)


class LocalBus:
    """Deliveries of ``topics`` to the subscribers of this process (module docstring)."""

    def __init__(self, topics: Iterable[str], depth: int, fed: Iterable[str] = ()):
        topics, fed = list(topics), list(fed)
        bad = [t for t in topics + fed if not isinstance(t, str) or not t.startswith('/')]
        if bad:
            raise ValueError(f'local bus: topic {bad[0]!r} is not an absolute topic name')
        both = set(topics) & set(fed)
        if both:
            raise ValueError(f'local bus: {sorted(both)[0]} is both published in this process '
                             'and fed from another')
        if depth < 1:
            raise ValueError(f'local bus: depth must be at least 1, got {depth}')
        self.depth = depth
        # topic -> its subscriptions, a tuple rebuilt on (un)subscribe: publish iterates it
        self._subscribers: dict[str, tuple[LocalSubscription, ...]] = dict.fromkeys(
            topics + fed, ())
        self._fed = frozenset(fed)
        self.feeders: dict[str, object] = {}   # fed topic -> its DDS reader (sil_common.ros)
        self._queue: deque[tuple[LocalSubscription, bytes]] = deque()
        self._limit = depth
        self._draining = False
        self.dropped = 0            # deliveries dropped by the bound (oldest first)
        self.delivered = 0          # deliveries run by drain
        self.sleeping = False       # the draining thread is (about to be) blocked in a wait
        self.waker: Callable[[], None] | None = None   # ends that wait
        self.closed = False

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics published in this process (fed ones: :attr:`fed_topics`)."""
        return tuple(t for t in self._subscribers if t not in self._fed)

    def carries(self, topic: str) -> bool:
        """Published in this process and delivered by the bus (not a fed topic)."""
        return topic in self._subscribers and topic not in self._fed

    def feeds(self, topic: str) -> bool:
        """Published elsewhere, taken by one DDS reader of this process, delivered by the
        bus to every subscriber here."""
        return topic in self._fed

    @property
    def fed_topics(self) -> tuple[str, ...]:
        return tuple(t for t in self._subscribers if t in self._fed)

    def subscriber_count(self, topic: str) -> int:
        return len(self._subscribers.get(topic, ()))

    @property
    def pending(self) -> int:
        """Deliveries queued, not yet run."""
        return len(self._queue)

    def _known(self, topic: str) -> None:
        if topic not in self._subscribers:
            raise ValueError(f'local bus: {topic} is not one of its topics '
                             f'({", ".join(self._subscribers) or "none"})')
        if self.closed:
            raise ValueError(f'local bus: closed ({topic})')

    def subscribe(self, topic: str, callback: Callable[[bytes], object]) -> LocalSubscription:
        self._known(topic)
        if not callable(callback):
            raise ValueError(f'local bus: the callback for {topic} is not callable')
        subscription = LocalSubscription(self, topic, callback)
        self._subscribers[topic] += (subscription,)
        self._limit = self.depth * max(1, sum(map(len, self._subscribers.values())))
        return subscription

    def unsubscribe(self, subscription: LocalSubscription) -> None:
        """No more deliveries to ``subscription``, not even those already queued (a
        destroyed rclpy subscription gets none either). Unknown or repeated: nothing."""
        kept = self._subscribers.get(subscription.topic, ())
        if subscription not in kept:
            return
        self._subscribers[subscription.topic] = tuple(s for s in kept if s is not subscription)
        self._limit = self.depth * max(1, sum(map(len, self._subscribers.values())))
        if any(s is subscription for s, _ in self._queue):
            # in place: a drain running now holds this deque
            kept_items = [item for item in self._queue if item[0] is not subscription]
            self._queue.clear()
            self._queue.extend(kept_items)

    def publish(self, topic: str, data: bytes) -> int:
        """Queue ``data`` for every subscriber of ``topic``; how many deliveries queued."""
        if topic in self._fed:
            raise ValueError(f'local bus: {topic} is fed from another process; its messages '
                             'come by feed()')
        subscribers = self._subscribers.get(topic)
        if subscribers is None:
            self._known(topic)
        if not isinstance(data, bytes):
            raise TypeError(f'local bus: {topic}: publish takes the CDR bytes, got '
                            f'{type(data).__name__}')
        if not subscribers:
            return 0
        self._enqueue(subscribers, data)
        if self.sleeping:
            self.sleeping = False        # one wake-up per wait, not one per publish
            waker = self.waker
            if waker is not None:
                waker()
        return len(subscribers)

    def feed(self, topic: str, data) -> int:
        """What the process's DDS reader of fed ``topic`` took (bytes, or the memoryview
        rclpy may hand a raw subscription), queued for every subscriber here."""
        if topic not in self._fed:
            self._known(topic)
            raise ValueError(f'local bus: {topic} is not fed from another process')
        subscribers = self._subscribers[topic]
        if subscribers:
            # from the draining thread's own take: no wait to end
            self._enqueue(subscribers, bytes(data))
        return len(subscribers)

    def _enqueue(self, subscribers: tuple[LocalSubscription, ...], data: bytes) -> None:
        """One delivery per subscriber, the oldest queued dropped beyond the bound."""
        queue = self._queue
        for subscription in subscribers:
            if len(queue) >= self._limit:
                queue.popleft()
                self.dropped += 1
            queue.append((subscription, data))

    def drain(self, max_deliveries: int) -> int:
        """Run queued deliveries in order, those their callbacks queue included, at most
        ``max_deliveries``; how many ran. A callback's exception propagates (its delivery
        is consumed, the rest stay queued)."""
        if self._draining:
            raise RuntimeError('local bus: drain() called from a delivery; deliveries must '
                               'not recurse')
        self._draining = True
        delivered = 0
        queue = self._queue
        try:
            while delivered < max_deliveries and queue:
                subscription, data = queue.popleft()
                delivered += 1
                subscription.callback(data)
        finally:
            self._draining = False
            self.delivered += delivered
        return delivered

    def close(self) -> int:
        """Drop every subscriber and queued delivery (the process's graph is going away);
        how many deliveries were still queued."""
        left = len(self._queue)
        self._queue.clear()
        self._subscribers = dict.fromkeys(self._subscribers, ())
        self.closed = True
        self.waker = None
        return left
