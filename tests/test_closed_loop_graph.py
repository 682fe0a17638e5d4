"""The closed loop over topics equals the offline run, and lockstep is deterministic."""

import numpy as np
import pytest
from ros_harness import Collector, ros_graph, spin_until
from sensor_msgs.msg import JointState

from building_sim import messages
from building_sim.nodes.simulator import SimulatorNode
from building_sim.parameters import load_parameters
from building_sim.scenario import load_scenario
from building_sim.simulation import simulate
from lqr_controller.nodes.controller import ControllerNode

SCENARIO = """\
description: short El Centro run with a sensor and an actuator fault
duration_s: 1.5
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 11}
model_mismatch: {stiffness_scale: 1.05}
faults:
  - {component: sensor_2, kind: bias, start_s: 0.5, magnitude: 0.01}
  - {component: actuator_1, kind: additive, start_s: 1.0, magnitude: 2.0e+3}
"""


@pytest.fixture(scope='module')
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('scenario') / 'short.yaml'
    path.write_text(SCENARIO)
    return path


def run_graph(scenario_file):
    with ros_graph(f'simulator.scenario:={scenario_file}',
                   "simulator.required_subscribers:=['/building/measurement=2',"
                   "'/control/command=1','/building/state=1']") as executor:
        collector = Collector({messages.MEASUREMENT: JointState, messages.COMMAND: JointState,
                               messages.STATE: JointState})
        simulator, controller = SimulatorNode(), ControllerNode()
        for node in (collector, simulator, controller):
            executor.add_node(node)
        n = simulator.sim.n_samples
        spin_until(executor, lambda: simulator.finished
                   and len(collector.messages[messages.COMMAND]) == n
                   and len(collector.messages[messages.STATE]) == n)
        for node in (collector, simulator, controller):
            node.destroy_node()
        return {topic: list(msgs) for topic, msgs in collector.messages.items()}


def as_arrays(received):
    measurement = np.array([m.velocity for m in received[messages.MEASUREMENT]])
    command = np.array([m.effort for m in received[messages.COMMAND]])
    state = np.array([list(m.position) + list(m.velocity) for m in received[messages.STATE]])
    stamps = [messages.stamp_to_ns(m.header.stamp) for m in received[messages.COMMAND]]
    return measurement, command, state, stamps


@pytest.fixture(scope='module')
def graph_runs(scenario_file):
    return run_graph(scenario_file), run_graph(scenario_file)


def test_topics_equal_offline_run_sample_by_sample(scenario_file, graph_runs):
    offline = simulate(load_parameters(), load_scenario(scenario_file))
    measurement, command, state, stamps = as_arrays(graph_runs[0])
    assert stamps == [k * 1_000_000 for k in range(offline.time_s.size)]
    for online, reference in ((measurement, offline.measurement), (command, offline.command),
                              (state, offline.state)):
        assert online.shape == reference.shape
        np.testing.assert_allclose(online, reference, rtol=1e-9,
                                   atol=1e-9 * np.abs(reference).max())
    # the faults did act: the run is not trivially equal
    assert np.abs(offline.command).max() > 0 and np.abs(measurement[:, 1]).max() > 0.01


def test_lockstep_runs_are_identical(graph_runs):
    first, second = (as_arrays(run) for run in graph_runs)
    for a, b in zip(first[:3], second[:3], strict=True):
        np.testing.assert_array_equal(a, b)
