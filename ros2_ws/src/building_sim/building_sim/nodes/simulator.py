"""Simulator node: the building of a scenario, published sample by sample.

Publishes /clock, /building/measurement, /building/ground_acceleration, /building/state
(every sample) and /building/fault_truth (on change and every 100 samples); applies the
commands of /control/command: its ``effort`` as forces (N) to ideal actuators, its
``position`` as voltages (V) to MR dampers (``building.actuator: mr``, whose load cells it
publishes in the measurement's ``effort``). Parameters (``simulator.*`` in the parameter file):

- ``scenario``: shipped scenario name or YAML path.
- ``mode``: ``lockstep`` (sample k+1 is computed only when every topic of
  ``lockstep_topics`` has delivered the message stamped t_k: as fast as the graph allows,
  bit-identical on every run) or ``realtime`` (1 kHz on the wall clock by a
  sleep-to-deadline thread, the latest command held; late commands, overruns and the
  deadlines' lateness counted; in the control loop process, ``lqr_controller
  control_loop``, the deadlines run on the executor's thread instead: :meth:`spin_here`).
- ``lockstep_max_lag``: ``topic=samples`` entries (lockstep only): sample k+1 also waits
  until that topic's latest stamp is at most ``samples`` behind t_k. For streams that are
  not published every sample (/fdi/diagnosis: at least every 100 samples), this bounds a
  slow subscriber's backlog below the queue depth, so nothing is lost.
- ``lockstep_final_topics``: ``topic`` or ``topic=samples`` entries, lag streams the last
  sample also waits for: their latest stamp at most ``samples`` (default 0) behind it, so
  the run does not end while they are still up to their lag behind.
- ``required_subscribers``: ``topic=count`` entries to wait for before sample 0: for a
  topic it publishes, subscribers over DDS plus, in the one-process graph, those of the
  local bus (``sil_common.local_bus``, no DDS readers); for another, DDS publishers.
- ``lockstep_timeout_s``: a lockstep run that makes no progress this long stops with an error.

When to compute the next sample is decided by ``building_sim.pacing`` (pure, tested without
DDS); this node only forwards its topics there and publishes what the plant gives back.
The per-sample streams go out as CDR bytes made by ``sil_common.cdr`` and the answers are
subscribed raw: rclpy's conversion of message objects was most of the CPU per sample.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from rclpy.clock import Clock as WallClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from building_sim.pacing import LockstepGate, PacingSettings, RealtimeDeadlines
from building_sim.scenario import load_scenario
from building_sim.simulation import BuildingSimulator, PlantDivergedError, Sample
from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.arrays import all_finite
from sil_common.parameters import get_str
from sil_common.ros import (
    SPIN_TIMEOUT_S,
    create_sample_publisher,
    create_sample_subscription,
    local_bus_of,
    node_parameters,
    run_node,
    take_polled,
)
from sil_common.ros_diagnostics import node_updater

WAIT_REPORT_S = 5.0                 # say what is missing while waiting this long
PROGRESS_EVERY_SAMPLES = 5000      # a progress line every 5 s of simulated time


class SimulatorNode(Node):

    def __init__(self):
        super().__init__('simulator', automatically_declare_parameters_from_overrides=True)
        params = node_parameters(self)
        scenario = load_scenario(get_str(params, 'simulator.scenario'))
        self.sim = BuildingSimulator(params, scenario)
        self.pacing = pacing = PacingSettings.from_parameters(params)
        n, m = self.sim.model.n_stories, self.sim.model.n_dampers
        # one of the two pacers, by mode (building_sim.pacing)
        self.gate = self.realtime = None
        if pacing.mode == 'lockstep':
            self.gate = LockstepGate(self.sim.sample_time_ns, pacing.lockstep_topics,
                                     pacing.lockstep_max_lag, pacing.lockstep_timeout_s,
                                     final_topics=pacing.lockstep_final_topics)
        else:
            self.realtime = RealtimeDeadlines(self.sim.sample_time_s, m,
                                              poll=self.take_commands)
        # MR dampers: the load cells ride in the measurement's effort, the voltages in the
        # command's position (docs/interfaces.md)
        self.measurement_bytes = contract.measurement_encoder(n, m if self.sim.mr else 0)
        self.command_field = (contract.COMMAND_VOLTAGE_FIELD if self.sim.mr
                              else contract.COMMAND_FORCE_FIELD)
        self.state_bytes = contract.state_encoder(n, m)
        self.ground_bytes = cdr.AccelStampedEncoder()

        # per-sample entities by sil_common.ros's helpers: in the one-process graph (a local
        # bus on the context) the in-process subscribers get the bytes without DDS
        self.clock_pub = create_sample_publisher(self, Clock, contract.CLOCK)
        self.measurement_pub = create_sample_publisher(self, JointState, contract.MEASUREMENT)
        self.ground_pub = create_sample_publisher(self, AccelStamped,
                                                  contract.GROUND_ACCELERATION)
        self.state_pub = create_sample_publisher(self, JointState, contract.STATE)
        self.truth_pub = create_sample_publisher(self, DiagnosticArray, contract.FAULT_TRUTH)
        # realtime: the deadline thread takes the commands itself at each deadline
        # (polled), not the spin loop's thread: a command in the reader by the deadline is
        # on time, whatever that thread's scheduling (docs/performance.md "The command
        # taken at the deadline"); lockstep steps on the command's arrival
        self.command_sub = create_sample_subscription(
            self, JointState, contract.COMMAND, self.on_command, raw=True,
            polled=self.realtime is not None)
        # lockstep pacing and lag topics, only their stamps read; realtime never waits for
        # them, so it does not subscribe (no deliveries to pay for)
        if self.gate is not None:
            for topic in pacing.lockstep_topics:
                if topic != contract.COMMAND:
                    create_sample_subscription(
                        self, JointState, topic, lambda data, t=topic: self.on_lockstep(t, data),
                        raw=True)
            for topic in pacing.lockstep_max_lag:
                msg_type = DiagnosticArray if topic in (contract.DIAGNOSIS,
                                                        contract.FAULT_TRUTH) else JointState
                create_sample_subscription(self, msg_type, topic,
                                           lambda data, t=topic: self.on_lagging(t, data),
                                           raw=True)
        # wall clock: must fire while no data (and no /clock) moves
        self.create_timer(0.05, self.on_watchdog,
                          clock=WallClock(clock_type=ClockType.STEADY_TIME))

        self.started = False
        self.finished = False
        self.stopping = False           # close(): the deadline thread ends at its next step
        self.realtime_thread: threading.Thread | None = None
        # realtime deadlines on the executor's thread (spin_here), not a thread of their own
        self.deadlines_here = False
        self.exit_code = 0
        self.last_truth: dict[str, bool] = {}
        # /building/state effort at t_k: the force applied over [t_k-1, t_k) (zero at k = 0);
        # with MR dampers sim.applied_force is already the one over [t_k, t_k+1) once
        # sample k is measured
        self.applied_before = np.zeros(m)
        self.undecodable = 0
        self.last_command_ns: int | None = None
        self.last_report = time.monotonic()
        self.wall_start = 0.0
        # /diagnostics: counts the node keeps anyway, sampled once a second
        realtime_hz = 1.0 / self.sim.sample_time_s if self.realtime is not None else None
        self.health = node_updater(self, health.CompositeTask('plant', [
            health.FunctionTask('plant', self.plant_health),
            health.FrequencyTask('plant', lambda: self.sim.index, expected_hz=lambda: (
                realtime_hz if self.started and not self.finished else None))]),
            health.StaleTask('command input', lambda: self.last_command_ns, what='command'),
            health.CounterTask('commands', lambda: {
                'late commands (samples)': self.late_commands,
                'overruns (samples)': self.overruns,
                'ignored messages (messages)': self.ignored_messages}))
        self.get_logger().info(
            f'scenario {scenario.name or "?"} ({scenario.duration_s:g} s, {self.sim.n_samples} '
            f'samples), mode {pacing.mode}; waiting for {pacing.required_subscribers or "no"} '
            'subscribers')

    @property
    def late_commands(self) -> int:
        return self.realtime.late_commands if self.realtime is not None else 0

    @property
    def overruns(self) -> int:
        return self.realtime.overruns if self.realtime is not None else 0

    def deadline_lateness_ms(self, q: float) -> float | None:
        """Realtime: the q-th percentile of how late the deadlines were reached, ms."""
        value = self.realtime.lateness_percentile_s(q) if self.realtime is not None else None
        return None if value is None else value * 1e3

    @property
    def ignored_messages(self) -> int:
        return self.undecodable + (self.gate.ignored if self.gate is not None else 0)

    # -- start, supervision, end --------------------------------------------------------
    def on_watchdog(self) -> None:
        if self.finished:
            return
        if not self.started:
            missing = self.unmet()
            if not missing:
                self.start()
            elif time.monotonic() - self.last_report > WAIT_REPORT_S:
                self.last_report = time.monotonic()
                self.get_logger().info(f'still waiting for {", ".join(missing)}')
            return
        if self.gate is not None and self.gate.stalled():
            self.get_logger().error(
                f'lockstep stalled at t = {self.sim.time_s():.3f} s: no message stamped then on '
                f'{", ".join(self.gate.missing())} for {self.pacing.lockstep_timeout_s:g} s; '
                'stopping')
            self.exit_code = 1
            self.finish()

    def unmet(self) -> list[str]:
        """The required_subscribers entries not met yet, as 'topic (have/need)'."""
        publishers = {contract.CLOCK: self.clock_pub, contract.MEASUREMENT: self.measurement_pub,
                      contract.GROUND_ACCELERATION: self.ground_pub,
                      contract.STATE: self.state_pub, contract.FAULT_TRUTH: self.truth_pub}
        missing = []
        for topic, count in self.pacing.required_subscribers.items():
            publisher = publishers.get(topic)
            matched = (publisher.get_subscription_count() if publisher is not None
                       else self.count_publishers(topic))
            if matched < count:
                missing.append(f'{topic} ({matched}/{count})')
        return missing

    def plant_health(self, stat):
        stat.add('mode (lockstep|realtime)', self.pacing.mode)
        stat.add('sim time (s)', f'{self.sim.time_s():.3f}')
        stat.add('samples simulated (samples)', str(self.sim.index))
        if not self.started:
            stat.summary(health.STALE, 'waiting for ' + (', '.join(self.unmet()) or 'start'))
        elif self.finished:
            stat.summary(health.ERROR if self.exit_code else health.OK,
                         f'finished at t = {self.sim.time_s():.3f} s')
        else:
            stat.summary(health.OK, f'running, t = {self.sim.time_s():.3f} s')
        return stat

    def start(self) -> None:
        self.started = True
        self.wall_start = time.monotonic()
        self.get_logger().info('all subscribers up: starting')
        if self.gate is not None:
            self.publish_sample(self.sim.sample())
        elif not self.deadlines_here:      # else spin_here runs the deadlines
            self.realtime_thread = threading.Thread(target=self.realtime_loop, daemon=True)
            self.realtime_thread.start()

    def finish(self) -> None:
        if self.gate is not None:
            self.gate.close()
        wall = time.monotonic() - self.wall_start if self.started else 0.0
        simulated = self.sim.time_s()
        factor = simulated / wall if wall > 0 else 0.0
        lateness = [self.deadline_lateness_ms(q) for q in (50, 99)]
        self.get_logger().info(
            f'done: {self.sim.index} samples, {simulated:.3f} s simulated in {wall:.3f} s wall '
            f'(real-time factor {factor:.3f}); late commands {self.late_commands}, '
            f'overruns {self.overruns}, ignored messages {self.ignored_messages}'
            + ('' if lateness[0] is None else
               f'; deadlines reached late by p50 {lateness[0]:.2f} ms, p99 {lateness[1]:.2f} ms'))
        self.finished_at = time.monotonic()
        self.finished = True

    # -- messages in --------------------------------------------------------------------
    def on_command(self, data: bytes) -> None:
        stamp, command, problem = cdr.joint_state_values(data, self.command_field)
        if stamp is None or command.shape != (self.sim.model.n_dampers,) or \
                not all_finite(command):
            self.undecodable += 1
            if problem is None and command.size == 0 and self.sim.mr:
                problem = ('no voltages in position (a controller for ideal actuators? the '
                           'graph runs building.actuator: mr)')
            self.get_logger().warning(f'ignoring malformed command stamped {stamp} ns'
                                      + (f': {problem}' if problem else ''),
                                      throttle_duration_sec=1.0)
            return
        self.last_command_ns = stamp
        if self.realtime is not None:
            self.realtime.hold(stamp, command)
        else:
            self.step(self.gate.command(stamp, command))

    def take_commands(self) -> None:
        """Realtime, at each deadline: the commands that have arrived (on_command)."""
        take_polled(self.command_sub)

    def on_lockstep(self, topic: str, data: bytes) -> None:
        stamp = self.read_stamp(data)
        if stamp is not None:
            self.step(self.gate.stamp(topic, stamp))

    def on_lagging(self, topic: str, data: bytes) -> None:
        stamp = self.read_stamp(data)
        if stamp is not None:
            self.step(self.gate.lag(topic, stamp))

    def read_stamp(self, data: bytes) -> int | None:
        try:
            return cdr.decode_stamp(data)
        except ValueError as error:
            self.undecodable += 1
            self.get_logger().warning(f'ignoring a message: {error}', throttle_duration_sec=1.0)
            return None

    # -- the plant ----------------------------------------------------------------------
    def realtime_loop(self) -> None:
        commands = self.realtime.commands(self.sim.n_samples)   # deadlines count from now
        self.publish_sample(self.sim.sample())
        for command in commands:
            if self.stopping:
                return
            self.step(command)
            if self.finished:
                return

    def spin_here(self, executor, stop: list) -> int:
        """The spin of a process whose executor also carries this node's command (the
        control loop process, ``lqr_controller control_loop``: the controller answers by
        the local bus on this thread). Realtime: the deadlines run on this thread, and the
        wait between two of them is the executor's (its deliveries, timers and services),
        so the measurement, the controller's answer and its use take no wake-up of another
        thread. Lockstep: the executor alone. Until the run ends or a stop (``stop``
        non-empty); the exit status."""
        self.run_deadlines_here(executor, stop)
        while not stop and not self.finished:
            if self.deadlines_here and self.started:
                self.realtime_loop()
                break
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        return self.exit_code

    def run_deadlines_here(self, executor, stop: list) -> None:
        """Realtime: the deadlines will run on the thread that calls :meth:`spin_here`
        (``executor``'s), not on a thread of their own. Call it before the start (the
        start makes that thread otherwise) when the process spins ``executor`` itself
        until the start, as ``run_sil.py --single-process`` does; lockstep: nothing."""
        if self.realtime is None:
            return
        self.deadlines_here = True
        bus = local_bus_of(self.context)
        self.realtime.sleep = lambda delay: self._spin_for(executor, delay, stop)

        def poll() -> None:
            # at each deadline, also one reached late (no sleep before it)
            if stop:
                # the one place a stop ends the deadlines: a loop that is behind never
                # sleeps, and a run that never caught up (one process on a loaded
                # machine) went on to its end when only the sleep looked
                self.stopping = True
            elif bus is not None and bus.pending:
                # the deliveries still queued, the controller's answer among them (and
                # the executor's timers that are due)
                executor.spin_once(timeout_sec=0.0)
        self.realtime.poll = poll

    def _spin_for(self, executor, delay_s: float, stop: list) -> None:
        """Spin ``executor`` for ``delay_s`` (the realtime deadlines' sleep, spin_here), or
        less on a stop (the poll that follows each sleep ends the deadlines then)."""
        end = time.monotonic() + delay_s
        while not stop:
            left = end - time.monotonic()
            if left <= 0:
                return
            executor.spin_once(timeout_sec=left)

    def close(self) -> None:
        """A stop (Ctrl-C, SIGTERM) or the end, before the node is destroyed: the realtime
        deadline thread ends first. It publishes at 1 kHz; a publish on the destroyed
        publishers was a traceback at every Ctrl-C of a realtime run."""
        self.stopping = True
        thread = self.realtime_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)

    def step(self, command: np.ndarray | None) -> None:
        """Sample k+1 from sample k and ``command`` (None: the gate still waits), then
        publish it or, after the last sample or a diverged plant, end the run."""
        if command is None:
            return
        try:
            self.applied_before = self.sim.advance(command).copy()
        except PlantDivergedError as error:
            self.get_logger().error(f'{error}; stopping')
            self.exit_code = 1
            self.finish()
            return
        self.report_progress()
        if self.sim.done:
            self.finish()
        else:
            self.publish_sample(self.sim.sample())

    def report_progress(self) -> None:
        if self.sim.index % PROGRESS_EVERY_SAMPLES == 0 and not self.sim.done:
            wall = time.monotonic() - self.wall_start
            self.get_logger().info(f'progress: {self.sim.time_s():.1f} of '
                                   f'{self.sim.scenario.duration_s:g} s simulated, real-time '
                                   f'factor {self.sim.time_s() / wall:.2f}')

    # -- messages out -------------------------------------------------------------------
    def publish_sample(self, sample: Sample) -> None:
        if self.gate is not None:
            # its answers count from now (the last sample's: the lag streams' too)
            self.gate.wait_for(sample.index, final=sample.index == self.sim.n_samples - 1)
        time_ns = sample.time_ns
        self.clock_pub.publish(cdr.encode_clock(time_ns))
        self.measurement_pub.publish(self.measurement_bytes.encode(
            time_ns, velocity=sample.measurement.tolist(), effort=sample.measured_force.tolist()))
        self.ground_pub.publish(
            self.ground_bytes.encode(time_ns, (float(sample.ground_acceleration), 0.0, 0.0)))
        n = self.sim.model.n_stories
        state = sample.state.tolist()
        self.state_pub.publish(self.state_bytes.encode(
            time_ns, position=state[:n], velocity=state[n:],
            effort=self.applied_before.tolist()))
        truth = self.sim.fault_truth(sample.index)
        if contract.truth_due(sample.index, truth != self.last_truth):
            self.truth_pub.publish(cdr.encode_diagnostic_array(
                time_ns, contract.fault_truth_statuses(truth)))
            self.last_truth = truth




def main(args=None):
    state = {}

    def factory():
        state['node'] = SimulatorNode()
        return state['node']

    # no linger after the last sample: run_node's flush_publishers waits until every
    # reader has acknowledged the last messages (a fixed 0.5 s did it before)
    code = run_node(factory, args, done=lambda node: node.finished)
    node = state.get('node')
    return code or (node.exit_code if node is not None else 0)
