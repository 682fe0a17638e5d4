"""DDS stays on loopback: the sockets of a running two-process graph (the controller node
and a probe that feeds it measurements and waits for its commands) are read from
/proc/<pid>/net/{udp,tcp}{,6} through the processes' socket inodes; any address that is not
127.0.0.0/8 or ::1 fails. The same graph with the profile switched off must show the
Ethernet address, so the check is shown to see what it is meant to see."""

from __future__ import annotations

import ipaddress
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sil_common.parameters import default_parameter_file
from sil_common.ros import LOOPBACK_PROFILE, PROFILE_VARIABLES

ROOT = Path(__file__).resolve().parent.parent
INSTALL = ROOT / 'ros2_ws' / 'install'
CONTROLLER = INSTALL / 'lqr_controller' / 'lib' / 'lqr_controller' / 'controller'
# Publishes measurements until 20 commands came back, prints 'ready', then keeps spinning.
PROBE = '''
import signal, sys, time                       # noqa: E401
import rclpy
from sensor_msgs.msg import JointState
from sil_common import cdr, contract
from sil_common.ros import SAMPLE_QOS, make_executor
rclpy.init()
node = rclpy.create_node('loopback_probe')
got = []
node.create_subscription(JointState, contract.COMMAND, got.append, SAMPLE_QOS, raw=True)
publisher = node.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
encoder = cdr.JointStateEncoder(contract.story_names(3), n_velocity=3)
executor = make_executor()
executor.add_node(node)
k = 0
deadline = time.monotonic() + 60
while len(got) < 20 and time.monotonic() < deadline:
    if publisher.get_subscription_count():
        k += 1
        publisher.publish(encoder.encode(k * 1_000_000, velocity=[0.0, 0.0, 0.0]))
    executor.spin_once(timeout_sec=0.01)
print('ready' if len(got) >= 20 else 'no commands', flush=True)
# exit on the test's SIGTERM (it ignored it: each test waited 10 s for the kill after it)
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    executor.spin_once(timeout_sec=0.1)
'''


def _address(hex_address: str) -> str:
    raw = bytes.fromhex(hex_address)
    if len(raw) == 4:
        return socket.inet_ntop(socket.AF_INET, struct.pack('<I', int(hex_address, 16)))
    # IPv6: four 32-bit words, each in host (little-endian) order
    return socket.inet_ntop(socket.AF_INET6, b''.join(raw[i:i + 4][::-1]
                                                      for i in range(0, 16, 4)))


def bound_addresses(pid: int) -> list[tuple[str, str, int]]:
    """(protocol, local address, port) of every IP socket the process holds."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            target = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[len('socket:['):-1])
    found = []
    for protocol in ('udp', 'udp6', 'tcp', 'tcp6'):
        table = Path(f'/proc/{pid}/net/{protocol}')
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                address, port = fields[1].split(':')
                found.append((protocol, _address(address), int(port, 16)))
    return found


def not_loopback(sockets):
    return [s for s in sockets if not ipaddress.ip_address(s[1]).is_loopback]


def _graph_sockets(env: dict) -> list[tuple[str, str, int]]:
    """Sockets of the controller and of the probe once commands flow between them."""
    controller = subprocess.Popen([str(CONTROLLER), '--ros-args', '--params-file',
                                   str(default_parameter_file())], env=env, text=True,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    probe = subprocess.Popen([sys.executable, '-c', PROBE], env=env, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        line = probe.stdout.readline().strip()
        assert line == 'ready', f'no commands came back from the controller: {line!r}'
        time.sleep(0.5)       # discovery traffic has opened every sender by now
        return bound_addresses(controller.pid) + bound_addresses(probe.pid)
    finally:
        ignored = []
        for process in (controller, probe):
            process.terminate()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
                ignored.append(process.args[0])
        assert not ignored, f'ignored SIGTERM for 10 s: {ignored}'


def test_every_socket_of_the_graph_is_on_loopback():
    loaded = [os.environ.get(name, '') for name in PROFILE_VARIABLES]
    assert any(Path(p).name == LOOPBACK_PROFILE and Path(p).is_file() for p in loaded), \
        f'the loopback profile is not loaded ({PROFILE_VARIABLES[0]}={loaded[0]!r}): ' \
        'source scripts/env.sh'
    # what the project's scripts and tests pass to their nodes (LOCALHOST included)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    sockets = _graph_sockets(env)
    assert sockets and not not_loopback(sockets), sockets


def test_the_check_sees_other_interfaces_without_the_profile():
    import psutil
    interfaces = {a.address for addresses in psutil.net_if_addrs().values()
                  for a in addresses if a.family == socket.AF_INET}
    if not any(not ipaddress.ip_address(a).is_loopback for a in interfaces):
        pytest.skip('this machine has no interface but loopback')
    env = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    assert not_loopback(_graph_sockets(env))
