"""Supervisor node: /uio/residual_1..8 + /building/measurement + /control/command ->
/fdi/diagnosis (interfaces.md). One core call per sample: ``Supervisor.step``.

Publishes at once on every change of decision, every 100 samples otherwise (10 Hz of
sim time at 1 kHz), and, from a wall-clock watchdog, STALE when data stops. The ten
per-sample streams are subscribed raw and decoded by ``sil_common.cdr`` (no rclpy message
conversion); the low-rate /fdi/diagnosis stays a typed DiagnosticArray.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fdi_supervisor.health import diagnosis_tasks
from fdi_supervisor.supervisor import Diagnosis, Supervisor, SupervisorConfig
from fdi_supervisor.synchroniser import Synchroniser
from sil_common import cdr
from sil_common import diagnostics as health
from sil_common.contract import (
    COMMAND,
    DIAGNOSIS,
    MEASUREMENT,
    NO_COMPLETE_SAMPLE,
    WAITING_FOR_DATA,
    ns_to_stamp,
    residual_topic,
)
from sil_common.parameters import get_float
from sil_common.ros import SAMPLE_QOS, node_parameters, run_node
from sil_common.ros_diagnostics import node_updater
from uio_bank.bank import bank_from_parameters

PERIODIC_SAMPLES = 100        # publish at least every 100 samples (10 Hz of sim time)
WATCHDOG_PERIOD_S = 0.1       # wall clock


def to_message(diagnosis: Diagnosis) -> DiagnosticArray:
    message = DiagnosticArray()
    message.header.stamp = ns_to_stamp(diagnosis.time_ns)
    for status in diagnosis.statuses:
        values = diagnosis.summary_values() if status.name == 'fdi' else status.values
        message.status.append(DiagnosticStatus(
            level=bytes([status.level]), name=status.name, message=status.message,
            hardware_id=status.name, values=[KeyValue(key=k, value=v) for k, v in values]))
    return message


class SupervisorNode(Node):
    def __init__(self, **kwargs):
        super().__init__('supervisor', automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        params = node_parameters(self)
        bank = bank_from_parameters(params)
        self.supervisor = Supervisor(SupervisorConfig.from_parameters(
            params, bank, bank.kind, bank.n_outputs))
        self.stale_timeout_s = get_float(params, 'supervisor.stale_timeout_s')
        n = len(bank.usable)
        self.topics = [residual_topic(i) for i in range(1, n + 1)] + [MEASUREMENT, COMMAND]
        self.sync = Synchroniser(self.topics)
        self.publisher = self.create_publisher(DiagnosticArray, DIAGNOSIS, SAMPLE_QOS)
        for topic in self.topics:
            field = 'effort' if topic == COMMAND else 'velocity'
            self.create_subscription(JointState, topic,
                                     lambda data, t=topic, f=field: self.on_message(t, f, data),
                                     SAMPLE_QOS, raw=True)
        self.samples = 0
        self.undecodable = 0
        self.last_sample_wall = None
        self.last_time_ns = 0
        self.create_timer(WATCHDOG_PERIOD_S, self.watchdog,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        # /diagnostics: the decision per component (as on /fdi/diagnosis), J_i and Th_i,
        # and the node's own intake
        self.last_diagnosis: Diagnosis | None = None
        self.sample_time_ns = self.supervisor.config.sample_time_ns
        self.health = node_updater(
            self, *diagnosis_tasks(lambda: self.last_diagnosis, self.supervisor.config),
            health.input_task('inputs', lambda: self.samples, what='complete sample'),
            health.CounterTask('intake', lambda: {
                'incomplete samples dropped (samples)': self.sync.dropped,
                'undecodable (messages)': self.undecodable,
                'invalid: NaN or wrong size (samples)': self.supervisor.intake.counts['invalid'],
                'out of order (samples)': self.supervisor.intake.counts['out_of_order'],
                'data gaps (gaps)': self.supervisor.intake.counts['gaps']}),
            health.LagTask('lag', self.lag_samples, self.sample_time_ns / 1e9))

    def on_message(self, topic: str, field: str, data: bytes) -> None:
        # bytes that do not decode give an empty vector: that sample is STALE like NaN;
        # without a readable stamp the message is dropped (the watchdog reports STALE)
        stamp, values, problem = cdr.joint_state_values(data, field)
        if problem is not None:
            self.undecodable += 1
            self.get_logger().warning(f'{topic}: {problem} ({self.undecodable} undecodable '
                                      f'messages)', throttle_duration_sec=1.0)
            if stamp is None:
                return
        for time_ns, parts in self.sync.add(topic, stamp, values):
            residuals = [parts[t] for t in self.topics[:-2]]
            if len({r.shape for r in residuals}) != 1:
                residuals = np.full((len(residuals), 0), np.nan)   # sizes differ: STALE
            diagnosis = self.last_diagnosis = self.supervisor.step(
                time_ns, residuals, parts[MEASUREMENT], parts[COMMAND])
            self.samples += 1
            self.last_sample_wall = time.monotonic()
            self.last_time_ns = max(self.last_time_ns, time_ns)
            if diagnosis.changed or self.samples % PERIODIC_SAMPLES == 0:
                self.publisher.publish(to_message(diagnosis))

    def watchdog(self) -> None:
        now = time.monotonic()
        if self.last_sample_wall is None:
            reason = WAITING_FOR_DATA
        elif now - self.last_sample_wall > self.stale_timeout_s:
            reason = f'{NO_COMPLETE_SAMPLE} for {now - self.last_sample_wall:.1f} s'
        else:
            return
        missing = self.sync.pending_streams()
        if missing:
            reason += f' (missing: {", ".join(missing)})'
        self.last_diagnosis = self.supervisor.stale(self.last_time_ns, reason)
        self.publisher.publish(to_message(self.last_diagnosis))

    def lag_samples(self) -> int | None:
        """Samples between the newest incomplete sample and the last decided one."""
        if self.last_sample_wall is None:
            return None
        newest = self.sync.newest_pending_ns()
        return 0 if newest is None else max(0, newest - self.last_time_ns) // self.sample_time_ns


def main(args=None):
    return run_node(SupervisorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
