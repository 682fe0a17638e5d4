"""sil_common.cdr against independent CDR code: rosbags' serialize_cdr/deserialize_cdr
(canonical bytes) and rclpy's serialize_message/deserialize_message (what the graph puts on
the wire), over random names, lengths and values; truncated and foreign bytes."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import AccelStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from sil_common import cdr
from sil_common.contract import joint_state, ns_to_stamp, stamp_to_ns

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
ALPHABET = list('abcxyz_019') + ['é', 'ß', '€']   # multi-byte UTF-8 too


def random_case(rng: np.random.Generator) -> dict:
    """Names and field lengths of any size (0 included), values over many magnitudes."""
    def name():
        return ''.join(rng.choice(ALPHABET, size=rng.integers(0, 12)))

    def values():
        n = int(rng.integers(0, 7))
        return rng.standard_normal(n) * 10.0 ** rng.integers(-12, 12, n)

    return {'stamp_ns': int(rng.integers(-2**31 * 10**9, 2**31 * 10**9 - 1)),
            'frame_id': name() if rng.random() < 0.3 else '',
            'names': [name() for _ in range(rng.integers(0, 6))],
            'position': values(), 'velocity': values(), 'effort': values()}


def rosbags_message(case: dict):
    sec, nanosec = divmod(case['stamp_ns'], 10**9)
    header = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
        sec=sec, nanosec=nanosec), frame_id=case['frame_id'])
    return T['sensor_msgs/msg/JointState'](
        header=header, name=list(case['names']), position=np.asarray(case['position']),
        velocity=np.asarray(case['velocity']), effort=np.asarray(case['effort']))


def rclpy_message(case: dict) -> JointState:
    message = joint_state(case['stamp_ns'], case['names'], position=case['position'],
                          velocity=case['velocity'], effort=case['effort'])
    message.header.frame_id = case['frame_id']
    return message


def our_bytes(case: dict) -> bytes:
    encoder = cdr.JointStateEncoder(case['names'], len(case['position']),
                                    len(case['velocity']), len(case['effort']),
                                    frame_id=case['frame_id'])
    return encoder.encode(case['stamp_ns'], case['position'], case['velocity'], case['effort'])


def assert_decoded(decoded: cdr.JointStateFields, case: dict) -> None:
    assert decoded.stamp_ns == case['stamp_ns']
    assert decoded.frame_id == case['frame_id']
    assert decoded.names == tuple(case['names'])
    for field in cdr.JOINT_STATE_FIELDS:
        expected = np.asarray(case[field], dtype=float)
        # exact: the bits travel unchanged
        np.testing.assert_array_equal(getattr(decoded, field), expected, err_msg=field)


CASES = [random_case(np.random.default_rng(seed)) for seed in range(300)]
CASES += [{'stamp_ns': 0, 'frame_id': '', 'names': [], 'position': np.zeros(0),
           'velocity': np.zeros(0), 'effort': np.zeros(0)},
          {'stamp_ns': 13_334_000_000, 'frame_id': '', 'names': ['story_1', 'story_2',
                                                                  'story_3'],
           'position': np.zeros(0), 'velocity': np.array([1e-3, -2.5, np.pi]),
           'effort': np.zeros(0)}]


def test_encoder_bytes_equal_rosbags_serialize_cdr():
    for case in CASES:
        expected = bytes(STORE.serialize_cdr(rosbags_message(case), 'sensor_msgs/msg/JointState'))
        assert our_bytes(case) == expected, case


def test_one_shot_encoder_equals_template_encoder():
    for case in CASES[:50]:
        assert cdr.encode_joint_state(case['stamp_ns'], case['names'], case['position'],
                                      case['velocity'], case['effort'],
                                      frame_id=case['frame_id']) == our_bytes(case)


def test_decode_rosbags_bytes():
    for case in CASES:
        data = bytes(STORE.serialize_cdr(rosbags_message(case), 'sensor_msgs/msg/JointState'))
        assert_decoded(cdr.decode_joint_state(data), case)


def test_decode_rclpy_serialize_message_bytes():
    """rclpy's bytes have trailing bytes and uninitialised padding: both ignored."""
    for case in CASES:
        assert_decoded(cdr.decode_joint_state(serialize_message(rclpy_message(case))), case)


