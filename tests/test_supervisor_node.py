"""The supervisor node in-process gives the batch core's decisions, sample by sample."""

import os
import time

import numpy as np
import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from building_sim.faults import Fault  # noqa: E402
from building_sim.scenario import load_scenario  # noqa: E402
from fdi_evaluation import closed_loop as offline  # noqa: E402
from fdi_supervisor.nodes.supervisor import SupervisorNode  # noqa: E402
from fdi_supervisor.supervisor import ERROR, OK, STALE, supervise  # noqa: E402
from sil_common.contract import (  # noqa: E402
    COMMAND,
    DIAGNOSIS,
    MEASUREMENT,
    RESIDUALS,
    damper_names,
    joint_state,
    residual_names,
    residuals_message_names,
    stamp_to_ns,
    story_names,
)
from sil_common.parameters import load_parameters  # noqa: E402
from sil_common.ros import SAMPLE_QOS, make_executor  # noqa: E402

WALL_DEADLINE_S = 120.0
NAN_SAMPLE, FAULT_START_S = 700, 1.0
NO_MISMATCH = (('supervisor.mismatch_level_m_s', 1.0e9),)


@pytest.fixture(scope='module')
def record():
    params = load_parameters()
    bank = offline.design(params)
    scenario = load_scenario('fault_free').replace(
        duration_s=1.6, faults=(Fault('actuator_2', 'additive', FAULT_START_S, 5.0e5),))
    run = offline.run(params, bank, scenario)
    residuals = run.residuals.copy()
    residuals[NAN_SAMPLE, 2, 0] = np.nan   # one bad sample: STALE, then warm-up again
    # the fault moves the building before the first warmed-up sample: the model-mismatch
    # hypothesis would explain it (tests/test_supervisor_mismatch.py); off here, in the
    # node too (NO_MISMATCH), to test the latch across a restart
    config = offline.supervisor_config(dict(params, **dict(NO_MISMATCH)), bank)
    sim = run.simulation
    batch = supervise(config, run.time_ns, residuals, sim.measurement, sim.command)
    return run, residuals, batch


