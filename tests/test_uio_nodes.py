"""The uio_bank and uio_observer nodes in this process: their topics equal the batch
computation sample by sample, with NaN, out-of-order and unpaired samples skipped and
counted. An EventsExecutor is spun by the test with a finite timeout; no sleeps."""

import numpy as np
import pytest
from rclpy.node import Node
from ros_harness import Collector, ros_graph, spin_until
from sensor_msgs.msg import JointState

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation.closed_loop import simulate
from sil_common import contract
from sil_common.parameters import ParameterError, load_parameters
from sil_common.ros import SAMPLE_QOS
from uio_bank.runtime import fill_gaps, run_bank

N_SAMPLES = 400
NAN_SAMPLE, MISSING_COMMAND, REPEATED = 100, 200, 50


@pytest.fixture(scope='module')
def record():
    scenario = load_scenario('elcentro').replace(
        duration_s=N_SAMPLES * 1e-3, faults=(Fault('sensor_2', 'bias', 0.1, 1e-2),))
    return simulate(load_parameters(), scenario)


class Feeder(Node):
    def __init__(self):
        super().__init__('uio_test_feeder')
        self.measurement = self.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
        self.command = self.create_publisher(JointState, contract.COMMAND, SAMPLE_QOS)

    def feed(self, record) -> list[int]:
        """Publish the record with three defects; returns the samples that can pair."""
        ts_ns = 1_000_000
        stories, dampers = contract.story_names(3), contract.damper_names(3)
        for k in range(N_SAMPLES):
            y = record.measurement[k].copy()
            if k == NAN_SAMPLE:
                y[1] = np.nan
            self.measurement.publish(contract.joint_state(k * ts_ns, stories, velocity=y))
            if k != MISSING_COMMAND:
                self.command.publish(contract.joint_state(k * ts_ns, dampers,
                                                          effort=record.command[k]))
            if k == REPEATED + 10:   # a stale duplicate, after later samples were paired
                self.measurement.publish(contract.joint_state(
                    REPEATED * ts_ns, stories, velocity=record.measurement[REPEATED]))
        return [k for k in range(N_SAMPLES) if k not in (NAN_SAMPLE, MISSING_COMMAND)]

    def feed_only(self, record, samples) -> list[int]:
        """Publish only ``samples`` (both halves); the others are lost on the way."""
        stories, dampers = contract.story_names(3), contract.damper_names(3)
        for k in samples:
            self.measurement.publish(contract.joint_state(k * 1_000_000, stories,
                                                          velocity=record.measurement[k]))
            self.command.publish(contract.joint_state(k * 1_000_000, dampers,
                                                      effort=record.command[k]))
        return list(samples)


def run_graph(node_factory, topics, record, *parameter_args):
    with ros_graph(*parameter_args) as executor:
        node = node_factory()
        feeder = Feeder()
        collector = Collector({topic: JointState for topic in topics}, 'uio_test_collector')
        for n in (node, feeder, collector):
            executor.add_node(n)
        spin_until(executor, lambda: feeder.measurement.get_subscription_count() >= 1
                   and feeder.command.get_subscription_count() >= 1
                   and all(collector.count_publishers(t) >= 1 for t in topics))
        valid = feeder.feed(record)
        spin_until(executor, lambda: all(len(collector.messages[t]) >= len(valid)
                                         for t in topics))
        counters = node.pairer.counters
        design = node.design
        received = {t: list(collector.messages[t]) for t in topics}
        for n in (collector, feeder, node):
            n.destroy_node()
    return design, counters, valid, received


def batch_residuals(design, record, valid):
    """The batch bank over the samples that can pair, the lost ones (the NaN sample, the
    one without a command) bridged as the node bridges them (uio_bank.runtime.fill_gaps)."""
    rows, (measurement, command) = fill_gaps(np.asarray(valid) * 1_000_000, 1_000_000,
                                             record.measurement[valid],
                                             record.command[valid])
    return [r[rows] for r in run_bank(design, measurement, command)]


def check_equal_to_batch(design, observers, valid, received, record):
    expected = batch_residuals(design, record, valid)
    for number in observers:
        msgs = received[contract.residual_topic(number)]
        assert [contract.stamp_to_ns(m.header.stamp) for m in msgs] == \
            [k * 1_000_000 for k in valid]
        assert all(list(m.name) == contract.story_names(3) for m in msgs)
        got = np.array([m.velocity for m in msgs])
        scale = max(np.abs(expected[number - 1]).max(), 1e-300)
        assert np.max(np.abs(got - expected[number - 1])) <= 1e-10 * scale, number