def test_known_layout_decodes_like_the_first_decoding():
    """A message laid out like one decoded before is read at the remembered offsets: the
    second decoding of each case (rosbags', ours, rclpy's bytes) is checked against the case,
    and the remembered layout is really used."""
    for case in CASES:
        for data in (bytes(STORE.serialize_cdr(rosbags_message(case),
                                               'sensor_msgs/msg/JointState')),
                     our_bytes(case), serialize_message(rclpy_message(case))):
            assert_decoded(cdr.decode_joint_state(data), case)
            assert cdr._known_layout(data) is not None
            assert_decoded(cdr.decode_joint_state(data), case)
            # another stamp and other values, same layout: read from the new bytes
            other = dict(case, stamp_ns=case['stamp_ns'] // 3 + 7, **{
                f: np.asarray(case[f]) * -2.0 + 1.0 for f in cdr.JOINT_STATE_FIELDS})
            if len(data) == len(our_bytes(case)) and data == our_bytes(case):
                assert_decoded(cdr.decode_joint_state(our_bytes(other)), other)


def test_known_layout_is_not_taken_for_other_bytes_of_the_same_length():
    """Same length as a remembered layout, but another name, frame_id, field split or a bad
    stamp: decoded from the bytes (or refused), never from the remembered layout."""
    base = {'stamp_ns': 5_000_000, 'frame_id': 'ab', 'names': ['story_1', 'story_2'],
            'position': np.zeros(0), 'velocity': np.array([1.0, 2.0]), 'effort': np.zeros(0)}
    known = our_bytes(base)
    cdr.decode_joint_state(known)
    assert cdr._known_layout(known) is not None
    variants = [dict(base, names=['story_1', 'story_9']), dict(base, frame_id='xy'),
                dict(base, velocity=np.array([1.0]), position=np.array([2.0]))]
    for variant in variants:
        data = our_bytes(variant)
        assert len(data) == len(known)
        assert_decoded(cdr.decode_joint_state(data), variant)
    with pytest.raises(ValueError, match='not below 1e9'):
        cdr.decode_joint_state(known[:8] + (10**9).to_bytes(4, 'little') + known[12:])
    with pytest.raises(ValueError, match='big-endian'):
        cdr.decode_joint_state(b'\x00\x00' + known[2:])
    for size in range(len(known)):
        with pytest.raises(ValueError, match='truncated'):
            cdr.decode_joint_state(known[:size])


def test_layout_offsets_read_the_values_rosbags_wrote():
    """joint_state_layout (the reader's bulk decoding) on rosbags' bytes of random cases."""
    for case in CASES:
        data = bytes(STORE.serialize_cdr(rosbags_message(case), 'sensor_msgs/msg/JointState'))
        layout, end = cdr.joint_state_layout(data)
        assert end == len(data)
        for field, (offset, count) in layout.items():
            values = np.frombuffer(data, '<f8', count, offset) if count else np.zeros(0)
            np.testing.assert_array_equal(values, case[field])
    with pytest.raises(ValueError, match='truncated'):
        cdr.joint_state_layout(data[:-1])      # the last case, one byte short


def test_rclpy_and_rosbags_read_our_bytes():
    for case in CASES:
        data = our_bytes(case)
        message = deserialize_message(data, JointState)
        assert stamp_to_ns(message.header.stamp) == case['stamp_ns']
        assert message.header.frame_id == case['frame_id']
        assert list(message.name) == list(case['names'])
        for field in cdr.JOINT_STATE_FIELDS:
            np.testing.assert_array_equal(np.array(getattr(message, field)),
                                          np.asarray(case[field], dtype=float))
        back = STORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')   # strict on size
        assert list(back.name) == list(case['names'])


