"""What every node shell of the graph shares: QoS, parameters, a clean main(), the spin
loop, and the per-sample publishers and subscriptions that take the local bus
(``sil_common.local_bus``) in the one-process graph."""

from __future__ import annotations

import functools
import gc
import os
import signal
import sys
import time
import weakref
from collections.abc import Callable, Iterable, MutableMapping
from pathlib import Path
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sil_common.contract import SAMPLE_QOS_DEPTH, SAMPLE_QOS_DURABILITY
from sil_common.local_bus import LocalBus
from sil_common.parameters import ParameterError, load_parameters, unknown_parameters

# The Fast DDS profile scripts/env.sh loads (sil_common/config): every socket on loopback.
LOOPBACK_PROFILE = 'fastdds_loopback.xml'
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def confine_dds_to_loopback_profile(environ: MutableMapping[str, str] = os.environ) -> bool:
    """With the loopback profile loaded, leave discovery to it: ROS_AUTOMATIC_DISCOVERY_RANGE
    becomes SYSTEM_DEFAULT. True if the profile is loaded.

    rmw_fastrtps of Jazzy adds an unrestricted UDP transport of its own in LOCALHOST mode,
    which binds sockets to every interface whatever the profile says; the profile itself
    discovers as LOCALHOST does. Runs on import (before any rclpy.init of the project), so
    a LOCALHOST exported by hand, by a test or by a script does not undo the profile.
    """
    loaded = any(Path(environ.get(name, '')).name == LOOPBACK_PROFILE
                 for name in PROFILE_VARIABLES)
    if loaded:
        environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    return loaded


confine_dds_to_loopback_profile()

# Per-sample streams at 1 kHz: reliable and deep enough for a second of backlog, so a
# slow subscriber delays the graph instead of losing samples. Transient local: discovery
# is not symmetric, a publisher may count a subscriber as matched before that subscriber
# accepts its data (the recorder lost the first ~80 samples so); a late-joining reader
# then still gets the samples it missed from the writer's history.
SAMPLE_QOS = QoSProfile(depth=SAMPLE_QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST,
                        durability=DurabilityPolicy[SAMPLE_QOS_DURABILITY])
# How long an EventsExecutor spin may block: it must have a finite timeout, else its
# timers never fire and it ignores SIGTERM.
SPIN_TIMEOUT_S = 0.1
# How long a node that stops waits for its subscribers' acknowledgements (flush_publishers).
ACK_TIMEOUT_S = 5.0


class Throttle:
    """At most one ``due()`` True per ``period_s`` of the steady clock, the first at once.

    A node asks it before formatting and logging a warning on a per-message path: rclpy's
    ``throttle_duration_sec`` resolves the caller's frame on every call, also the calls
    it then drops (~180 us each, measured): a supervisor that skips every message spent a
    quarter of its CPU there. One per call site, like rclpy's.
    """

    def __init__(self, period_s: float = 1.0):
        self.period_s = float(period_s)
        self._next = -float('inf')

    def due(self) -> bool:
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self.period_s
        return True


def node_parameters(node: Node) -> dict[str, Any]:
    """The node's parameters from ``--params-file`` as the flat mapping of the cores.

    Nodes are created with ``automatically_declare_parameters_from_overrides=True``; keys
    the file lacks take the shipped defaults (:func:`load_parameters`).
    """
    parameters = node.get_parameters_by_prefix('')
    overrides = {name: p.value for name, p in parameters.items() if name != 'use_sim_time'}
    unknown = unknown_parameters(overrides)
    if unknown:
        node.get_logger().warning(f'unknown parameters, not used (misspelt?): {", ".join(unknown)}')
    return load_parameters(None, overrides)


def command_line_overrides(args: list[str]) -> dict[str, str]:
    """``name -> value text`` of every ``-p/--param name:=value`` after ``--ros-args``."""
    overrides, in_ros_args, tokens = {}, False, iter(args)
    for token in tokens:
        if token == '--ros-args':
            in_ros_args = True
        elif token == '--':
            in_ros_args = False
        elif in_ros_args and token in ('-p', '--param'):
            name, separator, value = next(tokens, '').partition(':=')
            if separator:
                overrides[name] = value
    return overrides


