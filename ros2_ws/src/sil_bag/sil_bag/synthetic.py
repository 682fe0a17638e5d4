"""Contract messages with known content, for tests and benchmarks (message classes only,
no rclpy): every topic of sample k gets values that are a function of (topic, k)."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from rosgraph_msgs.msg import Clock

from sil_common import contract


def values_of(topic: str, k: int, size: int) -> np.ndarray:
    """Deterministic, non-repeating floats of (topic, sample k): a seeded generator."""
    seed = [k, sum(topic.encode())]
    return np.random.default_rng(seed).normal(size=size)


def _diagnostics(stamp: Time, names, level_of, detail: str) -> DiagnosticArray:
    array = DiagnosticArray()
    array.header.stamp = stamp
    for name in names:
        level = level_of(name)
        array.status.append(DiagnosticStatus(
            level=level, name=name, hardware_id=name, message=f'{name} {detail}',
            values=[KeyValue(key='level', value=str(int.from_bytes(level, 'little')))]))
    return array


def contract_messages(k: int, sample_time_ns: int, n: int = 3, m: int = 3,
                      fault_from: int | None = None) -> dict[str, object]:
    """One message per contract topic (both residual forms, and /clock) for sample k
    (stamp k*Ts)."""
    time_ns = k * sample_time_ns
    stamp = contract.ns_to_stamp(time_ns)
    stories, dampers = contract.story_names(n), contract.damper_names(m)
    ground = AccelStamped()
    ground.header.stamp = stamp
    ground.accel.linear.x = float(values_of(contract.GROUND_ACCELERATION, k, 1)[0])
    faulty = fault_from is not None and k >= fault_from
    components = [*(f'actuator_{i}' for i in range(1, m + 1)),
                  *(f'sensor_{j}' for j in range(1, n + 1))]
    ok, error = DiagnosticStatus.OK, DiagnosticStatus.ERROR
    result = {
        contract.CLOCK: Clock(clock=stamp),
        contract.MEASUREMENT: contract.joint_state(
            time_ns, stories, velocity=values_of(contract.MEASUREMENT, k, n)),
        contract.GROUND_ACCELERATION: ground,
        contract.STATE: contract.joint_state(
            time_ns, stories, position=values_of('drift', k, n),
            velocity=values_of(contract.STATE, k, n), effort=values_of('applied', k, m)),
        contract.FAULT_TRUTH: _diagnostics(
            stamp, components, lambda c: error if faulty and c == 'sensor_1' else ok, 'truth'),
        contract.COMMAND: contract.joint_state(
            time_ns, dampers, effort=values_of(contract.COMMAND, k, m)),
        contract.DIAGNOSIS: _diagnostics(
            stamp, [*components, 'ground_motion', 'fdi'],
            lambda c: error if faulty and c in ('sensor_1', 'fdi') else ok, f'at {k}'),
    }
    n_obs = contract.n_observers(m, n)
    # the merged residuals carry the measurement and the command they answer
    result[contract.RESIDUALS] = contract.joint_state(
        time_ns, contract.residuals_message_names(n_obs, n, m),
        velocity=[*values_of(contract.RESIDUALS, k, n_obs * n),
                  *values_of(contract.MEASUREMENT, k, n), *values_of(contract.COMMAND, k, m)])
    for topic in contract.residual_topics(n_obs):
        result[topic] = contract.joint_state(time_ns, stories, velocity=values_of(topic, k, n))
    return result
