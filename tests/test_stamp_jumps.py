"""A far-future stamp and a time reset fed into the running nodes (in this process).

What is required (sil_common.stamps.StampGuard, defaults 1 s and 10 samples):
- one message stamped 2e9 s among normal samples costs that message only: every normal
  sample before and after it is answered, with the values an offline computation over the
  normal samples alone gives;
- a new run from stamp 0 after a long one is answered from its first sample on, by a
  node whose state restarted (equal to a fresh offline computation);
- a far-future first message: normal output from the 10th normal sample on.
"""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_harness import Collector, ros_graph, spin_until
from sensor_msgs.msg import JointState

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop as offline
from lqr_controller.lqr import LqrController
from sil_common import contract
from sil_common.model import load_model
from sil_common.parameters import load_parameters
from sil_common.ros import SAMPLE_QOS
from sil_common.stamps import RESET_AFTER_SAMPLES
from uio_bank.runtime import run_bank

TS = 1_000_000
FAR_NS = 2_000_000_000 * 1_000_000_000         # 2e9 s
N = 400
STRAY_AT = 200


@pytest.fixture(scope='module')
def record():
    scenario = load_scenario('elcentro').replace(duration_s=N * 1e-3, faults=())
    return offline.simulate(load_parameters(), scenario)


def _stamps(messages):
    return [contract.stamp_to_ns(m.header.stamp) for m in messages]


def _publish(executor, publisher, messages):
    for k, message in enumerate(messages):
        publisher.publish(message)
        if k % 50 == 0:
            executor.spin_once(timeout_sec=0)


def test_controller_survives_a_far_future_stamp_and_a_time_reset(record):
    from lqr_controller.nodes.controller import ControllerNode
    stories = contract.story_names(3)
    y = record.measurement

    def measurement(stamp_ns, k):
        return contract.joint_state(stamp_ns, stories, velocity=y[k])
    stream = ([measurement(k * TS, k) for k in range(STRAY_AT)] + [measurement(FAR_NS, 0)]
              + [measurement(k * TS, k) for k in range(STRAY_AT, N)]
              + [measurement(k * TS, k) for k in range(100)])              # a new run
    with ros_graph() as executor:
        node = ControllerNode()
        collector = Collector({contract.COMMAND: JointState}, 'stamp_test_collector')
        source = collector.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
        for n in (node, collector):
            executor.add_node(n)
        spin_until(executor, lambda: source.get_subscription_count() >= 1
                   and collector.count_publishers(contract.COMMAND) >= 1)
        _publish(executor, source, stream)
        commands = collector.messages[contract.COMMAND]
        spin_until(executor, lambda: len(commands) >= N + 100, timeout_s=60)
        assert node.stamps.counts.ahead == 1 and node.stamps.counts.resets == 1
    assert _stamps(commands) == [k * TS for k in range(N)] + [k * TS for k in range(100)]
    _, model = load_model(load_parameters())
    expected = LqrController.from_parameters(load_parameters(), model)
    offline_commands = [expected.step(y[k]) for k in range(N)]
    expected.reset()                             # the new run: a restarted estimator
    offline_commands += [expected.step(y[k]) for k in range(100)]
    np.testing.assert_allclose([m.effort for m in commands], offline_commands,
                               rtol=1e-12, atol=1e-12 * np.abs(offline_commands).max())


def test_controller_whose_first_stamp_is_far_ahead_answers_from_the_10th_sample(record):
    from lqr_controller.nodes.controller import ControllerNode
    stories = contract.story_names(3)
    stream = [contract.joint_state(FAR_NS + 10**12, stories, velocity=record.measurement[0])]
    stream += [contract.joint_state((k + 5000) * TS, stories, velocity=record.measurement[k])
               for k in range(50)]
    with ros_graph() as executor:
        node = ControllerNode()
        collector = Collector({contract.COMMAND: JointState}, 'stamp_test_collector')
        source = collector.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
        for n in (node, collector):
            executor.add_node(n)
        spin_until(executor, lambda: source.get_subscription_count() >= 1)
        _publish(executor, source, stream)
        commands = collector.messages[contract.COMMAND]
        spin_until(executor, lambda: len(commands) >= 1 + 50 - (RESET_AFTER_SAMPLES - 1),
                   timeout_s=60)
    assert _stamps(commands) == [FAR_NS + 10**12] + [
        (k + 5000) * TS for k in range(RESET_AFTER_SAMPLES - 1, 50)]