def check_overrides_applied(node: Node, overrides: dict[str, str]) -> None:
    """A ParameterError for a ``-p`` value ROS did not apply.

    rcl silently drops a ``-p`` value of another type than the params file's, e.g.
    ``-p supervisor.stale_timeout_s:=abc`` over the file's 0.5: the node ran on 0.5,
    printing nothing.
    """
    import yaml
    for name, text in overrides.items():
        if not node.has_parameter(name):
            continue
        try:
            wanted = yaml.safe_load(text)
        except yaml.YAMLError:
            wanted = text
        actual = node.get_parameter(name).value
        if isinstance(actual, (list, tuple)) or hasattr(actual, 'tolist'):
            actual = list(actual)
        if type(wanted) is not type(actual) or wanted != actual:
            raise ParameterError(
                f'parameter {name}: -p value {text!r} was not applied by ROS (it kept '
                f'{actual!r} of the parameter file: give a {type(actual).__name__})')


EXECUTORS = ('sample_loop', 'events')
# SIL_EXECUTOR=events brings back rclpy's EventsExecutor in every node (the fallback)
EXECUTOR_VARIABLE = 'SIL_EXECUTOR'


def make_executor(kind: str | None = None, **options):
    """The executor of every node: ``sample_loop`` (:class:`SampleLoop`, the default) or
    ``events`` (rclpy's EventsExecutor); ``kind`` None reads $SIL_EXECUTOR.

    Both spin with ``spin_once(timeout_sec)`` and a finite timeout. ``options`` go to
    :class:`SampleLoop` (``batch_period_s``); EventsExecutor has none, and cannot spin a
    context with a local bus (it would never drain it: refused).
    """
    kind = kind or os.environ.get(EXECUTOR_VARIABLE) or EXECUTORS[0]
    if kind not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_VARIABLE}={kind}: need one of {", ".join(EXECUTORS)}')
    if kind == 'events':
        if local_bus_of() is not None:
            raise ValueError(f'{EXECUTOR_VARIABLE}=events: the local bus is drained by '
                             'SampleLoop only (turn the bus off)')
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SampleLoop(**options)


# -- the local bus: in-process deliveries of the one-process graph ------------------------
# One bus per rclpy context (run_sil.py --single-process attaches it); the nodes find it
# through their context when they create their per-sample entities, before any executor
# is theirs. Weak keys: a context that goes away takes its bus with it.
_LOCAL_BUSES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def attach_local_bus(topics: Iterable[str], context=None, fed: Iterable[str] = ()) -> LocalBus:
    """Give ``context`` (default: rclpy's) a :class:`sil_common.local_bus.LocalBus` for
    ``topics``: the per-sample topics whose every publisher is a node of this process;
    and ``fed``: topics published elsewhere that several nodes of this process take, by
    one DDS reader (:func:`create_sample_subscription`).

    Attach it after ``rclpy.init`` and before creating the nodes: only entities created
    afterwards by :func:`create_sample_publisher` / :func:`create_sample_subscription` use
    it. The context's :class:`SampleLoop` drains it (one SampleLoop per context: the last
    to collect its entities is the one woken by other threads' publishes). It is closed
    and detached when the context shuts down (rclpy's default context is reused by the
    next ``rclpy.init``).
    """
    context = context or rclpy.get_default_context()
    if context in _LOCAL_BUSES:
        raise ValueError('local bus: this context has one already')
    bus = LocalBus(topics, depth=SAMPLE_QOS_DEPTH, fed=fed)
    _LOCAL_BUSES[context] = bus

    def detach() -> None:
        if _LOCAL_BUSES.get(context) is bus:
            del _LOCAL_BUSES[context]
        bus.close()
    context.on_shutdown(detach)
    return bus


def local_bus_of(context=None) -> LocalBus | None:
    """The local bus of ``context`` (default: rclpy's), None when it has none (every node
    run as a process of its own: ``ros2 run``)."""
    return _LOCAL_BUSES.get(context or rclpy.get_default_context())


