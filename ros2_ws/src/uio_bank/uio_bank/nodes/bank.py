"""UIO bank node: every observer of the bank in one process, one vectorised step per sample.

Subscribes /building/measurement (y_k) and /control/command (u_k), pairs them by stamp
(uio_bank.pairing) and publishes /uio/residual_1..N: JointState, ``velocity`` = r_k (m/s),
names story_1..n, stamp t_k. The bank design comes from the ``uio.*`` parameters.
"""

from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import JointState

from building_sim import messages
from building_sim.model import load_model
from building_sim.nodes.support import SAMPLE_QOS, node_parameters, run_node
from uio_bank.bank import design_bank
from uio_bank.pairing import StampPairer
from uio_bank.runtime import ResidualBank


class UioBankNode(Node):

    def __init__(self, node_name: str = 'uio_bank', observers: tuple[int, ...] | None = None):
        super().__init__(node_name, automatically_declare_parameters_from_overrides=True)
        params = node_parameters(self)
        _, model = load_model(params)
        self.design = design_bank(model, params)
        self.bank = ResidualBank(self.design, observers if observers is not None
                                 else self.selected_observers(params))
        self.stories = messages.story_names(model.n_outputs)
        self.pairer = StampPairer(model.n_outputs, model.n_inputs)
        self.rejected = 0
        self.publishers_ = [self.create_publisher(JointState, messages.residual_topic(i),
                                                  SAMPLE_QOS) for i in self.bank.observers]
        self.create_subscription(JointState, messages.MEASUREMENT,
                                 lambda msg: self.on_sample(msg, msg.velocity, True), SAMPLE_QOS)
        self.create_subscription(JointState, messages.COMMAND,
                                 lambda msg: self.on_sample(msg, msg.effort, False), SAMPLE_QOS)
        blind = [o.number for o in self.design.observers if not self.design.usable[o.number - 1]]
        self.get_logger().info(f'{self.design.kind} bank, observers {list(self.bank.observers)}'
                               + (f'; blind (residual identically zero): {blind}' if blind else ''))

    def selected_observers(self, params) -> tuple[int, ...] | None:
        return None

    def on_sample(self, msg: JointState, values, is_measurement: bool) -> None:
        stamp = messages.stamp_to_ns(msg.header.stamp)
        counters = self.pairer.counters
        before = counters.unpaired + counters.out_of_order + counters.invalid
        add = self.pairer.add_measurement if is_measurement else self.pairer.add_command
        for time_ns, y, u in add(stamp, values):
            for publisher, residual in zip(self.publishers_, self.bank.step(y, u), strict=True):
                publisher.publish(messages.joint_state(time_ns, self.stories, velocity=residual))
        if counters.unpaired + counters.out_of_order + counters.invalid > before:
            # throttled: a persistent loss shows as a warning every second with the totals
            self.get_logger().warning(
                f'{self.pairer.last_problem}; skipped so far: {counters.unpaired} unpaired, '
                f'{counters.out_of_order} out of order, {counters.invalid} invalid '
                f'({counters.released} paired)', throttle_duration_sec=1.0)


def main(args=None):
    return run_node(UioBankNode, args)
