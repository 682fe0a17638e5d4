"""/diagnostics from the running graph: simulator, controller, UIO bank, supervisor and
recorder in this process, spun by the test.

Every node reports under REP-107 names with the building's hardware_id; the supervisor's
statuses carry the decisions of /fdi/diagnosis; each input goes STALE within the stated
time (sil_common.diagnostics: after STALE_AFTER_S, before STALE_AFTER_S + 2 PERIOD_S)
once the simulator stops; the bag holds /diagnostics; the recorder counts exactly the
gaps a publisher makes on purpose.
"""

from __future__ import annotations

import re
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from ros_harness import Collector, ros_graph, spin_until
from sensor_msgs.msg import JointState
from test_diagnostic_aggregator import load_analyzers, matching

from building_sim.nodes.simulator import SimulatorNode
from fdi_supervisor.nodes.supervisor import SupervisorNode
from lqr_controller.nodes.controller import ControllerNode
from sil_bag.nodes.recorder import Recorder
from sil_bag.reader import read_bag, read_diagnostics
from sil_common import cdr, contract
from sil_common import diagnostics as health
from sil_common.ros import SAMPLE_QOS
from sil_common.ros_diagnostics import DIAGNOSTICS_READER_QOS
from uio_bank.nodes.bank import UioBankNode

SCENARIO = """\
description: sensor 2 bias from 1 s, long enough for updates while the graph runs
duration_s: 3.0
ground_motion: {kind: none}
sensor_noise: {std_m_s: 1.0e-4, seed: 5}
faults:
  - {component: sensor_2, kind: bias, start_s: 1.0, magnitude: 4.0}
"""
INPUTS = ['simulator: command input', 'controller: measurement input', 'uio_bank: inputs',
          'supervisor: inputs', 'recorder: inputs']
# delivery of the status, the test's own spin, and the updaters' 1 Hz timers, which fire
# late when the one executor of six nodes is behind (0.39 s seen on a loaded machine)
SLACK_S = 1.0


class HealthListener(Node):
    """Every /diagnostics status received, with the steady time it arrived."""

    def __init__(self):
        super().__init__('health_listener')
        self.received: list[tuple[float, object]] = []
        self.create_subscription(DiagnosticArray, health.DIAGNOSTICS_TOPIC, self.on_array,
                                 DIAGNOSTICS_READER_QOS)

    def on_array(self, array: DiagnosticArray) -> None:
        now = time.monotonic()
        self.received += [(now, status) for status in array.status]

    def first(self, name: str, level: bytes, after: float = 0.0) -> float | None:
        return next((t for t, s in self.received if s.name == name and s.level == level
                     and t > after), None)


def test_graph_reports_health_and_goes_stale_in_time(tmp_path):
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(SCENARIO)
    bag = tmp_path / 'bag'
    # realtime: 3 s of wall clock whatever the machine's speed, so the 1 Hz updates see
    # the inputs flowing (lockstep finished a short run between two updates)
    with ros_graph(f'simulator.scenario:={scenario}', 'simulator.mode:=realtime',
                   "simulator.lockstep_topics:=['/control/command','/uio/residuals']",
                   "simulator.required_subscribers:=['/building/measurement=3',"
                   "'/control/command=1','/uio/residuals=1']") as executor:
        listener = HealthListener()
        collector = Collector({contract.DIAGNOSIS: DiagnosticArray})
        recorder = Recorder(bag, None, overwrite=False)
        supervisor, bank = SupervisorNode(), UioBankNode()
        for node in (listener, collector, recorder, supervisor, bank, ControllerNode()):
            executor.add_node(node)
        topics = [contract.RESIDUALS, contract.COMMAND]
        spin_until(executor, lambda: all(bank.count_subscribers(t) >= 2 for t in topics)
                   and collector.count_publishers(contract.DIAGNOSIS) >= 1)
        simulator = SimulatorNode()
        executor.add_node(simulator)
        n = simulator.sim.n_samples
        # every sample decided, or (realtime on a loaded machine loses some) the last
        # sample the supervisor got is 0.3 s old with the plant done
        spin_until(executor, lambda: simulator.finished and (
            supervisor.samples == n or (supervisor.last_sample_wall is not None
                                        and time.monotonic() - supervisor.last_sample_wall > 0.3)))
        stopped = supervisor.last_sample_wall      # the inputs' last data, the timing's zero
        # every input must go STALE; at most STALE_AFTER_S + 2 periods, plus slack
        limit_s = health.STALE_AFTER_S + 2 * health.PERIOD_S + SLACK_S
        spin_until(executor, lambda: all(listener.first(name, health.STALE, stopped)
                                         for name in INPUTS), timeout_s=limit_s + 5.0)
        recorder.close()
        diagnoses = list(collector.messages[contract.DIAGNOSIS])
    received = list(listener.received)

    statuses = [s for _, s in received]
    names = {s.name for s in statuses}
    assert {name.split(': ')[0] for name in names} == {'simulator', 'controller', 'uio_bank',
                                                      'supervisor', 'recorder'}
    analyzers = load_analyzers()
    for status in statuses:
        assert re.fullmatch(r'[a-z][a-z0-9_]*: [a-z][a-z0-9_ ]*', status.name), status.name
        assert status.hardware_id == health.HARDWARE_ID
        assert len(matching(analyzers, status.name)) == 1, status.name
        if status.name.split(': ')[1] not in ('fdi',) and not status.name.startswith(
                ('supervisor: sensor', 'supervisor: actuator', 'supervisor: ground')):
            for kv in status.values:     # units in the key (the mirrored ones keep the contract's)
                assert re.search(r'\(.+\)$', kv.key), (status.name, kv.key)

    for name in INPUTS:       # OK while data flowed, then STALE within the stated time
        ok = [t for t, s in received if s.name == name and s.level == health.OK and t <= stopped]
        assert ok, f'{name} never OK while the graph ran'
        silent_s = listener.first(name, health.STALE, stopped) - stopped
        assert health.STALE_AFTER_S - 0.1 <= silent_s <= limit_s, (name, silent_s)
        after = [s for t, s in received if s.name == name and t > stopped + limit_s]
        assert all(s.level == health.STALE for s in after), name

    # the supervisor's statuses are the decisions of /fdi/diagnosis
    decisions = [{s.name: (s.level, s.message) for s in m.status} for m in diagnoses]
    components = [name for name in decisions[0]]
    by_time: dict[float, dict] = {}
    for t, s in received:
        if s.name.startswith('supervisor: ') and s.name[12:] in components:
            by_time.setdefault(t, {})[s.name[12:]] = (s.level, s.message)
    assert by_time
    for snapshot in by_time.values():
        assert len(snapshot) == len(components)
        if all(level == health.STALE and message == 'no data yet'
               for level, message in snapshot.values()):
            continue   # before the first sample
        assert snapshot in decisions, snapshot
    isolated = [s for _, s in received if s.name == 'supervisor: sensor_2'
                and s.level == health.ERROR]
    if supervisor.supervisor.intake.counts['gaps'] == 0:
        assert isolated and isolated[0].message.startswith('fault isolated: sensor_2')
    else:
        # realtime in one test process on a loaded machine can lose runs of samples (seen
        # in a fresh-clone CI run: the executor behind by more than the readers' history,
        # the supervisor never warmed up again within the 3 s run); the designed answer is
        # a STALE decision naming the gap (and the mirror of every decision on
        # /diagnostics, checked above)
        assert any(level == health.STALE and 'data gap' in message
                   for decision in decisions for level, message in decision.values()), \
            'samples lost, but no decision says data gap'

    contents = read_bag(bag, [health.DIAGNOSTICS_TOPIC])
    logged = contents.raw(health.DIAGNOSTICS_TOPIC)
    assert len(logged) > 0
    assert logged.log_time_ns.min() >= 0 and logged.log_time_ns.max() <= (n - 1) * 1_000_000
    recorded = {name.split(': ')[0] for _, status in read_diagnostics(logged) for name in status}
    assert recorded == {'simulator', 'controller', 'uio_bank', 'supervisor', 'recorder'}