def test_non_finite_values_travel_unchanged():
    encoder = cdr.JointStateEncoder(['a', 'b', 'c'], n_velocity=3)
    values = [np.nan, np.inf, -np.inf]
    decoded = deserialize_message(encoder.encode(7, velocity=values), JointState)
    np.testing.assert_array_equal(np.array(decoded.velocity), values)
    np.testing.assert_array_equal(
        cdr.decode_joint_state(encoder.encode(7, velocity=values)).velocity, values)


def test_clock_and_accel_stamped_equal_rosbags():
    rng = np.random.default_rng(5)
    accel = cdr.AccelStampedEncoder()
    for _ in range(100):
        stamp_ns = int(rng.integers(0, 2**31 * 10**9))
        sec, nanosec = divmod(stamp_ns, 10**9)
        time = T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)
        clock = bytes(STORE.serialize_cdr(T['rosgraph_msgs/msg/Clock'](clock=time),
                                          'rosgraph_msgs/msg/Clock'))
        assert cdr.encode_clock(stamp_ns) == clock
        linear, angular = rng.standard_normal(3), rng.standard_normal(3)
        vector = T['geometry_msgs/msg/Vector3']
        message = T['geometry_msgs/msg/AccelStamped'](
            header=T['std_msgs/msg/Header'](stamp=time, frame_id=''),
            accel=T['geometry_msgs/msg/Accel'](linear=vector(*linear), angular=vector(*angular)))
        expected = bytes(STORE.serialize_cdr(message, 'geometry_msgs/msg/AccelStamped'))
        assert accel.encode(stamp_ns, linear, angular) == expected
        typed = deserialize_message(expected, AccelStamped)
        assert typed.accel.linear.x == linear[0]
        assert cdr.decode_stamp(clock) == stamp_ns == cdr.decode_stamp(expected)
        assert stamp_to_ns(deserialize_message(clock, Clock).clock) == stamp_ns


def test_decode_stamp_of_rclpy_messages():
    for stamp_ns in (0, 1, 999_999_999, 1_000_000_000, 40_000_000_000):
        clock = serialize_message(Clock(clock=ns_to_stamp(stamp_ns)))
        assert cdr.decode_stamp(clock) == stamp_ns


def test_every_truncation_is_a_value_error_naming_the_problem():
    for case in CASES[:40]:
        data = our_bytes(case)
        for size in range(len(data)):
            with pytest.raises(ValueError, match='truncated'):
                cdr.decode_joint_state(data[:size])


def test_foreign_bytes_are_value_errors():
    good = our_bytes(CASES[-1])
    with pytest.raises(ValueError, match='big-endian'):
        cdr.decode_joint_state(b'\x00\x00' + good[2:])
    with pytest.raises(ValueError, match='not a CDR encapsulation header'):
        cdr.decode_joint_state(b'garbage-garbage-garbage')
    with pytest.raises(ValueError, match='not below 1e9'):
        cdr.decode_joint_state(good[:8] + (10**9).to_bytes(4, 'little') + good[12:])
    # frame_id length 1 but no NUL there
    with pytest.raises(ValueError, match='NUL'):
        cdr.decode_joint_state(good[:16] + b'x' + good[17:])
    # a huge name count must not allocate or loop: truncated at once
    with pytest.raises(ValueError, match='names'):
        cdr.decode_joint_state(good[:20] + (2**31).to_bytes(4, 'little') + good[24:])
    # an AccelStamped read as a JointState: its doubles are no valid name sequence
    accel = cdr.AccelStampedEncoder().encode(5, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError):
        cdr.decode_joint_state(accel)


def test_joint_state_values_never_raises_on_bad_bytes():
    case = CASES[-1]
    data = our_bytes(case)
    stamp, values, problem = cdr.joint_state_values(data, 'velocity')
    assert (stamp, problem) == (case['stamp_ns'], None)
    np.testing.assert_array_equal(values, case['velocity'])
    # header readable, body cut: the stamp and an empty vector (cores reject it like NaN)
    stamp, values, problem = cdr.joint_state_values(data[:30], 'velocity')
    assert stamp == case['stamp_ns'] and values.shape == (0,) and 'truncated' in problem
    stamp, values, problem = cdr.joint_state_values(b'\x01\x02', 'effort')
    assert stamp is None and values.shape == (0,) and 'truncated' in problem


