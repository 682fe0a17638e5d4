"""Foxglove: the live bridge over the WebSocket protocol, and the layout on a recorded bag.

One graph run (simulator, controller, bank, supervisor, recorder and the bridge in this
process) is watched by a WebSocket client on 127.0.0.1 speaking the Foxglove protocol
(subprotocol foxglove.sdk.v1: JSON advertise/subscribe, binary message data = opcode 1,
uint32 subscription id, uint64 log time, payload). What it receives is compared with the
bag the recorder wrote of the same run, byte for byte; the layout's message paths are
evaluated on that bag by the rules of Foxglove's message path syntax.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import struct
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from ros_harness import Collector, ros_graph, spin_until
from websockets.sync.client import connect

from building_sim.nodes.simulator import SimulatorNode
from fdi_evaluation.foxglove_layout import layout_for_parameters
from fdi_supervisor.nodes.supervisor import SupervisorNode
from lqr_controller.nodes.controller import ControllerNode
from sil_bag.live_view import LIVE_TOPICS, Decimator, LiveView
from sil_bag.nodes.foxglove_bridge import FoxgloveBridge
from sil_bag.nodes.recorder import Recorder
from sil_bag.reader import deserialize, read_bag, typestore
from sil_bag.topics import DIAGNOSTIC_ARRAY, contract_topics
from sil_common import contract
from sil_common.parameters import load_parameters
from uio_bank.nodes.bank import UioBankNode

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / 'docs' / 'foxglove_layout.json'
SCENARIO = """\
description: sensor 2 bias from 0.8 s (the robust bank does not tell sensor_1 from actuator_1)
duration_s: 1.2
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 7}
faults:
  - {component: sensor_2, kind: bias, start_s: 0.8, magnitude: 4.0}
"""
RATE_HZ = 50.0


class FoxgloveClient(threading.Thread):
    """Subscribes to every channel the server advertises; keeps what arrives."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.url = url
        self.channels: dict[int, dict] = {}
        self.server_info: dict | None = None
        self.messages: list[tuple[str, int, bytes]] = []     # (topic, log time, payload)
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            with connect(self.url, subprotocols=['foxglove.sdk.v1']) as socket:
                while not self.stop.is_set():
                    try:
                        frame = socket.recv(timeout=0.05)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        self.on_json(socket, json.loads(frame))
                    elif frame[0] == 1:
                        subscription, log_time = struct.unpack_from('<IQ', frame, 1)
                        topic = self.channels[subscription]['topic']
                        self.messages.append((topic, log_time, bytes(frame[13:])))
        except BaseException as error:  # noqa: BLE001 - surfaced by the test
            self.error = error

    def on_json(self, socket, message: dict) -> None:
        if message['op'] == 'serverInfo':
            self.server_info = message
        elif message['op'] == 'advertise':
            new = [c for c in message['channels'] if c['id'] not in self.channels]
            self.channels.update({c['id']: c for c in new})
            socket.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': c['id'], 'channelId': c['id']} for c in new]}))


@pytest.fixture(scope='module')
def watched_run(tmp_path_factory):
    """(bag, client, samples, bridge view counts) of one run watched live."""
    tmp = tmp_path_factory.mktemp('foxglove')
    scenario = tmp / 'scenario.yaml'
    scenario.write_text(SCENARIO)
    bag = tmp / 'bag'
    with ros_graph(f'simulator.scenario:={scenario}',
                   "simulator.lockstep_topics:=['/control/command','/uio/residuals']",
                   "simulator.required_subscribers:=['/building/measurement=4',"
                   "'/control/command=1','/uio/residuals=1']") as executor:
        types = contract_topics(8, residuals='merged')
        bridge = FoxgloveBridge({t: types[t] for t in LIVE_TOPICS}, port=0, rate_hz=RATE_HZ)
        client = FoxgloveClient(f'ws://127.0.0.1:{bridge.server.port}')
        client.start()
        collector = Collector({contract.DIAGNOSIS: DiagnosticArray})
        recorder = Recorder(bag, list(types), overwrite=False)
        supervisor, bank = SupervisorNode(), UioBankNode()
        for node in (bridge, collector, recorder, supervisor, bank, ControllerNode()):
            executor.add_node(node)
        spin_until(executor, lambda: len(client.channels) == len(LIVE_TOPICS)
                   and bank.count_subscribers(contract.RESIDUALS) >= 2, timeout_s=30)
        time.sleep(0.2)                     # the client's subscribe reaches the server
        simulator = SimulatorNode()
        executor.add_node(simulator)
        n = simulator.sim.n_samples
        spin_until(executor, lambda: simulator.finished and supervisor.samples == n)
        deadline = time.monotonic() + 1.0   # the last decisions reach the bridge
        spin_until(executor, lambda: time.monotonic() > deadline)
        forwarded = dict(bridge.view.forwarded)
        recorder.close()
        client.stop.set()
        client.join(timeout=5)
        bridge.close()
    assert client.error is None, client.error
    return bag, client, n, forwarded


