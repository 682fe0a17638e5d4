"""UIO bank node: every observer of the bank in one process, one vectorised step per sample.

Subscribes /building/measurement (y_k) and /control/command (u_k), pairs them by stamp
(sil_common.pairing) and publishes one /uio/residuals per sample: JointState, ``name``
observer_<i>/story_<j> then measurement/story_<j> and known_input/damper_<i>,
``velocity`` = every observer's r_k (m/s), then the y_k and u_k it was computed from
(``contract.residuals_encoder``: the supervisor takes nothing else per sample), stamp t_k. The
single-observer node (observer.py) publishes its /uio/residual_<i> instead (``name``
story_1..n). The bank design comes from the ``uio.*`` parameters (``uio.bank: both``:
the robust bank's observers 1..n_obs then the paper bank's, 2 n_obs rows, the one-node
bank only: uio_bank.bank.CombinedBank). All streams are CDR
bytes (``sil_common.cdr``): no rclpy message conversion per sample.

MR dampers (``building.actuator: mr``): the damper-aware monitor of the offline chain
(``uio_bank.extended``, docs/mr_damper.md "Monitoring"): the bank runs on the measured
forces (the measurement's ``effort``, read in the same decoding as its ``velocity``) and
one Bouc-Wen damper-model residual per damper is fed the command's ``position``
(voltages); /uio/residuals then has n_obs + m observers, the damper rows
observer_<n_obs+i> with their value (N) in column story_1 and zeros after it. The
one-node bank only: the eight-node form is refused with a one-line error.

Lost samples (a gap in the paired stamps, e.g. under overload) are bridged: the observers
run over them on the straight line between the samples around the gap
(uio_bank.runtime.ResidualBank.bridge); no residual is published for them, so the bag and
the supervisor see the gap. A new timeline (sil_common.stamps) resets the observers.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.mr_damper import ACTUATORS
from sil_common.pairing import StampPairer
from sil_common.parameters import ParameterError, compiled_cores, get_str
from sil_common.ros import (
    HeldPublisher,
    Throttle,
    create_sample_publisher,
    create_sample_subscription,
    node_parameters,
    run_node,
)
from sil_common.ros_diagnostics import node_updater
from uio_bank.bank import bank_from_parameters
from uio_bank.extended import ExtendedResiduals, extended_from_parameters
from uio_bank.runtime import residual_bank

# node-only parameter (run_sil sets it): subscribers to wait for before the first residual
HOLD_PARAMETER = 'hold_until_subscribers'
HOLD_POLL_S = 0.05          # how often a hold checks its readers while nothing is published


class UioBankNode(Node):

    def __init__(self, node_name: str = 'uio_bank', observers: tuple[int, ...] | None = None,
                 **kwargs):
        super().__init__(node_name, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        params = node_parameters(self)
        compiled = compiled_cores(params)
        self.design = bank_from_parameters(params)
        model = self.design.model
        self.mr = get_str(params, 'building.actuator', ACTUATORS) == 'mr'
        p, m = model.n_outputs, model.n_inputs
        if self.mr:
            if observers is not None or self.selected_observers(params) is not None:
                raise ParameterError('the eight-node form (uio_observer) runs ideal actuators '
                                     'only: with MR dampers (building.actuator: mr) run the '
                                     'one-node bank (uio_bank)')
            self.extended = extended_from_parameters(params, self.design)
            self.bank = ExtendedResiduals(self.extended, compiled=compiled)
            n_residuals = self.extended.n_observers
        else:
            self.bank = residual_bank(self.design, observers if observers is not None
                                      else self.selected_observers(params),
                                      compiled=compiled)
            n_residuals = len(self.bank.observers)
        self.merged = observers is None and self.selected_observers(params) is None
        if self.merged:
            # the one-node bank: every residual of a sample in one message, with the
            # inputs they come from (the supervisor's excitation: no delivery of its own)
            self.residual_bytes = contract.residuals_encoder(n_residuals, p, m)
            self.publishers_ = [create_sample_publisher(self, JointState, contract.RESIDUALS)]
        else:
            self.residual_bytes = cdr.JointStateEncoder(contract.story_names(p), n_velocity=p)
            self.publishers_ = [create_sample_publisher(self, JointState,
                                                        contract.residual_topic(i))
                                for i in self.bank.observers]
        # the first residuals wait until the expected readers are matched (run_sil passes
        # hold_until_subscribers: the supervisor and the recorder): a writer
        # that published before matching lost them to the bag (sil_common.ros.HeldPublisher)
        expected = int(params.get(HOLD_PARAMETER, 0))
        if expected < 0:
            raise ParameterError(f'{HOLD_PARAMETER} must be >= 0, got {expected}')
        if expected:
            self.publishers_ = [HeldPublisher(publisher, expected, on_release=self.on_release)
                                for publisher in self.publishers_]
            self.hold_timer = self.create_timer(HOLD_POLL_S, self.poll_held)
        # MR: the measurement is [y_k, f_k] (p + m), the command the voltages v_k (m)
        self.pairer = StampPairer({contract.MEASUREMENT: p + m if self.mr else p,
                                   contract.COMMAND: m},
                                  sample_time_ns=contract.sample_time_ns(model.sample_time))
        self.rejected = 0
        self.skip_warnings = Throttle(1.0)
        self.last_step: tuple[int, tuple] | None = None   # (t_k ns, step arguments of k)
        self.bridged = {'gaps': 0, 'samples': 0}
        self.bridge_warnings = Throttle(1.0)
        if self.mr:
            create_sample_subscription(self, JointState, contract.MEASUREMENT,
                                       self.on_mr_measurement, raw=True)
            create_sample_subscription(self, JointState, contract.COMMAND,
                                       lambda data: self.on_bytes(data, 'position', False),
                                       raw=True)
        else:
            create_sample_subscription(self, JointState, contract.MEASUREMENT,
                                       lambda data: self.on_bytes(data, 'velocity', True),
                                       raw=True)
            create_sample_subscription(self, JointState, contract.COMMAND,
                                       lambda data: self.on_bytes(data, 'effort', False),
                                       raw=True)
        counters = self.pairer.counters
        self.sample_time_ns = contract.sample_time_ns(model.sample_time)
        self.health = node_updater(
            self, health.input_task('inputs', lambda: counters.released, what='paired sample'),
            health.CounterTask('pairing', lambda: {
                'unpaired (half-samples)': counters.unpaired,
                'out of order (messages)': counters.out_of_order,
                'invalid: NaN or wrong size (messages)': counters.invalid,
                'lost, bridged (samples)': self.bridged['samples']}),
            health.LagTask('lag', self.pairing_lag_samples, model.sample_time))
        blind = [o.number for o in self.design.observers if not self.design.usable[o.number - 1]]
        observed = (f'{self.extended.kind}: bank on the load cells, observers 1..'
                    f'{self.design.n_observers}, damper models {self.design.n_observers + 1}..'
                    f'{n_residuals}' if self.mr
                    else f'{self.design.kind} bank, observers {list(self.bank.observers)}')
        self.get_logger().info(observed + (f'; blind (residual identically zero): {blind}'
                                           if blind else '')
                               + ('; step compiled (numba, compiled_cores)'
                                  if compiled else ''))

    def selected_observers(self, params) -> tuple[int, ...] | None:
        return None

    def pairing_lag_samples(self) -> int | None:
        """Samples between the newest half-sample received and the last pair released."""
        released = self.pairer.last_released_ns
        if released is None:
            return None
        newest = self.pairer.newest_pending_ns()
        return 0 if newest is None else max(0, newest - released) // self.sample_time_ns

    def on_bytes(self, data: bytes, field: str, is_measurement: bool) -> None:
        stamp, values, problem = cdr.joint_state_values(data, field)
        if stamp is None:      # not even a stamp to pair by: counted as invalid
            self.pairer.reject('invalid', problem)
            self.warn_skipped()
            return
        # undecodable values arrive empty: the pairer counts them invalid like NaN
        self.on_values(stamp, values, is_measurement)

    def on_mr_measurement(self, data: bytes) -> None:
        """The MR measurement: velocities and load cells from one decoding, paired as one
        vector [y_k, f_k]; a message without its p + m values is counted invalid."""
        stamp, (velocity, force), problem = cdr.joint_state_arrays(data, ('velocity', 'effort'))
        if stamp is None:
            self.pairer.reject('invalid', problem)
            self.warn_skipped()
            return
        model = self.design.model
        if velocity.size == model.n_outputs and force.size == model.n_inputs:
            values = np.concatenate([velocity, force])
        else:      # e.g. no load cells (an ideal-actuator simulator): the wrong size
            values = velocity[:0]
        self.on_values(stamp, values, True)

    def on_sample(self, msg: JointState, values, is_measurement: bool) -> None:
        """Typed entry point (benchmarks/bench_uio.py hands messages over directly)."""
        self.on_values(contract.stamp_to_ns(msg.header.stamp), values, is_measurement)

    def on_values(self, stamp: int, values, is_measurement: bool) -> None:
        before, resets = self.pairer.counters.skipped, self.pairer.resets
        stream = contract.MEASUREMENT if is_measurement else contract.COMMAND
        released = self.pairer.add(stream, stamp, values)
        if self.pairer.resets > resets:      # a new timeline: the observers start afresh
            self.bank.reset()
            self.last_step = None
            self.get_logger().warning(f'{self.pairer.last_problem}; observers reset')
        for time_ns, parts in released:
            if self.mr:
                measured, p = parts[contract.MEASUREMENT], self.design.n_outputs
                arguments = (measured[:p], measured[p:], parts[contract.COMMAND])
            else:
                arguments = (parts[contract.MEASUREMENT], parts[contract.COMMAND])
            if self.last_step is not None and time_ns - self.last_step[0] > self.sample_time_ns:
                self.bridge(time_ns, arguments)
            self.last_step = (time_ns, arguments)
            if not self.merged:      # the eight-node form: a message per observer
                for publisher, residual in zip(self.publishers_, self.bank.step(*arguments),
                                               strict=True):
                    publisher.publish(self.residual_bytes.encode(time_ns,
                                                                 velocity=residual.tolist()))
                continue
            # one row, not split and joined again; MR: the rows of the extended bank
            row = (np.concatenate(self.bank.step(*arguments)) if self.mr
                   else self.bank.step_flat(*arguments))
            # then y_k and the known input u_k (MR: the load cells) it was computed from
            self.publishers_[0].publish(self.residual_bytes.encode(time_ns, velocity=[
                *row.tolist(), *arguments[0].tolist(), *arguments[1].tolist()]))
        if self.pairer.counters.skipped > before:
            self.warn_skipped()

    def bridge(self, time_ns: int, arguments: tuple) -> None:
        """Run the observers over the samples lost before ``time_ns`` (ResidualBank.bridge)."""
        last_ns, before = self.last_step
        missing = (time_ns - last_ns) // self.sample_time_ns - 1     # stamps are k Ts
        self.bank.bridge(before, arguments, missing)
        self.bridged['gaps'] += 1
        self.bridged['samples'] += missing
        if self.bridge_warnings.due():      # throttled, with the totals
            self.get_logger().warning(
                f'{missing} samples lost before {time_ns / 1e9:.3f} s, bridged; so far '
                f'{self.bridged["samples"]} samples in {self.bridged["gaps"]} gaps')

    def poll_held(self) -> None:
        """The hold ends when the readers match even if no sample comes meanwhile."""
        if self.hold_timer.is_canceled():       # released already: plain publishers
            return
        if all([publisher.poll() for publisher in self.publishers_]):
            self.hold_timer.cancel()
            # released: the plain publishers again, no wrapper call per sample at 1 kHz
            self.publishers_ = [publisher.publisher for publisher in self.publishers_]

    def on_release(self, why: str, held: int) -> None:
        if why != 'subscribers':      # a reader the run expected is missing or late
            self.get_logger().warning(f'published the first {held} residual samples with '
                                      f'fewer subscribers matched than expected ({why})')

    def warn_skipped(self) -> None:
        # throttled: a persistent loss shows as a warning every second with the totals
        if not self.skip_warnings.due():
            return
        counters = self.pairer.counters
        self.get_logger().warning(
            f'{self.pairer.last_problem}; skipped so far: {counters.unpaired} unpaired, '
            f'{counters.out_of_order} out of order, {counters.invalid} invalid '
            f'({counters.released} paired)')


# Off the command path (the controller answers the measurement; the bank's residuals go to
# the supervisor and the bag): at most one wait per 2 ms (sil_common.ros.SampleLoop), the
# ~4 messages arrived meanwhile taken in one go, instead of a wake-up per message: -30 % of
# the bank's CPU per sample, at most 2 ms more diagnosis latency (docs/performance.md).
BATCH_PERIOD_S = 0.002


def main(args=None):
    return run_node(UioBankNode, args, batch_period_s=BATCH_PERIOD_S)
