"""The supervisor node's reset: the /fdi/reset service (std_srvs/srv/Trigger) and the
parameter supervisor.reset_at_s, in-process (EventsExecutor spun by the test, no sleeps),
against the batch core with the same reset (``supervise(..., reset_at_ns=...)``)."""

import os
import time

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from building_sim.faults import Fault  # noqa: E402
from building_sim.scenario import load_scenario  # noqa: E402
from fdi_evaluation import closed_loop as offline  # noqa: E402
from fdi_supervisor.nodes.supervisor import RESET_AT, SupervisorNode  # noqa: E402
from fdi_supervisor.supervisor import ERROR, OK, WARN, supervise  # noqa: E402
from sil_common.contract import (  # noqa: E402
    DIAGNOSIS,
    RESET,
    RESIDUALS,
    joint_state,
    residuals_message_names,
    stamp_to_ns,
)
from sil_common.parameters import load_parameters  # noqa: E402
from sil_common.ros import SAMPLE_QOS, make_executor  # noqa: E402

WALL_DEADLINE_S = 120.0
RESET_SAMPLE = 3500           # after the bias (1.0-1.5 s) ended and its hold (1 s) expired


@pytest.fixture(scope='module')
def record():
    params = load_parameters()
    bank = offline.design(params)
    scenario = load_scenario('fault_free').replace(
        duration_s=4.0, faults=(Fault('sensor_3', 'bias', 1.0, 0.01, 1.5),))
    run = offline.run(params, bank, scenario)
    return run, offline.supervisor_config(params, bank)


class Rig:
    """The node, a source publishing the record's samples, and the diagnoses received."""

    def __init__(self, run, **overrides):
        self.run = run
        self.node = SupervisorNode(parameter_overrides=[
            Parameter(key, value=value) for key, value in overrides.items()])
        self.source = rclpy.create_node('reset_test_source')
        self.received = []
        self.source.create_subscription(DiagnosticArray, DIAGNOSIS, self.received.append,
                                        SAMPLE_QOS)
        # the default layout: y_k and u_k ride in /uio/residuals, one delivery per sample
        self.pubs = {RESIDUALS: self.source.create_publisher(JointState, RESIDUALS, SAMPLE_QOS)}
        self.executor = make_executor()
        self.executor.add_node(self.node)
        self.executor.add_node(self.source)
        self.deadline = time.monotonic() + WALL_DEADLINE_S
        self.spin_until(lambda: all(p.get_subscription_count() for p in self.pubs.values())
                        and self.source.count_publishers(DIAGNOSIS) > 0)

    def spin_until(self, condition):
        while not condition():
            self.executor.spin_once(timeout_sec=0.05)
            assert time.monotonic() < self.deadline, 'timed out'

    def publish(self, samples):
        sim, residuals = self.run.simulation, self.run.residuals
        for k in samples:
            t = int(self.run.time_ns[k])
            self.pubs[RESIDUALS].publish(joint_state(
                t, residuals_message_names(residuals.shape[1], 3, 3),
                velocity=[*residuals[k].ravel(), *sim.measurement[k], *sim.command[k]]))
            self.spin_until(lambda k=k: self.node.samples >= k + 1)
        last = int(self.run.time_ns[samples[-1]])
        self.spin_until(lambda: self.received
                        and stamp_to_ns(self.received[-1].header.stamp) >= last)

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.source.destroy_node()

    def assert_batch(self, batch):
        """Every message received is the batch decision at its stamp."""
        index = {int(t): k for k, t in enumerate(self.run.time_ns)}
        stamps = []
        for message in self.received:
            k = index[stamp_to_ns(message.header.stamp)]
            stamps.append(k)
            expected = batch.statuses_at(k)
            assert [(s.name, s.level[0], s.message) for s in message.status] == [
                (s.name, s.level, s.message) for s in expected], k
        assert {k for k, _ in batch.changes} <= set(stamps)     # every change published


@pytest.fixture()
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def final(message):
    return {s.name: s for s in message.status}


def test_reset_service_clears_the_latched_episode(record, ros):
    run, config = record
    rig = Rig(run)
    try:
        rig.publish(range(RESET_SAMPLE))
        before = final(rig.received[-1])
        assert before['sensor_3'].level[0] == WARN
        assert before['sensor_3'].message.startswith('fault ended: occurred at 1.000 s')
        assert before['fdi'].level[0] == WARN
        client = rig.source.create_client(Trigger, RESET)
        rig.spin_until(client.service_is_ready)
        future = client.call_async(Trigger.Request())
        rig.spin_until(future.done)
        response = future.result()
        assert response.success
        assert response.message == 'reset: 1 ended episode(s) of sensor_3'
        rig.publish(range(RESET_SAMPLE, run.time_ns.size))
        # published at once (a change of decision), every status OK
        first_after = next(m for m in rig.received
                           if stamp_to_ns(m.header.stamp) >= run.time_ns[RESET_SAMPLE])
        assert stamp_to_ns(first_after.header.stamp) == run.time_ns[RESET_SAMPLE]
        assert all(s.level[0] == OK for s in first_after.status)
        sim = run.simulation
        rig.assert_batch(supervise(config, run.time_ns, run.residuals, sim.measurement,
                                   sim.command, reset_at_ns=[run.time_ns[RESET_SAMPLE]]))
        # a second reset with nothing latched says so
        future = client.call_async(Trigger.Request())
        rig.spin_until(future.done)
        assert future.result().message == 'reset: nothing was latched'
    finally:
        rig.close()


def test_reset_parameter_resets_at_a_sim_time(record, ros):
    run, config = record
    rig = Rig(run)
    try:
        rig.publish(range(1200))          # the episode is ERROR now
        assert final(rig.received[-1])['sensor_3'].level[0] == ERROR
        # what `ros2 param set /supervisor supervisor.reset_at_s 3.7` does
        bad = rig.node.set_parameters([Parameter(RESET_AT, value='soon')])[0]
        assert not bad.successful and 'expected a time in s' in bad.reason
        assert rig.node.set_parameters([Parameter(RESET_AT, value=3.7)])[0].successful
        rig.publish(range(1200, run.time_ns.size))
        sim = run.simulation
        rig.assert_batch(supervise(config, run.time_ns, run.residuals, sim.measurement,
                                   sim.command, reset_at_ns=[3_700_000_000]))
        assert final(rig.received[-1])['sensor_3'].level[0] == OK
    finally:
        rig.close()


def test_reset_parameter_given_at_start_is_checked(ros):
    with pytest.raises(ValueError, match='supervisor.reset_at_s: expected a time'):
        SupervisorNode(parameter_overrides=[Parameter(RESET_AT, value='soon')])
    node = SupervisorNode(parameter_overrides=[Parameter(RESET_AT, value=2.5)])
    assert node.reset_at_ns == 2_500_000_000
    node.destroy_node()
