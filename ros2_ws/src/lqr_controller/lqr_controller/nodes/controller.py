"""Controller node: one damper command per measurement, stamped like the measurement.

Subscribes /building/measurement, publishes /control/command; the LQR gain, the Kalman
estimator and the force limit come from the ``controller.*`` parameters.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from building_sim import messages
from building_sim.model import load_model
from building_sim.nodes.support import SAMPLE_QOS, node_parameters, run_node
from lqr_controller.lqr import LqrController


class ControllerNode(Node):

    def __init__(self):
        super().__init__('controller', automatically_declare_parameters_from_overrides=True)
        params = node_parameters(self)
        _, model = load_model(params)
        self.controller = LqrController.from_parameters(params, model)
        self.dampers = messages.damper_names(model.n_inputs)
        self.last_stamp_ns = -1
        self.rejected = 0
        self.publisher = self.create_publisher(JointState, messages.COMMAND, SAMPLE_QOS)
        self.create_subscription(JointState, messages.MEASUREMENT, self.on_measurement,
                                 SAMPLE_QOS)

    def on_measurement(self, msg: JointState) -> None:
        stamp = messages.stamp_to_ns(msg.header.stamp)
        measurement = np.array(msg.velocity, dtype=float)
        problem = None
        if stamp <= self.last_stamp_ns:
            problem = f'out of order (after {self.last_stamp_ns} ns)'
        elif measurement.shape != (self.controller.model.n_outputs,):
            problem = f'has {measurement.size} velocities'
        elif not np.all(np.isfinite(measurement)):
            problem = 'is not finite'
        if problem is not None:
            # no command for a bad sample: the estimator is not corrupted, the plant holds
            self.rejected += 1
            self.get_logger().warning(f'measurement stamped {stamp} ns {problem}: no command '
                                      f'({self.rejected} rejected)', throttle_duration_sec=1.0)
            return
        self.last_stamp_ns = stamp
        command = self.controller.step(measurement)
        self.publisher.publish(messages.joint_state(stamp, self.dampers, effort=command))


def main(args=None):
    return run_node(ControllerNode, args)
