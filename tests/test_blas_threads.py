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

from sil_common.blas import (
    THREAD_VARIABLES,
    configure_node_blas,
    cpu_flags,
    pin_blas_kernels,
    use_one_blas_thread,
)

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


CPUINFO = '''processor\t: 0
vendor_id\t: AuthenticAMD
flags\t\t: fpu sse2 {extra} pni
processor\t: 1
flags\t\t: fpu
'''


def test_the_kernels_are_pinned_where_the_cpu_runs_them_and_a_value_set_is_kept():
    assert cpu_flags(CPUINFO.format(extra='avx2 fma')) == {'fpu', 'sse2', 'avx2', 'fma', 'pni'}
    environ = {}
    assert pin_blas_kernels(environ, cpu_flags(CPUINFO.format(extra='avx2 fma')))
    assert environ == {'OPENBLAS_CORETYPE': 'Haswell'}
    for extra in ('avx2', 'fma', ''):            # the Haswell kernels need both
        environ = {}
        assert not pin_blas_kernels(environ, cpu_flags(CPUINFO.format(extra=extra)))
        assert environ == {}
    environ = {'OPENBLAS_CORETYPE': 'Zen'}
    assert pin_blas_kernels(environ, frozenset())
    assert environ == {'OPENBLAS_CORETYPE': 'Zen'}
    assert cpu_flags('no flags here') == frozenset()


def test_a_node_process_gets_both_one_thread_and_the_kernels_of_this_cpu():
    environ = {}
    configure_node_blas(environ)
    pinned = {'OPENBLAS_CORETYPE': 'Haswell'} if pin_blas_kernels({}) else {}
    assert environ == dict.fromkeys(THREAD_VARIABLES, '1') | pinned


PINNED_KERNELS = '''
import {package}
import os
print(os.environ.get('OPENBLAS_CORETYPE'))
'''


@pytest.mark.skipif(not pin_blas_kernels({}), reason='the CPU has no AVX2 and FMA')
@pytest.mark.parametrize('package', [f'{p}.nodes' for p in NODE_PACKAGES] + ['fdi_evaluation'])
def test_importing_a_package_of_ours_first_pins_the_kernels(package):
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_CORETYPE'}
    out = subprocess.run([sys.executable, '-c', PINNED_KERNELS.format(package=package)],
                         capture_output=True, text=True, env=env, timeout=60, check=True)
    assert out.stdout.split() == ['Haswell']
