"""The topics of the interface contract and their message types (``interfaces.md``).

One table for the recorder, the replay and the readers, built from the topic names of
``sil_common.contract`` so a renamed topic changes in one place. The bank's size (the
number of per-observer topics of the eight-node form) follows from the building:
``contract.n_observers(m, p)``.
"""

from __future__ import annotations

import importlib
import struct

from sil_common import contract
from sil_common.diagnostics import DIAGNOSTICS_TOPIC

JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
ACCEL_STAMPED = 'geometry_msgs/msg/AccelStamped'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'


def residual_topics(n_observers: int) -> list[str]:
    """The eight-node form's ``/uio/residual_1..N``."""
    return contract.residual_topics(n_observers)


def contract_topics(n_observers: int, *, residuals: str = 'both',
                    clock: bool = False) -> dict[str, str]:
    """Topics of the contract -> their fully qualified message types.

    ``residuals``: ``'merged'`` (``/uio/residuals`` of the one-node bank), ``'split'``
    (``/uio/residual_1..N`` of the eight-node form) or ``'both'``. ``/clock`` only with
    ``clock=True``: it is not recorded (a replay publishes it again).
    """
    if residuals not in ('merged', 'split', 'both'):
        raise ValueError(f'residuals={residuals!r}: need merged, split or both')
    topics = {contract.CLOCK: CLOCK_TYPE} if clock else {}
    topics.update({
        contract.MEASUREMENT: JOINT_STATE,
        contract.GROUND_ACCELERATION: ACCEL_STAMPED,
        contract.STATE: JOINT_STATE,
        contract.FAULT_TRUTH: DIAGNOSTIC_ARRAY,
        contract.COMMAND: JOINT_STATE,
        contract.DIAGNOSIS: DIAGNOSTIC_ARRAY,
        DIAGNOSTICS_TOPIC: DIAGNOSTIC_ARRAY,     # REP-107 health, ~1 Hz per node
    })
    if residuals in ('merged', 'both'):
        topics[contract.RESIDUALS] = JOINT_STATE
    if residuals in ('split', 'both'):
        topics.update({topic: JOINT_STATE for topic in residual_topics(n_observers)})
    return topics


class TopicSelection(frozenset):
    """Topics to read from a bag: these names, and every ``/uio/residual_<i>`` of the
    eight-node form whatever the bank's size (a reader does not know it before reading)."""

    def __contains__(self, topic) -> bool:
        return frozenset.__contains__(self, topic) or observer_of_topic(topic) is not None


def observer_of_topic(topic: str) -> int | None:
    """i of ``/uio/residual_<i>``, else None."""
    prefix = contract.residual_topic(0)[:-1]
    number = topic[len(prefix):] if topic.startswith(prefix) else ''
    return int(number) if number.isdigit() and number[0] != '0' else None


def per_sample_topics(n_observers: int) -> set[str]:
    """Topics with one message per sample k (stamp k*Ts): the ones gaps are counted on.

    ``/building/fault_truth`` and ``/fdi/diagnosis`` may be published on change only.
    """
    return {contract.CLOCK, contract.MEASUREMENT, contract.GROUND_ACCELERATION,
            contract.STATE, contract.COMMAND, contract.RESIDUALS,
            *residual_topics(n_observers)}


# The message types of the contract and the module each class lives in. Only these are
# ever imported: a type name read from a bag must not choose a Python module to import.
CONTRACT_TYPES = {JOINT_STATE: 'sensor_msgs.msg', DIAGNOSTIC_ARRAY: 'diagnostic_msgs.msg',
                  ACCEL_STAMPED: 'geometry_msgs.msg', CLOCK_TYPE: 'rosgraph_msgs.msg'}


def jazzy_typestore():
    """rosbags' message types of ROS 2 Jazzy (schemas, type hashes, CDR)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def message_class(msgtype: str):
    """The rclpy message class of a contract type ``pkg/msg/Name``; a ValueError for any
    other type."""
    module = CONTRACT_TYPES.get(msgtype)
    if module is None:
        raise ValueError(f'message type {msgtype!r} is not one of the contract '
                         f'({", ".join(sorted(CONTRACT_TYPES))})')
    return getattr(importlib.import_module(module), msgtype.rsplit('/', 1)[1])


_STAMP = struct.Struct('<iI')
_STAMP_BIG_ENDIAN = struct.Struct('>iI')


def stamp_ns_of_cdr(data: bytes) -> int:
    """Sample time (ns) of a serialised contract message without deserialising it.

    Every contract type starts with a ``builtin_interfaces/Time`` (``header.stamp``, or
    ``clock`` of Clock), i.e. int32 sec and uint32 nanosec right after the 4-byte CDR
    encapsulation header; byte 1 of that header says the byte order.
    """
    sec, nanosec = (_STAMP if data[1] else _STAMP_BIG_ENDIAN).unpack_from(data, 4)
    return sec * contract.NANOSECONDS_PER_SECOND + nanosec