def test_bank_survives_a_far_future_sample(record):
    from uio_bank.nodes.bank import UioBankNode
    stories, dampers = contract.story_names(3), contract.damper_names(3)
    topic = contract.RESIDUALS
    with ros_graph() as executor:
        node = UioBankNode()
        collector = Collector({topic: JointState}, 'stamp_test_collector')
        y_pub = collector.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
        u_pub = collector.create_publisher(JointState, contract.COMMAND, SAMPLE_QOS)
        for n in (node, collector):
            executor.add_node(n)
        spin_until(executor, lambda: y_pub.get_subscription_count() >= 1
                   and u_pub.get_subscription_count() >= 1
                   and collector.count_publishers(topic) >= 1)
        for k in list(range(STRAY_AT)) + [None] + list(range(STRAY_AT, N)):
            stamp, j = (FAR_NS, 0) if k is None else (k * TS, k)
            y_pub.publish(contract.joint_state(stamp, stories, velocity=record.measurement[j]))
            u_pub.publish(contract.joint_state(stamp, dampers, effort=record.command[j]))
            if j % 50 == 0:
                executor.spin_once(timeout_sec=0)
        residuals = collector.messages[topic]
        spin_until(executor, lambda: residuals and _stamps(residuals)[-1] >= (N - 1) * TS,
                   timeout_s=30)
        design = node.design
    assert _stamps(residuals) == [k * TS for k in range(N)]
    assert node.pairer.counters.ahead == 2          # the stray measurement and command
    expected = np.stack(run_bank(design, record.measurement, record.command), axis=1)
    got = np.array([m.velocity for m in residuals])[:, :expected[0].size].reshape(
        expected.shape)
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


def test_supervisor_survives_a_far_future_sample(record):
    from fdi_supervisor.nodes.supervisor import SupervisorNode
    params = load_parameters()
    bank = offline.design(params)
    residuals = offline.residual_array(bank, record.measurement, record.command)
    n_obs = residuals.shape[1]
    topics = [contract.RESIDUALS]      # carrying y_k and u_k: the supervisor's one input
    names = contract.residuals_message_names(n_obs, 3, 3)
    with ros_graph('supervisor.stale_timeout_s:=30.0') as executor:
        node = SupervisorNode()
        collector = Collector({contract.DIAGNOSIS: DiagnosticArray}, 'stamp_test_collector')
        pubs = {t: collector.create_publisher(JointState, t, SAMPLE_QOS) for t in topics}
        for n in (node, collector):
            executor.add_node(n)
        spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()))
        for k in list(range(STRAY_AT)) + [None] + list(range(STRAY_AT, N)):
            stamp, j = (FAR_NS, 0) if k is None else (k * TS, k)
            pubs[contract.RESIDUALS].publish(contract.joint_state(stamp, names, velocity=[
                *residuals[j].ravel(), *record.measurement[j], *record.command[j]]))
            received = node.samples + node.pairer.counters.skipped
            spin_until(executor, lambda r=received: node.samples
                       + node.pairer.counters.skipped > r, timeout_s=30)
        spin_until(executor, lambda: node.samples >= N, timeout_s=30)
        diagnoses = list(collector.messages[contract.DIAGNOSIS])
    assert node.samples == N                    # every normal sample, not the stray one
    assert FAR_NS not in _stamps(diagnoses)
