"""The graph with the compiled cores (run_sil.py --compiled): the switch reaches the
controller, the bank and the supervisor in the default layout (the control loop and the
monitor processes) and in one process; both record the same samples, and the plant and
command streams are, to the bit, the offline chain's with the same switch
(fdi_evaluation.simulated_bag). Every diagnosis the node published is, to the bit, what the
supervisor core with the same config (``compiled_cores: true``) decides on the recorded
residual messages. The message carries J_i and Th_i to six digits, which
rounding does not reach: the Python core gives these bytes as well on this run (checked),
so the switch is seen in the node's log line, and the unrounded comparison with the Python
evaluation is tests/test_compiled_supervisor.py's."""

from __future__ import annotations

import pytest
from ros_harness import bag_decisions, damper_fault_scenario, record_graph

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_evaluation.simulated_bag import write_simulated_bag
from fdi_supervisor.nodes.supervisor import to_bytes
from fdi_supervisor.supervisor import Supervisor
from sil_bag.reader import read_bag, read_joint_states
from sil_bag.topics import per_sample_topics, stamp_ns_of_cdr
from sil_common import contract
from sil_common.parameters import load_parameters

pytest.importorskip('numba')
SCENARIO = damper_fault_scenario(2.0, 'compiled cores')
SAID = ('estimator: compiled (numba, compiled_cores)', 'step compiled (numba, compiled_cores)',
        'evaluation: compiled (numba, compiled_cores)')     # controller, bank, supervisor
EXACT = [contract.MEASUREMENT, contract.COMMAND, contract.STATE, contract.GROUND_ACCELERATION]


def offline_bytes(bag) -> dict[int, bytes]:
    """stamp -> the /fdi/diagnosis bytes of the compiled supervisor core stepped over the
    bag's /uio/residuals (residuals, then the y_k and u_k they carry)."""
    params = dict(load_parameters(), compiled_cores=True)
    supervisor = Supervisor(closed_loop.supervisor_config(params, closed_loop.design(params)))
    n_obs, p = supervisor.config.evaluation.n_observers, 3
    residuals = read_joint_states(bag.raw(contract.RESIDUALS))
    made = {}
    for stamp, row in zip(residuals.stamp_ns, residuals.velocity, strict=True):
        diagnosis = supervisor.step(int(stamp), row[:n_obs * p].reshape(n_obs, p),
                                    row[n_obs * p:(n_obs + 1) * p],
                                    row[(n_obs + 1) * p:])
        made[int(stamp)] = to_bytes(diagnosis)
    return made


def test_the_compiled_graph_publishes_what_the_compiled_core_decides(tmp_path):
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(SCENARIO)
    bags, outputs = {}, {}
    for name, options in (('default', []), ('one process', ['--single-process'])):
        bags[name] = tmp_path / name.replace(' ', '_')
        run = record_graph(bags[name], '--scenario', str(scenario), '--compiled', *options)
        logs = ''.join(f.read_text() for f in bags[name].with_name(
            bags[name].name + '_logs').glob('*.log'))
        outputs[name] = run.stdout + run.stderr + logs
        for said in SAID:
            assert said in outputs[name], (name, said)
        assert 'actuator_2' in run.stdout and 'isolated' in run.stdout, run.stdout[-2000:]
    recorded = {name: read_bag(bag) for name, bag in bags.items()}
    for topic in sorted(per_sample_topics(8) & set(recorded['default'].types)):
        streams = [{stamp_ns_of_cdr(d): bytes(d) for d in bag.raw(topic).data}
                   for bag in recorded.values()]
        assert len(streams[0]) == 2000 and streams[0] == streams[1], topic
    offline = read_bag(write_simulated_bag(tmp_path / 'offline', dict(
        load_parameters(), compiled_cores=True), load_scenario(scenario)))
    for topic in EXACT:
        assert len(offline.raw(topic)) == 2000
        for name, bag in recorded.items():
            assert bag.raw(topic).data == offline.raw(topic).data, (name, topic)
    expected = offline_bytes(recorded['default'])
    for name, bag in recorded.items():
        decisions = bag_decisions(bag)
        assert len(decisions) >= 2000 // contract.DIAGNOSIS_PERIOD_SAMPLES, name
        for data, _ in decisions:
            assert bytes(data) == expected[stamp_ns_of_cdr(data)], (name, stamp_ns_of_cdr(data))
        assert any(status.level == contract.ERROR for _, statuses in decisions
                   for component, status in statuses.items() if component == 'actuator_2')
