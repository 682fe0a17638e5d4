"""A bag cut mid-chunk, or left by a killed recorder, is read up to its last complete
chunk, and `recover` rewrites it as a closed bag that rosbags opens."""

from __future__ import annotations

import shutil
import signal
import time

import numpy as np
import pytest
import rclpy
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.rosbag2 import Reader
from test_bag_support import (
    N_OBSERVERS,
    RECORDED,
    SAMPLE_TIME_NS,
    publish_samples,
    start_recorder,
    stop_process,
    write_synthetic_bag,
)

from sil_bag.cli import recover_main
from sil_bag.reader import BagError, read_bag, read_joint_states
from sil_bag.topics import per_sample_topics, stamp_ns_of_cdr

SAMPLES = range(0, 4000)   # ~6 MB of CDR: several 1 MiB chunks


@pytest.fixture(scope='module')
def complete_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('recovery') / 'complete'
    return path, write_synthetic_bag(path, SAMPLES)


def _chunks(mcap_path):
    with mcap_path.open('rb') as stream:
        return sorted(make_reader(stream).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)


def test_bag_cut_mid_chunk_is_read_up_to_the_last_complete_chunk(complete_bag, tmp_path):
    path, written = complete_bag
    mcap_file = path / 'complete.mcap'
    chunks = _chunks(mcap_file)
    assert len(chunks) >= 3
    middle = chunks[len(chunks) // 2]
    cut = middle.chunk_start_offset + middle.chunk_length // 2
    cut_dir = tmp_path / 'cut'
    cut_dir.mkdir()
    (cut_dir / 'cut.mcap').write_bytes(mcap_file.read_bytes()[:cut])
    bag = read_bag(cut_dir)
    assert not bag.complete and any('not closed properly' in n for n in bag.notes)
    # expected: every message of the chunks that end before the cut, taken from the
    # complete file by the mcap library's own chunk parser
    complete_chunks = sum(c.chunk_start_offset + c.chunk_length <= cut for c in chunks)
    expected: dict[int, list] = {}
    with mcap_file.open('rb') as stream:
        records = StreamReader(stream, emit_chunks=True).records
        found = [r for r in records if isinstance(r, Chunk)][:complete_chunks]
    with mcap_file.open('rb') as stream:
        channels = {c.id: c.topic for c in make_reader(stream).get_summary().channels.values()}
    for chunk in found:
        for record in breakup_chunk(chunk):
            if isinstance(record, Message):
                expected.setdefault(channels[record.channel_id], []).append(record.log_time)
    assert 0 < sum(map(len, expected.values())) < sum(map(len, written.values()))
    for topic, by_stamp in written.items():
        raw = bag.raw(topic)
        assert list(raw.log_time_ns) == sorted(expected.get(topic, [])), topic
        if topic != '/clock':
            states = read_joint_states(raw)
            assert np.array_equal(states.velocity, [by_stamp[t] for t in raw.log_time_ns])


def test_recover_rewrites_a_cut_bag_as_a_closed_one(complete_bag, tmp_path, capsys):
    path, _ = complete_bag
    chunks = _chunks(path / 'complete.mcap')
    cut = chunks[1].chunk_start_offset + 100
    (tmp_path / 'cut').mkdir()
    (tmp_path / 'cut' / 'cut.mcap').write_bytes((path / 'complete.mcap').read_bytes()[:cut])
    salvaged = read_bag(tmp_path / 'cut')
    assert recover_main([str(tmp_path / 'cut'), '-o', str(tmp_path / 'fixed')]) == 0
    assert 'recovered' in capsys.readouterr().out
    with Reader(tmp_path / 'fixed') as reader:
        got = {}
        for connection, log_time, data in reader.messages():
            got.setdefault(connection.topic, []).append((log_time, bytes(data)))
    for topic, raw in salvaged.topics.items():
        assert got[topic] == list(zip(raw.log_time_ns.tolist(), raw.data, strict=True))


def test_cut_before_the_first_chunk_is_a_one_line_error(complete_bag, tmp_path):
    path, _ = complete_bag
    (tmp_path / 'head.mcap').write_bytes((path / 'complete.mcap').read_bytes()[:40])
    with pytest.raises(BagError, match='head.mcap: truncated before its first message'):
        read_bag(tmp_path / 'head.mcap')


def test_recorder_killed_leaves_a_readable_prefix(tmp_path):
    bag = tmp_path / 'killed'
    recorder = start_recorder(bag)
    rclpy.init()
    try:
        publish_samples(SAMPLES)
    finally:
        rclpy.shutdown()
    mcap_file = bag / 'killed.mcap'
    # chunks reach the file as they fill; wait (bounded) until at least two are there
    deadline = time.monotonic() + 30
    while mcap_file.stat().st_size < 1_000_000 and time.monotonic() < deadline:
        time.sleep(0.05)
    stop_process(recorder, signal.SIGKILL)
    assert not (bag / 'metadata.yaml').exists()
    contents = read_bag(bag)
    assert not contents.complete
    lengths = set()
    for topic in per_sample_topics(N_OBSERVERS) & set(RECORDED):
        stamps = [stamp_ns_of_cdr(data) for data in contents.raw(topic).data]
        # a prefix without holes: samples 0..K-1 of every per-sample topic
        assert list(stamps) == [k * SAMPLE_TIME_NS for k in range(len(stamps))], topic
        lengths.add(len(stamps))
    assert max(lengths) > 0
    target = tmp_path / 'killed_fixed'
    assert recover_main([str(bag), '-o', str(target)]) == 0
    with Reader(target) as reader:
        assert reader.message_count == sum(len(r) for r in contents.topics.values())
    shutil.rmtree(bag)