def test_bank_node_equals_batch(record):
    """The one-node bank: one /uio/residuals message per sample, every observer in it."""
    from uio_bank.nodes.bank import UioBankNode
    design, counters, valid, received = run_graph(UioBankNode, [contract.RESIDUALS], record)
    msgs = received[contract.RESIDUALS]
    n_obs = design.n_observers
    assert [contract.stamp_to_ns(m.header.stamp) for m in msgs] == [k * 1_000_000 for k in valid]
    assert all(list(m.name) == contract.residuals_message_names(n_obs, 3, 3) for m in msgs)
    carried = np.array([m.velocity for m in msgs])
    got = carried[:, :n_obs * 3].reshape(len(msgs), n_obs, 3)
    # after the residuals, the measurement and the command each was computed from
    np.testing.assert_array_equal(carried[:, n_obs * 3:], np.hstack(
        [record.measurement[valid], record.command[valid]]))
    expected = batch_residuals(design, record, valid)
    for o in range(n_obs):
        scale = max(np.abs(expected[o]).max(), 1e-300)
        assert np.max(np.abs(got[:, o] - expected[o])) <= 1e-10 * scale, o + 1
    assert counters.invalid == 1            # the NaN measurement
    assert counters.unpaired == 2           # its command, and the measurement without one
    assert counters.out_of_order == 1       # the stale duplicate
    assert counters.released == len(valid)


def test_observer_node_equals_batch(record):
    from uio_bank.nodes.observer import UioObserverNode
    topic = contract.residual_topic(5)
    design, _, valid, received = run_graph(UioObserverNode, [topic], record, 'observer:=5')
    check_equal_to_batch(design, [5], valid, received, record)


@pytest.mark.parametrize('value', ['9', '2.5'])
def test_observer_parameter_is_checked(value):
    from uio_bank.nodes.observer import UioObserverNode
    with ros_graph(f'observer:={value}'):
        with pytest.raises(ParameterError, match='parameter observer: need an integer in 1..8'):
            UioObserverNode()


def test_bank_node_bridges_lost_samples(record):
    """Samples lost on the way (30 and 3 in a row): the node publishes the others, its
    observers bridged over the gaps as the batch path fills them (fill_gaps), and counts
    what it bridged."""
    from uio_bank.nodes.bank import UioBankNode
    sent = [k for k in range(N_SAMPLES) if not (150 <= k < 180 or 300 <= k < 303)]
    with ros_graph() as executor:
        node, feeder = UioBankNode(), Feeder()
        collector = Collector({contract.RESIDUALS: JointState}, 'uio_test_collector')
        for n in (node, feeder, collector):
            executor.add_node(n)
        spin_until(executor, lambda: feeder.measurement.get_subscription_count() >= 1
                   and feeder.command.get_subscription_count() >= 1
                   and collector.count_publishers(contract.RESIDUALS) >= 1)
        feeder.feed_only(record, sent)
        spin_until(executor, lambda: len(collector.messages[contract.RESIDUALS]) >= len(sent))
        msgs = list(collector.messages[contract.RESIDUALS])
        bridged, design = dict(node.bridged), node.design
        for n in (collector, feeder, node):
            n.destroy_node()
    assert [contract.stamp_to_ns(m.header.stamp) for m in msgs] == [k * 1_000_000 for k in sent]
    assert bridged == {'gaps': 2, 'samples': 33}
    got = np.array([m.velocity for m in msgs])[:, :design.n_observers * 3].reshape(
        len(msgs), design.n_observers, 3)
    expected = batch_residuals(design, record, sent)
    for o in range(design.n_observers):
        scale = max(np.abs(expected[o]).max(), 1e-300)
        assert np.max(np.abs(got[:, o] - expected[o])) <= 1e-10 * scale, o + 1
    # stepped across instead (the bank before bridging), the residuals after a gap differ
    across = run_bank(design, record.measurement[sent], record.command[sent])
    assert np.max(np.abs(across[0] - expected[0])) > 1e3 * 1e-10 * np.abs(expected[0]).max()