def test_server_advertises_the_live_topics_with_the_bags_schemas(watched_run):
    bag, client, _, _ = watched_run
    assert client.server_info is not None and client.server_info['name'] == 'sil_building'
    advertised = {c['topic']: c for c in client.channels.values()}
    assert set(advertised) == set(LIVE_TOPICS)
    with (bag / 'bag.mcap').open('rb') as stream:
        schemas = {s.name: s.data.decode() for s in make_reader(stream).get_summary()
                   .schemas.values()}
    for topic, channel in advertised.items():
        assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg'
        assert channel['schemaName'] == contract_topics(8, residuals='merged')[topic]
        assert channel['schema'] == schemas[channel['schemaName']], topic


def test_messages_are_the_bags_bytes_decimated_per_sample_topic(watched_run):
    bag, client, n, forwarded = watched_run
    contents = read_bag(bag, LIVE_TOPICS)
    period_ns = round(1e9 / RATE_HZ)
    for topic in LIVE_TOPICS:
        got = [(t, data) for name, t, data in client.messages if name == topic]
        assert len(got) == forwarded[topic], topic          # the server lost none
        raw = contents.raw(topic)
        in_bag: dict[int, list[bytes]] = {}
        for t, data in zip(raw.log_time_ns, raw.data, strict=True):
            in_bag.setdefault(int(t), []).append(bytes(data))
        for t, data in got:
            assert data in in_bag.get(t, []), (topic, t)     # same bytes at the same time
        if contract_topics(8, residuals='merged')[topic] == DIAGNOSTIC_ARRAY:
            if topic == contract.DIAGNOSIS:   # every decision of the run, none decimated
                assert sorted(t for t, _ in got) == sorted(int(t) for t in raw.log_time_ns)
            continue
        stamps = [t for t, _ in got]
        assert min(np.diff(stamps)) >= period_ns, topic
        assert math.ceil(n / 20) * 0.9 <= len(stamps) <= math.ceil(n / 20), (topic, len(stamps))
    # and they decode (rosbags, independent of sil_common.cdr) to the bag's values
    state = [(t, data) for name, t, data in client.messages if name == contract.STATE]
    raw = contents.raw(contract.STATE)
    index = {int(t): i for i, t in enumerate(raw.log_time_ns)}
    for t, data in state[:5]:
        live = typestore().deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        recorded = deserialize(raw, index[t])
        assert np.array_equal(live.velocity, recorded.velocity)
        assert np.array_equal(live.effort, recorded.effort)


# -- the layout -------------------------------------------------------------------------
_TOKEN = re.compile(r'\.(\w+)|\[(\d+)\]|\[(:)\]|\{(\w+)=="([^"]*)"\}')


def message_path(path: str) -> tuple[str, list]:
    """(topic, steps) of a Foxglove message path of the forms the layout uses."""
    topic, _, rest = path.partition('.')
    rest = '.' + rest
    steps, position = [], 0
    while position < len(rest):
        match = _TOKEN.match(rest, position)
        assert match, f'{path}: cannot parse at {rest[position:]!r}'
        field, index, slice_all, key, literal = match.groups()
        steps.append(('field', field) if field else ('index', int(index)) if index else
                     ('all', None) if slice_all else ('filter', (key, literal)))
        position = match.end()
    return topic, steps


def evaluate(steps: list, message) -> list:
    """The values a path gives on one message (Foxglove's queriedData)."""
    values = [message]
    for kind, arg in steps:
        if kind == 'field':
            values = [getattr(v, arg) for v in values]
        elif kind == 'index':
            values = [v[arg] for v in values if arg < len(v)]
        elif kind == 'all':
            values = [item for v in values for item in v]
        else:
            key, literal = arg
            values = [v for v in values if str(getattr(v, key)) == literal]
    return values


def test_layout_file_is_the_one_made_from_the_parameter_file():
    assert json.loads(LAYOUT.read_text()) == layout_for_parameters(load_parameters())


