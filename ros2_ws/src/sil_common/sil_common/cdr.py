"""CDR bytes of the 1 kHz streams without rclpy's message conversion (pure struct/numpy).

rclpy turns every received message into a Python object and every published one back into
C structures; on this graph that is most of the CPU per sample. A node can instead publish
pre-serialised ``bytes`` (``Publisher.publish(bytes)``) and subscribe with ``raw=True``
(the callback gets ``bytes``). This module makes and reads those bytes:

- :class:`JointStateEncoder`: one ``struct.Struct`` per (names, field lengths); each
  message is a single ``pack`` of the stamp and the float64 values between constant byte
  runs (header, names, sequence counts, alignment padding).
- :func:`decode_joint_state`: any names and lengths, with the CDR rules checked.
- :func:`encode_clock`, :class:`AccelStampedEncoder`: the simulator's other streams.
- :func:`decode_stamp`: the stamp of any message that starts with a ``Time`` (a
  ``std_msgs/Header`` or ``rosgraph_msgs/Clock``).

Format (OMG XCDR1 as ROS 2 Jazzy writes it): a 4-byte encapsulation header ``00 01 00 00``
(CDR, little endian), then the fields in order; a primitive of size s is aligned to a
multiple of s counted from the end of that header (doubles: 8); a string is a uint32 length
including the NUL, the bytes, the NUL; a sequence is a uint32 count then the elements, and
an empty sequence of doubles has no alignment padding. The bytes made here are the
canonical ones (zero padding, no trailing bytes), equal to rosbags' ``serialize_cdr``;
rclpy's ``serialize_message`` adds trailing bytes and leaves padding uninitialised, which
the decoder accepts (padding contents and trailing bytes are ignored).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

NANOSECONDS_PER_SECOND = 1_000_000_000
CDR_LE = b'\x00\x01\x00\x00'          # encapsulation: plain CDR, little endian, options 0
_HEADER_SIZE = 4
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_EMPTY = np.zeros(0)
_EMPTY.flags.writeable = False
JOINT_STATE_FIELDS = ('position', 'velocity', 'effort')


class JointStateFields(NamedTuple):
    """A decoded ``sensor_msgs/msg/JointState``; arrays are float64 (read-only views)."""
    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def _split_stamp(stamp_ns: int) -> tuple[int, int]:
    sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
    if not -2**31 <= sec < 2**31:
        raise ValueError(f'stamp {stamp_ns} ns does not fit builtin_interfaces/Time (int32 s)')
    return sec, nanosec


class _Writer:
    """Canonical CDR body (positions counted after the encapsulation header)."""

    def __init__(self):
        self.body = bytearray()

    def align(self, size: int) -> None:
        self.body += b'\x00' * (-len(self.body) % size)

    def u32(self, value: int) -> None:
        self.align(4)
        self.body += _U32.pack(value)

    def string(self, text: str) -> None:
        encoded = text.encode('utf-8')
        if b'\x00' in encoded:
            raise ValueError(f'string {text!r} contains a NUL character')
        self.u32(len(encoded) + 1)
        self.body += encoded + b'\x00'


class JointStateEncoder:
    """``sensor_msgs/msg/JointState`` bytes for fixed names and field lengths.

    ``encode(stamp_ns, position=, velocity=, effort=)`` packs the stamp and the values
    (anything float() accepts; NaN and inf are kept) into the template made once here.
    A field of another length than declared is a ValueError.
    """

    def __init__(self, names: Sequence[str], n_position: int = 0, n_velocity: int = 0,
                 n_effort: int = 0, frame_id: str = ''):
        self.names = tuple(names)
        self.lengths = (int(n_position), int(n_velocity), int(n_effort))
        writer = _Writer()
        writer.body += bytes(_STAMP.size)     # the stamp is packed per message
        writer.string(frame_id)
        writer.u32(len(self.names))
        for name in self.names:
            writer.string(name)
        # constant runs between the stamp and the value blocks: count (+ padding to 8)
        runs, start = [], _STAMP.size
        for length in self.lengths:
            writer.u32(length)
            if length:
                writer.align(8)
            runs.append(bytes(writer.body[start:]))
            writer.body += bytes(8 * length)
            start = len(writer.body)
        self._runs = runs
        self._struct = struct.Struct('<4siI' + ''.join(
            f'{len(run)}s{length}d' for run, length in zip(runs, self.lengths, strict=True)))
        self.size = _HEADER_SIZE + len(writer.body)

    def encode(self, stamp_ns: int, position: Sequence[float] = (),
               velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bytes:
        sec, nanosec = _split_stamp(stamp_ns)
        run_p, run_v, run_e = self._runs
        try:
            return self._struct.pack(CDR_LE, sec, nanosec, run_p, *position, run_v, *velocity,
                                     run_e, *effort)
        except struct.error as error:
            given = tuple(len(v) for v in (position, velocity, effort))
            if given != self.lengths:
                raise ValueError(f'JointState of {len(self.names)} names needs field lengths '
                                 f'(position, velocity, effort) = {self.lengths}, '
                                 f'got {given}') from None
            raise ValueError(f'JointState values are not numbers: {error}') from None


def encode_joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float] = (),
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = '') -> bytes:
    """One JointState of any shape (makes a template each call: use the encoder in loops)."""
    return JointStateEncoder(names, len(position), len(velocity), len(effort),
                             frame_id).encode(stamp_ns, position, velocity, effort)


def encode_clock(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/msg/Clock`` bytes: the encapsulation header and one Time."""
    return CDR_LE + _STAMP.pack(*_split_stamp(stamp_ns))


