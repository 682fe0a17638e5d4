"""UIO bank node: every observer of the bank in one process, one vectorised step per sample.

Subscribes /building/measurement (y_k) and /control/command (u_k), pairs them by stamp
(sil_common.pairing) and publishes one /uio/residuals per sample: JointState, ``name``
observer_<i>/story_<j>, ``velocity`` = every observer's r_k (m/s), stamp t_k. The
single-observer node (observer.py) publishes its /uio/residual_<i> instead (``name``
story_1..n). The bank design comes from the ``uio.*`` parameters. All streams are CDR
bytes (``sil_common.cdr``): no rclpy message conversion per sample.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.pairing import StampPairer
from sil_common.ros import SAMPLE_QOS, node_parameters, run_node
from sil_common.ros_diagnostics import node_updater
from uio_bank.bank import bank_from_parameters
from uio_bank.runtime import ResidualBank


class UioBankNode(Node):

    def __init__(self, node_name: str = 'uio_bank', observers: tuple[int, ...] | None = None):
        super().__init__(node_name, automatically_declare_parameters_from_overrides=True)
        params = node_parameters(self)
        self.design = bank_from_parameters(params)
        model = self.design.model
        self.bank = ResidualBank(self.design, observers if observers is not None
                                 else self.selected_observers(params))
        p = model.n_outputs
        if observers is None and self.selected_observers(params) is None:
            # the one-node bank: every residual of a sample in one message
            names = contract.residual_names(len(self.bank.observers), p)
            self.publishers_ = [self.create_publisher(JointState, contract.RESIDUALS,
                                                      SAMPLE_QOS)]
        else:
            names = contract.story_names(p)
            self.publishers_ = [self.create_publisher(JointState, contract.residual_topic(i),
                                                      SAMPLE_QOS) for i in self.bank.observers]
        self.residual_bytes = cdr.JointStateEncoder(names, n_velocity=len(names))
        self.pairer = StampPairer({contract.MEASUREMENT: model.n_outputs,
                                   contract.COMMAND: model.n_inputs},
                                  sample_time_ns=contract.sample_time_ns(model.sample_time))
        self.rejected = 0
        self.create_subscription(JointState, contract.MEASUREMENT,
                                 lambda data: self.on_bytes(data, 'velocity', True), SAMPLE_QOS,
                                 raw=True)
        self.create_subscription(JointState, contract.COMMAND,
                                 lambda data: self.on_bytes(data, 'effort', False), SAMPLE_QOS,
                                 raw=True)
        counters = self.pairer.counters
        self.sample_time_ns = contract.sample_time_ns(model.sample_time)
        self.health = node_updater(
            self, health.input_task('inputs', lambda: counters.released, what='paired sample'),
            health.CounterTask('pairing', lambda: {
                'unpaired (half-samples)': counters.unpaired,
                'out of order (messages)': counters.out_of_order,
                'invalid: NaN or wrong size (messages)': counters.invalid}),
            health.LagTask('lag', self.pairing_lag_samples, model.sample_time))
        blind = [o.number for o in self.design.observers if not self.design.usable[o.number - 1]]
        self.get_logger().info(f'{self.design.kind} bank, observers {list(self.bank.observers)}'
                               + (f'; blind (residual identically zero): {blind}' if blind else ''))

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

    def on_sample(self, msg: JointState, values, is_measurement: bool) -> None:
        """Typed entry point (benchmarks/bench_uio.py hands messages over directly)."""
        self.on_values(contract.stamp_to_ns(msg.header.stamp), values, is_measurement)

    def on_values(self, stamp: int, values, is_measurement: bool) -> None:
        before, resets = self.pairer.counters.skipped, self.pairer.resets
        stream = contract.MEASUREMENT if is_measurement else contract.COMMAND
        released = self.pairer.add(stream, stamp, values)
        if self.pairer.resets > resets:      # a new timeline: the observers start afresh
            self.bank.reset()
            self.get_logger().warning(f'{self.pairer.last_problem}; observers reset')
        for time_ns, parts in released:
            residuals = self.bank.step(parts[contract.MEASUREMENT], parts[contract.COMMAND])
            if len(self.publishers_) == 1:
                self.publishers_[0].publish(self.residual_bytes.encode(
                    time_ns, velocity=np.concatenate(residuals).tolist()))
            else:
                for publisher, residual in zip(self.publishers_, residuals, strict=True):
                    publisher.publish(self.residual_bytes.encode(time_ns,
                                                                 velocity=residual.tolist()))
        if self.pairer.counters.skipped > before:
            self.warn_skipped()

    def warn_skipped(self) -> None:
        # throttled: a persistent loss shows as a warning every second with the totals
        counters = self.pairer.counters
        self.get_logger().warning(
            f'{self.pairer.last_problem}; skipped so far: {counters.unpaired} unpaired, '
            f'{counters.out_of_order} out of order, {counters.invalid} invalid '
            f'({counters.released} paired)', throttle_duration_sec=1.0)


def main(args=None):
    return run_node(UioBankNode, args)
