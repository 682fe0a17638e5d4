"""The small diagnostic updater every node of the graph shares: ``/diagnostics`` at 1 Hz.

No ``diagnostic_updater`` wheel exists for this venv, so :class:`Updater` is written here in
the shape of ``diagnostic_updater.Updater`` (ros/diagnostics, ros2-jazzy): a status per task
(``add(task)`` or ``add(name, fn)``, ``fn(stat) -> stat``), a period, one publisher of
``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics``, status names ``<node>: <task>``,
``setHardwareID``, ``update``/``force_update``/``broadcast``. The tasks
(``sil_common.diagnostics``) use only the DiagnosticStatusWrapper methods.

Swapping in the real updater on a Jazzy install is a one-file change, this file: replace
the class below by ``from diagnostic_updater import Updater`` (``apt install
ros-jazzy-diagnostic-updater``) and keep :func:`node_updater`. What then differs: the real
timer runs on the node's clock (ROS time; this one on the steady clock, like the graph's
other watchdogs); it declares the parameter ``diagnostic_updater.period``; it publishes a
'Node starting up' status when a task is added; a task that raises stops its timer (here
it becomes one ERROR status, :func:`sil_common.diagnostics.run_tasks`).
"""

from __future__ import annotations

from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sil_common.diagnostics import (
    DIAGNOSTICS_QOS_DEPTH,
    DIAGNOSTICS_QOS_DURABILITY,
    DIAGNOSTICS_TOPIC,
    HARDWARE_ID,
    PERIOD_S,
    DiagnosticTask,
    FunctionTask,
    StatusWrapper,
    run_tasks,
)

# what diagnostic_updater's publisher offers: reliable, volatile, keep last 1
DIAGNOSTICS_QOS = QoSProfile(depth=DIAGNOSTICS_QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST,
                             durability=DurabilityPolicy[DIAGNOSTICS_QOS_DURABILITY])
# what a reader of every node's /diagnostics needs (the recorder): a few seconds of arrivals
DIAGNOSTICS_READER_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                    history=HistoryPolicy.KEEP_LAST,
                                    durability=DurabilityPolicy[DIAGNOSTICS_QOS_DURABILITY])


class Updater:
    """diagnostic_updater.Updater's API on the steady clock (see the module docstring)."""

    def __init__(self, node: Node, period: float = PERIOD_S):
        self.node = node
        self.tasks: list[DiagnosticTask] = []
        self.hwid = ''
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                               DIAGNOSTICS_QOS)
        self._period = float(period)
        self.timer = node.create_timer(self._period, self.update,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def period(self) -> float:
        return self._period

    @period.setter
    def period(self, period: float) -> None:
        self._period = float(period)
        self.node.destroy_timer(self.timer)
        self.timer = self.node.create_timer(self._period, self.update,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def setHardwareID(self, hwid: str) -> None:  # diagnostic_updater's name
        self.hwid = hwid

    def add(self, *args) -> None:
        """``add(task)`` or ``add(name, fn)`` with ``fn(stat) -> stat``."""
        task = args[0] if len(args) == 1 else FunctionTask(*args)
        self.tasks.append(task)

    def removeByName(self, name: str) -> bool:  # diagnostic_updater's name
        for i, task in enumerate(self.tasks):
            if task.name == name:
                del self.tasks[i]
                return True
        return False

    def update(self) -> None:
        self.publish(run_tasks(self.tasks, self.node.get_name(), self.hwid))

    def force_update(self) -> None:
        self.update()

    def broadcast(self, lvl: bytes, msg: str) -> None:
        """The same level and message on every task's status (e.g. at shutdown)."""
        statuses = []
        for task in self.tasks:
            stat = StatusWrapper(f'{self.node.get_name()}: {task.name}', hardware_id=self.hwid)
            stat.summary(lvl, msg)
            statuses.append(stat)
        self.publish(statuses)

    def publish(self, statuses: list[StatusWrapper]) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.node.get_clock().now().to_msg()
        array.status = [to_message(s) for s in statuses]
        self.publisher.publish(array)


def to_message(stat: StatusWrapper) -> DiagnosticStatus:
    return DiagnosticStatus(level=stat.level, name=stat.name, message=stat.message,
                            hardware_id=stat.hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in stat.values])


def node_updater(node: Node, *tasks: DiagnosticTask | tuple[str, Callable],
                 period: float = PERIOD_S) -> Updater:
    """The node's updater with the building's hardware_id and ``tasks`` added."""
    updater = Updater(node, period)
    updater.setHardwareID(HARDWARE_ID)
    for task in tasks:
        if isinstance(task, tuple):
            updater.add(*task)
        else:
            updater.add(task)
    return updater
