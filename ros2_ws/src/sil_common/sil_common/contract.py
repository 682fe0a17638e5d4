"""The interface contract of the graph in code: topics, names, levels, rates, builders.

The contract is ``docs/interfaces.md``. Every node and every offline writer (simulated
bags, analysis) takes topic names, status names, levels, publication rates and the content
of the diagnostic messages from here, so a graph-recorded bag and an offline bag of the
same scenario carry the same messages. Only message packages are imported (no rclpy).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from sil_common import cdr
from sil_common.model import BuildingModel

CLOCK = '/clock'
MEASUREMENT = '/building/measurement'
GROUND_ACCELERATION = '/building/ground_acceleration'
STATE = '/building/state'
FAULT_TRUTH = '/building/fault_truth'
COMMAND = '/control/command'
DIAGNOSIS = '/fdi/diagnosis'
RESET = '/fdi/reset'                # service (std_srvs/srv/Trigger): clear the supervisor's latches
RESIDUALS = '/uio/residuals'       # one message per sample: every observer's residual
# the recorder's progress (JointState, no arrays: header.stamp = the latest stamp up to
# which the measurement and every residual stream that has begun are handed to its
# writer), one per write batch; lockstep paces the plant on it and ends at the last sample
RECORDER_PROGRESS = '/recorder/progress'
# how the supervisor's wall-clock watchdog STALE messages on /fdi/diagnosis begin, so that
# tools can tell them from decisions on data
WAITING_FOR_DATA = 'waiting for data'
NO_COMPLETE_SAMPLE = 'no complete sample'
WATCHDOG_MESSAGES = (WAITING_FOR_DATA, NO_COMPLETE_SAMPLE)

# QoS of the per-sample streams (nodes.support.SAMPLE_QOS builds the rclpy profile from
# these; sil_bag.writer writes the same profile into metadata.yaml): reliable, keep last.
SAMPLE_QOS_DEPTH = 1000
SAMPLE_QOS_DURABILITY = 'TRANSIENT_LOCAL'    # member name in rclpy and rosbags alike


def residual_topic(observer: int) -> str:
    """``/uio/residual_<observer>`` of the eight-node form, observers numbered from 1."""
    return f'/uio/residual_{observer}'


def residual_topics(n_observers: int) -> list[str]:
    return [residual_topic(i) for i in range(1, n_observers + 1)]


def n_observers(n_dampers: int, n_sensors: int) -> int:
    """Size of the bank: one observer per damper, the ground motion, one per sensor, and
    the last one (paper numbering: 1..m actuators, m+1 ground, m+2..m+1+p sensors)."""
    return n_dampers + 1 + n_sensors + 1


def bank_size(params: Mapping) -> int:
    """Observers of the bank of the parameters' building (:func:`n_observers`), from its
    sizes alone (no discretisation)."""
    model = BuildingModel.from_parameters(params)
    return n_observers(model.n_dampers, model.C.shape[0])


def residual_names(n_observers: int, n_outputs: int) -> list[str]:
    """The residual grid of a ``/uio/residuals`` message: ``observer_<i>/story_<j>``,
    observer-major (the whole ``name`` of a message of an earlier version)."""
    return [f'observer_{i}/story_{j}' for i in range(1, n_observers + 1)
            for j in range(1, n_outputs + 1)]


# the inputs the one-node bank computed a sample's residuals from, carried after them in
# /uio/residuals so that the supervisor needs no other delivery per sample: y_k (m/s)
MEASUREMENT_INPUT = 'measurement'
KNOWN_INPUT = 'known_input'     # u_k (N): the commanded forces; MR dampers: the load cells


def input_names(n_outputs: int, n_inputs: int) -> list[str]:
    """The inputs' names in ``/uio/residuals``: ``measurement/story_<j>`` (y_k, m/s), then
    ``known_input/damper_<i>`` (the bank's u_k, N)."""
    return ([f'{MEASUREMENT_INPUT}/{name}' for name in story_names(n_outputs)]
            + [f'{KNOWN_INPUT}/{name}' for name in damper_names(n_inputs)])


def residuals_message_names(n_observers: int, n_outputs: int, n_inputs: int) -> list[str]:
    """``name`` of a ``/uio/residuals`` message: the residual grid, then the inputs."""
    return residual_names(n_observers, n_outputs) + input_names(n_outputs, n_inputs)


def residuals_encoder(n_observers: int, n_outputs: int, n_inputs: int) -> cdr.JointStateEncoder:
    """/uio/residuals (the one builder of its bytes): ``velocity`` = every observer's
    residual, observer-major, then y_k and u_k (:func:`residuals_message_names`)."""
    names = residuals_message_names(n_observers, n_outputs, n_inputs)
    return cdr.JointStateEncoder(names, n_velocity=len(names))


class ResidualLayout(NamedTuple):
    """What a ``/uio/residuals`` name list holds, in the order of its ``velocity``."""

    n_observers: int
    n_outputs: int
    n_inputs: int | None     # dampers of the known input; None: no inputs carried

    @property
    def n_residuals(self) -> int:
        return self.n_observers * self.n_outputs

    @property
    def size(self) -> int:
        return self.n_residuals + (0 if self.n_inputs is None
                                   else self.n_outputs + self.n_inputs)


def residual_layout(names: Sequence[str]) -> ResidualLayout:
    """The layout of a ``/uio/residuals`` name list: the observer-major residual grid that
    :func:`residual_names` makes, followed by the inputs (:func:`input_names`) or, in bags
    of earlier versions, by nothing; ValueError otherwise."""
    names = list(names)
    n_known = 0
    while n_known < len(names) and names[-1 - n_known].startswith(KNOWN_INPUT + '/'):
        n_known += 1
    n_measured = 0
    while (n_known + n_measured < len(names)
           and names[-1 - n_known - n_measured].startswith(MEASUREMENT_INPUT + '/')):
        n_measured += 1
    carried = n_known + n_measured
    n_obs, n_out = residual_shape(names[:len(names) - carried])
    if not carried:
        return ResidualLayout(n_obs, n_out, None)
    if names[len(names) - carried:] != input_names(n_out, n_known):
        raise ValueError(f'/uio/residuals inputs are not {MEASUREMENT_INPUT}/story_1..'
                         f'{n_out} then {KNOWN_INPUT}/damper_1..{n_known}')
    return ResidualLayout(n_obs, n_out, n_known)


def residual_rows(names: Sequence[str], velocity) -> tuple[Any, Any]:
    """(residuals (..., n_obs, p), inputs (..., p + m) or None) of the ``velocity`` of
    ``/uio/residuals`` messages (one row per message) with these ``names``."""
    import numpy as np
    layout = residual_layout(names)
    values = np.asarray(velocity, dtype=float)
    residuals = values[..., :layout.n_residuals].reshape(
        values.shape[:-1] + (layout.n_observers, layout.n_outputs))
    return residuals, (None if layout.n_inputs is None
                       else values[..., layout.n_residuals:layout.size])


def residual_shape(names: Sequence[str]) -> tuple[int, int]:
    """(observers, outputs) of a residual grid's names; ValueError if it is not the
    complete observer-major grid that :func:`residual_names` makes."""
    if not names:
        raise ValueError('/uio/residuals message without residual names')
    last = names[-1]
    try:
        observer, story = last.split('/')
        n_obs, n_out = int(observer.removeprefix('observer_')), int(story.removeprefix('story_'))
    except ValueError:
        raise ValueError(f'/uio/residuals name {last!r} is not observer_<i>/story_<j>') from None
    if list(names) != residual_names(n_obs, n_out):
        raise ValueError(f'/uio/residuals names are not the observer-major grid of {n_obs} '
                         f'observers x {n_out} outputs')
    return n_obs, n_out


# -- status names and levels of /fdi/diagnosis and /building/fault_truth -------------------
# diagnostic_msgs/DiagnosticStatus levels (a byte in the message)
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}
GROUND_MOTION = 'ground_motion'
MODEL_MISMATCH = 'model_mismatch'   # the supervisor's mismatch hypothesis (a WARN)
SUMMARY = 'fdi'
# the simulator publishes /building/fault_truth on every change and at least every
# TRUTH_PERIOD_SAMPLES samples; the supervisor /fdi/diagnosis on every change of decision
# and at least every DIAGNOSIS_PERIOD_SAMPLES samples it decided (10 Hz at 1 kHz)
TRUTH_PERIOD_SAMPLES = 100
DIAGNOSIS_PERIOD_SAMPLES = 100


