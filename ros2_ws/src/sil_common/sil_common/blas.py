"""How our processes run OpenBLAS: call these before numpy loads.

:func:`use_one_blas_thread` - one BLAS thread per node process. The nodes' matrices have
at most a few tens of rows: OpenBLAS's worker threads cost more than they save on them,
and they spin-wait for work (``exec_blas_async_wait``). With the plant and the controller
at SCHED_FIFO (``run_sil.py --rt-priority``) that spinning hung both processes at 100 %
CPU each in the model's ``expm`` at start-up: each main thread spun, waiting for its
worker thread, which the other process's spinning thread, of the same FIFO priority, kept
off the second core (gdb backtrace on the 2-core machine).

:func:`pin_blas_kernels` - the same OpenBLAS kernels on every x86-64 machine with AVX2
(``OPENBLAS_CORETYPE=Haswell``). OpenBLAS picks its kernels by CPU at load time, and
kernels of another CPU round differently: the model's discretisation (``expm``) and with
it every stream of the offline chain and the graph changed in the last bits from an
AVX-512 machine (SkylakeX kernels) to an AMD one without AVX-512 (Haswell kernels), and
the golden streams (tests/golden_streams.py), which pin those bits, failed on the second.
Without AVX2 and FMA (the Haswell kernels' instructions) nothing is pinned.

Each ``<package>.nodes`` package calls both on import (:func:`configure_node_blas`), so
``ros2 run`` gets them too, and so does ``scripts/run_sil.py``; ``fdi_evaluation`` and the
tests pin the kernels. A value already in the environment is kept.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')
CORETYPE_VARIABLE = 'OPENBLAS_CORETYPE'
PINNED_CORETYPE = 'Haswell'
PINNED_CORETYPE_NEEDS = frozenset({'avx2', 'fma'})   # the kernels' instructions (cpuinfo flags)


def use_one_blas_thread(environ: MutableMapping[str, str] = os.environ) -> None:
    """One BLAS/OpenMP thread unless the environment already says how many."""
    for variable in THREAD_VARIABLES:
        environ.setdefault(variable, '1')


def cpu_flags(cpuinfo: str | None = None) -> frozenset[str]:
    """The first processor's flags in ``/proc/cpuinfo`` (``cpuinfo``: its text); empty
    where there is none (not Linux, not x86)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path('/proc/cpuinfo').read_text()
        except OSError:
            return frozenset()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(':')
        if key.strip() == 'flags':
            return frozenset(value.split())
    return frozenset()


def pin_blas_kernels(environ: MutableMapping[str, str] = os.environ,
                     flags: frozenset[str] | None = None) -> bool:
    """``OPENBLAS_CORETYPE=Haswell`` where the CPU has AVX2 and FMA and the environment
    names no core type; True if the environment now pins one."""
    if CORETYPE_VARIABLE in environ:
        return True
    if not PINNED_CORETYPE_NEEDS <= (cpu_flags() if flags is None else flags):
        return False
    environ[CORETYPE_VARIABLE] = PINNED_CORETYPE
    return True


def configure_node_blas(environ: MutableMapping[str, str] = os.environ) -> None:
    """What a node process calls before numpy loads: one BLAS thread, the pinned kernels."""
    use_one_blas_thread(environ)
    pin_blas_kernels(environ)
