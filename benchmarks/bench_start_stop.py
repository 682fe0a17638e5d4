#!/usr/bin/env python3
"""A graph run's start and stop: wall time around a short run, side by side.

    python benchmarks/bench_start_stop.py [--rounds 3] [--seconds 1 3] [--baseline DIR]
    python benchmarks/bench_start_stop.py --ctrl-c [--rounds 3] [--baseline DIR] [-- OPTIONS]
    python benchmarks/bench_start_stop.py --per-node [--rounds 5] [--baseline DIR]

Runs scripts/run_sil.py (the default graph, lockstep, recorder on; OPTIONS after ``--``
are the run script's, e.g. ``-- --mode realtime``) on El Centro shortened to each of
``--seconds``, ``--rounds`` times, and prints per run: the total wall time of the command,
the plant's wait for its readers (from its first log line to "all subscribers up"), the
plant's run (to "done"), the stop (from "done" to the command's exit) and the nodes' CPU
seconds (the run script's sum). With ``--baseline DIR`` (another checkout, set up with
its own scripts/setup.sh) each run alternates with the same run of that checkout, so the
two are measured side by side under the same load. docs/performance.md "Start and stop".

``--ctrl-c``: instead, a 60 s run interrupted (SIGINT to the run script, as Ctrl-C in its
terminal) once the plant reports 5 s simulated; printed: the wall time from the signal to
the command's exit, and whether the recorder's drain was cut at its bound.

``--per-node``: instead, the CPU seconds (user + system, interpreter start included) of
each node's import and construction on the shipped parameter file, in a fresh interpreter,
the least of ``--rounds``, beside the baseline's and their ratio (docs/performance.md "What
a node loads at start").
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOG_STAMP = re.compile(r'\[INFO\] \[([0-9.]+)\]')
CPU = re.compile(r'CPU seconds per node: (.*)')
RECORDER_SOURCE = Path('ros2_ws/src/sil_bag/sil_bag/nodes/recorder.py')


def scenario_file(folder: Path, seconds: float) -> Path:
    path = folder / f'elcentro_{seconds:g}s.yaml'
    path.write_text(f'description: El Centro, {seconds:g} s (bench_start_stop)\n'
                    f'duration_s: {seconds}\nground_motion: {{kind: elcentro, peak_m_s2: 1.0}}\n')
    return path


def _clean_env() -> dict[str, str]:
    # each checkout's env.sh sets its own paths (this process's PYTHONPATH and
    # AMENT_PREFIX_PATH would mix the two checkouts)
    env = {key: os.environ[key] for key in ('HOME', 'TERM', 'ROS_DOMAIN_ID', 'LANG')
           if key in os.environ}
    env['PATH'] = '/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin'
    return env


def _run_command(checkout: Path, scenario: Path, bag: Path, options: list[str]) -> str:
    # exec: the signal of --ctrl-c goes to the run script itself
    return (f'source {checkout}/scripts/env.sh >/dev/null && exec python '
            f'{checkout}/scripts/run_sil.py --scenario {scenario} --bag {bag} '
            + ' '.join(options))


def _plant_log(logs: Path) -> Path:
    """The log of the process the run follows: the control loop (the default) or the
    simulator alone."""
    loop = logs / 'control_loop.log'
    return loop if loop.exists() else logs / 'simulator.log'


def one_run(checkout: Path, scenario: Path, bag: Path,
            options: list[str]) -> dict[str, float] | str:
    """Figures of one run, or the reason it has none."""
    start, start_wall = time.monotonic(), time.time()
    run = subprocess.run(['bash', '-c', _run_command(checkout, scenario, bag, options)],
                         capture_output=True, text=True, env=_clean_env(), timeout=600)
    wall = time.monotonic() - start
    logs = Path(f'{bag}_logs')
    try:
        if run.returncode != 0:
            return f'exit status {run.returncode}: {(run.stderr or run.stdout).strip()[-200:]}'
        lines = _plant_log(logs).read_text().splitlines()
        stamped = [(float(m.group(1)), line) for line in lines if (m := LOG_STAMP.search(line))]
        first = stamped[0][0] if stamped else None
        stamps = {key: t for t, line in stamped
                  for key, said in (('up', 'all subscribers up'), ('done', ']: done:'))
                  if said in line}
        cpu = CPU.search(run.stdout)
        if first is None or 'up' not in stamps or 'done' not in stamps or cpu is None:
            return 'no plant log or CPU line'
        return {'total_s': wall, 'start_wait_s': stamps['up'] - first,
                'run_s': stamps['done'] - stamps['up'],
                'stop_s': start_wall + wall - stamps['done'],
                'node_cpu_s': sum(float(item.split()[-1]) for item in cpu.group(1).split(','))}
    finally:
        shutil.rmtree(bag, ignore_errors=True)
        shutil.rmtree(logs, ignore_errors=True)


def interrupted_run(checkout: Path, scenario: Path, bag: Path,
                    options: list[str]) -> dict[str, float] | str:
    """A run interrupted at 5 s simulated: the stop's wall time, or why there is none."""
    run = subprocess.Popen(['bash', '-c', _run_command(checkout, scenario, bag, options)],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           env=_clean_env())
    logs = Path(f'{bag}_logs')
    try:
        for line in run.stdout:
            if 'progress: 5.0 of' in line:
                break
        else:
            return f'exit status {run.wait()} before 5 s simulated'
        run.send_signal(signal.SIGINT)
        signalled = time.monotonic()
        output = run.communicate(timeout=120)[0]
        stop_s = time.monotonic() - signalled
        if run.returncode != 130:
            return f'exit status {run.returncode}: {output.strip()[-200:]}'
        said = 'new samples still came'
        recorder = (logs / 'recorder.log').read_text()
        # a recorder before 7ec70cf says nothing of a cut drain
        knows = said in (checkout / RECORDER_SOURCE).read_text()
        return {'stop_s': stop_s, 'cut': ('yes' if said in recorder else 'no') if knows
                else '(not said)'}
    finally:
        if run.poll() is None:
            run.kill()
        shutil.rmtree(bag, ignore_errors=True)
        shutil.rmtree(logs, ignore_errors=True)


