"""Reading a bag: the one module replay, analysis and plots read through; no rclpy.

The mcap library parses the file (the summary of a closed bag; the record stream of a bag
whose recorder was killed, up to its last complete chunk), rosbags' Jazzy type store
deserialises. Any problem - missing, empty, truncated beyond use, foreign file - is a
:class:`BagError` whose one-line message names the file and the problem.

Every chunk's CRC is verified (both readers check it): a corrupt chunk is skipped, the
rest of the bag is read, and ``Bag.notes`` names the chunk (its byte offset and time span)
and what was still read; ``Bag.corrupt_chunks`` lists them.

Per-sample JointState and AccelStamped topics are decoded in bulk (a 40 s bag holds
~500k messages; deserialising each in Python costs ~10 us): messages of a topic that have
the same byte length and the same bytes outside the stamp and the float64 payload have
the same layout, which is taken from the first one and checked against rosbags'
deserialisation of it; anything else falls back to rosbags message by message.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.rosbag2 import Reader as Rosbag2Reader

from sil_bag.topics import ACCEL_STAMPED, JOINT_STATE, jazzy_typestore, stamp_ns_of_cdr
from sil_common import cdr
from sil_common.parameters import load_yaml

MCAP_MAGIC = b'\x89MCAP0\r\n'
METADATA_FILE = 'metadata.yaml'
# How a note about a corrupt chunk begins (analyze and plot exit 1 on it: data was lost).
CORRUPT_CHUNK = 'corrupt chunk'
_CHUNK_CRC_OFFSET = 1 + 8 + 24      # opcode, length, start/end time, uncompressed size


class BagError(Exception):
    """A bag that cannot be read; ``str()`` is one line naming the file and the problem."""


@dataclass
class RawTopic:
    """The serialised messages of one topic, in log-time order."""

    topic: str
    msgtype: str
    log_time_ns: np.ndarray          # (N,) int64, the bag's time stamps
    data: list[bytes]

    def __len__(self) -> int:
        return len(self.data)


@dataclass(frozen=True)
class CorruptChunk:
    """A chunk whose CRC (or decompression) failed: its messages are not read."""

    offset: int                      # byte offset of the chunk record in the .mcap file
    start_ns: int                    # log time span its header claims
    end_ns: int
    reason: str


@dataclass
class Bag:
    """What a bag holds: raw messages per topic, and whether it was closed properly."""

    path: Path                       # the bag directory, or the .mcap file given
    mcap_path: Path
    topics: dict[str, RawTopic]
    types: dict[str, str]            # every topic of the bag -> type, read or not
    complete: bool                   # False: summary missing (recorder killed), salvaged
    notes: list[str] = field(default_factory=list)
    corrupt_chunks: list[CorruptChunk] = field(default_factory=list)

    def raw(self, topic: str) -> RawTopic:
        """The messages of ``topic``; an empty RawTopic if the bag has none."""
        found = self.topics.get(topic)
        if found is None:
            return RawTopic(topic, self.types.get(topic, ''), np.zeros(0, np.int64), [])
        return found


def _fail(path: Path, problem: str) -> BagError:
    return BagError(f'{path}: {problem}')


def resolve_bag(path: Path | str) -> tuple[Path, Path]:
    """(bag path, .mcap file) of a rosbag2 directory or of an .mcap file."""
    path = Path(path)
    if not path.exists():
        raise _fail(path, 'no such file or directory')
    if path.is_file():
        return path, path
    metadata = path / METADATA_FILE
    if metadata.exists():
        info = _read_metadata(metadata)
        storage = info.get('storage_identifier')
        if storage != 'mcap':
            raise _fail(metadata, f'storage {storage!r} is not mcap')
        files = info.get('relative_file_paths') or []
        if len(files) != 1:
            raise _fail(metadata, f'expected one storage file, found {len(files)}')
        mcap_path = path / files[0]
        if not mcap_path.exists():
            raise _fail(mcap_path, 'listed in metadata.yaml but missing')
        return path, mcap_path
    candidates = sorted(path.glob('*.mcap'))
    if len(candidates) != 1:
        raise _fail(path, f'not a bag: no {METADATA_FILE} and {len(candidates)} .mcap files')
    return path, candidates[0]


def _read_metadata(metadata: Path) -> dict:
    try:
        document = load_yaml(metadata.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise _fail(metadata, f'unreadable: {str(error).splitlines()[0]}') from None
    if not isinstance(document, dict) or not isinstance(
            document.get('rosbag2_bagfile_information'), dict):
        raise _fail(metadata, 'not rosbag2 metadata (no rosbag2_bagfile_information)')
    return document['rosbag2_bagfile_information']


def _check_magic(mcap_path: Path) -> bool:
    """True if the file ends with the MCAP magic (it was closed properly)."""
    try:
        size = mcap_path.stat().st_size
        with mcap_path.open('rb') as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(0, size - len(MCAP_MAGIC)))
            tail = stream.read()
    except OSError as error:
        raise _fail(mcap_path, f'cannot read: {error.strerror}') from None
    if size == 0:
        raise _fail(mcap_path, 'empty file')
    if head != MCAP_MAGIC[:len(head)] or len(head) < len(MCAP_MAGIC):
        raise _fail(mcap_path, 'not an MCAP file (bad magic)')
    return size >= 2 * len(MCAP_MAGIC) and tail == MCAP_MAGIC


def bag_time_range(path: Path | str) -> tuple[int, int] | None:
    """(first, last) bag time stamp (ns) of a closed rosbag2 bag from its index, or None
    (not closed, or not a rosbag2 directory): lets callers split the reading."""
    bag_path, mcap_path = resolve_bag(path)
    if not (bag_path.is_dir() and (bag_path / METADATA_FILE).exists()
            and _check_magic(mcap_path)):
        return None
    try:
        with Rosbag2Reader(bag_path) as reader:
            if not reader.message_count:
                return None
            return int(reader.start_time), int(reader.end_time) - 1
    except Exception as error:  # noqa: BLE001 - a foreign file: one line
        raise _fail(bag_path, f'unreadable bag: {str(error).splitlines()[0]}') from None


def read_bag(path: Path | str, topics: Iterable[str] | None = None,
             time_range: tuple[int, int] | None = None) -> Bag:
    """Read the messages of ``topics`` (all if None) of a bag into memory.

    A bag without its summary (recorder killed) is read up to its last complete record;
    ``Bag.complete`` is False and ``Bag.notes`` says how much was read. ``time_range``
    (start, stop) ns, stop excluded, reads part of a closed rosbag2 bag (bag_time_range).
    """
    bag_path, mcap_path = resolve_bag(path)
    # a frozenset (e.g. topics.ResidualSelection, which also matches topics by pattern) is
    # used as given
    wanted = None if topics is None else (topics if isinstance(topics, frozenset)
                                          else frozenset(topics))
    complete = _check_magic(mcap_path)
    notes: list[str] = []
    if not (bag_path / METADATA_FILE).exists() and bag_path.is_dir():
        notes.append(f'{bag_path}: no {METADATA_FILE} (recorder did not close the bag)')
    if complete:
        try:
            if bag_path.is_dir() and (bag_path / METADATA_FILE).exists():
                bag = _read_rosbag2(bag_path, mcap_path, wanted, time_range)
            else:
                bag = _read_closed_mcap(bag_path, mcap_path, wanted, notes)
            unverified = _chunks_without_crc(mcap_path)
            if unverified:
                bag.notes.append(f'{mcap_path}: {unverified} chunk(s) carry no CRC (written '
                                 f'by another writer): not verified')
            return bag
        except BagError as error:
            # a corrupt chunk stops both readers: read the records one by one instead,
            # skipping what is corrupt; if that finds nothing wrong, the error stands
            bag = _read_records(bag_path, mcap_path, wanted, True, notes)
            if not bag.corrupt_chunks:
                raise error from None
            return _in_time_range(bag, time_range)
    return _in_time_range(_read_records(bag_path, mcap_path, wanted, False, notes), time_range)


def _in_time_range(bag: Bag, time_range: tuple[int, int] | None) -> Bag:
    if time_range is None:
        return bag
    start, stop = time_range
    for topic, raw in bag.topics.items():
        keep = np.flatnonzero((raw.log_time_ns >= start) & (raw.log_time_ns < stop))
        bag.topics[topic] = RawTopic(topic, raw.msgtype, raw.log_time_ns[keep],
                                     [raw.data[i] for i in keep])
    return bag


def _read_closed_mcap(bag_path: Path, mcap_path: Path, wanted, notes: list[str]) -> Bag:
    try:
        with mcap_path.open('rb') as stream:
            schemas, channels, messages = _read_indexed(stream, wanted)
    except Exception as error:  # noqa: BLE001 - mcap, zstd, struct... errors: one line
        problem = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise _fail(mcap_path, f'corrupt MCAP: {problem}') from None
    return _bag(bag_path, mcap_path, schemas, channels, messages, True, notes, [])


def _read_records(bag_path: Path, mcap_path: Path, wanted, complete: bool,
                  notes: list[str]) -> Bag:
    """Every record that can be read, in file order, corrupt chunks skipped."""
    try:
        with mcap_path.open('rb') as stream:
            schemas, channels, messages, cut, corrupt = _read_stream(stream, wanted)
    except OSError as error:
        raise _fail(mcap_path, f'cannot read: {error.strerror}') from None
    read = sum(len(m[0]) for m in messages.values())
    if not complete:
        notes.append(f'{mcap_path}: not closed properly (no summary); read {read} messages, '
                     f'up to byte {cut} of the last complete chunk; `recover` rewrites it '
                     f'as a closed bag')
    for chunk in corrupt:
        notes.append(f'{mcap_path}: {CORRUPT_CHUNK} at byte {chunk.offset} '
                     f'({chunk.start_ns / 1e9:.3f}-{chunk.end_ns / 1e9:.3f} s: '
                     f'{chunk.reason}): its messages are lost; read {read} messages of the '
                     f'other chunks')
    if not complete and not messages and not channels:
        raise _fail(mcap_path, 'truncated before its first message')
    return _bag(bag_path, mcap_path, schemas, channels, messages, complete, notes, corrupt)


def _bag(bag_path, mcap_path, schemas, channels, messages, complete, notes, corrupt) -> Bag:
    types = {}
    for channel in channels.values():
        schema = schemas.get(channel.schema_id)
        if channel.message_encoding != 'cdr' or schema is None:
            raise _fail(mcap_path, f'topic {channel.topic}: not a ROS 2 CDR channel '
                        f'(encoding {channel.message_encoding!r})')
        types[channel.topic] = schema.name
    result = {}
    for channel_id, (times, data) in messages.items():
        channel = channels[channel_id]
        log_time = np.asarray(times, dtype=np.int64)
        order = np.argsort(log_time, kind='stable')
        if np.any(order != np.arange(len(order))):
            log_time = log_time[order]
            data = [data[i] for i in order]
        result[channel.topic] = RawTopic(channel.topic, types[channel.topic], log_time, data)
    return Bag(bag_path, mcap_path, result, types, complete, notes, list(corrupt))


def _chunks_without_crc(mcap_path: Path) -> int:
    """Chunks of a closed MCAP whose CRC field is 0 (not verifiable), from its index."""
    with mcap_path.open('rb') as stream:
        try:
            summary = make_reader(stream).get_summary()
        except Exception:  # noqa: BLE001 - no readable index: the readers said what
            return 0
        missing = 0
        for index in summary.chunk_indexes if summary else ():
            stream.seek(index.chunk_start_offset + _CHUNK_CRC_OFFSET)
            missing += stream.read(4) == bytes(4)
        return missing


def _read_rosbag2(bag_path: Path, mcap_path: Path, wanted, time_range=None) -> Bag:
    """A closed rosbag2 directory, through rosbags' reader (2.5x faster than the mcap
    library's on a 40 s bag: 1.0 s against 2.6 s for 480k messages)."""
    messages: dict[str, tuple[list[int], list[bytes]]] = {}
    try:
        with Rosbag2Reader(bag_path) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            selected = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if selected:
                start, stop = time_range if time_range is not None else (None, None)
                for connection, log_time, data in reader.messages(connections=selected,
                                                                  start=start, stop=stop):
                    times, payload = messages.setdefault(connection.topic, ([], []))
                    times.append(log_time)
                    payload.append(data)
    except Exception as error:  # noqa: BLE001 - any failure of a foreign file is one line
        problem = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise _fail(bag_path, f'unreadable bag: {problem}') from None
    topics = {}
    for topic, (times, data) in messages.items():
        log_time = np.asarray(times, dtype=np.int64)
        if np.any(np.diff(log_time) < 0):
            order = np.argsort(log_time, kind='stable')
            log_time, data = log_time[order], [data[i] for i in order]
        topics[topic] = RawTopic(topic, types[topic], log_time, data)
    return Bag(bag_path, mcap_path, topics, types, True, [])


