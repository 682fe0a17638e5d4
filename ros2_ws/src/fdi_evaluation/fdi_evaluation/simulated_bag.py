"""A bag of an offline closed-loop run, as the node graph would record it; no rclpy.

The offline cores (simulate, run_bank, supervise) produce every contract stream of a
scenario; rosbags serialises them (CDR) and BagWriter stores them. Used for the README's
figures from the shipped scenarios and for the 40 s analysis benchmark.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sil_bag.reader import typestore
from sil_bag.topics import (
    ACCEL_STAMPED,
    CLOCK_TYPE,
    DIAGNOSTIC_ARRAY,
    JOINT_STATE,
    contract_topics,
    residual_topics,
)
from sil_bag.writer import BagWriter
from sil_common import contract

TRUTH_EVERY_SAMPLES = 100      # as the simulator node: on change and every 100 samples
DIAGNOSIS_EVERY_SAMPLES = 100  # the contract: on change and at least 10 Hz
ERROR, OK, WARN = 2, 0, 1


class ContractSerializer:
    """rosbags serialisation (CDR) of the contract messages from plain values."""

    def __init__(self):
        self.store = typestore()
        self.types = self.store.types

    def time(self, time_ns: int):
        sec, nanosec = divmod(int(time_ns), contract.NANOSECONDS_PER_SECOND)
        return self.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)

    def header(self, time_ns: int):
        return self.types['std_msgs/msg/Header'](stamp=self.time(time_ns), frame_id='')

    def clock(self, time_ns: int) -> bytes:
        return bytes(self.store.serialize_cdr(
            self.types[CLOCK_TYPE](clock=self.time(time_ns)), CLOCK_TYPE))

    def joint_state(self, time_ns, names, position=(), velocity=(), effort=()) -> bytes:
        message = self.types[JOINT_STATE](
            header=self.header(time_ns), name=list(names),
            position=np.array(position, float), velocity=np.array(velocity, float),
            effort=np.array(effort, float))  # contiguous copies: rosbags needs them
        return bytes(self.store.serialize_cdr(message, JOINT_STATE))

    def accel(self, time_ns: int, x: float) -> bytes:
        vector = self.types['geometry_msgs/msg/Vector3']
        accel = self.types['geometry_msgs/msg/Accel'](linear=vector(x=float(x), y=0.0, z=0.0),
                                                      angular=vector(x=0.0, y=0.0, z=0.0))
        message = self.types[ACCEL_STAMPED](header=self.header(time_ns), accel=accel)
        return bytes(self.store.serialize_cdr(message, ACCEL_STAMPED))

    def diagnostics(self, time_ns: int, statuses) -> bytes:
        """statuses: (name, level, message, ((key, value), ...))"""
        status_type = self.types['diagnostic_msgs/msg/DiagnosticStatus']
        key_value = self.types['diagnostic_msgs/msg/KeyValue']
        message = self.types[DIAGNOSTIC_ARRAY](header=self.header(time_ns), status=[
            status_type(level=level, name=name, message=text, hardware_id=name,
                        values=[key_value(key=k, value=v) for k, v in values])
            for name, level, text, values in statuses])
        return bytes(self.store.serialize_cdr(message, DIAGNOSTIC_ARRAY))


def _truth_statuses(truth: Mapping[str, np.ndarray], k: int):
    statuses = []
    for name, active in truth.items():
        on = bool(active[k])
        if name == 'ground_motion':
            level = WARN if on else OK
        else:
            level = ERROR if on else OK
        statuses.append((name, level, 'active' if on else 'healthy', ()))
    return statuses


def write_simulated_bag(path: Path | str, params: Mapping[str, Any], scenario, *,
                        overwrite: bool = False) -> Path:
    """Simulate ``scenario`` in closed loop with the monitor and write its bag."""
    from fdi_evaluation.closed_loop import design, diagnose, run

    bank = design(params)
    closed_loop = run(params, bank, scenario)
    diagnosis = diagnose(params, bank, closed_loop)
    sim = closed_loop.simulation
    n, m = sim.measurement.shape[1], sim.command.shape[1]
    stories, dampers = contract.story_names(n), contract.damper_names(m)
    serializer = ContractSerializer()
    changes = {k: statuses for k, statuses in diagnosis.changes}
    current = None
    last_truth = None
    time_ns = closed_loop.time_ns
    with BagWriter(path, contract_topics(len(bank.observers)), overwrite=overwrite,
                   custom_data={'scenario': str(getattr(scenario, 'name', ''))}) as writer:
        for k, t in enumerate(time_ns):
            t = int(t)
            writer.write(contract.CLOCK, t, serializer.clock(t))
            writer.write(contract.MEASUREMENT, t,
                         serializer.joint_state(t, stories, velocity=sim.measurement[k]))
            writer.write(contract.GROUND_ACCELERATION, t,
                         serializer.accel(t, sim.ground_acceleration[k]))
            writer.write(contract.STATE, t, serializer.joint_state(
                t, stories, position=sim.state[k, :n], velocity=sim.state[k, n:],
                effort=sim.applied_force[k]))
            truth = _truth_statuses(sim.fault_active, k)
            if truth != last_truth or k % TRUTH_EVERY_SAMPLES == 0:
                writer.write(contract.FAULT_TRUTH, t, serializer.diagnostics(t, truth))
                last_truth = truth
            writer.write(contract.COMMAND, t,
                         serializer.joint_state(t, dampers, effort=sim.command[k]))
            for o, topic in enumerate(residual_topics(len(bank.observers))):
                writer.write(topic, t, serializer.joint_state(
                    t, stories, velocity=closed_loop.residuals[k, o]))
            changed = k in changes
            if changed:
                current = changes[k]
            if current is not None and (changed or k % DIAGNOSIS_EVERY_SAMPLES == 0):
                writer.write(contract.DIAGNOSIS, t, serializer.diagnostics(
                    t, [(s.name, s.level, s.message, tuple(s.values)) for s in current]))
    return Path(path)
