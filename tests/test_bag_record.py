"""Recording: a recorder subprocess records every contract topic published here; the bag
is read back with rosbags and with the mcap library (independent readers) and every
message is compared with what was published; stamps have no gaps."""

from __future__ import annotations

import signal

import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from test_bag_support import (
    N_OBSERVERS,
    RECORDED,
    SAMPLE_TIME_NS,
    fields_of,
    publish_samples,
    start_recorder,
    stop_process,
)

from sil_bag.reader import read_bag, read_joint_states
from sil_bag.topics import per_sample_topics
from sil_common import contract
from sil_common.diagnostics import DIAGNOSTICS_TOPIC
from sil_common.ros import SAMPLE_QOS

SAMPLES = range(0, 600)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """(bag path, published messages, recorder output) of one recorded run."""
    bag = tmp_path_factory.mktemp('record') / 'bag'
    recorder = start_recorder(bag)
    rclpy.init()
    try:
        # every contract topic but /diagnostics, which the recorder's own health fills
        published = publish_samples(SAMPLES, [t for t in RECORDED if t != DIAGNOSTICS_TOPIC],
                                    fault_from=300)
    finally:
        rclpy.shutdown()
    output = stop_process(recorder, signal.SIGINT)
    assert recorder.returncode == 0, output
    return bag, published, output


def test_metadata_is_what_rosbag2_of_jazzy_writes(recorded):
    bag, published, _ = recorded
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['bag.mcap']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(RECORDED)
    assert contract.CLOCK not in topics    # rosbag2 makes a clock on play; replay publishes it
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, topic in topics.items():
        metadata = topic['topic_metadata']
        assert metadata['type'] == RECORDED[name]
        assert metadata['serialization_format'] == 'cdr'
        assert metadata['type_description_hash'] == store.hash_rihs01(metadata['type'])
        assert metadata['offered_qos_profiles'][0]['reliability'] == 'reliable'
        if name == DIAGNOSTICS_TOPIC:   # the recorder's own health, QoS of diagnostic_updater
            assert metadata['offered_qos_profiles'][0]['durability'] == 'volatile'
            assert topic['message_count'] > 0
            continue
        # what the publishers offer (nodes.support.SAMPLE_QOS), so a replay offers the same
        assert metadata['offered_qos_profiles'][0]['durability'] == 'transient_local'
        assert metadata['offered_qos_profiles'][0]['depth'] == SAMPLE_QOS.depth
        assert topic['message_count'] == len(published[name])
    assert info['ros_distro'] == 'jazzy'
    assert info['message_count'] == sum(len(v) for v in published.values()) + \
        topics[DIAGNOSTICS_TOPIC]['message_count']


def test_mcap_has_ros2msg_schemas_with_dependencies_and_zstd_chunks(recorded):
    bag, _, _ = recorded
    with (bag / 'bag.mcap').open('rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary.chunk_indexes and all(c.compression == 'zstd'
                                             for c in summary.chunk_indexes)
        schemas = {s.name: s for s in summary.schemas.values()}
        assert all(s.encoding == 'ros2msg' for s in schemas.values())
        joint_state = schemas['sensor_msgs/msg/JointState'].data.decode()
        assert 'MSG: std_msgs/Header' in joint_state
        assert 'MSG: builtin_interfaces/Time' in joint_state
        assert all(c.message_encoding == 'cdr' for c in summary.channels.values())


def test_every_sample_of_every_topic_recorded_without_gaps(recorded):
    bag, published, output = recorded
    assert 'gaps: none' in output, output
    with Reader(bag) as reader:
        store = get_typestore(Stores.ROS2_JAZZY)
        stamps = {c.topic: [] for c in reader.connections}
        for connection, _, data in reader.messages():
            message = store.deserialize_cdr(data, connection.msgtype)
            stamps[connection.topic].append(fields_of(message)['stamp'])
    expected = [k * SAMPLE_TIME_NS for k in SAMPLES]
    for topic in per_sample_topics(N_OBSERVERS) & set(RECORDED):
        assert sorted(stamps[topic]) == expected, topic


def _compare(decoded: dict, published: dict, reader: str) -> None:
    for topic, by_stamp in published.items():
        got = decoded[topic]
        assert len(got) == len(by_stamp), (reader, topic)
        for fields in got:
            assert fields == fields_of(by_stamp[fields['stamp']]), (reader, topic)


def test_rosbags_reader_gives_back_every_published_message(recorded):
    bag, published, _ = recorded
    store = get_typestore(Stores.ROS2_JAZZY)
    decoded = {}
    with Reader(bag) as reader:
        for connection, _, data in reader.messages():
            message = store.deserialize_cdr(data, connection.msgtype)
            decoded.setdefault(connection.topic, []).append(fields_of(message))
    _compare(decoded, published, 'rosbags')


def test_mcap_ros2_reader_gives_back_every_published_message(recorded):
    bag, published, _ = recorded
    decoded = {}
    with (bag / 'bag.mcap').open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append(fields_of(message))
    _compare(decoded, published, 'mcap')


def test_bulk_decoding_equals_publication(recorded):
    """sil_bag.reader's bulk path: every row equals the published message."""
    bag, published, _ = recorded
    contents = read_bag(bag)
    assert contents.complete and not contents.notes
    for topic, msgtype in RECORDED.items():
        if msgtype != 'sensor_msgs/msg/JointState':
            continue
        states = read_joint_states(contents.raw(topic))
        for row, stamp in enumerate(states.stamp_ns):
            expected = fields_of(published[topic][int(stamp)])
            assert states.names == expected['name']
            for name in ('position', 'velocity', 'effort'):
                assert list(getattr(states, name)[row]) == expected[name], (topic, name)


def test_recorder_refuses_to_overwrite(recorded):
    bag, _, _ = recorded
    recorder = start_recorder(bag)
    output, _ = recorder.communicate(timeout=30)
    assert recorder.returncode == 2
    assert 'exists already' in output and str(bag) in output


def test_type_hashes_in_the_bag_are_those_of_the_ros_graph(recorded):
    """metadata.yaml's type_description_hash (from rosbags' Jazzy type store) equals the
    hash rclpy announces for the same type (what ros2 bag play checks against)."""
    from sil_bag.topics import message_class
    bag, _, _ = recorded
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    rclpy.init()
    try:
        node = rclpy.create_node('bag_test_hashes')
        for topic in info['topics_with_message_count']:
            metadata = topic['topic_metadata']
            node.create_publisher(message_class(metadata['type']), metadata['name'], 10)
            (endpoint,) = node.get_publishers_info_by_topic(metadata['name'])
            assert str(endpoint.topic_type_hash) == metadata['type_description_hash']
        node.destroy_node()
    finally:
        rclpy.shutdown()