class LocalBusPublisher:
    """An rclpy publisher of a local-bus topic: each message goes to DDS, for the
    subscribers of other processes (recorder, ``ros2 topic echo``, Foxglove: same topic,
    type and bytes), and to this process's subscribers by the bus, whose subscriptions
    are not DDS readers. Anything else is the rclpy publisher's (``wait_for_all_acked``...).
    """

    def __init__(self, publisher, bus: LocalBus):
        self.publisher = publisher
        self.bus = bus
        self.topic_name = publisher.topic_name

    def publish(self, msg) -> None:
        self.publisher.publish(msg)
        if isinstance(msg, bytes):
            self.bus.publish(self.topic_name, msg)
        elif self.bus.subscriber_count(self.topic_name):
            from rclpy.serialization import serialize_message
            self.bus.publish(self.topic_name, serialize_message(msg))

    def get_subscription_count(self) -> int:
        """Every subscriber the messages reach: DDS-matched (other processes) + local. The
        simulator's start gate counts this (``simulator.required_subscribers``)."""
        return self.publisher.get_subscription_count() + self.bus.subscriber_count(
            self.topic_name)

    def __getattr__(self, name):
        return getattr(self.publisher, name)


def create_sample_publisher(node: Node, msg_type, topic: str, qos: QoSProfile = SAMPLE_QOS):
    """``node.create_publisher``, wrapped in a :class:`LocalBusPublisher` when the node's
    context has a local bus that carries ``topic`` (remapped as rclpy remaps it)."""
    publisher = node.create_publisher(msg_type, topic, qos)
    bus = local_bus_of(node.context)
    if bus is not None and bus.carries(publisher.topic_name):
        return LocalBusPublisher(publisher, bus)
    return publisher


class HeldPublisher:
    """A publisher that keeps its first messages until ``expected`` subscribers are matched
    (or ``timeout_s`` after the first one, or ``limit`` messages), then publishes them in
    order and every later one at once.

    Why: a writer that publishes before it has matched a reader relies on transient-local
    history to reach it, and that did not happen: the recorder's bag missed the first
    277 / 501 residual samples of two lockstep runs (the bank's writer matched the
    recorder's reader after them; every other topic complete). The bounds keep a missing
    subscriber from stalling the graph (lockstep lets the residuals lag 500 samples, so
    the hold must end by itself); ending by a bound is reported by ``released_by``.
    ``publish`` takes what the wrapped publisher takes (CDR bytes).
    """

    def __init__(self, publisher, expected: int, *, limit: int = SAMPLE_QOS_DEPTH,
                 timeout_s: float = 2.0, now: Callable[[], float] = time.monotonic,
                 on_release: Callable[[str, int], None] | None = None):
        self.publisher = publisher
        self.on_release = on_release            # (why, messages held) once, at the release
        self.expected = expected
        self.limit = limit
        self.timeout_s = timeout_s
        self.now = now
        self.held: list | None = [] if expected > 0 else None
        self.first_held_s: float | None = None
        self.released_by: str | None = None     # 'subscribers', 'timeout' or 'limit'

    def publish(self, message) -> None:
        if self.held is None:
            self.publisher.publish(message)
            return
        if self.first_held_s is None:
            self.first_held_s = self.now()
        self.held.append(message)
        if len(self.held) >= self.limit:
            self._release('limit')
        else:
            self.poll()

    def poll(self) -> bool:
        """Release the held messages if the subscribers are matched or the timeout is
        over; True once released. Call it from a timer too: the readers match, and the
        timeout runs out, while nothing is published (a lockstep plant waits for these
        very messages)."""
        if self.held is None:
            return True
        if self.publisher.get_subscription_count() >= self.expected:
            self._release('subscribers')
        elif self.first_held_s is not None and self.now() - self.first_held_s > self.timeout_s:
            self._release('timeout')
        return self.held is None

    def _release(self, why: str) -> None:
        held, self.held, self.released_by = self.held, None, why
        for message in held:
            self.publisher.publish(message)
        if self.on_release is not None:
            self.on_release(why, len(held))

    def __getattr__(self, name):
        return getattr(self.publisher, name)


# marks a DDS subscription whose node takes its messages itself (take_polled): the
# SampleLoop neither waits on it nor takes from it
POLLED_ATTRIBUTE = 'sil_polled'


