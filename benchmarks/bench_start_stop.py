#!/usr/bin/env python3
"""A graph run's start and stop: wall time around a short run, side by side.

    python benchmarks/bench_start_stop.py [--rounds 3] [--seconds 1 3] [--baseline DIR]
    python benchmarks/bench_start_stop.py --per-node [--rounds 5] [--baseline DIR]

Runs scripts/run_sil.py (lockstep, every node its own process, recorder on) on El Centro
shortened to each of ``--seconds``, ``--rounds`` times, and prints per run: the total
wall time of the command, the simulator's wait for its readers (from its first log line
to "all subscribers up"), the plant's run (to "done") and the nodes' CPU seconds (the
run script's sum). With ``--baseline DIR`` (another checkout, set up with its own
scripts/setup.sh) each run alternates with the same run of that checkout, so the two
are measured side by side under the same load. docs/performance.md "Start and stop".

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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOG_STAMP = re.compile(r'\[INFO\] \[([0-9.]+)\]')
CPU = re.compile(r'CPU seconds per node: (.*)')


def scenario_file(folder: Path, seconds: float) -> Path:
    path = folder / f'elcentro_{seconds:g}s.yaml'
    path.write_text(f'description: El Centro, {seconds:g} s (bench_start_stop)\n'
                    f'duration_s: {seconds}\nground_motion: {{kind: elcentro, peak_m_s2: 1.0}}\n')
    return path


def one_run(checkout: Path, scenario: Path, bag: Path) -> dict[str, float] | str:
    """Figures of one run, or the reason it has none."""
    command = (f'source {checkout}/scripts/env.sh && python {checkout}/scripts/run_sil.py '
               f'--scenario {scenario} --bag {bag}')
    # a clean environment: each checkout's env.sh sets its own paths (this process's
    # PYTHONPATH and AMENT_PREFIX_PATH would mix the two checkouts)
    env = {key: os.environ[key] for key in ('HOME', 'TERM', 'ROS_DOMAIN_ID', 'LANG')
           if key in os.environ}
    env['PATH'] = '/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin'
    start = time.monotonic()
    run = subprocess.run(['bash', '-c', command], capture_output=True, text=True, env=env,
                         timeout=600)
    wall = time.monotonic() - start
    logs = Path(f'{bag}_logs')
    try:
        if run.returncode != 0:
            return f'exit status {run.returncode}: {(run.stderr or run.stdout).strip()[-200:]}'
        stamps = [float(s) for s in LOG_STAMP.findall((logs / 'simulator.log').read_text())]
        cpu = CPU.search(run.stdout)
        if len(stamps) < 3 or cpu is None:
            return 'no simulator log or CPU line'
        return {'total_s': wall, 'start_wait_s': stamps[1] - stamps[0],
                'run_s': stamps[2] - stamps[1],
                'node_cpu_s': sum(float(item.split()[-1]) for item in cpu.group(1).split(','))}
    finally:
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
    env = {key: os.environ[key] for key in ('HOME', 'TERM', 'ROS_DOMAIN_ID', 'LANG')
           if key in os.environ}
    env['PATH'] = '/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin'
    run = subprocess.run(['bash', '-c', f'source {checkout}/scripts/env.sh && python -c '
                          '"$0" "$@"', NODE_START, module, class_name],
                         capture_output=True, text=True, env=env, timeout=120)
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
    print(f'load {os.getloadavg()[0]:.1f}, ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}')
    print(f'{"checkout":<14} {"run":>5} {"total s":>8} {"start wait s":>13} {"plant s":>8} '
          f'{"node CPU s":>11}')
    try:
        for _ in range(args.rounds):
            for seconds in args.seconds:
                scenario = scenario_file(folder, seconds)
                for name, checkout in checkouts:
                    figures = one_run(checkout, scenario, folder / 'bag')
                    if isinstance(figures, str):
                        print(f'{name:<14} {seconds:>4g}s  failed: {figures}', flush=True)
                        continue
                    print(f'{name:<14} {seconds:>4g}s {figures["total_s"]:>8.2f} '
                          f'{figures["start_wait_s"]:>13.2f} {figures["run_s"]:>8.2f} '
                          f'{figures["node_cpu_s"]:>11.1f}', flush=True)
    except KeyboardInterrupt:
        print('interrupted')
        return 130
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f'load {os.getloadavg()[0]:.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