class AccelStampedEncoder:
    """``geometry_msgs/msg/AccelStamped`` bytes: ``encode(stamp_ns, linear, angular)``."""

    def __init__(self, frame_id: str = ''):
        writer = _Writer()
        writer.body += bytes(_STAMP.size)
        writer.string(frame_id)
        writer.align(8)
        self._run = bytes(writer.body[_STAMP.size:])
        self._struct = struct.Struct(f'<4siI{len(self._run)}s6d')

    def encode(self, stamp_ns: int, linear: Sequence[float] = (0.0, 0.0, 0.0),
               angular: Sequence[float] = (0.0, 0.0, 0.0)) -> bytes:
        if len(linear) != 3 or len(angular) != 3:
            raise ValueError(f'AccelStamped needs 3 linear and 3 angular components, got '
                             f'{len(linear)} and {len(angular)}')
        return self._struct.pack(CDR_LE, *_split_stamp(stamp_ns), self._run, *linear, *angular)


def encode_diagnostic_array(stamp_ns: int, statuses: Sequence, frame_id: str = '') -> bytes:
    """``diagnostic_msgs/msg/DiagnosticArray`` bytes of ``statuses`` (objects or tuples with
    name, level, message, hardware_id, values as in ``sil_common.contract.Status``)."""
    writer = _Writer()
    writer.body += _STAMP.pack(*_split_stamp(stamp_ns))
    writer.string(frame_id)
    writer.u32(len(statuses))
    for name, level, message, hardware_id, values in statuses:
        if not 0 <= int(level) <= 255:
            raise ValueError(f'status {name!r}: level {level} is not a byte')
        writer.body.append(int(level))
        writer.string(name)
        writer.string(message)
        writer.string(hardware_id)
        writer.u32(len(values))
        for key, value in values:
            writer.string(key)
            writer.string(value)
    return CDR_LE + bytes(writer.body)


# -- decoding --------------------------------------------------------------------------------
def _check_encapsulation(data: bytes) -> None:
    if len(data) < _HEADER_SIZE + _STAMP.size:
        raise ValueError(f'truncated CDR message: {len(data)} bytes, a stamped message has '
                         f'at least {_HEADER_SIZE + _STAMP.size}')
    if data[:2] != b'\x00\x01':
        kind = 'big-endian CDR (not supported)' if data[:2] == b'\x00\x00' else \
            f'not a CDR encapsulation header ({bytes(data[:4]).hex(" ")})'
        raise ValueError(f'CDR message starts with {kind}; need 00 01 (CDR, little endian)')


def _read_stamp(data: bytes) -> int:
    sec, nanosec = _STAMP.unpack_from(data, _HEADER_SIZE)
    if nanosec >= NANOSECONDS_PER_SECOND:
        raise ValueError(f'stamp nanosec {nanosec} is not below 1e9: not a Time')
    return sec * NANOSECONDS_PER_SECOND + nanosec


def decode_stamp(data: bytes) -> int:
    """Stamp (int ns) of a message whose first field is a Time (Header or Clock)."""
    _check_encapsulation(data)
    return _read_stamp(data)


def _truncated(data: bytes, what: str, pos: int, size: int) -> ValueError:
    return ValueError(f'truncated CDR message: {what} needs {size} bytes at offset {pos}, '
                      f'the message has {len(data)}')


def _string(data: bytes, pos: int, what: str) -> tuple[str, int]:
    """The CDR string at ``pos`` (aligned here) and the offset after it."""
    pos += -pos & 3                      # offsets counted from the 4-byte header: same modulo 4
    if pos + 4 > len(data):
        raise _truncated(data, f'{what} length', pos, 4)
    (size,) = _U32.unpack_from(data, pos)
    pos += 4
    end = pos + size
    if end > len(data):
        raise _truncated(data, what, pos, size)
    if size == 0 or data[end - 1] != 0:
        raise ValueError(f'{what} at offset {pos} is not NUL-terminated: not a CDR string')
    try:
        return data[pos:end - 1].decode('utf-8'), end
    except UnicodeDecodeError:
        raise ValueError(f'{what} at offset {pos} is not UTF-8') from None


