"""Supervisor node: /uio/residuals -> /fdi/diagnosis (docs/interfaces.md). One core call
per sample: ``Supervisor.step``.

One delivery per sample: the one-node bank's /uio/residuals carries every observer's
residual and the y_k and u_k the bank computed them from, which are what the adaptive
thresholds need (``contract.residual_layout``). With ``supervisor.excitation_input:
topics`` it takes y_k and u_k from /building/measurement and /control/command instead
(three deliveries; for the residuals of a bag of an earlier version, which carry no
inputs). With ``supervisor.residual_input: split`` it takes the eight-node form's
/uio/residual_1..N and those two topics. Publishes at once on every change of decision, every
``contract.DIAGNOSIS_PERIOD_SAMPLES`` samples otherwise (10 Hz of sim time at 1 kHz), and,
from a wall-clock watchdog, STALE when data stops. Everything is CDR bytes made and read
by ``sil_common.cdr`` with the content of ``sil_common.contract`` (no rclpy conversion),
and the streams are paired by stamp (``sil_common.pairing``).

Reset (``Supervisor.reset``: the isolated fault, the open episode, the ended episodes'
latched WARN): the service ``/fdi/reset`` (std_srvs/srv/Trigger) at once, or the
parameter ``supervisor.reset_at_s`` (sim time, s; negative: none) before the first sample
stamped at or after it (``ros2 param set /supervisor supervisor.reset_at_s 0.0``: the
next sample).

MR dampers (``building.actuator: mr``): the damper-aware monitor (docs/mr_damper.md
"Monitoring"): the config of the ExtendedDesign (``uio_bank.extended``, calibration
``supervisor.calibration_files.robust_mr`` / ``paper_mr``), residuals of n_obs + m rows,
and e_u = the measured damper forces, the bank's known input (carried in /uio/residuals;
with ``excitation_input: topics`` read with y_k from the one /building/measurement
message, ``velocity`` and ``effort``: no /control/command subscription). The merged
residual input only (the eight-node form runs ideal actuators).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from fdi_supervisor.calibration import params_file_dirs
from fdi_supervisor.health import diagnosis_tasks
from fdi_supervisor.supervisor import Diagnosis, Supervisor, SupervisorConfig
from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.contract import (
    COMMAND,
    DIAGNOSIS,
    MEASUREMENT,
    NO_COMPLETE_SAMPLE,
    RESET,
    WAITING_FOR_DATA,
)
from sil_common.mr_damper import ACTUATORS
from sil_common.pairing import StampPairer
from sil_common.parameters import ParameterError, get_float, get_str
from sil_common.ros import (
    Throttle,
    create_sample_publisher,
    create_sample_subscription,
    node_parameters,
    run_node,
)
from sil_common.ros_diagnostics import node_updater
from uio_bank.bank import bank_from_parameters
from uio_bank.extended import extended_from_parameters

WATCHDOG_PERIOD_S = 0.1       # wall clock
RESIDUAL_INPUTS = ('merged', 'split')
EXCITATION_INPUTS = ('residuals', 'topics')
RESET_AT = 'supervisor.reset_at_s'


def to_bytes(diagnosis: Diagnosis) -> bytes:
    """The /fdi/diagnosis message of a decision (the contract's one builder)."""
    return cdr.encode_diagnostic_array(diagnosis.time_ns, contract.diagnosis_statuses(
        diagnosis.statuses, diagnosis.evaluation, diagnosis.threshold))


class SupervisorNode(Node):
    def __init__(self, **kwargs):
        super().__init__('supervisor', automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        params = node_parameters(self)
        bank = bank_from_parameters(params)
        # MR dampers: the supervisor of the extended design, e_u = the load cells
        self.mr = get_str(params, 'building.actuator', ACTUATORS) == 'mr'
        if self.mr:
            bank = extended_from_parameters(params, bank)
        # relative calibration file names: beside the --params-file first
        self.supervisor = Supervisor(SupervisorConfig.from_parameters(
            params, bank, params_file_dirs(sys.argv)))
        if self.supervisor.config.compiled_evaluation:
            self.get_logger().info('evaluation: compiled (numba, compiled_cores)')
        self.stale_timeout_s = get_float(params, 'supervisor.stale_timeout_s')
        self.n_observers, self.n_outputs = len(bank.usable), bank.n_outputs
        self.merged = get_str(params, 'supervisor.residual_input', RESIDUAL_INPUTS) == 'merged'
        if self.mr and not self.merged:
            raise ParameterError('supervisor.residual_input: split needs ideal actuators (the '
                                 'eight-node form); with MR dampers (building.actuator: mr) '
                                 'the one-node bank\'s merged /uio/residuals')
        if bank.kind == 'both' and not self.merged:
            raise ParameterError('supervisor.residual_input: split takes the eight-node form of '
                                 'one bank; uio.bank: both needs the one-node bank\'s merged '
                                 '/uio/residuals')
        residual_topics = ([contract.RESIDUALS] if self.merged
                           else contract.residual_topics(self.n_observers))
        # the excitation's inputs y_k and e_u (the commanded forces; MR: the load cells):
        # carried by the merged residuals, else their own topics (MR: e_u in the
        # measurement message itself)
        excitation_input = get_str(params, 'supervisor.excitation_input', EXCITATION_INPUTS)
        self.carried_inputs = self.merged and excitation_input == 'residuals'
        self.n_inputs = (bank.bank if self.mr else bank).n_inputs     # u_k: m values
        # where the merged message's residuals, y_k and u_k end (set once, read per sample)
        self.carried_ends = (self.n_observers * self.n_outputs,
                             (self.n_observers + 1) * self.n_outputs,
                             (self.n_observers + 1) * self.n_outputs + self.n_inputs)
        self.input_topics = ([] if self.carried_inputs else [MEASUREMENT] if self.mr
                             else [MEASUREMENT, COMMAND])
        self.topics = residual_topics + self.input_topics
        self.residual_topics = residual_topics
        # values unchecked: the supervisor answers a bad one with a STALE diagnosis
        self.pairer = StampPairer(self.topics,
                                  sample_time_ns=self.supervisor.config.sample_time_ns)
        self.publisher = create_sample_publisher(self, DiagnosticArray, DIAGNOSIS)
        for topic in self.topics:
            fields = (('velocity', 'effort') if self.mr and topic == MEASUREMENT
                      else ('effort',) if topic == COMMAND else ('velocity',))
            create_sample_subscription(
                self, JointState, topic,
                lambda data, t=topic, f=fields: self.on_message(t, f, data), raw=True)
        self.samples = 0
        self.undecodable = 0
        self.undecodable_warnings, self.skip_warnings = Throttle(1.0), Throttle(1.0)
        self.layout_warnings = Throttle(1.0)
        self.wrong_layout = 0
        self.last_sample_wall = None
        self.last_time_ns = 0
        self.create_timer(WATCHDOG_PERIOD_S, self.watchdog,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        # the operator's reset: a service at once, or a parameter at a sim time
        self.create_service(Trigger, RESET, self.on_reset)
        self.reset_at_ns: int | None = None
        self.add_on_set_parameters_callback(self.on_parameters)
        if not self.has_parameter(RESET_AT):
            self.declare_parameter(RESET_AT, -1.0, ParameterDescriptor(
                description='reset the latches before the first sample stamped at or after '
                            'this sim time (s); negative: none', dynamic_typing=True))
        else:       # given at start (parameter file or -p): checked like a later set
            result = self.on_parameters([self.get_parameter(RESET_AT)])
            if not result.successful:
                raise ParameterError(f'parameter {result.reason}')
        # /diagnostics: the decision per component (as on /fdi/diagnosis), J_i and Th_i,
        # and the node's own intake
        self.last_diagnosis: Diagnosis | None = None
        self.sample_time_ns = self.supervisor.config.sample_time_ns
        self.health = node_updater(
            self, *diagnosis_tasks(lambda: self.last_diagnosis, self.supervisor.config),
            health.input_task('inputs', lambda: self.samples, what='complete sample'),
            health.CounterTask('intake', lambda: {
                'incomplete samples dropped (messages)': self.pairer.counters.unpaired,
                'undecodable (messages)': self.undecodable,
                'invalid: NaN or wrong size (samples)': self.supervisor.intake.counts['invalid'],
                'out of order (samples)': self.supervisor.intake.counts['out_of_order'],
                'data gaps (gaps)': self.supervisor.intake.counts['gaps']}),
            health.LagTask('lag', self.lag_samples, self.sample_time_ns / 1e9))

    def on_message(self, topic: str, fields: str | tuple[str, ...], data: bytes) -> None:
        # bytes that do not decode give empty vectors: that sample is STALE like NaN;
        # without a readable stamp the message is dropped (the watchdog reports STALE)
        if isinstance(fields, str):       # one field named alone
            fields = (fields,)
        stamp, arrays, problem = cdr.joint_state_arrays(data, fields)
        values = arrays if len(arrays) > 1 else arrays[0]
        if problem is not None:
            self.undecodable += 1
            if self.undecodable_warnings.due():
                self.get_logger().warning(f'{topic}: {problem} ({self.undecodable} '
                                          'undecodable messages)')
            if stamp is None:
                return
        skipped, resets = self.pairer.counters.skipped, self.pairer.resets
        released = self.pairer.add(topic, stamp, values)
        if self.pairer.resets > resets:      # a new timeline: a fresh supervisor
            self.supervisor = Supervisor(self.supervisor.config)
            self.last_time_ns = 0
            self.get_logger().warning(f'{self.pairer.last_problem}; supervisor reset')
        for time_ns, parts in released:
            if self.reset_at_ns is not None and time_ns >= self.reset_at_ns:
                self.reset_at_ns = None
                self.get_logger().info(f'{self.reset()} ({RESET_AT})')
            if self.carried_inputs:
                residuals, measurement, command = self.carried_sample(parts[contract.RESIDUALS])
            else:
                residuals = self.residual_array([parts[t] for t in self.residual_topics])
                # MR: (velocities, load cells) of the one measurement message
                measurement, command = (parts[MEASUREMENT] if self.mr
                                        else (parts[MEASUREMENT], parts[COMMAND]))
            diagnosis = self.last_diagnosis = self.supervisor.step(
                time_ns, residuals, measurement, command)
            if contract.diagnosis_due(self.samples, diagnosis.changed):
                self.publisher.publish(to_bytes(diagnosis))
            self.samples += 1
            self.last_sample_wall = time.monotonic()
            self.last_time_ns = max(self.last_time_ns, time_ns)
        # throttled here, before the logger: rclpy's throttle costs ~180 us per dropped call
        if self.pairer.counters.skipped > skipped and self.skip_warnings.due():
            counters = self.pairer.counters
            self.get_logger().warning(
                f'{self.pairer.last_problem}; skipped so far: {counters.unpaired} unpaired, '
                f'{counters.out_of_order} out of order')

    def reset(self) -> str:
        """Clear the supervisor's latches; what was cleared, in words."""
        isolator = self.supervisor.isolator
        cleared = [f'isolated {isolator.latched_fault}'] if isolator.latched_fault else []
        if isolator.ended_episodes:
            cleared.append(f'{len(isolator.ended_episodes)} ended episode(s) of '
                           f'{", ".join(sorted({e.fault for e in isolator.ended_episodes}))}')
        if isolator.episode_open:
            cleared.append('the open episode')
        self.supervisor.reset()
        return 'reset: ' + ('; '.join(cleared) if cleared else 'nothing was latched')

    def on_reset(self, request, response):
        response.message = self.reset()
        response.success = True
        self.get_logger().info(f'{response.message} ({RESET})')
        return response

    def on_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name != RESET_AT:
                continue
            value = parameter.value
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not np.isfinite(value):
                return SetParametersResult(successful=False, reason=f'{RESET_AT}: expected a '
                                           f'time in s (negative: none), got {value!r}')
            self.reset_at_ns = None if value < 0 else round(value * 1e9)
        return SetParametersResult(successful=True)

    def residual_array(self, parts: list[np.ndarray]) -> np.ndarray:
        """(n_obs, p) residuals of one sample; of another size: NaN, so the core says STALE."""
        if self.merged:
            flat = parts[0]
            if flat.size == self.n_observers * self.n_outputs:
                return flat.reshape(self.n_observers, self.n_outputs)
        elif len({r.shape for r in parts}) == 1:
            return np.stack(parts)
        return np.full((self.n_observers, 0), np.nan)

    def carried_sample(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(residuals (n_obs, p), y_k, u_k) of one merged message with its inputs; of
        another size (e.g. a bag of an earlier version, without inputs): NaN, so the core
        says STALE, and a throttled warning that says what to set."""
        residuals_end, measurement_end, size = self.carried_ends
        if flat.size == size:
            return (flat[:residuals_end].reshape(self.n_observers, self.n_outputs),
                    flat[residuals_end:measurement_end], flat[measurement_end:])
        self.wrong_layout += 1
        if self.layout_warnings.due():
            hint = ('; residuals without their inputs (a bag of an earlier version?) need '
                    'supervisor.excitation_input: topics') if flat.size == residuals_end else ''
            self.get_logger().warning(
                f'{contract.RESIDUALS}: {flat.size} values, expected {size} '
                f'({self.n_observers} x {self.n_outputs} residuals, {self.n_outputs} + '
                f'{self.n_inputs} inputs){hint} ({self.wrong_layout} samples STALE)')
        nan = np.full(0, np.nan)
        return np.full((self.n_observers, 0), np.nan), nan, nan

    def watchdog(self) -> None:
        now = time.monotonic()
        if self.last_sample_wall is None:
            reason = WAITING_FOR_DATA
        elif now - self.last_sample_wall > self.stale_timeout_s:
            reason = f'{NO_COMPLETE_SAMPLE} for {now - self.last_sample_wall:.1f} s'
        else:
            return
        missing = self.pairer.pending_streams()
        if missing:
            reason += f' (missing: {", ".join(missing)})'
        self.last_diagnosis = self.supervisor.stale(self.last_time_ns, reason)
        self.publisher.publish(to_bytes(self.last_diagnosis))

    def lag_samples(self) -> int | None:
        """Samples between the newest incomplete sample and the last decided one."""
        if self.last_sample_wall is None:
            return None
        newest = self.pairer.newest_pending_ns()
        return 0 if newest is None else max(0, newest - self.last_time_ns) // self.sample_time_ns


# off the command path: its one stream (three with excitation_input: topics) of a few
# samples is taken per wake-up (at most one per 5 ms: sil_common.ros.SampleLoop), at up
# to 5 ms of diagnosis latency
BATCH_PERIOD_S = 0.005


def main(args=None):
    return run_node(SupervisorNode, args, batch_period_s=BATCH_PERIOD_S)


if __name__ == '__main__':
    raise SystemExit(main())
