"""Writing a rosbag2 (format version 9, MCAP storage) from serialised messages; no rclpy.

rosbags does the file format: ``metadata.yaml`` with the fields rosbag2 of Jazzy writes,
an ``.mcap`` file with ``ros2msg`` schemas (with their dependencies) and ``cdr`` channels,
zstd-compressed chunks of 1 MiB (``CompressionMode.STORAGE``: the compression is inside
the MCAP chunks, so ``metadata.yaml`` says no file/message compression, as rosbag2 does).
Every chunk carries the CRC32 of its uncompressed records (rosbags writes 0, i.e. none;
:func:`_write_chunk_crcs` fills it in), so readers can tell a corrupt chunk.

Writing runs on its own thread behind a bounded queue: the subscription callbacks only
append bytes, so compressing a chunk or a slow disk never stalls the executor. When the
queue is full, a live writer (the recorder: ``wait_when_full=False``) drops what does not
fit and counts it; an offline writer (the default: a simulated bag, ``recover``, a copy)
waits for room, since nothing is lost by waiting there. The first write error (a full
disk) stops the writing: :attr:`BagWriter.failure` says so at once, and
:meth:`BagWriter.close` truncates the file to its last complete record (readable by every
reader of the project, ``recover`` closes it) and raises :class:`BagWriteError` with one
line naming the path, the cause and what the bag still holds.
"""

from __future__ import annotations

import os
import queue
import shutil
import struct
import threading
import time
import zlib
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from sil_bag.reader import walk_records
from sil_bag.topics import jazzy_typestore
from sil_common.contract import SAMPLE_QOS_DEPTH, SAMPLE_QOS_DURABILITY
from sil_common.diagnostics import (
    DIAGNOSTICS_QOS_DEPTH,
    DIAGNOSTICS_QOS_DURABILITY,
    DIAGNOSTICS_TOPIC,
)
from sil_common.parameters import load_yaml

ROSBAG2_VERSION = 9  # what rosbag2 of Jazzy writes
# A closed chunk sits in the file object's buffer until flushed; flushing this often bounds
# what a SIGKILL can lose to the open chunk plus this much.
FLUSH_PERIOD_S = 0.2
# Messages waiting for the writer thread at most: 7 s of the graph's 13 per-sample topics
# at 1 kHz (~30 MB); beyond it messages are dropped and counted, never queued without end.
MAX_QUEUE_MESSAGES = 100_000
# MCAP chunk record: opcode (1), length (8), message start/end time and uncompressed size
# (3 x 8), then the uint32 CRC of the uncompressed records.
_CHUNK_CRC_OFFSET = 1 + 8 + 24
# What a directory given to --overwrite may hold to count as a bag.
_BAG_ENTRY_SUFFIXES = ('.mcap', '.yaml', '.yaml.tmp')


class BagWriteError(OSError):
    """The bag cannot be created or written; the message (one line) names the path."""


# RMW_DURATION_INFINITE as the RMW reports a default (unset) deadline, lifespan and lease
# duration of a discovered publisher, so as rosbag2 records them (rosbag2_storage qos.cpp)
INFINITE = QosTime(sec=9223372036, nsec=854775807)


def sample_qos(depth: int = SAMPLE_QOS_DEPTH,
               durability: str = SAMPLE_QOS_DURABILITY) -> Qos:
    """The offered QoS of the contract's publishers (SAMPLE_QOS), as metadata.yaml holds it."""
    return Qos(history=QosHistory.KEEP_LAST, depth=depth,
               reliability=QosReliability.RELIABLE,
               durability=QosDurability[durability],
               deadline=INFINITE, lifespan=INFINITE, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=INFINITE, avoid_ros_namespace_conventions=False)


def offered_qos(topic: str, depth: int = SAMPLE_QOS_DEPTH) -> Qos:
    """What the graph's publishers of ``topic`` offer: SAMPLE_QOS, but /diagnostics as
    diagnostic_updater offers it (reliable, volatile, keep last 1)."""
    if topic == DIAGNOSTICS_TOPIC:
        return sample_qos(DIAGNOSTICS_QOS_DEPTH, DIAGNOSTICS_QOS_DURABILITY)
    return sample_qos(depth)


def _cause(error: BaseException) -> str:
    """An OSError as its strerror (``No space left on device``), anything else its text."""
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return str(error).splitlines()[0] if str(error) else type(error).__name__


def is_bag(path: Path) -> bool:
    """A .mcap file, or a directory holding nothing but metadata.yaml and .mcap files."""
    if path.is_file():
        return path.suffix == '.mcap'
    if not path.is_dir() or path.is_symlink():
        return False
    return all(entry.is_file() and entry.name.endswith(_BAG_ENTRY_SUFFIXES)
               for entry in path.iterdir())


