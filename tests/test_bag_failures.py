"""A recorder that never fails silently, and bags that say when they are damaged.

- a full disk (a 1 MB tmpfs the test mounts; an injected write error where mounting is
  not allowed): the recorder stops with one line naming the bag and the cause, exits 1,
  and what it wrote before is read back message by message equal to what was published;
- a flipped byte in a chunk: every reader names the corrupt chunk, reads the others
  (equal to a clean read without that chunk's messages), analyze exits 1 with the note;
- the bounded queue drops and counts instead of growing; dropping makes the exit status 1;
- ``--overwrite`` removes only a bag; ``-o`` where nothing can be created is one line.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rosbags.rosbag2 import Reader as RosbagsReader
from test_bag_support import SAMPLE_TIME_NS, recorder_command, write_synthetic_bag

from sil_bag.reader import CORRUPT_CHUNK, read_bag, read_joint_states, walk_records
from sil_bag.synthetic import contract_messages, values_of
from sil_bag.topics import contract_topics, message_class
from sil_bag.writer import BagWriteError, BagWriter, prepare_bag_path
from sil_common import contract
from sil_common.diagnostics import DIAGNOSTICS_TOPIC
from sil_common.ros import SAMPLE_QOS, make_executor

MEASUREMENT = contract.MEASUREMENT


def _env():
    return dict(os.environ, PYTHONUNBUFFERED='1')


@pytest.fixture()
def small_disk(tmp_path):
    """A 1 MB tmpfs mounted for the test (skips where mounting is not allowed)."""
    mount = tmp_path / 'small'
    mount.mkdir()
    result = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=1m', 'tmpfs', str(mount)],
                            capture_output=True, text=True)
    if result.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here ({result.stderr.strip()}); the injected '
                    'write error test covers the writer')
    try:
        yield mount
    finally:
        subprocess.run(['umount', '-l', str(mount)], check=False)


def _publish_until_exit(process: subprocess.Popen, samples: int) -> dict[str, dict[int, object]]:
    """Publish contract messages of ``samples`` samples while the recorder lives."""
    types = contract_topics(contract.n_observers(3, 3))   # what the recorder records
    node = rclpy.create_node('bag_failure_publisher')
    executor = make_executor()
    executor.add_node(node)
    published: dict[str, dict[int, object]] = {t: {} for t in types}
    try:
        pubs = {t: node.create_publisher(message_class(types[t]), t, SAMPLE_QOS) for t in types}
        deadline = time.monotonic() + 30
        while not all(p.get_subscription_count() for p in pubs.values()):
            assert time.monotonic() < deadline and process.poll() is None, 'no recorder'
            executor.spin_once(timeout_sec=0.05)
        for k in range(samples):
            if process.poll() is not None:
                break
            for topic, message in contract_messages(k, SAMPLE_TIME_NS).items():
                if topic not in pubs:        # /clock: not recorded
                    continue
                pubs[topic].publish(message)
                published[topic][k * SAMPLE_TIME_NS] = message
            if k % 200 == 199:       # flow control; a recorder that stopped acknowledges nothing
                for p in pubs.values():
                    p.wait_for_all_acked(rclpy.duration.Duration(seconds=2))
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    return published


def _check_prefix_equals_published(bag_path: Path, published) -> int:
    """Every message the bag holds is the published one of its stamp; returns the count."""
    bag = read_bag(bag_path)
    assert not bag.complete and any('not closed properly' in n for n in bag.notes), bag.notes
    states = read_joint_states(bag.raw(MEASUREMENT))
    assert len(states.stamp_ns) > 0
    for stamp, velocity in zip(states.stamp_ns, states.velocity, strict=True):
        k = int(stamp) // SAMPLE_TIME_NS
        assert int(stamp) in published[MEASUREMENT]
        np.testing.assert_array_equal(velocity, values_of(MEASUREMENT, k, 3))
    # stamps of every topic form one run from the first sample, no holes
    for topic, raw in bag.topics.items():
        if topic == DIAGNOSTICS_TOPIC:    # the recorder's own health, ~1 Hz: not per sample
            continue
        k = raw.log_time_ns // SAMPLE_TIME_NS
        assert np.array_equal(k, np.arange(len(k))), topic
    return sum(len(raw) for raw in bag.topics.values())


def test_full_disk_stops_the_recorder_with_one_line_and_a_readable_bag(small_disk, tmp_path):
    bag = small_disk / 'bag'
    recorder = subprocess.Popen(recorder_command(bag), env=_env(), text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    rclpy.init()
    try:
        published = _publish_until_exit(recorder, samples=20_000)
    finally:
        rclpy.shutdown()
    if recorder.poll() is None:
        recorder.send_signal(2)
    out, err = recorder.communicate(timeout=60)
    assert recorder.returncode == 1, (out, err)
    errors = [line for line in err.splitlines() if line.startswith('error:')]
    assert len(errors) == 1 and 'Traceback' not in err, err
    assert str(bag) in errors[0] and 'No space left on device' in errors[0], errors[0]
    assert 'readable' in errors[0]
    held = _check_prefix_equals_published(bag, published)
    assert held > 1000
    # the file ends at a record boundary: the partial chunk was cut (space given back)
    mcap = bag / 'bag.mcap'
    with mcap.open('rb') as stream:
        ends = [end for _, _, end in walk_records(stream)]
    assert ends[-1] == mcap.stat().st_size
    print(f'1 MB tmpfs: the bag holds {held} messages of '
          f'{sum(len(v) for v in published.values())} published')


class _FullDisk:
    """A file object that refuses to write past ``room`` bytes (errno ENOSPC)."""

    def __init__(self, file, room: int):
        self.file, self.room = file, room

    def write(self, data):
        if self.file.tell() + len(data) > self.room:
            head = self.room - self.file.tell()
            if head > 0:
                self.file.write(bytes(data)[:head])
            raise OSError(28, 'No space left on device')
        return self.file.write(data)

    def __getattr__(self, name):
        return getattr(self.file, name)


def test_injected_write_error_is_one_line_and_the_bag_prefix_is_readable(tmp_path):
    writer = BagWriter(tmp_path / 'bag', {MEASUREMENT: 'sensor_msgs/msg/JointState'})
    storage = writer._writer.storage
    storage.bio = _FullDisk(storage.bio, room=700_000)
    from sil_common import cdr
    accepted = 0
    for k in range(60_000):
        data = cdr.encode_joint_state(k * SAMPLE_TIME_NS, contract.story_names(3),
                                      velocity=values_of(MEASUREMENT, k, 3))
        accepted += writer.write(MEASUREMENT, k * SAMPLE_TIME_NS, data)
        if writer.failure:
            break
        if k % 1000 == 0:
            time.sleep(0.01)              # let the writer thread work
    deadline = time.monotonic() + 30
    while writer.failure is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert writer.failure and 'No space left on device' in writer.failure
    assert not writer.write(MEASUREMENT, 10**12, b'x')   # refused once writing has failed
    with pytest.raises(BagWriteError) as error:
        writer.close()
    text = str(error.value)
    assert len(text.splitlines()) == 1 and str(tmp_path / 'bag') in text, text
    assert 'No space left on device' in text and 'messages up to t =' in text, text
    bag = read_bag(tmp_path / 'bag')
    states = read_joint_states(bag.raw(MEASUREMENT))
    # a prefix, nothing more than was accepted (all of it when the failing write was a
    # flush of chunks already complete: seen once)
    assert 0 < len(states.stamp_ns) <= accepted
    assert np.array_equal(states.stamp_ns, np.arange(len(states.stamp_ns)) * SAMPLE_TIME_NS)
    for k in (0, len(states.stamp_ns) - 1):
        np.testing.assert_array_equal(states.velocity[k], values_of(MEASUREMENT, k, 3))
    assert f'the bag holds the {len(states.stamp_ns)} messages' in text


def _chunk_spans(mcap: Path) -> list[tuple[int, int]]:
    from mcap.records import Chunk
    with mcap.open('rb') as stream:
        return [(s, e) for s, r, e in walk_records(stream) if isinstance(r, Chunk)]


@pytest.fixture()
def corrupt_bag(tmp_path):
    """A 3000-sample bag (4 chunks) with one byte flipped inside chunk 2's data, and the
    clean copy's messages."""
    write_synthetic_bag(tmp_path / 'bag', range(3000))
    clean = read_bag(tmp_path / 'bag')
    mcap = tmp_path / 'bag' / 'bag.mcap'
    spans = _chunk_spans(mcap)
    assert len(spans) >= 3
    start, end = spans[1]
    data = bytearray(mcap.read_bytes())
    # what that chunk holds, from the intact file by the mcap library: (topic, log time)
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    with mcap.open('rb') as stream:
        records = list(StreamReader(stream, emit_chunks=True).records)
    topics = {r.id: r.topic for r in records if isinstance(r, Channel)}
    chunk = [r for r in records if isinstance(r, Chunk)][1]
    held = [(topics[m.channel_id], m.log_time) for m in breakup_chunk(chunk, validate_crc=True)
            if isinstance(m, Message)]
    data[(start + end) // 2] ^= 0x40
    mcap.write_bytes(bytes(data))
    return tmp_path / 'bag', clean, start, held


def test_a_corrupt_chunk_is_named_and_the_other_chunks_are_read(corrupt_bag):
    path, clean, offset, held = corrupt_bag
    # the CRC is really in the file: both libraries refuse the chunk on their own
    from mcap.reader import make_reader
    with (path / 'bag.mcap').open('rb') as stream, pytest.raises(Exception, match='crc'):
        list(make_reader(stream, validate_crcs=True).iter_messages())
    with RosbagsReader(path) as reader, pytest.raises(Exception, match='checksum'):
        list(reader.messages())
    bag = read_bag(path)
    notes = [n for n in bag.notes if CORRUPT_CHUNK in n]
    assert len(notes) == 1 and f'at byte {offset}' in notes[0], bag.notes
    assert len(bag.corrupt_chunks) == 1 and len(held) > 1000
    for topic, raw in clean.topics.items():
        lost = {t for name, t in held if name == topic}
        inside = np.isin(raw.log_time_ns, list(lost))
        got = bag.raw(topic)
        assert np.array_equal(got.log_time_ns, raw.log_time_ns[~inside]), topic
        assert got.data == [d for d, i in zip(raw.data, inside, strict=True) if not i], topic
    read = sum(len(r) for r in bag.topics.values())
    assert f'read {read} messages' in notes[0]
    assert 0 < read < sum(len(r) for r in clean.topics.values())


def test_analyze_and_plot_print_the_note_and_exit_1(tmp_path, capsys):
    from building_sim.scenario import load_scenario
    from fdi_evaluation.cli import analyze_main, plot_main
    from fdi_evaluation.simulated_bag import write_simulated_bag
    from sil_common.parameters import load_parameters
    scenario = load_scenario('elcentro').replace(duration_s=3.0)
    path = write_simulated_bag(tmp_path / 'bag', load_parameters(), scenario)
    mcap = next(Path(path).glob('*.mcap'))
    offset, end = _chunk_spans(mcap)[1]
    data = bytearray(mcap.read_bytes())
    data[(offset + end) // 2] ^= 0x40
    mcap.write_bytes(bytes(data))
    assert analyze_main([str(path)]) == 1
    out = capsys.readouterr()
    assert f'{CORRUPT_CHUNK} at byte {offset}' in out.out + out.err
    assert plot_main([str(path), '-o', str(tmp_path / 'figures')]) == 1
    out = capsys.readouterr()
    assert f'{CORRUPT_CHUNK} at byte {offset}' in out.out + out.err


def test_replay_and_recover_warn_about_the_corrupt_chunk(corrupt_bag, tmp_path, capsys):
    from sil_bag.cli import recover_main
    path, _, offset, _ = corrupt_bag
    assert recover_main([str(path), '-o', str(tmp_path / 'recovered')]) == 0
    assert f'{CORRUPT_CHUNK} at byte {offset}' in capsys.readouterr().out
    assert not read_bag(tmp_path / 'recovered').notes     # the copy is whole and verified


def test_full_queue_drops_and_counts_instead_of_growing(tmp_path):
    """The live writer (the recorder's)."""
    writer = BagWriter(tmp_path / 'bag', {MEASUREMENT: 'sensor_msgs/msg/JointState'},
                       max_queue=100, wait_when_full=False)
    release = __import__('threading').Event()
    original = writer._writer.write
    writer._writer.write = lambda *a: (release.wait(), original(*a))   # a stalled disk
    from sil_common import cdr
    results = [writer.write(MEASUREMENT, k * SAMPLE_TIME_NS, cdr.encode_joint_state(
        k * SAMPLE_TIME_NS, contract.story_names(3), velocity=[0.0] * 3)) for k in range(500)]
    assert writer.backlog() <= 100
    assert results.count(False) == writer.dropped[MEASUREMENT] >= 399
    release.set()
    writer.close()
    assert len(read_bag(tmp_path / 'bag').raw(MEASUREMENT)) == results.count(True)


def test_an_offline_writer_waits_for_room_and_loses_nothing(tmp_path):
    """The default (a simulated bag, recover, a copy): a full queue makes ``write`` wait
    for the writing thread, nothing is dropped; a write error ends the wait at once."""
    import threading
    writer = BagWriter(tmp_path / 'bag', {MEASUREMENT: 'sensor_msgs/msg/JointState'},
                       max_queue=100)
    release = threading.Event()
    original = writer._writer.write
    writer._writer.write = lambda *a: (release.wait(), original(*a))   # a stalled disk
    from sil_common import cdr
    messages = [cdr.encode_joint_state(k * SAMPLE_TIME_NS, contract.story_names(3),
                                       velocity=[float(k), 0.0, 0.0]) for k in range(500)]
    results = []
    producer = threading.Thread(target=lambda: results.extend(
        writer.write(MEASUREMENT, k * SAMPLE_TIME_NS, m) for k, m in enumerate(messages)))
    producer.start()
    time.sleep(0.5)
    assert producer.is_alive() and writer.backlog() <= 100    # waiting, not dropping
    release.set()
    producer.join(30)
    writer.close()
    assert results == [True] * 500 and not writer.dropped
    assert read_bag(tmp_path / 'bag').raw(MEASUREMENT).data == messages   # all, in order

    failing = BagWriter(tmp_path / 'full', {MEASUREMENT: 'sensor_msgs/msg/JointState'},
                        max_queue=10)
    failing._writer.write = lambda *a: (time.sleep(0.2), (_ for _ in ()).throw(
        OSError(28, 'No space left on device')))
    started = time.monotonic()
    accepted = sum(failing.write(MEASUREMENT, k * SAMPLE_TIME_NS, messages[k])
                   for k in range(100))
    assert accepted < 100 and time.monotonic() - started < 10
    assert 'No space left on device' in failing.failure
    with pytest.raises(BagWriteError):
        failing.close()


def test_recorder_exits_1_naming_what_it_dropped(tmp_path, capfd):
    from ros_harness import ros_graph, spin_until

    from sil_bag.nodes.recorder import Recorder
    with ros_graph() as executor:
        recorder = Recorder(tmp_path / 'bag', {MEASUREMENT: 'sensor_msgs/msg/JointState'},
                            overwrite=False)
        recorder.writer.max_queue = 0           # nothing fits: every message is dropped
        node = rclpy.create_node('drop_test_publisher')
        publisher = node.create_publisher(message_class('sensor_msgs/msg/JointState'),
                                          MEASUREMENT, SAMPLE_QOS)
        executor.add_node(recorder)
        executor.add_node(node)
        spin_until(executor, lambda: publisher.get_subscription_count() >= 1, 30)
        for k in range(20):
            publisher.publish(contract_messages(k, SAMPLE_TIME_NS)[MEASUREMENT])
        spin_until(executor, lambda: sum(recorder.writer.dropped.values()) >= 20, 30)
        assert recorder.close() == 1
    err = capfd.readouterr().err
    assert 'dropped 20 messages' in err and f'{MEASUREMENT} 20' in err, err


def test_recorder_announces_its_progress_only_once_every_topic_has_a_publisher(tmp_path):
    """--await-publishers (run_sil.py's recorder): /recorder/progress, which the plant waits
    for before its first sample, appears only when each recorded topic's reader has matched
    a publisher - the readers' side of the match, which the plant's counts do not see."""
    from ros_harness import ros_graph, spin_until

    from sil_bag.nodes.recorder import Recorder
    joint_state = message_class('sensor_msgs/msg/JointState')
    topics = {MEASUREMENT: 'sensor_msgs/msg/JointState',
              contract.STATE: 'sensor_msgs/msg/JointState'}

    def spin_for(executor, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)

    with ros_graph() as executor:
        recorder = Recorder(tmp_path / 'bag', topics, overwrite=False, await_publishers=True)
        node = rclpy.create_node('await_test_publisher')
        executor.add_node(recorder)
        executor.add_node(node)
        spin_for(executor, 0.5)
        assert sorted(recorder.unmatched_topics()) == sorted(topics)
        assert node.count_publishers(contract.RECORDER_PROGRESS) == 0
        node.create_publisher(joint_state, MEASUREMENT, SAMPLE_QOS)
        spin_until(executor, lambda: recorder.unmatched_topics() == [contract.STATE], 30)
        spin_for(executor, 0.5)
        assert recorder.progress is None
        assert node.count_publishers(contract.RECORDER_PROGRESS) == 0
        node.create_publisher(joint_state, contract.STATE, SAMPLE_QOS)
        spin_until(executor, lambda: node.count_publishers(contract.RECORDER_PROGRESS) == 1, 30)
        assert recorder.unmatched_topics() == []
        assert recorder.close() == 0


@pytest.mark.parametrize('residual_topics', [[contract.RESIDUALS],
                                             [contract.residual_topic(1),
                                              contract.residual_topic(2)]],
                         ids=['one-node bank', 'eight-node form'])
def test_recorder_progress_counts_the_residuals_and_never_goes_back(tmp_path, residual_topics):
    """/recorder/progress, which a lockstep plant gates on and waits for at its last sample:
    the latest stamp up to which the measurement and every residual stream that has begun
    are in the bag (the plant does not read the residuals itself); never backwards. The
    expected stamp is computed here from what was fed, stream by stream."""
    from rclpy.serialization import serialize_message
    from ros_harness import ros_graph

    from sil_bag.nodes.recorder import Recorder
    joint_state = 'sensor_msgs/msg/JointState'
    topics = {MEASUREMENT: joint_state, contract.STATE: joint_state,
              **dict.fromkeys(residual_topics, joint_state)}
    fed: dict[str, int] = {}
    published: list[int] = []

    def feed(topic, samples):
        for k in samples:
            recorder.on_message(topic, serialize_message(
                contract.joint_state(k * SAMPLE_TIME_NS, [])))
            fed[topic] = k * SAMPLE_TIME_NS
        before = recorder.progress_ns
        recorder.publish_progress()
        if recorder.progress_ns != before:
            published.append(recorder.progress_ns)

    def expected():
        paced = [fed[t] for t in [MEASUREMENT, *residual_topics] if t in fed]
        return min(paced)

    with ros_graph():
        recorder = Recorder(tmp_path / 'bag', topics, overwrite=False)
        assert recorder.progress_stamp_ns() is None
        feed(MEASUREMENT, range(5))
        assert recorder.progress_stamp_ns() == expected() == 4 * SAMPLE_TIME_NS
        feed(residual_topics[0], range(1))           # the bank's first residuals, late
        assert recorder.progress_stamp_ns() == expected() == 0
        feed(contract.STATE, range(50))              # not a paced stream
        feed(residual_topics[0], range(1, 7))
        feed(MEASUREMENT, range(5, 9))
        for topic in residual_topics[1:]:
            feed(topic, range(3))
        assert recorder.progress_stamp_ns() == expected()
        for topic in residual_topics:
            feed(topic, range(max(0, fed[topic] // SAMPLE_TIME_NS + 1), 9))
        assert recorder.progress_stamp_ns() == expected() == 8 * SAMPLE_TIME_NS
        assert recorder.close() == 0
    # strictly increasing: sorted, no stamp twice
    assert published == sorted(set(published)), published
    assert published[0] == 4 * SAMPLE_TIME_NS and published[-1] == 8 * SAMPLE_TIME_NS


@pytest.mark.parametrize('content', [['notes.txt'], ['metadata.yaml', 'sub/']])
def test_overwrite_removes_only_a_bag(tmp_path, content):
    target = tmp_path / 'home'
    target.mkdir()
    for name in content:
        if name.endswith('/'):
            (target / name).mkdir()
        else:
            (target / name).write_text('precious\n')
    with pytest.raises(BagWriteError, match='is not a bag.*not removed'):
        prepare_bag_path(target, overwrite=True)
    assert sorted(p.name for p in target.iterdir()) == sorted(n.rstrip('/') for n in content)
    write_synthetic_bag(tmp_path / 'old_bag', range(10))
    prepare_bag_path(tmp_path / 'old_bag', overwrite=True)         # a bag is replaced
    assert not (tmp_path / 'old_bag').exists()


@pytest.mark.parametrize('output, problem', [
    ('/proc/no_such_bag', 'cannot create the bag'),
    ('HOME', 'is not a bag'),
])
def test_recorder_refuses_an_output_it_cannot_use_in_one_line(output, problem, tmp_path):
    if output == 'HOME':
        output = str(tmp_path / 'home')
        Path(output).mkdir()
        (Path(output) / '.bashrc').write_text('# mine\n')
    result = subprocess.run(recorder_command(Path(output), '--overwrite'), env=_env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and problem in lines[0] and output in lines[0], result.stderr
    if output.endswith('home'):
        assert (Path(output) / '.bashrc').read_text() == '# mine\n'


def test_run_sil_exits_1_naming_the_recorder_on_a_full_disk(small_disk, tmp_path):
    scenario = tmp_path / 'long.yaml'
    scenario.write_text('duration_s: 20.0\nground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
                        'sensor_noise: {std_m_s: 1.0e-4, seed: 1}\n')
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run([sys.executable, str(root / 'scripts' / 'run_sil.py'),
                             '--scenario', str(scenario), '--bag', str(small_disk / 'bag')],
                            capture_output=True, text=True, timeout=300, env=_env())
    assert result.returncode == 1, result.stdout[-2000:] + result.stderr[-2000:]
    assert 'node recorder' in result.stderr, result.stderr
    assert 'No space left on device' in result.stdout + result.stderr
    assert 'Traceback' not in result.stdout + result.stderr
    assert read_bag(small_disk / 'bag').raw(MEASUREMENT).log_time_ns.size > 0
