"""run_sil's scheduling of the realtime graph: the command path (simulator, controller) at
SCHED_FIFO where allowed, the nodes off it niced (their process and, where the kernel
groups by session, their session's autogroup) when --monitor-nice asks."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope='module')
def run_sil():
    spec = importlib.util.spec_from_file_location('run_sil_under_test',
                                                  ROOT / 'scripts' / 'run_sil.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def wait_for_exec(pid: int, program: str) -> None:
    """Until the process runs ``program``: nice and chrt set the scheduling, then exec it."""
    deadline = time.monotonic() + 10.0
    while (Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')[0] != program.encode()
           and time.monotonic() < deadline):
        time.sleep(0.01)


def autogroup_nice(pid: int) -> int | None:
    """The nice value of the process's autogroup, None where the kernel has none."""
    try:
        return int(Path(f'/proc/{pid}/autogroup').read_text().split()[-1])
    except OSError:
        return None


def test_monitors_are_niced_and_the_command_path_is_not(run_sil, tmp_path):
    graph = run_sil.Graph(tmp_path, monitor_nice=7)
    try:
        for name in ('uio_bank', 'recorder', *run_sil.COMMAND_PATH):
            graph.start(name, ['sleep', '30'])
        pids = {name: process.pid for name, process in graph.processes.items()}
        for pid in pids.values():
            wait_for_exec(pid, 'sleep')
        for name in ('uio_bank', 'recorder'):
            assert os.getpriority(os.PRIO_PROCESS, pids[name]) == 7, name
            assert autogroup_nice(pids[name]) in (7, None), name
        for name in run_sil.COMMAND_PATH:
            assert os.getpriority(os.PRIO_PROCESS, pids[name]) == 0, name
            assert autogroup_nice(pids[name]) in (0, None), name
    finally:
        graph.stop()
    assert all(process.poll() is not None for process in graph.processes.values())


def test_no_monitor_nice_changes_nothing(run_sil, tmp_path):
    graph = run_sil.Graph(tmp_path)
    try:
        graph.start('supervisor', ['sleep', '30'])
        pid = graph.processes['supervisor'].pid
        assert os.getpriority(os.PRIO_PROCESS, pid) == 0
        assert autogroup_nice(pid) in (0, None)
    finally:
        graph.stop()


def fifo_allowed() -> bool:
    return subprocess.run(['chrt', '-f', '10', 'true'], capture_output=True).returncode == 0


def test_priority_zero_is_off(run_sil):
    assert run_sil.realtime_prefix(0) == []


@pytest.mark.skipif(not fifo_allowed(), reason='SCHED_FIFO is not allowed here')
def test_the_command_path_runs_sched_fifo_where_allowed(run_sil, tmp_path):
    prefix = run_sil.realtime_prefix(run_sil.RT_PRIORITY)
    assert prefix == ['chrt', '-f', str(run_sil.RT_PRIORITY)]
    process = subprocess.Popen([*prefix, 'sleep', '30'])
    try:
        wait_for_exec(process.pid, 'sleep')
        assert os.sched_getscheduler(process.pid) == os.SCHED_FIFO
        assert os.sched_getparam(process.pid).sched_priority == run_sil.RT_PRIORITY
    finally:
        process.kill()
        process.wait()


@pytest.mark.parametrize('option', [['--rt-priority', '100'], ['--monitor-nice', '20'],
                                    ['--monitor-nice', '-1']])
def test_out_of_range_priorities_are_one_line_errors(option):
    result = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), *option],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.count('\n') == 1 and result.stderr.startswith('error: --')
