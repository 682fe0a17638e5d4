"""One BLAS thread per node process: call :func:`use_one_blas_thread` before numpy loads.

The nodes' matrices have at most a few tens of rows: OpenBLAS's worker threads cost more
than they save on them, and they spin-wait for work (``exec_blas_async_wait``). With the
plant and the controller at SCHED_FIFO (``run_sil.py --rt-priority``) that spinning hung
both processes at 100 % CPU each in the model's ``expm`` at start-up: each main thread
spun, waiting for its worker thread, which the other process's spinning thread, of the
same FIFO priority, kept off the second core (gdb backtrace on the 2-core machine). Each
``<package>.nodes`` package calls it on import, so ``ros2 run`` gets it too; a value
already in the environment is kept.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def use_one_blas_thread(environ: MutableMapping[str, str] = os.environ) -> None:
    """One BLAS/OpenMP thread unless the environment already says how many."""
    for variable in THREAD_VARIABLES:
        environ.setdefault(variable, '1')