def test_encoder_refuses_wrong_lengths_and_non_numbers():
    encoder = cdr.JointStateEncoder(['a', 'b'], n_effort=2)
    with pytest.raises(ValueError, match=r'\(0, 0, 2\), got \(0, 0, 3\)'):
        encoder.encode(0, effort=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match='not numbers'):
        encoder.encode(0, effort=['x', 2.0])
    with pytest.raises(ValueError, match='int32'):
        encoder.encode(2**31 * 10**9, effort=[1.0, 2.0])


# -- the node shells on bad bytes: counted and warned (or STALE), like NaN; never a crash --
class Published(list):
    """Stands in for a publisher: keeps what the node publishes."""

    def publish(self, message):
        self.append(message)


@pytest.fixture()
def ros():
    from ros_harness import ros_graph
    with ros_graph() as executor:
        yield executor


def measurement_bytes(stamp_ns: int, y) -> bytes:
    return cdr.JointStateEncoder(['story_1', 'story_2', 'story_3'], n_velocity=3).encode(
        stamp_ns, velocity=list(y))


def test_controller_node_rejects_bad_bytes_and_keeps_its_estimate(ros):
    from lqr_controller.lqr import LqrController
    from lqr_controller.nodes.controller import ControllerNode
    from sil_common.model import load_model
    from sil_common.parameters import load_parameters
    node = ControllerNode()
    node.publisher = Published()
    reference = LqrController.from_parameters(load_parameters(), load_model(load_parameters())[1])
    ys = np.random.default_rng(3).standard_normal((3, 3)) * 1e-2
    node.on_measurement(measurement_bytes(0, ys[0]))
    node.on_measurement(b'garbage')                                  # no stamp at all
    node.on_measurement(measurement_bytes(1_000_000, ys[1])[:40])    # stamp, body cut
    node.on_measurement(measurement_bytes(1_000_000, ys[1]))
    node.on_measurement(measurement_bytes(2_000_000, ys[2]))
    assert node.rejected == 2
    assert [cdr.decode_joint_state(b).stamp_ns for b in node.publisher] == [0, 10**6, 2 * 10**6]
    for data, y in zip(node.publisher, ys, strict=True):
        np.testing.assert_array_equal(cdr.decode_joint_state(data).effort, reference.step(y))
    node.destroy_node()


def test_bank_node_counts_bad_bytes_as_invalid(ros):
    from sil_common.model import load_model
    from sil_common.parameters import load_parameters
    from uio_bank.bank import design_bank
    from uio_bank.nodes.bank import UioBankNode
    from uio_bank.runtime import ResidualBank
    node = UioBankNode()
    node.publishers_ = [Published() for _ in node.publishers_]
    params = load_parameters()
    reference = ResidualBank(design_bank(load_model(params)[1], params))
    command = cdr.JointStateEncoder(['damper_1', 'damper_2', 'damper_3'], n_effort=3)
    y, u = np.array([1e-3, -2e-3, 3e-3]), np.array([10.0, -20.0, 5.0])
    node.on_bytes(b'\x00\x01', 'velocity', True)
    node.on_bytes(measurement_bytes(0, y)[:33], 'velocity', True)
    assert node.pairer.counters.invalid == 2
    node.on_bytes(measurement_bytes(0, y), 'velocity', True)
    node.on_bytes(command.encode(0, effort=u.tolist()), 'effort', False)
    assert node.pairer.counters.released == 1
    ((data,),) = node.publishers_       # one /uio/residuals message: every observer
    np.testing.assert_array_equal(cdr.decode_joint_state(data).velocity,
                                  np.concatenate([*reference.step(y, u), y, u]))
    node.destroy_node()