def create_sample_subscription(node: Node, msg_type, topic: str, callback: Callable,
                               qos: QoSProfile = SAMPLE_QOS, raw: bool = False,
                               polled: bool = False):
    """``node.create_subscription``, or, when the node's context has a local bus that
    carries ``topic``, a subscription of that bus and no DDS reader at all.

    No DDS reader, rather than one that is created and never waited on: Fast DDS would
    still deliver (and rmw queue) every message to it, the per-delivery cost the bus is
    there to save (~10 us of the main thread each in one process, measured); and one that
    is waited on too would deliver each message twice. What this costs: ``ros2 topic
    info`` does not list the in-process subscribers of the bus's topics. ``raw`` False:
    the callback gets the message deserialised, as rclpy would hand it (the run script's
    watcher; not per sample).

    A topic the bus *feeds* (published in another process): the first subscriber of the
    process creates its one DDS reader (on its node, with its QoS, raw), which hands
    every message it takes to the bus; every subscriber, that first one too, is a bus
    subscription. The reader lives as long as that node: the nodes of such a process are
    made and destroyed together (``run_nodes``).

    ``polled``: the node takes this DDS reader's messages itself, when it needs them, with
    :func:`take_polled` from a thread of its own (the realtime plant, at each deadline):
    :class:`SampleLoop` neither waits on it nor takes from it, so no wake-up of the loop's
    thread stands between a message's arrival and its use. A bus subscription is not
    polled: the bus delivers it on the loop's thread as before. Under rclpy's executors
    (``SIL_EXECUTOR=events``) the executor takes it too; both call the same callback, which
    must then be thread-safe.
    """
    bus = local_bus_of(node.context)
    if bus is not None:
        name = node.resolve_topic_name(topic)
        if bus.feeds(name) and name not in bus.feeders:
            bus.feeders[name] = node.create_subscription(
                msg_type, topic, functools.partial(bus.feed, name), qos, raw=True)
        if bus.carries(name) or bus.feeds(name):
            return bus.subscribe(name, callback if raw else _deserialising(callback, msg_type))
    subscription = node.create_subscription(msg_type, topic, callback, qos, raw=raw)
    if polled:
        setattr(subscription, POLLED_ATTRIBUTE, True)
    return subscription


def take_polled(subscription, max_take: int = SAMPLE_QOS_DEPTH) -> int:
    """Every message a ``polled`` subscription (:func:`create_sample_subscription`) holds
    now, at most ``max_take``, each handed to its callback in this thread; how many. Not a
    polled subscription (a bus one, delivered by the loop): 0. The node or its context
    going away meanwhile (a stop): the messages taken so far."""
    if not getattr(subscription, POLLED_ATTRIBUTE, False):
        return 0
    from rclpy.exceptions import InvalidHandle
    taken = 0
    while taken < max_take:
        try:
            with subscription.handle:
                message = subscription.handle.take_message(subscription.msg_type,
                                                           subscription.raw)
        except (InvalidHandle, RuntimeError):     # destroyed, or rcl's context shut down
            break
        if message is None:
            break
        taken += 1
        subscription.callback(message[0])      # its exceptions are the caller's
    return taken


def _deserialising(callback: Callable, msg_type) -> Callable[[bytes], object]:
    from rclpy.serialization import deserialize_message
    return lambda data: callback(deserialize_message(data, msg_type))