# each node built alone in a fresh interpreter; prints its CPU seconds so far
NODE_START = """
import resource, sys, tempfile
from pathlib import Path
import rclpy
from sil_common.parameters import default_parameter_file
module_name, class_name = sys.argv[1:3]
module = __import__(module_name, fromlist=['_'])
rclpy.init(args=['--ros-args', '--params-file', str(default_parameter_file()),
                 '-p', 'observer:=3'])
if class_name == 'Recorder':
    module.Recorder(Path(tempfile.mkdtemp()) / 'bag', None, overwrite=False).close()
else:
    getattr(module, class_name)().destroy_node()
usage = resource.getrusage(resource.RUSAGE_SELF)
print(usage.ru_utime + usage.ru_stime)
"""
NODES = [('simulator', 'building_sim.nodes.simulator', 'SimulatorNode'),
         ('controller', 'lqr_controller.nodes.controller', 'ControllerNode'),
         ('uio_bank', 'uio_bank.nodes.bank', 'UioBankNode'),
         ('uio_observer', 'uio_bank.nodes.observer', 'UioObserverNode'),
         ('supervisor', 'fdi_supervisor.nodes.supervisor', 'SupervisorNode'),
         ('recorder', 'sil_bag.nodes.recorder', 'Recorder')]


def node_start_cpu_s(checkout: Path, module: str, class_name: str) -> float | str:
    """CPU seconds of one node's start in a fresh interpreter of ``checkout``, or why not."""
    run = subprocess.run(['bash', '-c', f'source {checkout}/scripts/env.sh && python -c '
                          '"$0" "$@"', NODE_START, module, class_name],
                         capture_output=True, text=True, env=_clean_env(), timeout=120)
    try:
        return float(run.stdout.split()[-1])
    except (ValueError, IndexError):
        return f'exit status {run.returncode}: {run.stderr.strip()[-200:]}'