def test_layout_panels_read_the_recorded_bag(watched_run):
    bag, _, n, _ = watched_run
    layout = json.loads(LAYOUT.read_text())
    config = layout['configById']

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(node['second'])

    assert sorted(leaves(layout['layout'])) == sorted(config)
    kinds = {key.split('!')[0] for key in config}
    assert kinds == {'Plot', 'StateTransitions', 'DiagnosticSummary'}
    contents = read_bag(bag)
    series: dict[str, list] = {}
    for key, panel in config.items():
        if key.startswith('DiagnosticSummary'):
            assert contents.types[panel['topicToRender']] == DIAGNOSTIC_ARRAY
            assert len(contents.raw(panel['topicToRender'])) > 0
            continue
        for entry in panel['paths']:
            topic, steps = message_path(entry['value'])
            raw = contents.raw(topic)
            assert len(raw) > 0, entry['value']
            values = []
            for i in range(len(raw)):
                found = evaluate(steps, deserialize(raw, i))
                assert len(found) == 1, (entry['value'], found)   # one value per message
                values.append(float(found[0]) if not isinstance(found[0], bytes)
                              else found[0][0])
            series[entry['label']] = values
    # what the panels then show: numbers, and the run's story
    assert all(all(isinstance(v, float) for v in s) for s in series.values())
    assert any(np.isfinite(series[f'J_{i} evaluation']).any() for i in range(1, 9))
    assert np.isfinite(series['true story 1']).all()
    assert np.isfinite(series['applied damper 1']).all()
    assert series['sensor_2 injected'][-1] == 2 and series['sensor_2 injected'][0] == 0
    for component in ('sensor_2', 'fdi'):     # ERROR on data; STALE after the run stopped
        decided = [v for v in series[f'{component} diagnosed'] if v != 3]
        assert decided[-1] == 2 and series[f'{component} diagnosed'][-1] == 3, component
    assert 2 not in series['actuator_2 diagnosed']            # never a wrong isolation
    above = [i for i in range(1, 9) if any(
        j > th for j, th in zip(series[f'J_{i} evaluation'], series[f'Th_{i} threshold'],
                                strict=True))]
    assert above, 'no observer above its threshold after the fault'


# -- Foxglove's own readers on the bag (optional: needs npm and the npm registry) --------------
JS_PACKAGES = ['@mcap/core@2', '@foxglove/rosmsg@5', '@foxglove/rosmsg2-serialization@3',
               'fzstd@0.1']


@pytest.fixture(scope='module')
def foxglove_js() -> Path:
    """A folder with Foxglove's MCAP and ROS 2 readers installed and tests/js/decode_bag.mjs."""
    folder = Path(tempfile.gettempdir()) / 'sil_foxglove_js'
    if not (folder / 'node_modules' / 'fzstd').is_dir():
        if shutil.which('npm') is None or shutil.which('node') is None:
            pytest.skip('node/npm not available')
        folder.mkdir(exist_ok=True)
        try:
            result = subprocess.run(['npm', 'install', '--prefix', str(folder), '--no-audit',
                                     '--no-fund', '--silent', *JS_PACKAGES],
                                    capture_output=True, text=True, timeout=300)
        except subprocess.TimeoutExpired:
            pytest.skip('npm install timed out')
        if result.returncode != 0:
            pytest.skip(f'npm cannot install {" ".join(JS_PACKAGES)}: '
                        f'{(result.stderr.strip().splitlines() or ["?"])[-1]}')
    shutil.copy(ROOT / 'tests' / 'js' / 'decode_bag.mjs', folder / 'decode_bag.mjs')
    return folder


def test_foxglove_readers_decode_the_bag(watched_run, foxglove_js):
    bag = watched_run[0]
    topics = [contract.MEASUREMENT, contract.STATE, contract.DIAGNOSIS, '/diagnostics']
    result = subprocess.run(['node', str(foxglove_js / 'decode_bag.mjs'),
                             str(bag / 'bag.mcap'), *topics],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    decoded: dict[str, list] = {t: [] for t in topics}
    for line in result.stdout.splitlines():
        record = json.loads(line)
        decoded[record['topic']].append((int(record['log_time']), record['message']))
    contents = read_bag(bag, topics)
    for topic in topics:
        raw = contents.raw(topic)
        assert len(decoded[topic]) == len(raw) > 0, topic
        for i, (log_time, message) in enumerate(decoded[topic]):
            assert log_time == int(raw.log_time_ns[i]), topic
            ours = deserialize(raw, i)
            stamp = message['header']['stamp']
            assert (stamp['sec'], stamp['nanosec']) == (ours.header.stamp.sec,
                                                        ours.header.stamp.nanosec)
            if contract_topics(8, residuals='merged')[topic] == DIAGNOSTIC_ARRAY:
                assert [(s['name'], s['level'], s['message'], s['hardware_id'],
                         [(kv['key'], kv['value']) for kv in s['values']])
                        for s in message['status']] == [
                    (s.name, s.level, s.message, s.hardware_id,
                     [(kv.key, kv.value) for kv in s.values]) for s in ours.status], topic
            else:
                assert message['name'] == list(ours.name)
                for field in ('position', 'velocity', 'effort'):
                    assert message[field] == list(getattr(ours, field)), (topic, field)


def test_decimator_admits_one_stamp_per_period_and_restarts_on_a_reset():
    decimator = Decimator(20)
    admitted = [t for t in [0, 1, 19, 20, 21, 45, 60, 64, 5, 10, 25] if decimator.admit(t)]
    assert admitted == [0, 20, 45, 5, 25]
    with pytest.raises(ValueError, match='positive'):
        LiveView({}, rate_hz=0)
