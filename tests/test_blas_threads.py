"""Every node process runs its numerics in one BLAS thread (sil_common.blas).

Checked in a fresh interpreter per package, as ``ros2 run`` starts a node: importing the
package's ``nodes`` sets the thread count before numpy loads, and a BLAS call then starts
no worker thread; with two threads asked for explicitly (a value the user exported is
kept) the same call does start them, so the count can tell the difference.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from sil_common.blas import THREAD_VARIABLES, use_one_blas_thread

NODE_PACKAGES = ('building_sim', 'lqr_controller', 'uio_bank', 'fdi_supervisor', 'sil_bag')

# threads of the process after a BLAS call large enough for OpenBLAS to share it out
THREADS_AFTER_BLAS = '''
import os
import {package}
import numpy as np
np.ones((400, 400)) @ np.ones((400, 400))
print(os.environ.get('OPENBLAS_NUM_THREADS'), len(os.listdir('/proc/self/task')))
'''


def threads_after_blas(package: str, **environment: str) -> tuple[str, int]:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES} | environment
    out = subprocess.run([sys.executable, '-c', THREADS_AFTER_BLAS.format(package=package)],
                         capture_output=True, text=True, env=env, timeout=60, check=True)
    value, threads = out.stdout.split()
    return value, int(threads)


@pytest.mark.skipif(os.cpu_count() < 2 or not os.path.isdir('/proc/self/task'),
                    reason='needs two cores and Linux /proc')
@pytest.mark.parametrize('package', NODE_PACKAGES)
def test_importing_the_nodes_package_gives_one_blas_thread(package, threads_with_two):
    value, threads = threads_after_blas(f'{package}.nodes')
    assert value == '1'
    assert threads < threads_with_two, (threads, threads_with_two)


@pytest.fixture(scope='module')
def threads_with_two():
    """The same call where two BLAS threads are asked for (and the nodes package not
    imported): the count the test must come in under."""
    value, threads = threads_after_blas('os', OPENBLAS_NUM_THREADS='2')
    assert value == '2'
    return threads


def test_a_value_in_the_environment_is_kept():
    environ = {'OPENBLAS_NUM_THREADS': '4'}
    use_one_blas_thread(environ)
    assert environ == {'OPENBLAS_NUM_THREADS': '4', 'OMP_NUM_THREADS': '1',
                       'MKL_NUM_THREADS': '1'}
