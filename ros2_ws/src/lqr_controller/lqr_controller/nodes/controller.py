"""Controller node: one damper command per measurement, stamped like the measurement.

Subscribes /building/measurement, publishes /control/command; the LQR gain, the Kalman
estimator and the force limit come from the ``controller.*`` parameters. Both streams are
CDR bytes (``sil_common.cdr``): no rclpy message conversion on the 1 kHz path. Stamps pass
a ``sil_common.stamps.StampGuard``: one stamped far ahead is refused (warned once), a time
reset (a new run) restarts the estimator with a warning.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from lqr_controller.lqr import LqrController
from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.model import load_model
from sil_common.parameters import get_float
from sil_common.ros import SAMPLE_QOS, node_parameters, run_node
from sil_common.ros_diagnostics import node_updater
from sil_common.stamps import ACCEPT, RESET, StampGuard

NOT_FINITE = 'is not finite'


class ControllerNode(Node):

    def __init__(self):
        super().__init__('controller', automatically_declare_parameters_from_overrides=True)
        params = node_parameters(self)
        _, model = load_model(params)
        self.controller = LqrController.from_parameters(params, model)
        self.command_bytes = cdr.JointStateEncoder(contract.damper_names(model.n_inputs),
                                                   n_effort=model.n_inputs)
        self.stamps = StampGuard(contract.sample_time_ns(get_float(params, 'sample_time_s')))
        self.rejected = 0
        self.publisher = self.create_publisher(JointState, contract.COMMAND, SAMPLE_QOS)
        self.create_subscription(JointState, contract.MEASUREMENT, self.on_measurement,
                                 SAMPLE_QOS, raw=True)
        self.received = self.nan_dropped = 0
        self.health = node_updater(
            self, health.input_task('measurement input', lambda: self.received,
                                    what='measurement'),
            health.CounterTask('rejected measurements', lambda: {
                'NaN dropped (messages)': self.nan_dropped,
                'rejected in all (messages)': self.rejected}))

    def on_measurement(self, data: bytes) -> None:
        self.received += 1
        stamp, measurement, problem = cdr.joint_state_values(data, 'velocity')
        verdict = None
        if problem is not None:
            problem = f'does not decode ({problem})'
        else:
            verdict = self.stamps.admit(stamp)
            if self.stamps.warrants_warning(verdict):
                self.get_logger().warning(f'measurement: {self.stamps.last_problem}')
            if verdict == RESET:
                self.controller.reset()     # the estimate belongs to the old timeline
            elif verdict != ACCEPT:
                problem = f'refused ({self.stamps.last_problem})'
        if problem is None and measurement.shape != (self.controller.model.n_outputs,):
            problem = f'has {measurement.size} velocities'
        elif problem is None and not np.all(np.isfinite(measurement)):
            problem = NOT_FINITE
        if problem is not None:
            # no command for a bad sample: the estimator is not corrupted, the plant holds
            self.rejected += 1
            self.nan_dropped += problem == NOT_FINITE
            self.get_logger().warning(f'measurement stamped {stamp} ns {problem}: no command '
                                      f'({self.rejected} rejected)', throttle_duration_sec=1.0)
            return
        command = self.controller.step(measurement)
        self.publisher.publish(self.command_bytes.encode(stamp, effort=command.tolist()))


def main(args=None):
    return run_node(ControllerNode, args)
