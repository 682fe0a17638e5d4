"""The control loop process: the simulator and the controller, two nodes in one process
(``ros2 run lqr_controller control_loop``), as a component container would hold them.

Same nodes, names, parameters, topics and bytes as ``building_sim simulator`` and
``lqr_controller controller`` run apart (docs/interfaces.md). What changes is the path of
a sample's command: the measurement goes from the simulator to the controller, and the
command back, by the process's local bus (``sil_common.local_bus``), not by DDS; DDS still
carries both, with the same bytes, to every other process (bank, supervisor, recorder).
docs/performance.md "The control loop in one process".
"""

from __future__ import annotations

import sys

from building_sim.nodes.simulator import SimulatorNode
from lqr_controller.nodes.controller import ControllerNode
from sil_common import contract
from sil_common.ros import run_nodes

# what the two nodes publish to each other
LOCAL_TOPICS = (contract.MEASUREMENT, contract.COMMAND)


def main(args=None):
    # the controller first: the simulator counts its subscription before it starts; the
    # simulator's spin runs the realtime deadlines on the loop's thread
    return run_nodes([ControllerNode, SimulatorNode], args, local_topics=LOCAL_TOPICS,
                     spin=lambda nodes, executor, stop: nodes[-1].spin_here(executor, stop))


if __name__ == '__main__':
    sys.exit(main())