def test_supervisor_node_gives_stale_on_bad_bytes(ros):
    from fdi_supervisor.nodes.supervisor import SupervisorNode
    from fdi_supervisor.supervisor import STALE
    from sil_common.contract import RESIDUALS, residuals_encoder
    node = SupervisorNode()
    node.publisher = Published()
    residual = residuals_encoder(8, 3, 3)       # 24 residuals, then y_k and u_k
    node.on_message(RESIDUALS, 'velocity', b'not cdr at all')   # dropped, counted
    assert node.undecodable == 1 and not node.publisher
    assert node.topics == [RESIDUALS]       # y_k and u_k ride in the residuals
    node.on_message(RESIDUALS, 'velocity', residual.encode(0, velocity=[0.0] * 30)[:29])
    assert node.undecodable == 2 and node.samples == 1
    (data,) = node.publisher
    _, statuses = cdr.decode_diagnostic_array(data)
    assert all(status.level == STALE for status in statuses)
    assert any('wrong sizes' in status.message for status in statuses)
    node.destroy_node()


def test_supervisor_node_names_the_parameter_for_residuals_without_inputs(ros, capfd):
    """A /uio/residuals of an earlier version (the residual grid only): STALE, and a
    warning that says what to set; a whole message of this version is decided."""
    from fdi_supervisor.nodes.supervisor import SupervisorNode
    from fdi_supervisor.supervisor import STALE
    from sil_common.contract import RESIDUALS, residual_names, residuals_encoder
    node = SupervisorNode()
    node.publisher = Published()
    old = cdr.JointStateEncoder(residual_names(8, 3), n_velocity=24)
    node.on_message(RESIDUALS, 'velocity', old.encode(0, velocity=[0.0] * 24))
    assert node.samples == 1 and node.wrong_layout == 1
    _, statuses = cdr.decode_diagnostic_array(node.publisher[-1])
    assert all(status.level == STALE for status in statuses)
    assert 'supervisor.excitation_input: topics' in capfd.readouterr().err
    node.on_message(RESIDUALS, 'velocity', residuals_encoder(8, 3, 3).encode(
        1_000_000, velocity=[0.0] * 30))
    assert node.samples == 2 and node.wrong_layout == 1
    assert node.supervisor.intake.counts['invalid'] == 1     # the old message only
    node.destroy_node()


def test_simulator_node_ignores_bad_commands():
    from ros_harness import ros_graph

    from building_sim.nodes.simulator import SimulatorNode
    with ros_graph('simulator.scenario:=fault_free'):
        node = SimulatorNode()
        node.on_command(b'\x00\x01\x00\x00')                           # no stamp
        node.on_command(cdr.JointStateEncoder(['damper_1'], n_effort=1).encode(0, effort=[1.0]))
        node.on_lockstep('/x', b'junk')
        node.on_lagging('/x', b'')
        assert node.ignored_messages == 4
        node.destroy_node()


def test_residual_layout_reads_both_layouts_and_refuses_others():
    """The names of /uio/residuals: the grid then the inputs (this version), the grid
    alone (bags of earlier versions); anything else is a one-line ValueError."""
    from sil_common import contract
    names = contract.residuals_message_names(11, 3, 3)      # the MR building's
    assert names[33:] == ['measurement/story_1', 'measurement/story_2', 'measurement/story_3',
                          'known_input/damper_1', 'known_input/damper_2',
                          'known_input/damper_3']
    layout = contract.residual_layout(names)
    assert layout == (11, 3, 3) and layout.n_residuals == 33 and layout.size == 39
    assert contract.residual_layout(contract.residual_names(8, 3)) == (8, 3, None)
    assert contract.residual_layout(contract.residual_names(8, 3)).size == 24
    assert contract.residuals_encoder(8, 3, 2).names == tuple(
        contract.residuals_message_names(8, 3, 2))
    for broken in (names[:33] + names[34:],            # a measurement name missing
                   names[:33] + names[36:] + names[33:36],   # inputs swapped
                   names[:32] + names[33:],            # a residual missing
                   names[33:]):                        # no residuals
        with pytest.raises(ValueError) as error:
            contract.residual_layout(broken)
        assert '\n' not in str(error.value)
