"""The closed loop over topics equals the offline run, and lockstep is deterministic."""

import numpy as np
import pytest
from ros_harness import Collector, ros_graph, spin_until
from sensor_msgs.msg import JointState

from building_sim.nodes.simulator import SimulatorNode
from building_sim.scenario import load_scenario
from fdi_evaluation.closed_loop import simulate
from lqr_controller.nodes.controller import ControllerNode
from sil_common import contract
from sil_common.parameters import load_parameters
from sil_common.ros import SAMPLE_QOS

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
        collector = Collector({contract.MEASUREMENT: JointState, contract.COMMAND: JointState,
                               contract.STATE: JointState})
        simulator, controller = SimulatorNode(), ControllerNode()
        for node in (collector, simulator, controller):
            executor.add_node(node)
        n = simulator.sim.n_samples
        spin_until(executor, lambda: simulator.finished
                   and len(collector.messages[contract.COMMAND]) == n
                   and len(collector.messages[contract.STATE]) == n)
        for node in (collector, simulator, controller):
            node.destroy_node()
        return {topic: list(msgs) for topic, msgs in collector.messages.items()}


def as_arrays(received):
    measurement = np.array([m.velocity for m in received[contract.MEASUREMENT]])
    command = np.array([m.effort for m in received[contract.COMMAND]])
    state = np.array([list(m.position) + list(m.velocity) for m in received[contract.STATE]])
    stamps = [contract.stamp_to_ns(m.header.stamp) for m in received[contract.COMMAND]]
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


def test_lockstep_waits_for_a_lagging_stream(scenario_file):
    """With /fdi/diagnosis=50, sample k+1 is computed only while its stamp >= t_k - 50 Ts."""
    from diagnostic_msgs.msg import DiagnosticArray

    with ros_graph(f'simulator.scenario:={scenario_file}',
                   "simulator.lockstep_max_lag:=['/fdi/diagnosis=50']",
                   "simulator.required_subscribers:=['/building/measurement=1',"
                   "'/control/command=1','/fdi/diagnosis=1']") as executor:
        simulator, controller = SimulatorNode(), ControllerNode()
        slow = controller.create_publisher(DiagnosticArray, contract.DIAGNOSIS, SAMPLE_QOS)
        for node in (simulator, controller):
            executor.add_node(node)
        spin_until(executor, lambda: simulator.sim.index == 50)
        for _ in range(100):                       # nothing more happens while it waits
            executor.spin_once(timeout_sec=0.001)
        assert simulator.sim.index == 50
        diagnosis = DiagnosticArray()
        diagnosis.header.stamp = contract.ns_to_stamp(40 * 1_000_000)
        slow.publish(diagnosis)
        spin_until(executor, lambda: simulator.sim.index == 91)
        for _ in range(100):
            executor.spin_once(timeout_sec=0.001)
        assert simulator.sim.index == 91
        for node in (simulator, controller):
            node.destroy_node()


def test_stalled_lockstep_stops_with_an_error_on_the_wall_clock(scenario_file):
    """No controller answers sample 0: after lockstep_timeout_s of wall time (its watchdog
    runs on the steady clock, not on the /clock that has stopped) the simulator ends with
    exit code 1."""
    with ros_graph(f'simulator.scenario:={scenario_file}', 'simulator.lockstep_timeout_s:=0.3',
                   'use_sim_time:=true') as executor:
        simulator = SimulatorNode()
        listener = Collector({contract.MEASUREMENT: JointState})   # never answers
        for node in (simulator, listener):
            executor.add_node(node)
        spin_until(executor, lambda: simulator.finished, timeout_s=40)
        assert simulator.exit_code == 1 and simulator.sim.index == 0
        assert 0.3 <= simulator.finished_at - simulator.wall_start < 5


def test_realtime_mode_publishes_every_sample_in_order_and_counts_late_commands(tmp_path):
    """Every sample goes out in order; the plant steps with the latest command it holds,
    never a newer one than the answer to the previous sample nor an older one than it used
    before; ``late_commands`` is exactly the number of steps that did not use the answer to
    the previous sample, read back from the forces the plant applied (/building/state
    effort at t_k is the force applied over [t_{k-1}, t_k); no actuator fault)."""
    path = tmp_path / 'short.yaml'
    path.write_text('duration_s: 0.3\nground_motion: {kind: elcentro}\n'
                    'sensor_noise: {std_m_s: 1.0e-4, seed: 4}\n')   # no two commands equal
    with ros_graph(f'simulator.scenario:={path}', 'simulator.mode:=realtime',
                   "simulator.required_subscribers:=['/building/measurement=2',"
                   "'/control/command=1','/building/state=1']") as executor:
        topics = (contract.MEASUREMENT, contract.COMMAND, contract.STATE)
        collector = Collector(dict.fromkeys(topics, JointState))
        simulator, controller = SimulatorNode(), ControllerNode()
        for node in (collector, simulator, controller):
            executor.add_node(node)
        spin_until(executor, lambda: simulator.finished
                   and all(len(collector.messages[t]) == 300 for t in topics), timeout_s=30)
        for topic in topics:
            stamps = [contract.stamp_to_ns(m.header.stamp) for m in collector.messages[topic]]
            assert stamps == [k * 1_000_000 for k in range(300)], topic
        assert simulator.sim.index == 300
        commands = [tuple(m.effort) for m in collector.messages[contract.COMMAND]]
        assert len(set(commands)) == 300 and (0.0, 0.0, 0.0) not in commands
        # forces applied stepping into samples 1..300 (the last one is not published)
        applied = [tuple(m.effort) for m in collector.messages[contract.STATE][1:]]
        applied.append(tuple(simulator.sim.applied_force))
        answer_of = {command: j for j, command in enumerate(commands)}
        answer_of[(0.0, 0.0, 0.0)] = -1                 # held before the first answer
        used = [answer_of.get(force) for force in applied]
        assert None not in used                         # every step used a command received
        assert all(j <= k - 1 for k, j in enumerate(used, start=1))   # none from the future
        assert used == sorted(used)                     # the latest held, never an older one
        late = sum(j != k - 1 for k, j in enumerate(used, start=1))
        assert simulator.late_commands == late
        for node in (collector, simulator, controller):
            node.destroy_node()


def test_deadlines_on_the_executor_s_thread_stop_even_when_every_deadline_is_late(tmp_path):
    """spin_here's deadlines (the control loop process, one process in realtime) see a stop
    at every deadline, not only in the wait before one: a loop that is always behind never
    waits, and a stop (Ctrl-C, the recorder's death) went unseen until the run's end."""
    path = tmp_path / 'long.yaml'
    path.write_text('duration_s: 2.0\nground_motion: {kind: elcentro}\n')
    with ros_graph(f'simulator.scenario:={path}', 'simulator.mode:=realtime'):
        simulator = SimulatorNode()
        stop: list[bool] = []
        simulator.run_deadlines_here(executor=None, stop=stop)    # no bus: never spun
        clock = [0.0]

        def now() -> float:          # every deadline reached 2 ms late: never a wait
            clock[0] += 2e-3
            if clock[0] > 0.02:      # ~10 deadlines in: the stop
                stop.append(True)
            return clock[0]
        simulator.realtime.now = now
        simulator.realtime.sleep = lambda _: pytest.fail('a late deadline waited')
        simulator.start()
        simulator.realtime_loop()
        assert simulator.stopping and not simulator.finished
        assert 5 <= simulator.sim.index <= 15 < simulator.sim.n_samples
        simulator.destroy_node()