@pytest.fixture()
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.mark.parametrize('excitation_input', ['residuals', 'topics'])
def test_node_publishes_the_batch_decisions(record, ros, excitation_input):
    """y_k and u_k carried by /uio/residuals (the default: the node subscribes to nothing
    else) or on their own topics: the offline chain's decisions either way."""
    run, residuals, batch = record
    sim = run.simulation
    node = SupervisorNode(parameter_overrides=[
        Parameter('supervisor.stale_timeout_s', value=0.3),
        Parameter('supervisor.excitation_input', value=excitation_input)]
        + [Parameter(key, value=value) for key, value in NO_MISMATCH])
    source = rclpy.create_node('supervisor_test_source')
    received = []
    source.create_subscription(DiagnosticArray, DIAGNOSIS, received.append, SAMPLE_QOS)
    n_obs = residuals.shape[1]
    carried = excitation_input == 'residuals'
    pubs = {t: source.create_publisher(JointState, t, SAMPLE_QOS)
            for t in [RESIDUALS, MEASUREMENT, COMMAND]}
    read = [RESIDUALS] if carried else [RESIDUALS, MEASUREMENT, COMMAND]
    executor = make_executor()
    executor.add_node(node)
    executor.add_node(source)
    deadline = time.monotonic() + WALL_DEADLINE_S
    while not all(pubs[t].get_subscription_count() for t in read) or \
            source.count_publishers(DIAGNOSIS) == 0:
        executor.spin_once(timeout_sec=0.05)
        assert time.monotonic() < deadline
    # the default takes one delivery per sample: no reader of the measurement or command
    assert [pubs[t].get_subscription_count() for t in (MEASUREMENT, COMMAND)] == \
        ([0, 0] if carried else [1, 1])
    stories, dampers = story_names(3), damper_names(3)
    times = run.time_ns
    for k, t in enumerate(times):
        if carried:
            pubs[RESIDUALS].publish(joint_state(
                int(t), residuals_message_names(n_obs, 3, 3), velocity=[
                    *residuals[k].ravel(), *sim.measurement[k], *sim.command[k]]))
            while node.samples < k + 1:   # the node has processed sample k
                executor.spin_once(timeout_sec=0.05)
                assert time.monotonic() < deadline, f'node stuck at sample {k}'
            continue
        pubs[RESIDUALS].publish(joint_state(int(t), residual_names(n_obs, 3),
                                            velocity=residuals[k].ravel()))
        pubs[COMMAND].publish(joint_state(int(t), dampers, effort=sim.command[k]))
        pubs[MEASUREMENT].publish(joint_state(int(t), stories, velocity=sim.measurement[k]))
        while node.samples < k + 1:   # the node has processed sample k
            executor.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline, f'node stuck at sample {k}'
    while not received or stamp_to_ns(received[-1].header.stamp) < times[-1]:
        executor.spin_once(timeout_sec=0.05)
        assert time.monotonic() < deadline
    index = {int(t): k for k, t in enumerate(times)}
    stamps = []
    for message in received:
        k = index[stamp_to_ns(message.header.stamp)]
        stamps.append(k)
        expected = batch.statuses_at(k)
        got = [(s.name, s.level[0], s.message) for s in message.status]
        assert got == [(s.name, s.level, s.message) for s in expected], k
        # J_i, Th_i as the batch formats them: the same numbers ('nan' where not evaluated)
        values = {kv.key: kv.value for kv in message.status[-1].values}
        for i in range(n_obs):
            assert values[f'J_{i + 1}'] == f'{batch.evaluation[k, i]:.6g}', (k, i)
            assert values[f'Th_{i + 1}'] == f'{batch.threshold[k, i]:.6g}', (k, i)
    # published at once on every change of decision, and at least every 100 samples
    assert {k for k, _ in batch.changes} <= set(stamps)
    assert max(np.diff(stamps)) <= 100
    # the damper fault (onset 1.0 s, inside the warm-up that the NaN at 0.7 s restarted) is
    # isolated at the first warmed-up sample, 0.5 s after the NaN, and nothing else is
    final = {s.name: s for s in received[-1].status}
    params = load_parameters()
    onset_s = times[NAN_SAMPLE + 1] / 1e9 + params['supervisor.warmup_s']
    assert FAULT_START_S < onset_s
    assert final['fdi'].message == f'fault isolated: actuator_2 (onset {onset_s:.3f} s)'
    assert final['actuator_2'].level[0] == ERROR
    assert dict((kv.key, kv.value) for kv in final['actuator_2'].values) == {
        'onset_time': f'{onset_s:.3f}'}
    assert all(s.level[0] == OK for name, s in final.items()
               if name.startswith(('actuator', 'sensor')) and name != 'actuator_2')
    # data stops: the wall-clock watchdog publishes STALE
    count = len(received)
    while len(received) == count or received[-1].status[-1].level[0] != STALE:
        executor.spin_once(timeout_sec=0.05)
        assert time.monotonic() < deadline
    assert 'no complete sample' in received[-1].status[-1].message
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    source.destroy_node()


@pytest.mark.parametrize('residual_input', ['merged', 'split'])
def test_an_unknown_excitation_input_is_a_one_line_error(residual_input):
    """Checked whichever the residual input (the split form always reads the topics)."""
    from ros_harness import ros_graph

    from sil_common.parameters import ParameterError
    with ros_graph('supervisor.excitation_input:=sometimes',
                   f'supervisor.residual_input:={residual_input}'):
        with pytest.raises(ParameterError) as error:
            SupervisorNode()
    assert str(error.value) == ("parameter supervisor.excitation_input: 'sometimes' is not "
                                'one of residuals, topics')
