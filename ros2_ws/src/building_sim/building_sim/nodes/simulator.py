"""Simulator node: the building of a scenario, published sample by sample.

Publishes /clock, /building/measurement, /building/ground_acceleration, /building/state
(every sample) and /building/fault_truth (on change and every 100 samples); applies the
commands of /control/command. Parameters (``simulator.*`` in the parameter file):

- ``scenario``: shipped scenario name or YAML path.
- ``mode``: ``lockstep`` (sample k+1 is computed only when every topic of
  ``lockstep_topics`` has delivered the message stamped t_k: as fast as the graph allows,
  bit-identical on every run) or ``realtime`` (1 kHz on the wall clock by a
  sleep-to-deadline thread, the latest command held; late commands and overruns counted).
- ``lockstep_max_lag``: ``topic=samples`` entries (lockstep only): sample k+1 also waits
  until that topic's latest stamp is at most ``samples`` behind t_k. For streams that are
  not published every sample (/fdi/diagnosis: at least every 100 samples), this bounds a
  slow subscriber's backlog below the queue depth, so nothing is lost.
- ``required_subscribers``: ``topic=count`` entries to wait for before sample 0.
- ``lockstep_timeout_s``: a lockstep run that makes no progress this long stops with an error.

The per-sample streams go out as CDR bytes made by ``sil_common.cdr`` and the answers are
subscribed raw: rclpy's conversion of message objects was most of the CPU per sample.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped
from rclpy.clock import Clock as WallClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from building_sim.scenario import load_scenario
from building_sim.simulation import BuildingSimulator, PlantDivergedError, Sample
from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.parameters import ParameterError, get_float, get_str
from sil_common.ros import SAMPLE_QOS, node_parameters, run_node
from sil_common.ros_diagnostics import node_updater

TRUTH_EVERY_SAMPLES = 100
LINGER_S = 0.5
WAIT_REPORT_S = 5.0                 # say what is missing while waiting this long
PROGRESS_EVERY_SAMPLES = 5000      # a progress line every 5 s of simulated time


class SimulatorNode(Node):

    def __init__(self):
        super().__init__('simulator', automatically_declare_parameters_from_overrides=True)
        params = node_parameters(self)
        scenario = load_scenario(get_str(params, 'simulator.scenario'))
        self.sim = BuildingSimulator(params, scenario)
        self.mode = get_str(params, 'simulator.mode', ('lockstep', 'realtime'))
        self.lockstep_topics = _string_list(params.get('simulator.lockstep_topics',
                                                       [contract.COMMAND]))
        self.lockstep_timeout_s = get_float(params, 'simulator.lockstep_timeout_s')
        if not self.lockstep_timeout_s > 0:
            raise ParameterError('simulator.lockstep_timeout_s must be positive, got '
                                 f'{self.lockstep_timeout_s:g}')
        self.required = _parse_counts(params.get('simulator.required_subscribers', []),
                                      'simulator.required_subscribers')
        self.max_lag_ns = {topic: lag * self.sim.sample_time_ns for topic, lag in _parse_counts(
            params.get('simulator.lockstep_max_lag', []), 'simulator.lockstep_max_lag').items()}
        n, m = self.sim.model.n_stories, self.sim.model.n_dampers
        stories = contract.story_names(n)
        self.measurement_bytes = cdr.JointStateEncoder(stories, n_velocity=n)
        self.state_bytes = cdr.JointStateEncoder(stories, n_position=n, n_velocity=n, n_effort=m)
        self.ground_bytes = cdr.AccelStampedEncoder()

        self.clock_pub = self.create_publisher(Clock, contract.CLOCK, SAMPLE_QOS)
        self.measurement_pub = self.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
        self.ground_pub = self.create_publisher(AccelStamped, contract.GROUND_ACCELERATION,
                                                SAMPLE_QOS)
        self.state_pub = self.create_publisher(JointState, contract.STATE, SAMPLE_QOS)
        self.truth_pub = self.create_publisher(DiagnosticArray, contract.FAULT_TRUTH, SAMPLE_QOS)
        self.create_subscription(JointState, contract.COMMAND, self.on_command, SAMPLE_QOS,
                                 raw=True)
        # lockstep pacing and lag topics, only their stamps read; realtime never waits for
        # them, so it does not subscribe (no deliveries to pay for)
        if self.mode == 'lockstep':
            for topic in self.lockstep_topics:
                if topic != contract.COMMAND:
                    self.create_subscription(
                        JointState, topic, lambda data, t=topic: self.on_lockstep(t, data),
                        SAMPLE_QOS, raw=True)
            for topic in self.max_lag_ns:
                msg_type = DiagnosticArray if topic in (contract.DIAGNOSIS,
                                                        contract.FAULT_TRUTH) else JointState
                self.create_subscription(msg_type, topic,
                                         lambda data, t=topic: self.on_lagging(t, data),
                                         SAMPLE_QOS, raw=True)

        self.lock = threading.Lock()
        self.command = np.zeros(self.sim.model.n_dampers)   # latest command (realtime)
        self.command_ns = -1
        self.arrived: dict[str, int] = {}                    # topic -> latest stamp (lockstep)
        self.pending: np.ndarray | None = None               # command answering sample k
        self.started = False
        self.finished = False
        self.exit_code = 0
        self.last_truth: dict[str, bool] = {}
        self.late_commands = 0
        self.overruns = 0
        self.ignored_messages = 0
        self.last_progress = time.monotonic()
        self.wall_start = 0.0
        self.get_logger().info(
            f'scenario {scenario.name or "?"} ({scenario.duration_s:g} s, {self.sim.n_samples} '
            f'samples), mode {self.mode}; waiting for {self.required or "no"} subscribers')
        # wall clock: must fire while no data (and no /clock) moves
        self.create_timer(0.05, self.on_watchdog,
                          clock=WallClock(clock_type=ClockType.STEADY_TIME))
        # /diagnostics: counts the node keeps anyway, sampled once a second
        realtime_hz = 1.0 / self.sim.sample_time_s if self.mode == 'realtime' else None
        self.health = node_updater(self, health.CompositeTask('plant', [
            health.FunctionTask('plant', self.plant_health),
            health.FrequencyTask('plant', lambda: self.sim.index, expected_hz=lambda: (
                realtime_hz if self.started and not self.finished else None))]),
            health.StaleTask('command input', lambda: self.command_ns if self.mode == 'realtime'
                             else self.arrived.get(contract.COMMAND), what='command'),
            health.CounterTask('commands', lambda: {
                'late commands (samples)': self.late_commands,
                'overruns (samples)': self.overruns,
                'ignored messages (messages)': self.ignored_messages}))

    # -- readiness and supervision ------------------------------------------------------
    def unmet(self) -> list[str]:
        """The required_subscribers entries not met yet, as 'topic (have/need)'."""
        publishers = {contract.CLOCK: self.clock_pub, contract.MEASUREMENT: self.measurement_pub,
                      contract.GROUND_ACCELERATION: self.ground_pub,
                      contract.STATE: self.state_pub, contract.FAULT_TRUTH: self.truth_pub}
        missing = []
        for topic, count in self.required.items():
            publisher = publishers.get(topic)
            matched = (publisher.get_subscription_count() if publisher is not None
                       else self.count_publishers(topic))
            if matched < count:
                missing.append(f'{topic} ({matched}/{count})')
        return missing

    def on_watchdog(self) -> None:
        if self.finished:
            return
        if not self.started:
            missing = self.unmet()
            if not missing:
                self.start()
            elif time.monotonic() - self.last_progress > WAIT_REPORT_S:
                self.last_progress = time.monotonic()
                self.get_logger().info(f'still waiting for {", ".join(missing)}')
            return
        if self.mode == 'lockstep' and \
                time.monotonic() - self.last_progress > self.lockstep_timeout_s:
            missing = [t for t in self.lockstep_topics
                       if self.arrived.get(t, -1) != self.sim.index * self.sim.sample_time_ns]
            self.get_logger().error(
                f'lockstep stalled at t = {self.sim.time_s():.3f} s: no message stamped then on '
                f'{", ".join(missing)} for {self.lockstep_timeout_s:g} s; stopping')
            self.exit_code = 1
            self.finish()

    def plant_health(self, stat):
        stat.add('mode (lockstep|realtime)', self.mode)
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
        self.wall_start = self.last_progress = time.monotonic()   # the stall clock starts now
        self.get_logger().info('all subscribers up: starting')
        if self.mode == 'lockstep':
            self.publish_sample(self.sim.sample())
        else:
            threading.Thread(target=self.realtime_loop, daemon=True).start()

    def finish(self) -> None:
        wall = time.monotonic() - self.wall_start if self.started else 0.0
        simulated = self.sim.time_s()
        factor = simulated / wall if wall > 0 else 0.0
        self.get_logger().info(
            f'done: {self.sim.index} samples, {simulated:.3f} s simulated in {wall:.3f} s wall '
            f'(real-time factor {factor:.3f}); late commands {self.late_commands}, '
            f'overruns {self.overruns}, ignored messages {self.ignored_messages}')
        self.finished_at = time.monotonic()
        self.finished = True

    # -- lockstep ----------------------------------------------------------------------
    def on_command(self, data: bytes) -> None:
        stamp, command, problem = cdr.joint_state_values(data, 'effort')
        if stamp is None or command.shape != self.command.shape or \
                not np.all(np.isfinite(command)):
            self.ignored_messages += 1
            self.get_logger().warning(f'ignoring malformed command stamped {stamp} ns'
                                      + (f': {problem}' if problem else ''),
                                      throttle_duration_sec=1.0)
            return
        if self.mode == 'realtime':
            with self.lock:
                if stamp > self.command_ns:
                    self.command, self.command_ns = command, stamp
            return
        if stamp == self.sim.index * self.sim.sample_time_ns:
            self.pending = command
        self.arrive(contract.COMMAND, stamp)

    def on_lockstep(self, topic: str, data: bytes) -> None:
        stamp = self.read_stamp(data)
        if stamp is not None:
            self.arrive(topic, stamp)

    def read_stamp(self, data: bytes) -> int | None:
        try:
            return cdr.decode_stamp(data)
        except ValueError as error:
            self.ignored_messages += 1
            self.get_logger().warning(f'ignoring a message: {error}', throttle_duration_sec=1.0)
            return None

    def arrive(self, topic: str, stamp: int) -> None:
        """A lockstep stream's message stamped ``stamp`` (only lockstep calls this)."""
        if self.finished or not self.started:
            return
        expected = self.sim.index * self.sim.sample_time_ns
        if stamp != expected:
            self.ignored_messages += 1
            return
        self.arrived[topic] = stamp
        self.try_advance()

    def on_lagging(self, topic: str, data: bytes) -> None:
        stamp = self.read_stamp(data)
        if stamp is None:
            return
        self.arrived[topic] = max(self.arrived.get(topic, -1), stamp)
        if self.started and not self.finished:
            self.try_advance()

    def try_advance(self) -> None:
        """Compute sample k+1 once every answer to sample k (and no lag too long) is in."""
        expected = self.sim.index * self.sim.sample_time_ns
        if self.pending is None or any(self.arrived.get(t) != expected
                                       for t in self.lockstep_topics):
            return
        if any(self.arrived.get(t, -1) < expected - lag for t, lag in self.max_lag_ns.items()):
            return
        command, self.pending = self.pending, None
        if not self.advance_plant(command):
            return
        self.last_progress = time.monotonic()
        self.report_progress()
        if self.sim.done:
            self.finish()
        else:
            self.publish_sample(self.sim.sample())

    def advance_plant(self, command: np.ndarray) -> bool:
        """One plant step; False (and the run stopped with an error) if it diverged."""
        try:
            self.sim.advance(command)
            return True
        except PlantDivergedError as error:
            self.get_logger().error(f'{error}; stopping')
            self.exit_code = 1
            self.finish()
            return False

    # -- real time ---------------------------------------------------------------------
    def realtime_loop(self) -> None:
        period_s = self.sim.sample_time_s
        origin = time.monotonic()
        self.publish_sample(self.sim.sample())
        for k in range(1, self.sim.n_samples + 1):
            if self.finished:
                return
            delay = origin + k * period_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -period_s:
                self.overruns += 1                # more than a period behind the wall clock
            with self.lock:
                command, stamp = self.command, self.command_ns
            if stamp != (k - 1) * self.sim.sample_time_ns:
                self.late_commands += 1           # the answer to k-1 is not here: hold the last
            if not self.advance_plant(command):
                return
            self.report_progress()
            if not self.sim.done:
                self.publish_sample(self.sim.sample())
        self.finish()

    def report_progress(self) -> None:
        if self.sim.index % PROGRESS_EVERY_SAMPLES == 0 and not self.sim.done:
            wall = time.monotonic() - self.wall_start
            self.get_logger().info(f'progress: {self.sim.time_s():.1f} of '
                                   f'{self.sim.scenario.duration_s:g} s simulated, real-time '
                                   f'factor {self.sim.time_s() / wall:.2f}')

    # -- publishing --------------------------------------------------------------------
    def publish_sample(self, sample: Sample) -> None:
        time_ns = sample.time_ns
        self.clock_pub.publish(cdr.encode_clock(time_ns))
        self.measurement_pub.publish(
            self.measurement_bytes.encode(time_ns, velocity=sample.measurement.tolist()))
        self.ground_pub.publish(
            self.ground_bytes.encode(time_ns, (float(sample.ground_acceleration), 0.0, 0.0)))
        n = self.sim.model.n_stories
        state = sample.state.tolist()
        self.state_pub.publish(self.state_bytes.encode(
            time_ns, position=state[:n], velocity=state[n:],
            effort=self.sim.applied_force.tolist()))
        truth = self.sim.fault_truth(sample.index)
        if truth != self.last_truth or sample.index % TRUTH_EVERY_SAMPLES == 0:
            self.truth_pub.publish(fault_truth_message(contract.ns_to_stamp(time_ns), truth))
            self.last_truth = truth


