"""The run script stops cleanly: on Ctrl-C, and when one of its processes dies."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from run_script_support import (
    assert_no_process_left,
    make_run_files,
    processes_using,
    start_long_run,
)


@pytest.fixture
def run_files(tmp_path):
    return make_run_files(tmp_path)


@pytest.mark.parametrize('options, program, name', [
    ([], b'lqr_controller/control_loop', 'control_loop'),         # the default: the loop
    (['--no-loop-process'], b'lqr_controller/controller', 'controller'),
    # one process in realtime: its deadlines hold the thread, a timer sees the recorder go
    (['--single-process', '--mode', 'realtime'], b'sil_bag/recorder', 'recorder')],
    ids=['control-loop', 'controller', 'one-realtime-recorder'])
def test_a_node_that_dies_stops_the_run(run_files, options, program, name):
    run, params, _ = start_long_run(run_files, *options)
    try:
        killed = [pid for pid in processes_using(str(params))
                  if program in Path(f'/proc/{pid}/cmdline').read_bytes()]
        assert len(killed) == 1
        os.kill(killed[0], signal.SIGKILL)
        killed_at = time.monotonic()
        output, _ = run.communicate(timeout=60)
        stopped_s = time.monotonic() - killed_at
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 1
    assert f'node {name} died with exit status -9' in output
    if name == 'recorder':
        # no wait for a dead recorder's acknowledgements (5 s per node: 20 s before;
        # 0.6 s measured now, the bound far from both)
        assert stopped_s < 12.0, (stopped_s, output[-2000:])
    assert_no_process_left(params)


@pytest.mark.parametrize('options', [[], ['--single-process'], ['--mode', 'realtime'],
                                     ['--mode', 'realtime', '--no-loop-process'],
                                     ['--single-process', '--mode', 'realtime']],
                         ids=['processes', 'one', 'realtime', 'realtime-apart', 'one-realtime'])
def test_ctrl_c_stops_every_node_and_closes_the_bag(run_files, options):
    """One process too: rclpy's own signal handler used to shut its context down from
    another thread while a node published (a traceback, no exit status 130). Realtime
    too: the simulator's deadline thread published on its destroyed publishers (a
    traceback echoed from the simulator at every Ctrl-C; it now ends first); with the
    control loop process (the default) and in one process the deadlines run on its
    executor's thread and a stop ends them there. Interrupted after the first progress
    line (5 s simulated): interrupted at "all subscribers up", a loaded machine had not
    yet scheduled the simulator's first sample when the recorder closed its bag (CI of
    stop 22: an empty measurement topic)."""
    run, params, bag = start_long_run(run_files, *options, until='progress: 5.0 of')
    try:
        run.send_signal(signal.SIGINT)
        output, _ = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 130, output
    assert 'Traceback' not in output, output
    said = ('[run] interrupted' if '--single-process' in options
            else '[run] interrupted: stopping every node')
    assert said in output, output
    assert f'bag: {bag}' in output
    assert_no_process_left(params)
    from sil_bag.reader import read_bag
    recorded = read_bag(bag)                     # closed properly: metadata and summary
    assert (bag / 'metadata.yaml').is_file() and not recorded.notes, recorded.notes
    assert len(recorded.raw('/building/measurement')) > 0
    # the plant stopped before the recorder: its drain ended with the data, not at its
    # 5 s bound with samples still coming (a Ctrl-C took 5.3-6 s so)
    recorder_log = (bag.parent / f'{bag.name}_logs' / 'recorder.log').read_text()
    assert 'bag closed' in recorder_log, recorder_log[-2000:]
    assert 'new samples still came' not in recorder_log, recorder_log[-2000:]