def truth_due(index: int, changed: bool) -> bool:
    """Whether the fault truth of sample ``index`` (0-based) is published."""
    return changed or index % TRUTH_PERIOD_SAMPLES == 0


def diagnosis_due(index: int, changed: bool) -> bool:
    """Whether the decision on the ``index``-th decided sample (0-based) is published: on
    every change, and on every DIAGNOSIS_PERIOD_SAMPLES-th sample (99, 199, ...)."""
    return changed or (index + 1) % DIAGNOSIS_PERIOD_SAMPLES == 0


def actuator_names(n_dampers: int) -> list[str]:
    return [f'actuator_{i}' for i in range(1, n_dampers + 1)]


def sensor_names(n_sensors: int) -> list[str]:
    return [f'sensor_{j}' for j in range(1, n_sensors + 1)]


def load_cell_names(n_dampers: int) -> list[str]:
    return [f'load_cell_{i}' for i in range(1, n_dampers + 1)]


def component_names(n_stories: int, n_dampers: int, load_cells: bool = False) -> list[str]:
    """Names of the monitored components, as on /fdi/diagnosis and /building/fault_truth
    (``load_cells``: the MR building's damper force sensors too)."""
    return (actuator_names(n_dampers) + sensor_names(n_stories)
            + (load_cell_names(n_dampers) if load_cells else []))


