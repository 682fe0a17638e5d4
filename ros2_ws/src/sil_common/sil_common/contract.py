"""Topic names, QoS and message conversions shared by every node of the graph.

The contract is ``shared/design/interfaces.md``. Only message packages are imported here
(no rclpy), so offline tools can build and read the same messages.
"""

from __future__ import annotations

from collections.abc import Sequence

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

CLOCK = '/clock'
MEASUREMENT = '/building/measurement'
GROUND_ACCELERATION = '/building/ground_acceleration'
STATE = '/building/state'
FAULT_TRUTH = '/building/fault_truth'
COMMAND = '/control/command'
DIAGNOSIS = '/fdi/diagnosis'
N_OBSERVERS = 8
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
    """``/uio/residual_<observer>``, observers numbered from 1 as in the paper."""
    return f'/uio/residual_{observer}'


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