class SampleLoop:
    """The spin loop of the 1 kHz nodes: rclpy's wait set, waited on once, then every
    message ready taken in one go (batches when behind) and handed to the subscriptions'
    callbacks; timers, services, event handlers and guard conditions of the nodes too.

    The executor API the nodes and scripts use: ``add_node``, ``remove_node``,
    ``get_nodes``, ``spin_once(timeout_sec)``, ``wake``, ``shutdown``. One thread; no
    callback groups, no coroutines that wait (every callback of the graph runs to its end).
    Why: rclpy's executors cost 120-300 us of CPU per delivered message (Python around each
    callback, a new wait set per wait); this loop keeps one wait set and its handles for
    its life and re-collects the nodes' entities only when one is created or destroyed
    (rclpy calls ``wake`` then). ``batch_period_s`` > 0: at most one wait per period (the
    rest slept), so a node off the command path takes its messages in batches and shares
    each wake-up among them, at the cost of up to that much latency.

    Its context's local bus (:func:`attach_local_bus`, the one-process graph) is drained
    here too: after the wait and the DDS takes, at most ``max_take`` deliveries per
    ``spin_once`` (those the deliveries queue included, so a lockstep ping-pong runs
    ~100 samples per call and the timers still run between); while deliveries are queued
    the wait does not block, and a publish from another thread ends a blocked wait.
    """

    COLD_POLL_S = 0.1      # services, QoS events, guard conditions: this often at most
    # (a service call, e.g. /fdi/reset, is answered within it: well inside the 0.5 s
    # after which a node's wall-clock watchdog reports STALE)

    def __init__(self, *, context=None, batch_period_s: float = 0.0,
                 max_take: int = SAMPLE_QOS_DEPTH):
        from rclpy.impl.implementation_singleton import rclpy_implementation
        self._rclpy = rclpy_implementation
        self._context = context or rclpy.get_default_context()
        self._nodes: list[Node] = []
        self.batch_period_s = batch_period_s
        self.max_take = max_take       # messages per spin_once at most: timers stay on time
        with self._context.handle:
            self._guard = rclpy_implementation.GuardCondition(self._context.handle)
        self._held = None              # ExitStack of the handles in use
        self._stale = True
        self._is_shutdown = False
        self._last_wait = 0.0
        self._next_cold_poll = 0.0
        self._timers_due = 0.0
        self._behind = False           # the last take stopped at max_take: no sleep
        self._bus: LocalBus | None = None   # the context's, looked up at each _collect
        self._context.on_shutdown(self.wake)

    # -- the executor API ---------------------------------------------------------------
    def add_node(self, node: Node) -> bool:
        if node in self._nodes:
            return False
        self._nodes.append(node)
        node.executor = self         # rclpy then calls wake() on every entity created
        self.wake()
        return True

    def remove_node(self, node: Node) -> None:
        if node in self._nodes:
            self._nodes.remove(node)
            node.executor = None
            self.wake()

    def get_nodes(self) -> list[Node]:
        return list(self._nodes)

    def wake(self) -> None:
        """Entities changed, or a stop: re-collect them and end the current wait."""
        self._stale = True
        if not self._is_shutdown:
            with self._guard:
                self._guard.trigger_guard_condition()

    def _end_wait(self) -> None:
        """The local bus's waker: a delivery was queued (by another thread) while this
        loop waits; end the wait without re-collecting the entities."""
        if not self._is_shutdown:
            with self._guard:
                self._guard.trigger_guard_condition()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        if not self._is_shutdown:
            self._is_shutdown = True
            if self._bus is not None and self._bus.waker == self._end_wait:
                self._bus.waker = None
            self._release()
            for node in list(self._nodes):
                self.remove_node(node)
            self._guard.destroy_when_not_in_use()
        return True

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait at most ``timeout_sec`` (None: 1 s, then return), then run
        everything ready: every message of every subscription (taken in turn, one per
        subscription per round, at most ``max_take``), the timers that are due; services,
        clients, QoS events and the nodes' guard conditions every ``COLD_POLL_S``."""
        if self._is_shutdown:
            return
        if self.batch_period_s and not self._behind:
            idle = self._last_wait + self.batch_period_s - time.monotonic()
            if idle > 0:
                time.sleep(idle)
            self._last_wait = time.monotonic()
        self._behind = False
        if self._stale:            # set by wake(): new entities, or a shutdown
            if not self._context.ok():
                raise ExternalShutdownException()
            self._collect()
        # timers are not waited on (each costs ~6 us per wait in rmw_fastrtps): the wait
        # ends by the next one due at the latest
        timeout_s = SPIN_TIMEOUT_S * 10 if timeout_sec is None else timeout_sec
        if self._timers:
            timeout_s = max(0.0, min(timeout_s, self._timers_due - time.monotonic()))
        bus = self._bus
        if bus is not None:
            # set before the check: a publish from another thread after it ends the wait
            bus.sleeping = True
            if bus.pending:
                timeout_s = 0.0
        wait_set = self._wait_set
        wait_set.clear_entities()
        for handle in self._subscription_handles:
            wait_set.add_subscription(handle)
        wait_set.add_guard_condition(self._guard)
        wait_set.wait(int(timeout_s * 1e9))
        if bus is not None:
            bus.sleeping = False
        if self._subscriptions:
            self._take(self._subscriptions)
        if bus is not None and bus.pending:
            bus.drain(self.max_take)
            self._behind = self._behind or bus.pending > 0
        now = time.monotonic()
        if now >= self._timers_due:
            self._run_timers(now)
        if self._cold_wait_set is not None and now >= self._next_cold_poll:
            self._next_cold_poll = now + self.COLD_POLL_S
            self._poll_cold()

    def _run_timers(self, now: float) -> None:
        """Every timer that is due; then when the next one is (no check before)."""
        due = now + SPIN_TIMEOUT_S
        for timer in self._timers:
            handle = timer.handle
            if handle.is_timer_ready():
                handle.call_timer()
                _run(timer.callback())
            left_ns = handle.time_until_next_call()
            if left_ns is not None:          # None: cancelled
                due = min(due, now + left_ns / 1e9)
        self._timers_due = due

    def _poll_cold(self) -> None:
        """Services (parameters), clients, event handlers (QoS), guard conditions: polled
        apart, without waiting. Each entity in the waited set costs every wait: the
        nodes' ~20 of them doubled the loop's CPU per message."""
        wait_set = self._cold_wait_set
        wait_set.clear_entities()
        for guard in self._guards:
            wait_set.add_guard_condition(guard.handle)
        for service in self._services:
            wait_set.add_service(service.handle)
        for client in self._clients:
            wait_set.add_client(client.handle)
        for waitable in self._waitables:
            waitable.add_to_wait_set(wait_set)
        wait_set.wait(0)
        if self._guards:
            ready = wait_set.get_ready_entities('guard_condition')
            for guard in self._guards:
                if guard.handle.pointer in ready and guard.callback is not None:
                    _run(guard.callback())
        if self._services:
            ready = wait_set.get_ready_entities('service')
            for service in self._services:
                if service.handle.pointer in ready:
                    request, header = service.handle.service_take_request(
                        service.srv_type.Request)
                    if header is not None:
                        service.send_response(_run(service.callback(
                            request, service.srv_type.Response())), header)
        if self._clients:
            ready = wait_set.get_ready_entities('client')
            for client in self._clients:
                if client.handle.pointer in ready:
                    header, response = client.handle.take_response(client.srv_type.Response)
                    if header is not None:
                        try:
                            future = client.get_pending_request(
                                header.request_id.sequence_number)
                        except KeyError:       # cancelled
                            continue
                        future.set_result(response)
        for waitable in self._waitables:
            if waitable.is_ready(wait_set):
                _run(waitable.execute(waitable.take_data()))

    # -- inside -------------------------------------------------------------------------
    def _take(self, subscriptions: list) -> None:
        """Rounds of one message of every subscription, until a round takes none (or
        ``max_take``): an empty take costs less than asking the wait set which are ready,
        and a message published by a callback of this loop (one process: the simulator
        answering a command) is taken in the next round, not after the next wait."""
        taken = 0
        while taken < self.max_take:
            before = taken
            for handle, msg_type, raw, callback, with_info in subscriptions:
                message = handle.take_message(msg_type, raw)
                if message is not None:
                    taken += 1
                    _run(callback(*message) if with_info else callback(message[0]))
            if taken == before:
                break
        self._behind = taken >= self.max_take

    def _collect(self) -> None:
        """The nodes' entities, their handles held (not destroyed while waited on)."""
        from contextlib import ExitStack

        from rclpy.exceptions import InvalidHandle
        from rclpy.subscription import Subscription
        self._release()
        self._stale = False
        self._held = held = ExitStack()
        self._bus = local_bus_of(self._context)
        if self._bus is not None:
            self._bus.waker = self._end_wait

        def usable(entities):
            kept = []
            for entity in entities:
                try:
                    held.enter_context(entity.handle)
                    kept.append(entity)
                except InvalidHandle:       # destroyed meanwhile
                    pass
            return kept
        # polled ones are their node's to take (take_polled)
        subscriptions = usable(s for n in self._nodes for s in n.subscriptions
                               if not getattr(s, POLLED_ATTRIBUTE, False))
        timers = usable(t for n in self._nodes for t in n.timers)
        self._guards = usable(g for n in self._nodes for g in n.guards)
        self._services = usable(s for n in self._nodes for s in n.services)
        self._clients = usable(c for n in self._nodes for c in n.clients)
        self._waitables = []
        for waitable in (w for n in self._nodes for w in n.waitables):
            try:
                held.enter_context(waitable)
                self._waitables.append(waitable)
            except InvalidHandle:
                pass
        held.enter_context(self._context.handle)
        held.enter_context(self._guard)
        with_info = Subscription.CallbackType.WithMessageInfo
        self._subscriptions = [(s.handle, s.msg_type, s.raw, s.callback,
                                s._callback_type == with_info) for s in subscriptions]
        self._subscription_handles = [s.handle for s in subscriptions]
        self._timers = timers
        self._timers_due = 0.0
        self._wait_set = self._rclpy.WaitSet(len(subscriptions), 1, 0, 0, 0, 0,
                                             self._context.handle)
        self._cold_wait_set = None
        if self._guards or self._services or self._clients or self._waitables:
            counts = [w.get_num_entities() for w in self._waitables]
            self._cold_wait_set = self._rclpy.WaitSet(
                sum(c.num_subscriptions for c in counts),
                len(self._guards) + sum(c.num_guard_conditions for c in counts),
                sum(c.num_timers for c in counts),
                len(self._clients) + sum(c.num_clients for c in counts),
                len(self._services) + sum(c.num_services for c in counts),
                sum(c.num_events for c in counts), self._context.handle)

    def _release(self) -> None:
        if self._held is not None:
            self._held.close()
            self._held = None
        self._stale = True


