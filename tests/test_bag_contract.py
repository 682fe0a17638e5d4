"""One contract, two writers: the bag the node graph records (scripts/run_sil.py, lockstep)
and the bag the offline chain writes (fdi_evaluation.simulated_bag) of the same scenario
carry the same messages, topic by topic: the same topics, stamps and bytes of every
per-sample stream, the residuals to rounding (the node steps one sample at a time, the
offline bank runs the whole record), and the same fault truth and diagnoses, values
included."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ros_harness import bag_statuses, damper_fault_scenario, record_graph, sample_decisions

from building_sim.scenario import load_scenario
from fdi_evaluation.simulated_bag import write_simulated_bag
from sil_bag.reader import read_bag, read_diagnostics, read_joint_states
from sil_common import contract
from sil_common.parameters import load_parameters

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = damper_fault_scenario(2.5, 'contract test')
EXACT = [contract.MEASUREMENT, contract.COMMAND, contract.STATE,
         contract.GROUND_ACCELERATION]


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    folder = tmp_path_factory.mktemp('contract')
    scenario = folder / 'contract.yaml'
    scenario.write_text(SCENARIO)
    graph = folder / 'graph'
    record_graph(graph, '--scenario', str(scenario))
    offline = write_simulated_bag(folder / 'offline', load_parameters(),
                                  load_scenario(scenario))
    return read_bag(graph), read_bag(offline)


def test_the_same_topics_with_the_same_types(bags):
    graph, offline = bags
    assert graph.types == offline.types
    assert contract.RESIDUALS in graph.types and contract.CLOCK not in graph.types


@pytest.mark.parametrize('topic', EXACT)
def test_per_sample_streams_are_byte_identical(bags, topic):
    graph, offline = bags
    assert len(offline.raw(topic)) == 2500
    assert list(graph.raw(topic).log_time_ns) == list(offline.raw(topic).log_time_ns)
    assert graph.raw(topic).data == offline.raw(topic).data


def test_residuals_equal_to_rounding(bags):
    graph, offline = bags
    node, batch = (read_joint_states(b.raw(contract.RESIDUALS)) for b in bags)
    assert node.names == batch.names == contract.residuals_message_names(8, 3, 3)
    assert np.array_equal(node.stamp_ns, batch.stamp_ns)
    scale = np.abs(batch.velocity).max(axis=0)
    assert np.all(np.abs(node.velocity - batch.velocity) <= 1e-9 * scale + 1e-18)


def test_residuals_carry_the_measurement_and_command_they_answer(bags):
    """The inputs after the residuals are, to the bit, the same sample's recorded
    /building/measurement velocity and /control/command effort (both bags)."""
    for bag in bags:
        residuals = read_joint_states(bag.raw(contract.RESIDUALS))
        measurement = read_joint_states(bag.raw(contract.MEASUREMENT))
        command = read_joint_states(bag.raw(contract.COMMAND))
        assert np.array_equal(residuals.stamp_ns, measurement.stamp_ns)
        assert np.array_equal(residuals.stamp_ns, command.stamp_ns)
        assert np.array_equal(residuals.velocity[:, 24:27], measurement.velocity)
        assert np.array_equal(residuals.velocity[:, 27:], command.effort)
        assert np.abs(command.effort).max() > 0      # a controlled run: not zeros equal


def test_fault_truth_is_the_same_message_at_the_same_samples(bags):
    graph, offline = (bag_statuses(b, contract.FAULT_TRUTH) for b in bags)
    assert graph == offline
    levels = {stamp: dict((name, level) for name, level, *_ in statuses)
              for stamp, statuses in graph}
    assert levels[1_200_000_000]['actuator_2'] == contract.ERROR
    assert levels[1_100_000_000]['actuator_2'] == contract.OK
    assert read_diagnostics(bags[0].raw(contract.FAULT_TRUTH))   # readable by the analysis


def test_diagnoses_are_the_same_decisions_with_the_same_values(bags):
    graph, offline = sample_decisions(*bags)
    assert [s for s, _ in graph] == [s for s, _ in offline]
    isolated = False
    for (stamp, node), (_, batch) in zip(graph, offline, strict=True):
        assert [row[:4] for row in node] == [row[:4] for row in batch], stamp
        for (name, *_, node_values), (*_, batch_values) in zip(node, batch, strict=True):
            assert [k for k, _ in node_values] == [k for k, _ in batch_values]
            for (key, a), (_, b) in zip(node_values, batch_values, strict=True):
                if key.startswith(('J_', 'Th_')):   # step vs batch evaluation: to rounding
                    assert float(a) == pytest.approx(float(b), rel=1e-5, nan_ok=True), key
                else:
                    assert a == b, (name, key)
        isolated |= any(name == 'actuator_2' and level == contract.ERROR
                        for name, level, *_ in node)
    assert isolated
    keys = [k for k, _ in graph[-1][1][-1][4]]
    assert keys[-16:] == [f'{q}_{i}' for i in range(1, 9) for q in ('J', 'Th')]
