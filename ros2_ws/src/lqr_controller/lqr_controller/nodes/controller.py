"""Controller node: one damper command per measurement, stamped like the measurement.

Subscribes /building/measurement, publishes /control/command; the law is the
``controller.kind`` of the parameter file (lqr_controller.command_law, the offline closed
loop's): ``lqr`` forces in ``effort`` (N); with MR dampers (``clipped_optimal``,
``passive_off``, ``passive_on``) voltages in ``position`` (V) and the desired force in
``effort`` (N), the clipped-optimal law fed the load-cell forces of the measurement's
``effort``. Both streams are CDR bytes (``sil_common.cdr``): no rclpy message conversion on
the 1 kHz path. Stamps pass a ``sil_common.stamps.StampGuard``: one stamped far ahead is
refused (warned once), a time reset (a new run) restarts the estimator with a warning.
"""

from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import JointState

from lqr_controller.command_law import CommandLaw
from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.arrays import all_finite
from sil_common.model import load_model
from sil_common.parameters import compiled_cores, get_float
from sil_common.ros import (
    Throttle,
    create_sample_publisher,
    create_sample_subscription,
    node_parameters,
    run_node,
)
from sil_common.ros_diagnostics import node_updater
from sil_common.stamps import ACCEPT, RESET, StampGuard

NOT_FINITE = 'is not finite'


class ControllerNode(Node):

    def __init__(self, **kwargs):
        super().__init__('controller', automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        params = node_parameters(self)
        _, model = load_model(params)
        self.law = CommandLaw.from_parameters(params, model)
        if compiled_cores(params) and self.law.lqr is not None:
            self.get_logger().info('estimator: compiled (numba, compiled_cores)')
        self.model = model
        self.command_bytes = contract.command_encoder(model.n_inputs, self.law.voltages)
        # the load cells (MR dampers) come in the measurement's effort
        self.fields = ('velocity', 'effort') if self.law.voltages else ('velocity',)
        if self.law.voltages:
            contract.check_load_cells(model.n_outputs, model.n_inputs)
        self.stamps = StampGuard(contract.sample_time_ns(get_float(params, 'sample_time_s')))
        self.rejected = 0
        self.rejection_warnings = Throttle(1.0)
        self.publisher = create_sample_publisher(self, JointState, contract.COMMAND)
        create_sample_subscription(self, JointState, contract.MEASUREMENT, self.on_measurement,
                                   raw=True)
        self.received = self.nan_dropped = 0
        self.health = node_updater(
            self, health.input_task('measurement input', lambda: self.received,
                                    what='measurement'),
            health.CounterTask('rejected measurements', lambda: {
                'NaN dropped (messages)': self.nan_dropped,
                'rejected in all (messages)': self.rejected}))

    def on_measurement(self, data: bytes) -> None:
        self.received += 1
        stamp, arrays, problem = cdr.joint_state_arrays(data, self.fields)
        measurement, *rest = arrays
        load_cells = rest[0] if rest else measurement[:0]     # none with ideal actuators
        verdict = None
        if problem is not None:
            problem = f'does not decode ({problem})'
        else:
            verdict = self.stamps.admit(stamp)
            if self.stamps.warrants_warning(verdict):
                self.get_logger().warning(f'measurement: {self.stamps.last_problem}')
            if verdict == RESET:
                self.law.reset()            # the estimate belongs to the old timeline
            elif verdict != ACCEPT:
                problem = f'refused ({self.stamps.last_problem})'
        if problem is None and measurement.shape != (self.model.n_outputs,):
            problem = f'has {measurement.size} velocities'
        elif problem is None and self.law.voltages and load_cells.shape != (self.model.n_inputs,):
            problem = f'has {load_cells.size} load-cell forces (effort), need {self.model.n_inputs}'
        elif problem is None and not (all_finite(measurement) and all_finite(load_cells)):
            problem = NOT_FINITE
        if problem is not None:
            # no command for a bad sample: the estimator is not corrupted, the plant holds
            self.rejected += 1
            self.nan_dropped += problem == NOT_FINITE
            if self.rejection_warnings.due():
                self.get_logger().warning(f'measurement stamped {stamp} ns {problem}: no '
                                          f'command ({self.rejected} rejected)')
            return
        command = self.law.step(measurement, load_cells)
        self.publisher.publish(self.command_bytes.encode(
            stamp, position=() if command.voltage_V is None else command.voltage_V.tolist(),
            effort=command.force_N.tolist()))


def main(args=None):
    return run_node(ControllerNode, args)