def _u32(data: bytes, pos: int, what: str) -> tuple[int, int]:
    pos += -pos & 3
    if pos + 4 > len(data):
        raise _truncated(data, what, pos, 4)
    return _U32.unpack_from(data, pos)[0], pos + 4


def _double_span(data: bytes, pos: int, what: str) -> tuple[int, int]:
    """(offset of the first float64, count) of the CDR sequence<float64> at ``pos``."""
    pos += -pos & 3
    if pos + 4 > len(data):
        raise _truncated(data, f'{what} count', pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    pos += 4
    if count == 0:
        return pos, 0
    pos += -(pos - _HEADER_SIZE) & 7
    if pos + 8 * count > len(data):
        raise _truncated(data, f'{what} ({count} float64)', pos, 8 * count)
    return pos, count


# Names seen before, keyed by their CDR bytes: a stream repeats its names every message.
_names_cache: dict[bytes, tuple[tuple[str, ...], int]] = {}
_NAMES_CACHE_SIZE = 64


def _names(data: bytes, pos: int) -> tuple[tuple[str, ...], int]:
    """The name sequence at ``pos`` and the offset after it."""
    pos += -pos & 3
    if pos + 4 > len(data):
        raise _truncated(data, 'name count', pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    if pos + 4 + 5 * count > len(data):     # each name takes 5 bytes at least: no huge
        raise _truncated(data, f'{count} names', pos + 4, 5 * count)   # loop on a foreign count
    names, end = [], pos + 4
    for i in range(count):
        name, end = _string(data, end, f'name[{i}]')
        names.append(name)
    if len(_names_cache) < _NAMES_CACHE_SIZE:
        _names_cache[data[pos:end]] = (tuple(names), end - pos)
    return tuple(names), end


class _KnownLayout(NamedTuple):
    """Everything of a JointState but its stamp and float64 values, as decoded once.

    ``runs``: (offset, bytes) of every other byte of the message (the encapsulation
    header, frame_id, names, counts, padding, trailing bytes). Bytes of the same length
    whose runs are equal decode to the same frame_id, names and field offsets: only the
    stamp and the values need reading.
    """
    runs: tuple[tuple[int, bytes], ...]
    frame_id: str
    names: tuple[str, ...]
    fields: tuple[tuple[int, int], ...]      # (offset, count) of position, velocity, effort


# Layouts decoded before, by message length: a stream repeats its layout every message.
# Bounded: bytes whose padding or trailing bytes vary (rclpy's serialize_message) would add
# one per message; when full it starts afresh, and a node's streams are learnt again from
# their next message.
_known_layouts: dict[int, list[_KnownLayout]] = {}
_KNOWN_LAYOUTS_SIZE = 64


def _remember_layout(data: bytes, decoded: JointStateFields,
                     fields: tuple[tuple[int, int], ...]) -> None:
    if sum(map(len, _known_layouts.values())) >= _KNOWN_LAYOUTS_SIZE:
        _known_layouts.clear()
    runs, start = [], 0
    for offset, count in ((_HEADER_SIZE, 2),) + fields:    # the stamp: two 4-byte words
        if count:
            if offset > start:
                runs.append((start, bytes(data[start:offset])))
            start = offset + (4 if offset == _HEADER_SIZE else 8) * count
    if len(data) > start:
        runs.append((start, bytes(data[start:])))
    _known_layouts.setdefault(len(data), []).append(
        _KnownLayout(tuple(runs), decoded.frame_id, decoded.names, fields))


def _known_layout(data: bytes) -> _KnownLayout | None:
    for layout in _known_layouts.get(len(data), ()):
        for offset, run in layout.runs:
            if not data.startswith(run, offset):
                break
        else:
            return layout
    return None


def decode_joint_state(data: bytes) -> JointStateFields:
    """Every field of ``sensor_msgs/msg/JointState`` CDR bytes (any names, any lengths).

    Truncated or foreign bytes raise ValueError saying what is wrong and where. The arrays
    are read-only views of ``data`` (a core that wants to modify one must copy it).
    Bytes laid out like a message decoded before (same length, every byte but the stamp
    and the values equal) are read at the offsets found then.
    """
    layout = _known_layout(data)
    if layout is not None:
        (p, n_p), (v, n_v), (e, n_e) = layout.fields
        return JointStateFields(
            _read_stamp(data), layout.frame_id, layout.names,
            np.frombuffer(data, '<f8', n_p, p) if n_p else _EMPTY,
            np.frombuffer(data, '<f8', n_v, v) if n_v else _EMPTY,
            np.frombuffer(data, '<f8', n_e, e) if n_e else _EMPTY)
    _check_encapsulation(data)
    stamp_ns = _read_stamp(data)
    frame_id, pos = _string(data, _HEADER_SIZE + _STAMP.size, 'header.frame_id')
    names = None
    for key, (cached, size) in _names_cache.items():   # few streams: a short scan
        if data.startswith(key, pos + (-pos & 3)):
            names, pos = cached, pos + (-pos & 3) + size
            break
    if names is None:
        names, pos = _names(data, pos)
    spans = []
    arrays = []
    for field in JOINT_STATE_FIELDS:
        offset, count = _double_span(data, pos, field)
        spans.append((offset, count))
        arrays.append(np.frombuffer(data, '<f8', count, offset) if count else _EMPTY)
        pos = offset + 8 * count
    decoded = JointStateFields(stamp_ns, frame_id, names, *arrays)
    _remember_layout(data, decoded, tuple(spans))
    return decoded


def joint_state_layout(data: bytes) -> tuple[dict[str, tuple[int, int]], int]:
    """({field: (byte offset, count)} of the float64 fields, end offset) of JointState bytes.

    For bulk decoding of many messages that share one layout (sil_bag.reader): the
    offsets index ``data`` itself. Raises ValueError like :func:`decode_joint_state`.
    """
    _check_encapsulation(data)
    _read_stamp(data)
    _, pos = _string(data, _HEADER_SIZE + _STAMP.size, 'header.frame_id')
    _, pos = _names(data, pos)
    layout = {}
    for field in JOINT_STATE_FIELDS:
        offset, count = _double_span(data, pos, field)
        layout[field] = (offset, count)
        pos = offset + 8 * count
    return layout, pos


def joint_state_values(data: bytes, field: str) -> tuple[int | None, np.ndarray, str | None]:
    """(stamp_ns, the float64 array of ``field``, problem) of JointState bytes, never raising.

    Bytes that do not decode give an empty array and the problem in one line: every core
    rejects an empty vector (wrong size) as it rejects NaN, so bad bytes take the same
    counted-warning / STALE path. The stamp is None when even the header is unreadable.
    """
    stamp_ns, (values,), problem = joint_state_arrays(data, (field,))
    return stamp_ns, values, problem


_FIELD_INDEX = {field: 3 + i for i, field in enumerate(JOINT_STATE_FIELDS)}


def joint_state_arrays(data: bytes, fields: Sequence[str]
                       ) -> tuple[int | None, tuple[np.ndarray, ...], str | None]:
    """:func:`joint_state_values` of several fields from one decoding (e.g. the MR
    measurement's velocities and load-cell forces)."""
    try:
        indices = [_FIELD_INDEX[field] for field in fields]
    except KeyError as error:
        raise KeyError(f'JointState has no float64 field {error.args[0]!r}') from None
    layout = _known_layout(data)
    try:
        if layout is not None:       # the decoding's fast path, only the fields asked for
            spans, arrays = layout.fields, []
            for i in indices:
                offset, count = spans[i - 3]
                arrays.append(np.frombuffer(data, '<f8', count, offset) if count else _EMPTY)
            return _read_stamp(data), tuple(arrays), None
        decoded = decode_joint_state(data)
        return decoded.stamp_ns, tuple([decoded[i] for i in indices]), None
    except ValueError as error:
        problem = str(error)
    try:
        stamp_ns = decode_stamp(data)
    except ValueError:
        stamp_ns = None
    return stamp_ns, (_EMPTY,) * len(fields), problem


class DiagnosticStatusFields(NamedTuple):
    name: str
    level: int
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


def decode_diagnostic_array(data: bytes) -> tuple[int, tuple[DiagnosticStatusFields, ...]]:
    """(stamp_ns, statuses) of ``diagnostic_msgs/msg/DiagnosticArray`` bytes."""
    _check_encapsulation(data)
    stamp_ns = _read_stamp(data)
    pos = _HEADER_SIZE + _STAMP.size
    _, pos = _string(data, pos, 'header.frame_id')
    count, pos = _u32(data, pos, 'status count')
    statuses = []
    for index in range(count):
        what = f'status[{index}]'
        if pos >= len(data):
            raise _truncated(data, what, pos, 1)
        level = data[pos]
        name, pos = _string(data, pos + 1, what + '.name')
        message, pos = _string(data, pos, what + '.message')
        hardware_id, pos = _string(data, pos, what + '.hardware_id')
        n_values, pos = _u32(data, pos, what + '.values count')
        values = []
        for v in range(n_values):
            key, pos = _string(data, pos, f'{what}.values[{v}].key')
            value, pos = _string(data, pos, f'{what}.values[{v}].value')
            values.append((key, value))
        statuses.append(DiagnosticStatusFields(name, level, message, hardware_id,
                                               tuple(values)))
    return stamp_ns, tuple(statuses)