# $SIL_PROFILE_DIR set: every node run by run_node writes a cProfile of its main thread's
# spin loop to <dir>/<node name>.prof (benchmarks: where the time goes; ~2x slower)
PROFILE_VARIABLE = 'SIL_PROFILE_DIR'


def _start_profile():
    if not os.environ.get(PROFILE_VARIABLE):
        return None
    import cProfile
    profile = cProfile.Profile(time.thread_time)     # CPU of this thread, not waits
    profile.enable()
    return profile


def _save_profile(profile, name: str) -> None:
    if profile is not None:
        profile.disable()
        profile.dump_stats(str(Path(os.environ[PROFILE_VARIABLE]) / f'{name}.prof'))


def _run(result):
    """A callback's result; a coroutine (``async def`` callback) is run to its end, and
    one that waits on something (a future) is refused: this loop has no task queue."""
    if hasattr(result, 'send') and hasattr(result, 'throw'):
        try:
            result.send(None)
        except StopIteration as stop:
            return stop.value
        result.close()
        raise RuntimeError('SampleLoop: a callback awaited a future; use make_executor('
                           "'events') for such a node")
    return result


def flush_publishers(node: Node, timeout_s: float = ACK_TIMEOUT_S) -> list[str]:
    """Wait until every matched subscriber acknowledged every sample the node published
    (at most ``timeout_s`` in all); the topics still unacknowledged then.

    A reliable sample still in flight when its publisher is destroyed is lost: a recorder
    starved of CPU lost the last 4 samples of a run so.
    """
    deadline = time.monotonic() + timeout_s
    late = []
    for publisher in node.publishers:
        left = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(publisher.topic_name)
    return late