def test_recorder_counts_the_gaps_made_on_purpose(tmp_path):
    skipped = set(range(50, 53)) | {100} | set(range(200, 207))      # 11 samples
    stamps = [k for k in range(300) if k not in skipped]
    stamps.insert(150, 20)                                             # one out of order
    with ros_graph() as executor:
        recorder = Recorder(tmp_path / 'bag', [contract.MEASUREMENT, health.DIAGNOSTICS_TOPIC],
                            overwrite=False)
        listener = HealthListener()
        publisher_node = rclpy.create_node('gap_publisher')
        for node in (recorder, listener, publisher_node):
            executor.add_node(node)
        publisher = publisher_node.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
        spin_until(executor, lambda: publisher.get_subscription_count() >= 1)
        encoder = cdr.JointStateEncoder(contract.story_names(3), n_velocity=3)
        for k in stamps:
            publisher.publish(encoder.encode(k * 1_000_000, velocity=[0.0, 0.0, 0.0]))
        spin_until(executor, lambda: sum(g.count for g in recorder.gaps.topics.values())
                   == len(stamps), timeout_s=10.0)
        received_all = time.monotonic()
        # the first report after everything arrived, and the one after it (nothing new)
        spin_until(executor, lambda: len(gap_reports(listener, received_all)) >= 2,
                   timeout_s=10.0)
        spin_until(executor, lambda: listener.first('recorder: inputs', health.STALE,
                                                    received_all) is not None, timeout_s=10.0)
        recorder.close()
        final_report = recorder.gaps.report()
        executor.remove_node(publisher_node)
        publisher_node.destroy_node()
    reports = gap_reports(listener, received_all)
    for report in reports:
        values = {kv.key: kv.value for kv in report.values}
        assert values['missing samples (samples)'] == str(len(skipped))
        assert values['out of order (messages)'] == '1'
    assert reports[-1].level == health.OK          # nothing new in the last period
    warnings = [s for _, s in listener.received if s.name == 'recorder: gaps'
                and s.level == health.WARN]
    assert warnings and all('missing samples' in s.message or 'out of order' in s.message
                            for s in warnings)
    bag_status = [s for _, s in listener.received if s.name == 'recorder: bag'][-1]
    bag_values = {kv.key: kv.value for kv in bag_status.values}
    mcap_size = sum(p.stat().st_size for p in (tmp_path / 'bag').glob('*.mcap'))
    assert 0 < int(bag_values['bytes written (B)']) <= mcap_size
    assert bag_values['queue depth (messages)'] == '0'
    assert f'{len(skipped)} missing' in final_report[0], final_report


def gap_reports(listener: HealthListener, after: float) -> list:
    return [s for t, s in listener.received if s.name == 'recorder: gaps' and t > after]
