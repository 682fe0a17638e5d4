"""Through the node graph: simulator + controller + UIO bank + supervisor in one process.

The paper's sensor and actuator faults (their magnitudes, onset moved to 1 s to keep the
runs short) and one fault during El Centro's strong motion: the diagnosis names the
right component with its onset (with the model_mismatch hypothesis off, the default: with
it on the strong-motion case is the ``model_mismatch`` WARN, tests/test_supervisor_mismatch
.py) and equals the offline batch chain sample by sample.
"""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_harness import Collector, ros_graph, spin_until

from building_sim.nodes.simulator import SimulatorNode
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop as offline
from fdi_supervisor.nodes.supervisor import SupervisorNode
from fdi_supervisor.supervisor import ERROR, WARN, supervise
from lqr_controller.nodes.controller import ControllerNode
from sil_common import contract
from sil_common.parameters import load_parameters
from uio_bank.nodes.bank import UioBankNode

SCENARIOS = {
    # the paper's scenario 1 on sensor 2: the default (robust) bank cannot tell sensor_1
    # from actuator_1 (docs/supervisor.md "Weak sensitivities and leakage")
    'paper_sensor_fault': ("""\
description: paper scenario 1 (sensor bias 4 m/s) on sensor 2, onset at 1 s
duration_s: 1.3
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 21}
faults:
  - {component: sensor_2, kind: bias, start_s: 1.0, magnitude: 4.0}
""", 'sensor_2', 1.0),
    'paper_actuator_fault': ("""\
description: paper scenario 2 (damper 2 force 0.5e6 N), onset at 1 s
duration_s: 1.3
ground_motion: {kind: none}
sensor_noise: {std_m_s: 1.0e-4, seed: 22}
faults:
  - {component: actuator_2, kind: additive, start_s: 1.0, magnitude: 5.0e+5}
""", 'actuator_2', 1.0),
    'elcentro_sensor_fault': ("""\
description: sensor 3 bias 0.05 m/s in El Centro's strong motion
duration_s: 3.3
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 23}
faults:
  - {component: sensor_3, kind: bias, start_s: 3.0, magnitude: 0.05}
""", 'sensor_3', 3.0),
}
ONSET_TOLERANCE_S = 0.02


@pytest.mark.parametrize('name', list(SCENARIOS))
def test_graph_diagnosis_names_the_fault_and_equals_batch(name, tmp_path):
    text, component, onset = SCENARIOS[name]
    path = tmp_path / f'{name}.yaml'
    path.write_text(text)
    with ros_graph(f'simulator.scenario:={path}',
                   "simulator.lockstep_topics:=['/control/command','/uio/residuals']",
                   "simulator.required_subscribers:=['/building/measurement=2',"
                   "'/control/command=1','/uio/residuals=1']") as executor:
        collector = Collector({contract.DIAGNOSIS: DiagnosticArray})
        supervisor, bank_node = SupervisorNode(), UioBankNode()
        nodes = [collector, supervisor, bank_node, ControllerNode()]
        for node in nodes:
            executor.add_node(node)
        # the bank must see the supervisor's subscriptions before sample 0 is published
        topics = [contract.RESIDUALS, contract.COMMAND]
        spin_until(executor, lambda: all(bank_node.count_subscribers(t) >= 1 for t in topics)
                   and collector.count_publishers(contract.DIAGNOSIS) >= 1)
        nodes.append(SimulatorNode())
        executor.add_node(nodes[-1])
        simulator = nodes[-1]
        n = simulator.sim.n_samples
        spin_until(executor, lambda: simulator.finished and supervisor.samples == n
                   and collector.messages[contract.DIAGNOSIS]
                   and contract.stamp_to_ns(collector.messages[contract.DIAGNOSIS][-1]
                                            .header.stamp) == (n - 1) * 1_000_000)
        received = list(collector.messages[contract.DIAGNOSIS])
        for node in nodes:
            node.destroy_node()
    final = {s.name: s for s in received[-1].status}
    if component == contract.MODEL_MISMATCH:
        assert final[component].level[0] == WARN, final['fdi'].message
        assert final['fdi'].message.startswith('model mismatch explains the alarms')
    else:
        assert final[component].level[0] == ERROR, final['fdi'].message
        assert final['fdi'].message.startswith(f'fault isolated: {component}')
    onset_time = float({kv.key: kv.value for kv in final[component].values}['onset_time'])
    assert onset - 1e-9 <= onset_time <= onset + ONSET_TOLERANCE_S
    others = [c for c in final if c.startswith(('actuator', 'sensor')) and c != component]
    for message in received:      # never a wrong component, never an alarm before onset
        status = {s.name: s for s in message.status}
        assert all(status[c].level[0] != ERROR for c in others)
        if contract.stamp_to_ns(message.header.stamp) < onset * 1e9:
            assert status['fdi'].level[0] in (0, 3), status['fdi'].message
    # the same decisions as the offline chain (simulate + run_bank + supervise)
    params = load_parameters()
    bank = offline.design(params)
    run = offline.run(params, bank, load_scenario(path))
    batch = supervise(offline.supervisor_config(params, bank), run.time_ns, run.residuals,
                      run.simulation.measurement, run.simulation.command)
    index = {int(t): k for k, t in enumerate(run.time_ns)}
    for message in received:
        if message.status[-1].message.startswith(contract.WATCHDOG_MESSAGES):
            continue      # the wall-clock watchdog, not a sample's decision
        k = index[contract.stamp_to_ns(message.header.stamp)]
        got = [(s.name, s.level[0], s.message) for s in message.status]
        assert got == [(s.name, s.level, s.message) for s in batch.statuses_at(k)], k
    assert np.all(np.isfinite(batch.evaluation[batch.levels[:, -1] != 3]))