def fault_truth_message(stamp, truth: dict[str, bool]) -> DiagnosticArray:
    """/building/fault_truth: ERROR = fault active, OK = healthy; ground motion WARN."""
    array = DiagnosticArray()
    array.header.stamp = stamp
    for name, active in truth.items():
        status = DiagnosticStatus(name=name, hardware_id=name)
        if name == 'ground_motion':
            status.level = DiagnosticStatus.WARN if active else DiagnosticStatus.OK
            status.message = 'ground motion present' if active else 'ground at rest'
        else:
            status.level = DiagnosticStatus.ERROR if active else DiagnosticStatus.OK
            status.message = 'fault injected' if active else 'healthy'
        array.status.append(status)
    return array


def _string_list(value) -> list[str]:
    """A list parameter; one string given where a list is expected is a list of one."""
    return [value] if isinstance(value, str) else [str(v) for v in value]


def _parse_counts(entries, key: str) -> dict[str, int]:
    """``['topic=3', ...]`` -> ``{'topic': 3}`` (a bare topic counts 1)."""
    counts: dict[str, int] = {}
    for entry in _string_list(entries):
        if not entry.strip():
            continue
        topic, _, count = entry.partition('=')
        try:
            counts[topic] = int(count or 1)
        except ValueError:
            raise ParameterError(f'{key}: {entry!r} is not topic=count') from None
    return counts


def main(args=None):
    state = {}

    def factory():
        state['node'] = SimulatorNode()
        return state['node']

    # linger after the last sample so reliable delivery of the last messages completes
    code = run_node(factory, args, done=lambda node: node.finished
                    and time.monotonic() - node.finished_at > LINGER_S)
    node = state.get('node')
    return code or (node.exit_code if node is not None else 0)