def per_node(checkouts, rounds: int) -> int:
    """The per-node start table (least CPU of ``rounds``, checkouts alternated)."""
    best = {(name, node): float('inf') for name, _ in checkouts for node, *_ in NODES}
    for _ in range(rounds):
        for node, module, class_name in NODES:
            for name, checkout in checkouts:
                cpu = node_start_cpu_s(checkout, module, class_name)
                if isinstance(cpu, str):
                    print(f'{name}: {node} failed: {cpu}', file=sys.stderr)
                    return 1
                best[name, node] = min(best[name, node], cpu)
    names = [name for name, _ in checkouts]
    print(f'{"node":<14}' + ''.join(f'{n + " CPU s":>20}' for n in names)
          + (f'{"ratio":>8}' if len(names) == 2 else ''))
    for node, *_ in NODES:
        row = f'{node:<14}' + ''.join(f'{best[n, node]:>20.2f}' for n in names)
        if len(names) == 2:
            row += f'{best[names[1], node] / best[names[0], node]:>8.2f}'
        print(row)
    total = {n: sum(best[n, node] for node, *_ in NODES) for n in names}
    print(f'{"sum":<14}' + ''.join(f'{total[n]:>20.2f}' for n in names))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--seconds', type=float, nargs='+', default=[1.0, 3.0])
    parser.add_argument('--baseline', type=Path, default=None,
                        help='another checkout (set up) to alternate with')
    parser.add_argument('--per-node', action='store_true',
                        help='each node\'s start alone (import and construction CPU)')
    parser.add_argument('--ctrl-c', action='store_true',
                        help='the wall time of a stop by Ctrl-C (SIGINT at 5 s simulated)')
    parser.add_argument('options', nargs='*', help='after --: options of scripts/run_sil.py')
    args = parser.parse_args()
    if args.baseline is not None and not (args.baseline / 'scripts' / 'env.sh').exists():
        print(f'error: {args.baseline}: not a checkout of this project', file=sys.stderr)
        return 2
    checkouts = [('this checkout', ROOT)]
    if args.baseline is not None:
        checkouts.insert(0, ('baseline', args.baseline.resolve()))
    os.environ.setdefault('ROS_DOMAIN_ID', '46')
    if args.per_node:
        print(f'load {os.getloadavg()[0]:.1f}; least of {args.rounds} rounds')
        return per_node(checkouts, args.rounds)
    folder = Path(tempfile.mkdtemp(prefix='bench_start_stop_'))
    print(f'load {os.getloadavg()[0]:.1f}, ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, '
          f'run_sil.py options: {" ".join(args.options) or "(none)"}')
    if args.ctrl_c:
        print(f'{"checkout":<14} {"stop after Ctrl-C s":>20} {"recorder drain cut":>19}')
    else:
        print(f'{"checkout":<14} {"run":>5} {"total s":>8} {"start wait s":>13} '
              f'{"plant s":>8} {"stop s":>7} {"node CPU s":>11}')
    try:
        for _ in range(args.rounds):
            for seconds in [60.0] if args.ctrl_c else args.seconds:
                scenario = scenario_file(folder, seconds)
                for name, checkout in checkouts:
                    measure = interrupted_run if args.ctrl_c else one_run
                    figures = measure(checkout, scenario, folder / 'bag', args.options)
                    if isinstance(figures, str):
                        print(f'{name:<14} {seconds:>4g}s  failed: {figures}', flush=True)
                    elif args.ctrl_c:
                        print(f'{name:<14} {figures["stop_s"]:>20.2f} '
                              f'{figures["cut"]:>19}', flush=True)
                    else:
                        print(f'{name:<14} {seconds:>4g}s {figures["total_s"]:>8.2f} '
                              f'{figures["start_wait_s"]:>13.2f} {figures["run_s"]:>8.2f} '
                              f'{figures["stop_s"]:>7.2f} {figures["node_cpu_s"]:>11.1f}',
                              flush=True)
    except KeyboardInterrupt:
        print('interrupted')
        return 130
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f'load {os.getloadavg()[0]:.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