def _read_indexed(stream, wanted):
    reader = make_reader(stream, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None:
        raise ValueError('no summary section')
    channels = dict(summary.channels)
    schemas = dict(summary.schemas)
    selected = [c.topic for c in channels.values() if wanted is None or c.topic in wanted]
    messages: dict[int, tuple[list[int], list[bytes]]] = {}
    if selected:
        # file order is enough: read_bag sorts each topic by log time
        for _, channel, message in reader.iter_messages(topics=selected, log_time_order=False):
            times, data = messages.setdefault(channel.id, ([], []))
            times.append(message.log_time)
            data.append(message.data)
    return schemas, channels, messages


def _read_stream(stream, wanted):
    """Records of an MCAP in file order, up to the first incomplete one; a chunk whose CRC
    or decompression fails is skipped and listed. (schemas, channels, messages by channel,
    byte offset after the last complete record, corrupt chunks)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: dict[int, tuple[list[int], list[bytes]]] = {}
    keep: dict[int, bool] = {}
    corrupt: list[CorruptChunk] = []
    cut = len(MCAP_MAGIC)

    def take(record) -> None:
        if isinstance(record, Message):
            if keep.get(record.channel_id):
                times, data = messages.setdefault(record.channel_id, ([], []))
                times.append(record.log_time)
                data.append(record.data)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            keep[record.id] = wanted is None or record.topic in wanted

    for start, record, end in walk_records(stream):
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception as error:  # noqa: BLE001 - CRC, zstd, struct: the chunk is bad
                reason = str(error).splitlines()[0] if str(error) else type(error).__name__
                corrupt.append(CorruptChunk(start, record.message_start_time,
                                            record.message_end_time, reason))
                inner = []
            for item in inner:
                take(item)
        else:
            take(record)
        cut = end
    return schemas, channels, messages, cut, corrupt


def walk_records(stream) -> Iterator[tuple[int, object, int]]:
    """(start offset, record, end offset) of the top-level records of an MCAP stream up to
    the first one that is incomplete or unreadable (chunks are not opened)."""
    if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return
    records = StreamReader(stream, skip_magic=True, emit_chunks=True).records
    start = stream.tell()
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception:  # noqa: BLE001 - whatever the cut breaks, what precedes it is kept
            return
        end = stream.tell()
        yield start, record, end
        start = end


def iter_time_ordered(bag: Bag, topics: Iterable[str] | None = None
                      ) -> Iterator[tuple[int, str, bytes]]:
    """(log_time_ns, topic, data) of the chosen topics merged in log-time order."""
    chosen = [bag.topics[t] for t in (bag.topics if topics is None else topics)
              if t in bag.topics]
    if not chosen:
        return
    times = np.concatenate([raw.log_time_ns for raw in chosen])
    which = np.concatenate([np.full(len(raw), i) for i, raw in enumerate(chosen)])
    index = np.concatenate([np.arange(len(raw)) for raw in chosen])
    for k in np.lexsort((which, times)):
        raw = chosen[which[k]]
        yield int(times[k]), raw.topic, raw.data[index[k]]


# -- decoding -------------------------------------------------------------------------

_TYPESTORE = None


def typestore():
    global _TYPESTORE  # one per process: building it costs ~0.1 s
    if _TYPESTORE is None:
        _TYPESTORE = jazzy_typestore()
    return _TYPESTORE


def deserialize(raw: RawTopic, index: int):
    """Message ``index`` of a topic as a rosbags message object."""
    try:
        return typestore().deserialize_cdr(raw.data[index], raw.msgtype)
    except Exception as error:  # rosbags raises SerdeError, struct.error, KeyError...
        raise BagError(f'{raw.topic} message {index}: cannot deserialise as '
                       f'{raw.msgtype}: {error}') from None


def stamps_ns(header_or_time) -> int:
    time = getattr(header_or_time, 'stamp', header_or_time)
    return int(time.sec) * 1_000_000_000 + int(time.nanosec)


@dataclass
class JointStates:
    """A JointState topic as arrays; rows follow the topic's messages."""

    stamp_ns: np.ndarray     # (N,) int64 header stamps
    names: list[str]         # names of the first message (all messages, if uniform)
    position: np.ndarray     # (N, k) float64, k = 0 if the field is empty
    velocity: np.ndarray
    effort: np.ndarray


_FLOAT_FIELDS = {JOINT_STATE: ('position', 'velocity', 'effort'),
                 ACCEL_STAMPED: ('linear', 'angular')}


def _float_layout(data: bytes, msgtype: str) -> dict[str, tuple[int, int]] | None:
    """Byte offset and count of the float64 fields of a little-endian message, or None.

    Only a guess to be checked: read_joint_states compares the result with rosbags.
    """
    try:
        if msgtype == JOINT_STATE:
            fields, end = cdr.joint_state_layout(data)
        elif msgtype == ACCEL_STAMPED and data[:2] == cdr.CDR_LE[:2]:
            # Header (stamp, frame_id), then two Vector3 of float64 aligned to 8
            frame_end = 12 + 4 + struct.unpack_from('<I', data, 12)[0]
            linear = frame_end + (-(frame_end - 4) & 7)
            fields, end = {'linear': (linear, 3), 'angular': (linear + 24, 3)}, linear + 48
        else:
            return None
    except (ValueError, struct.error):
        return None
    if not 0 <= len(data) - end <= 3:  # CDR may pad the end to 4 bytes
        return None
    return fields


def _rosbags_floats(message, msgtype: str) -> dict[str, np.ndarray]:
    if msgtype == JOINT_STATE:
        return {name: np.asarray(getattr(message, name), dtype=np.float64)
                for name in _FLOAT_FIELDS[msgtype]}
    return {name: np.array([getattr(message.accel, name).x, getattr(message.accel, name).y,
                            getattr(message.accel, name).z]) for name in _FLOAT_FIELDS[msgtype]}


def decode_floats(raw: RawTopic) -> tuple[np.ndarray, dict[str, np.ndarray], object]:
    """(stamps ns (N,), {field: (N, k) float64}, first message) of a JointState or
    AccelStamped topic, in bulk where the layout allows and message by message otherwise."""
    n = len(raw)
    fields = _FLOAT_FIELDS[raw.msgtype]
    stamps = np.zeros(n, np.int64)
    if n == 0:
        return stamps, {name: np.zeros((0, 0)) for name in fields}, None
    first = deserialize(raw, 0)
    width = {name: len(value) for name, value in _rosbags_floats(first, raw.msgtype).items()}
    values = {name: np.full((n, width[name]), np.nan) for name in fields}
    lengths = np.fromiter((len(d) for d in raw.data), dtype=np.int64, count=n)
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        block = np.frombuffer(b''.join([raw.data[i] for i in rows]), np.uint8)
        block = block.reshape(len(rows), int(length))
        layout = _float_layout(raw.data[rows[0]], raw.msgtype)
        if layout is not None and _bulk_decode(raw, rows, block, layout, width, stamps, values):
            continue
        for i in rows:  # irregular messages: the slow, always-right path
            message = deserialize(raw, int(i))
            stamp = message.header.stamp
            stamps[i] = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
            for name, value in _rosbags_floats(message, raw.msgtype).items():
                if len(value) != width[name]:
                    raise BagError(f'{raw.topic} message {i}: {name} has {len(value)} '
                                   f'values, the first message {width[name]}')
                values[name][i] = value
    return stamps, values, first


def _bulk_decode(raw, rows, block, layout, width, stamps, values) -> bool:
    """Decode rows sharing one layout; False (nothing written) if the layout is not shared
    or does not reproduce rosbags' reading of the group's first message."""
    static = np.ones(block.shape[1], bool)
    static[4:12] = False
    for offset, count in layout.values():
        static[offset:offset + 8 * count] = False
    if not np.array_equal(block[:, static], np.broadcast_to(block[0, static],
                                                            (len(rows), int(static.sum())))):
        return False
    decoded = {name: block[:, o:o + 8 * c].copy().view('<f8') for name, (o, c) in layout.items()}
    reference = _rosbags_floats(deserialize(raw, int(rows[0])), raw.msgtype)
    for name, value in reference.items():
        if decoded[name].shape[1] != width[name] or not np.array_equal(
                decoded[name][0], value, equal_nan=True):
            return False
    sec = block[:, 4:8].copy().view('<i4')[:, 0].astype(np.int64)
    nanosec = block[:, 8:12].copy().view('<u4')[:, 0].astype(np.int64)
    stamps[rows] = sec * 1_000_000_000 + nanosec
    for name in values:
        values[name][rows] = decoded[name]
    return True


def read_joint_states(raw: RawTopic) -> JointStates:
    if raw.msgtype and raw.msgtype != JOINT_STATE:
        raise BagError(f'{raw.topic}: type {raw.msgtype}, expected {JOINT_STATE}')
    stamps, values, first = decode_floats(raw) if len(raw) else (
        np.zeros(0, np.int64), {}, None)
    empty = np.zeros((len(raw), 0))
    return JointStates(stamps, list(first.name) if first is not None else [],
                       values.get('position', empty), values.get('velocity', empty),
                       values.get('effort', empty))


def read_accel_x(raw: RawTopic) -> tuple[np.ndarray, np.ndarray]:
    """(stamps ns, accel.linear.x) of an AccelStamped topic."""
    if not len(raw):
        return np.zeros(0, np.int64), np.zeros(0)
    if raw.msgtype != ACCEL_STAMPED:
        raise BagError(f'{raw.topic}: type {raw.msgtype}, expected {ACCEL_STAMPED}')
    stamps, values, _ = decode_floats(raw)
    return stamps, values['linear'][:, 0]


@dataclass
class Status:
    """One DiagnosticStatus, as plain Python."""

    level: int
    message: str
    values: dict[str, str]


def read_diagnostics(raw: RawTopic) -> list[tuple[int, dict[str, Status]]]:
    """(stamp ns, {status name: Status}) of every message of a DiagnosticArray topic.

    Periodic repeats (same bytes after the stamp) are not deserialised again: they share
    the statuses of the message they repeat, with their own stamp.
    """
    changes = []
    previous = None
    for i, data in enumerate(raw.data):
        body = data[12:]
        if body == previous and changes:
            changes.append((stamp_ns_of_cdr(data), changes[-1][1]))
            continue
        previous = body
        message = deserialize(raw, i)
        statuses = {s.name: Status(int.from_bytes(bytes(s.level), 'little')
                                   if isinstance(s.level, (bytes, bytearray)) else int(s.level),
                                   s.message, {kv.key: kv.value for kv in s.values})
                    for s in message.status}
        changes.append((stamps_ns(message.header), statuses))
    return changes