# SIL_GC_FREEZE=0: keep the start-up objects in the collector's care (benchmarks: the
# figures without freeze_start_up_objects, side by side)
GC_FREEZE_VARIABLE = 'SIL_GC_FREEZE'


def freeze_start_up_objects() -> bool:
    """Move every object alive now (imports, the model, the observer bank...) out of the
    garbage collector's sight: a node calls it once it is built, before its first sample.

    Why: the cyclic collector's oldest generation is swept every so often as objects
    survive, and a sweep walks every object of the process: 14-20 ms for the supervisor's
    ~83 000 (measured), a stall of the 1 kHz loop of that many samples (late commands in
    the plant and controller, the latency p99 of the monitors). Frozen objects are never
    swept (nor freed: they live as long as the node anyway); what the run allocates later
    is collected as before. Returns False where $SIL_GC_FREEZE is 0."""
    if os.environ.get(GC_FREEZE_VARIABLE, '1') == '0':
        return False
    gc.collect()
    gc.freeze()
    return True


def run_node(factory: Callable[[], Node], args: list[str] | None = None,
             done: Callable[[Node], bool] | None = None,
             spin: Callable[[Node, Any, list], int] | None = None,
             batch_period_s: float = 0.0) -> int:
    """Create the node, spin it until shutdown or ``done(node)``, and exit cleanly.

    Ctrl-C and SIGTERM are a normal stop; a bad parameter, or a file the node cannot
    open, is a one-line error, exit 2. ``spin(node, executor, stop)`` replaces the spin
    loop (``stop`` becomes non-empty on a signal) and returns the exit status. The
    executor is :func:`make_executor`'s (``batch_period_s``: see :class:`SampleLoop`). At
    the end the node's ``close()`` runs if it has one (a non-zero int it returns is the
    exit status), and its publishers are flushed (:func:`flush_publishers`) unless its
    ``flush_on_stop`` is False (a node that publishes nothing a reader needs after a stop).
    """
    return run_nodes([factory], args, done=None if done is None else lambda nodes: done(nodes[0]),
                     spin=None if spin is None else (
                         lambda nodes, executor, stop: spin(nodes[0], executor, stop)),
                     batch_period_s=batch_period_s)