def prepare_bag_path(path: Path, overwrite: bool) -> None:
    """Refuse an existing bag unless ``overwrite``; then the old one is removed. Only a
    bag is ever removed (``-o ~ --overwrite`` must not delete a home directory)."""
    try:
        if path.exists() or path.is_symlink():
            if not overwrite:
                raise BagWriteError(f'{path}: exists already; give --overwrite to replace it')
            if not is_bag(path):
                raise BagWriteError(f'{path}: is not a bag (only a directory of metadata.yaml '
                                    f'and .mcap files, or a .mcap file, is replaced); not '
                                    f'removed')
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink()
        path.parent.mkdir(parents=True, exist_ok=True)
    except BagWriteError:
        raise
    except OSError as error:
        raise BagWriteError(f'{path}: cannot create the bag: {_cause(error)}') from None


def _write_chunk_crcs(storage) -> None:
    """Make rosbags' MCAP storage write the CRC32 of every chunk (it writes 0).

    The CRC is computed on the chunk's uncompressed records before rosbags compresses and
    writes them, and patched into the chunk record it has just written.
    """
    close_chunk = storage.close_chunk

    def close_chunk_with_crc() -> None:
        crc = zlib.crc32(storage.chunk.bio.getbuffer())
        start = storage.bio.tell()
        close_chunk()
        end = storage.bio.tell()
        storage.bio.seek(start + _CHUNK_CRC_OFFSET)
        storage.bio.write(struct.pack('<I', crc))
        storage.bio.seek(end)

    storage.close_chunk = close_chunk_with_crc


