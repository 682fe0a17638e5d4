#!/usr/bin/env python3
"""A graph run's start and stop: wall time around a short run, side by side.

    python benchmarks/bench_start_stop.py [--rounds 3] [--seconds 1 3] [--baseline DIR]

Runs scripts/run_sil.py (lockstep, every node its own process, recorder on) on El Centro
shortened to each of ``--seconds``, ``--rounds`` times, and prints per run: the total
wall time of the command, the simulator's wait for its readers (from its first log line
to "all subscribers up"), the plant's run (to "done") and the nodes' CPU seconds (the
run script's sum). With ``--baseline DIR`` (another checkout, set up with its own
scripts/setup.sh) each run alternates with the same run of that checkout, so the two
are measured side by side under the same load. docs/performance.md "Start and stop".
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--seconds', type=float, nargs='+', default=[1.0, 3.0])
    parser.add_argument('--baseline', type=Path, default=None,
                        help='another checkout (set up) to alternate with')
    args = parser.parse_args()
    if args.baseline is not None and not (args.baseline / 'scripts' / 'env.sh').exists():
        print(f'error: {args.baseline}: not a checkout of this project', file=sys.stderr)
        return 2
    checkouts = [('this checkout', ROOT)]
    if args.baseline is not None:
        checkouts.insert(0, ('baseline', args.baseline.resolve()))
    os.environ.setdefault('ROS_DOMAIN_ID', '46')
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