def run_nodes(factories: list[Callable[[], Node]], args: list[str] | None = None,
              done: Callable[[list[Node]], bool] | None = None,
              spin: Callable[[list[Node], Any, list], int] | None = None,
              batch_period_s: float = 0.0, local_topics: Iterable[str] = (),
              fed_topics: Iterable[str] = ()) -> int:
    """:func:`run_node` for several nodes in one process, on one executor, made in the
    order given (``done`` and ``spin`` get the list); ``close()`` and the flush run for
    each, in the reverse order.

    ``local_topics`` / ``fed_topics`` (either non-empty): the process gets a local bus
    (:func:`attach_local_bus`) before its nodes are made: the per-sample topics the nodes
    publish to each other go by it, and the fed ones, which several of them take from
    another process, come by one DDS reader each. Ignored (every delivery by DDS, with a
    note) under ``SIL_EXECUTOR=events``, which does not drain the bus.
    """
    try:
        rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except RuntimeError as error:     # rclpy's RCLError: e.g. a params file rcl cannot parse
        print(f'error: {str(error).splitlines()[0]}', file=sys.stderr)
        return 2
    status = 0
    nodes: list[Node] = []
    try:
        stop = []
        signal.signal(signal.SIGINT, lambda *_: stop.append(True))
        signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
        try:
            executor = make_executor(batch_period_s=batch_period_s)
            local_topics, fed_topics = list(local_topics), list(fed_topics)
            if (local_topics or fed_topics) and isinstance(executor, SampleLoop):
                attach_local_bus(local_topics, fed=fed_topics)
            elif local_topics or fed_topics:
                print(f'note: {EXECUTOR_VARIABLE}={os.environ.get(EXECUTOR_VARIABLE)}: no '
                      'local bus, every delivery by DDS', file=sys.stderr)
            overrides = command_line_overrides(list(sys.argv if args is None else args))
            for factory in factories:
                nodes.append(factory())
                check_overrides_applied(nodes[-1], overrides)
        except (ParameterError, ValueError, OSError) as error:
            print(f'error: {error}', file=sys.stderr)
            for node in reversed(nodes):
                node.destroy_node()
            return 2
        for node in nodes:
            executor.add_node(node)
        freeze_start_up_objects()
        profile = _start_profile()
        try:
            if spin is not None:
                status = spin(nodes, executor, stop)
            else:
                while rclpy.ok() and not stop and not (done and done(nodes)):
                    executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            _save_profile(profile, '+'.join(node.get_name() for node in nodes))
            for node in reversed(nodes):
                close = getattr(node, 'close', None)
                if close is not None:
                    status = close() or status
                late = flush_publishers(node) if getattr(node, 'flush_on_stop', True) else []
                if late:
                    print(f'warning: {node.get_name()}: not every subscriber acknowledged the '
                          f'last samples of {", ".join(late)} within {ACK_TIMEOUT_S:g} s',
                          file=sys.stderr)
            executor.shutdown(timeout_sec=1.0)
            for node in reversed(nodes):
                node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return status