class BagWriter:
    """A rosbag2 MCAP bag written from a background thread.

    ``write(topic, log_time_ns, data)`` may be called from any thread and only enqueues
    (False: not queued - dropped, counted in ``dropped``, or writing has failed);
    ``close()`` drains the queue, writes the summary and ``metadata.yaml``.
    ``wait_when_full``: with the queue full (``max_queue`` messages), ``write`` waits until
    the writing thread has made room (True, the default: an offline writer, which loses
    nothing so) or drops and counts (False: a live recorder, whose callbacks must never
    block the executor). A simulated 40 s bag written without waiting had lost about half
    of its samples on a loaded machine (20 752 of 40 000 measurements), silently.
    """

    def __init__(self, path: Path | str, topics: Mapping[str, str], *, overwrite: bool = False,
                 qos_depth: int = SAMPLE_QOS_DEPTH, custom_data: Mapping[str, str] | None = None,
                 max_queue: int = MAX_QUEUE_MESSAGES, wait_when_full: bool = True):
        self.path = Path(path)
        prepare_bag_path(self.path, overwrite)
        typestore = jazzy_typestore()
        self._writer = Writer(self.path, version=ROSBAG2_VERSION,
                              storage_plugin=StoragePlugin.MCAP)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        try:
            self._writer.open()
        except Exception as error:  # rosbags raises WriterError or OSError here
            raise BagWriteError(f'{self.path}: cannot create the bag: {_cause(error)}') from None
        self.mcap_path = Path(self._writer.storage.path)
        _write_chunk_crcs(self._writer.storage)
        self._connections = {
            topic: self._writer.add_connection(topic, msgtype, typestore=typestore,
                                               offered_qos_profiles=[offered_qos(topic, qos_depth)])
            for topic, msgtype in topics.items()}
        self.max_queue = int(max_queue)
        self.wait_when_full = wait_when_full
        self._queue: queue.SimpleQueue = queue.SimpleQueue()   # lists of messages
        self._queued = 0                          # messages in the queue
        self._count_lock = threading.Lock()
        self._room = threading.Condition(self._count_lock)    # the writing thread took some
        self.dropped: Counter[str] = Counter()   # topic -> messages the full queue refused
        self.failure: str | None = None          # one line, set at the first write error
        self.written = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
        self._thread.start()

    def write(self, topic: str, log_time_ns: int, data: bytes) -> bool:
        return self.write_many([(topic, log_time_ns, data)]) == 1

    def write_many(self, items: list[tuple[str, int, bytes]]) -> int:
        """``write`` for a batch of ``(topic, log_time_ns, data)``, queued as one item (one
        wake-up of the writing thread instead of one per message); the number queued
        (with ``wait_when_full`` False the rest dropped and counted as ``write`` does)."""
        if self.failure is not None or not items:
            return 0
        if self.wait_when_full:
            with self._room:
                # a batch larger than the whole queue goes in once the queue is empty
                while (self._queued and self._queued + len(items) > self.max_queue
                       and self.failure is None and self._thread.is_alive()):
                    self._room.wait(FLUSH_PERIOD_S)
            if self.failure is not None:
                return 0
        else:
            room = self.max_queue - self._queued
            if room < len(items):
                for topic, _, _ in items[max(room, 0):]:
                    self.dropped[topic] += 1
                items = items[:max(room, 0)]
        if items:
            with self._count_lock:
                self._queued += len(items)
            self._queue.put(items)
        return len(items)

    def backlog(self) -> int:
        """Messages received but not yet handed to the file format (approximate)."""
        return self._queued

    def _run(self) -> None:
        connections = self._connections
        writer = self._writer
        next_flush = time.monotonic() + FLUSH_PERIOD_S
        try:
            while True:
                try:
                    item = self._queue.get(timeout=FLUSH_PERIOD_S)
                except queue.Empty:
                    item = ()
                if item is None:  # close() sentinel: everything before it is written
                    break
                for topic, log_time_ns, data in item:
                    writer.write(connections[topic], log_time_ns, data)
                    self.written += 1
                if item:
                    with self._room:
                        self._queued -= len(item)
                        self._room.notify_all()
                now = time.monotonic()
                if now >= next_flush:
                    # rosbags' MCAP storage writes a chunk to its file object only when the
                    # chunk is complete, so a flush never leaves half a chunk behind.
                    writer.storage.bio.flush()
                    next_flush = now + FLUSH_PERIOD_S
        except BaseException as error:  # the thread must not die silently
            self.failure = f'{self.path}: writing failed: {_cause(error)}'
            with self._room:
                self._room.notify_all()     # a write waiting for room: it fails at once

    def close(self) -> None:
        """Write everything queued, the MCAP summary and metadata.yaml. Idempotent.

        After a write error: the file is cut to its last complete record and
        BagWriteError says what it still holds."""
        if self._closed:
            return
        self._closed = True
        if self._thread.is_alive():   # else it stopped at a write error
            self._queue.put(None)
            self._thread.join()
        if self.failure is None:
            try:
                self._writer.close()
                write_jazzy_metadata(self.path)
                return
            except Exception as error:  # noqa: BLE001 - e.g. the summary on a full disk
                self.failure = f'{self.path}: closing failed: {_cause(error)}'
        raise BagWriteError(f'{self.failure}; {self._salvage()}')

    def _salvage(self) -> str:
        """Cut the .mcap after its last complete record; what it holds, as text."""
        try:
            self._writer.abort()
        except OSError:
            pass          # the buffered tail could not be flushed either
        try:
            messages, last_ns = cut_to_complete_records(self.mcap_path)
        except OSError as error:
            return f'the bag could not be cut to its readable part: {_cause(error)}'
        if not messages:
            return 'the bag holds no readable message'
        return (f'the bag holds the {messages} messages up to t = {last_ns / 1e9:.3f} s '
                f'(readable, not closed: `recover` rewrites it as a closed bag)')

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# metadata.yaml as rosbag2 of Jazzy encodes BagMetadata (rosbag2_storage/yaml.hpp, branch
# jazzy): its key order at every level; values as rosbags computed them
_BAG_KEYS = ('version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
             'topics_with_message_count', 'compression_format', 'compression_mode',
             'relative_file_paths', 'files', 'custom_data', 'ros_distro')
_TOPIC_KEYS = ('name', 'type', 'serialization_format', 'offered_qos_profiles',
               'type_description_hash')
_QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
             'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
_FILE_KEYS = ('path', 'starting_time', 'duration', 'message_count')
_TIME_KEYS = ('sec', 'nsec')


