"""Shared test set-up: DDS stays on loopback, every run gets its own ROS domain, and no
ROS node outlives its test."""

import gc
import os
import random
import sys

import pytest

from sil_common.blas import pin_blas_kernels, use_one_blas_thread

# before numpy loads: the BLAS kernels of every machine with AVX2, so that the golden
# streams' bits are those of any such machine (sil_common.blas); graph runs inherit it.
# And one BLAS thread, as in every node process: the count of scipy's OpenBLAS was
# otherwise the default or 1 depending on whether a test module importing a nodes package
# (which sets 1) came before scipy loaded, and a knife-edge design (a DARE that fails with
# one count and not the other) changed with the order of the test files.
pin_blas_kernels()
use_one_blas_thread()

# Set before rclpy is imported anywhere: each pytest run talks only to itself, and each
# pytest-xdist worker (gw0, gw1, gw2) of a run gets a domain of its own next to the run's
# (three workers on two cores: the graph tests spend much of their time waiting).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))
_worker = os.environ.get('PYTEST_XDIST_WORKER', '')
if _worker.startswith('gw'):
    os.environ['ROS_DOMAIN_ID'] = str(
        (int(os.environ['ROS_DOMAIN_ID']) + 1 + int(_worker[2:])) % 101 + 1)


@pytest.fixture(autouse=True)
def _no_node_outlives_its_test():
    """Destroy every rclpy node left alive after a test (e.g. one a failed assertion's
    traceback still references): its transient-local publishers would otherwise replay
    their history into every later test's graph on this domain - one failure became ten."""
    yield
    node_module = sys.modules.get('rclpy.node')
    if node_module is None:
        return
    for obj in gc.get_objects():
        try:
            is_node = isinstance(obj, node_module.Node)
        except ReferenceError:   # a dead weakref.proxy (seen once after a WebSocket test)
            continue
        if is_node:
            try:
                obj.destroy_node()
            except Exception:  # noqa: BLE001, S110 - already destroyed or context gone
                pass


@pytest.fixture
def context():
    """rclpy initialised for one test; yields a list to put the test's nodes in, destroyed
    after it."""
    import rclpy
    rclpy.init()
    nodes = []
    yield nodes
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