class Status(NamedTuple):
    """One ``diagnostic_msgs/DiagnosticStatus`` as plain values; ``values`` (key, value)."""

    name: str
    level: int
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...] = ()


def fault_truth_statuses(truth: Mapping[str, bool]) -> list[Status]:
    """/building/fault_truth: per component ERROR = fault active, OK = healthy; the
    ground motion WARN while the ground moves."""
    statuses = []
    for name, active in truth.items():
        if name == GROUND_MOTION:
            level, text = (WARN, 'ground motion present') if active else (OK, 'ground at rest')
        else:
            level, text = (ERROR, 'fault injected') if active else (OK, 'healthy')
        statuses.append(Status(name, level, text, name))
    return statuses


def diagnosis_statuses(statuses: Iterable, evaluation: Sequence[float],
                       threshold: Sequence[float]) -> list[Status]:
    """/fdi/diagnosis: the supervisor's statuses (objects with name, level, message and
    values), the summary status ``fdi`` extended by J_i and Th_i of every observer."""
    out = []
    for status in statuses:
        values = tuple(status.values)
        if status.name == SUMMARY:
            values += tuple(pair for i, (j, th) in enumerate(zip(evaluation, threshold,
                                                                 strict=True), 1)
                            for pair in ((f'J_{i}', f'{j:.6g}'), (f'Th_{i}', f'{th:.6g}')))
        out.append(Status(status.name, int(status.level), status.message, status.name,
                          values))
    return out


NANOSECONDS_PER_SECOND = 1_000_000_000


def stamp_to_ns(stamp: Time) -> int:
    return stamp.sec * NANOSECONDS_PER_SECOND + stamp.nanosec


def ns_to_stamp(time_ns: int) -> Time:
    sec, nanosec = divmod(int(time_ns), NANOSECONDS_PER_SECOND)
    return Time(sec=sec, nanosec=nanosec)


def sample_time_ns(sample_time_s: float) -> int:
    """Ts in integer nanoseconds; stamps are ``k * Ts`` exactly, so they pair by equality."""
    return round(sample_time_s * NANOSECONDS_PER_SECOND)


def story_names(n: int) -> list[str]:
    return [f'story_{i}' for i in range(1, n + 1)]


def damper_names(m: int) -> list[str]:
    return [f'damper_{i}' for i in range(1, m + 1)]


def joint_state(time_ns: int, names: Sequence[str], *, position: Sequence[float] = (),
                velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> JointState:
    """A JointState stamped ``time_ns``; arrays are converted to lists of float."""
    message = JointState()
    message.header.stamp = ns_to_stamp(time_ns)
    message.name = list(names)
    message.position = [float(v) for v in position]
    message.velocity = [float(v) for v in velocity]
    message.effort = [float(v) for v in effort]
    return message


# -- the per-sample JointState streams: names and field lengths ---------------------------
def check_load_cells(n_stories: int, n_load_cells: int) -> None:
    """ValueError (one line) unless /building/measurement can carry ``n_load_cells`` load
    cells: none (ideal actuators) or one per story (MR dampers, m = n), since a JointState
    has one value per name in every non-empty field and the names are the stories."""
    if n_load_cells not in (0, n_stories):
        raise ValueError(
            f'MR dampers on the graph need one damper per story (m = n): '
            f'/building/measurement carries the load-cell forces in effort, one per story '
            f'name; this building has n = {n_stories} stories and m = {n_load_cells} dampers')


def measurement_encoder(n_stories: int, n_load_cells: int = 0) -> cdr.JointStateEncoder:
    """/building/measurement: ``name`` story_1..n, ``velocity`` the measured inter-story
    velocities (m/s), ``effort`` the load-cell forces (N, damper i at index i) with MR
    dampers, empty with ideal actuators (:func:`check_load_cells`)."""
    check_load_cells(n_stories, n_load_cells)
    return cdr.JointStateEncoder(story_names(n_stories), n_velocity=n_stories,
                                 n_effort=n_load_cells)


def state_encoder(n_stories: int, n_dampers: int) -> cdr.JointStateEncoder:
    """/building/state: drifts (m), inter-story velocities (m/s), applied forces (N)."""
    return cdr.JointStateEncoder(story_names(n_stories), n_position=n_stories,
                                 n_velocity=n_stories, n_effort=n_dampers)


def command_encoder(n_dampers: int, voltages: bool = False) -> cdr.JointStateEncoder:
    """/control/command: ``name`` damper_1..m, ``effort`` the force (N: commanded, or with
    MR dampers the controller's desired force), ``position`` the voltages (V) with MR
    dampers only (``voltages``), empty with ideal actuators."""
    return cdr.JointStateEncoder(damper_names(n_dampers),
                                 n_position=n_dampers if voltages else 0, n_effort=n_dampers)


# the /control/command field the simulator applies: volts to MR dampers, newtons otherwise
COMMAND_VOLTAGE_FIELD = 'position'
COMMAND_FORCE_FIELD = 'effort'