class _Rosbag2Dumper(yaml.SafeDumper):
    """yaml-cpp's look: sequences indented under their key, null as ~, empty string as \"\"."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)


_Rosbag2Dumper.add_representer(type(None), lambda d, _: d.represent_scalar(
    'tag:yaml.org,2002:null', '~'))
_Rosbag2Dumper.add_representer(str, lambda d, text: d.represent_scalar(
    'tag:yaml.org,2002:str', text, style='"' if text == '' else None))


def _ordered(mapping: Mapping, keys: tuple[str, ...]) -> dict:
    return {key: mapping[key] for key in keys if key in mapping} | {
        key: value for key, value in mapping.items() if key not in keys}


def write_jazzy_metadata(bag: Path | str, ros_distro: str | None = None) -> None:
    """Rewrite the bag's metadata.yaml, written by rosbags, as rosbag2 of Jazzy writes it.

    rosbags leaves ``ros_distro: rosbags`` (rosbag2 writes $ROS_DISTRO: the graph runs on
    Jazzy, whose message definitions and RIHS01 type hashes the bag holds) and sorts every
    mapping; the fields are put in rosbag2's order. The rest (version 9, type hashes,
    offered QoS as strings, custom_data, files with durations and counts) is rosbags' own.
    """
    path = Path(bag) / 'metadata.yaml'
    document = load_yaml(path.read_text())
    info = document['rosbag2_bagfile_information']
    info['ros_distro'] = ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy'
    topics = []
    for entry in info.get('topics_with_message_count', []):
        topic = _ordered(entry['topic_metadata'], _TOPIC_KEYS)
        topic['offered_qos_profiles'] = [
            {key: _ordered(value, _TIME_KEYS) if isinstance(value, dict) else value
             for key, value in _ordered(q, _QOS_KEYS).items()}
            for q in topic.get('offered_qos_profiles') or []]
        topics.append({'topic_metadata': topic, 'message_count': entry['message_count']})
    info['topics_with_message_count'] = topics
    info['files'] = [_ordered(f, _FILE_KEYS) for f in info.get('files', [])]
    text = yaml.dump({'rosbag2_bagfile_information': _ordered(info, _BAG_KEYS)},
                     Dumper=_Rosbag2Dumper, sort_keys=False, default_flow_style=False,
                     width=1 << 16)
    temporary = path.with_suffix('.yaml.tmp')
    temporary.write_text(text)
    temporary.replace(path)


@dataclass
class TopicGaps:
    """Per-topic bookkeeping of stamps: counts, gaps and disorder, in samples."""

    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    missing: int = 0        # samples skipped between consecutive stamps
    out_of_order: int = 0   # stamps not after the previous one (duplicates included)
    gaps: list[tuple[int, int]] = field(default_factory=list)  # first few (after, before) ns


class GapCounter:
    """Counts missing samples by stamp on per-sample topics (stamps are exactly k*Ts)."""

    MAX_GAPS_KEPT = 10

    def __init__(self, sample_time_ns: int, topics):
        self.sample_time_ns = int(sample_time_ns)
        self.topics = {topic: TopicGaps() for topic in topics}

    def add(self, topic: str, stamp_ns: int) -> None:
        gaps = self.topics.get(topic)
        if gaps is None:
            return
        gaps.count += 1
        last = gaps.last_ns
        if last is None:
            gaps.first_ns = gaps.last_ns = stamp_ns
            return
        step = stamp_ns - last
        if step <= 0:
            gaps.out_of_order += 1
            return
        if step != self.sample_time_ns:
            skipped = round(step / self.sample_time_ns) - 1
            if skipped > 0:
                gaps.missing += skipped
                if len(gaps.gaps) < self.MAX_GAPS_KEPT:
                    gaps.gaps.append((last, stamp_ns))
        gaps.last_ns = stamp_ns

    def total_missing(self) -> int:
        """Gaps inside every stream plus samples a stream lacks at its start or end compared
        with the other per-sample streams (a lost tail is a gap too)."""
        return sum(self.missing_of(topic) for topic in self.topics)

    def _span(self) -> tuple[int, int] | None:
        seen = [g for g in self.topics.values() if g.count]
        if not seen:
            return None
        return min(g.first_ns for g in seen), max(g.last_ns for g in seen)

    def missing_of(self, topic: str) -> int:
        gaps = self.topics[topic]
        span = self._span()
        if span is None:
            return 0
        if not gaps.count:
            return (span[1] - span[0]) // self.sample_time_ns + 1
        head = (gaps.first_ns - span[0]) // self.sample_time_ns
        tail = (span[1] - gaps.last_ns) // self.sample_time_ns
        return gaps.missing + head + tail

    def report(self) -> list[str]:
        """One line per per-sample topic, for the recorder's exit report."""
        lines = []
        for topic, gaps in sorted(self.topics.items()):
            missing = self.missing_of(topic)
            line = (f'{topic}: {gaps.count} messages, {missing} missing, '
                    f'{gaps.out_of_order} out of order')
            if gaps.gaps:
                first = ', '.join(f'({a / 1e9:.3f}, {b / 1e9:.3f}) s' for a, b in gaps.gaps[:3])
                line += f'; first gaps between {first}'
            lines.append(line)
        return lines


def cut_to_complete_records(mcap_path: Path | str) -> tuple[int, int]:
    """Truncate an MCAP file after its last complete record (a write that failed halfway
    leaves a partial one; cutting it also gives the space back on a full disk).

    Returns (messages the file still holds, last log time ns of them, 0 if none)."""
    messages, last_ns, cut = 0, 0, None
    with Path(mcap_path).open('r+b') as stream:
        for _, record, end in walk_records(stream):
            inner = [record]
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception:  # noqa: BLE001 - a bad chunk holds nothing readable
                    inner = []
            for item in inner:
                if isinstance(item, Message):
                    messages += 1
                    last_ns = max(last_ns, item.log_time)
            cut = end
        if cut is not None:
            stream.truncate(cut)
    return messages, last_ns
