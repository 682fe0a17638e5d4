"""The monitor process: the one-node UIO bank and the supervisor, two nodes in one process
(``ros2 run fdi_supervisor monitor``), as a component container would hold them.

Same nodes, names, parameters, topics and bytes as ``uio_bank`` and ``supervisor`` run
apart (docs/interfaces.md); what changes is the cost of a sample. Apart, the two take
five DDS deliveries per sample (the bank the measurement and the command, the supervisor
those two again and the residuals) at ~25-30 us of rclpy/DDS each, and each process runs
its own Fast DDS threads. Here the process has one DDS reader of the measurement and one
of the command, whose messages reach both nodes by the process's local bus
(``sil_common.local_bus``, fed topics), and the residuals go from the bank to the
supervisor by the bus too (DDS still carries them to the recorder and everyone else):
two deliveries per sample instead of five. docs/performance.md "The monitor process".

So this supervisor takes the residuals of its own bank only: a /uio/residuals published by
another process (a replay of a bag's recorded residuals) does not reach it. To evaluate
those, run ``fdi_supervisor supervisor`` on its own.

Loop: one SampleLoop, batched as the bank's (``uio_bank.nodes.bank.BATCH_PERIOD_S``, the
shorter of the two nodes' periods).
"""

from __future__ import annotations

import sys

from fdi_supervisor.nodes.supervisor import SupervisorNode
from sil_common import contract
from sil_common.ros import run_nodes
from uio_bank.nodes.bank import BATCH_PERIOD_S, UioBankNode

# what the two nodes publish to each other, and what both take from other processes
LOCAL_TOPICS = (contract.RESIDUALS,)
FED_TOPICS = (contract.MEASUREMENT, contract.COMMAND)


def main(args=None):
    return run_nodes([UioBankNode, SupervisorNode], args, batch_period_s=BATCH_PERIOD_S,
                     local_topics=LOCAL_TOPICS, fed_topics=FED_TOPICS)


if __name__ == '__main__':
    sys.exit(main())
