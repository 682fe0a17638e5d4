#!/usr/bin/env python3
"""The whole graph at 1 kHz: real time, lockstep, one-node vs eight-process bank.

    python benchmarks/bench_graph.py [--seconds 40] [--skip-eight | --foxglove]

Runs scripts/run_sil.py on El Centro (shortened to --seconds) in each configuration, one
after the other in one run, and prints side by side: real-time factor, late commands and
overruns of the simulator, latency from measurement to diagnosis (p50, p99; measured in
the run script's process), and whether the bag holds every sample of every per-sample
topic. Targets (issue 6): realtime RTF >= 0.99 with every sample recorded; lockstep >= 2x
real time as one process. ``--foxglove``: realtime (twice) and lockstep without and with
the live bridge (run_sil --foxglove), alternated, so its cost is read side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

PER_SAMPLE = ['/clock', '/building/measurement', '/building/ground_acceleration',
              '/building/state', '/control/command'] + [f'/uio/residual_{i}' for i in range(1, 9)]


def bag_complete(bag: Path, samples: int) -> str:
    """'yes' if every per-sample topic has every stamp 0..N-1 exactly once."""
    from sil_bag.reader import read_bag
    recorded = read_bag(bag, PER_SAMPLE)
    missing = {topic: samples - len(recorded.raw(topic)) for topic in PER_SAMPLE}
    lost = {t: n for t, n in missing.items() if n}
    return 'yes' if not lost else 'NO: ' + ', '.join(f'{t} -{n}' for t, n in lost.items())


def run(name: str, scenario: Path, workdir: Path, *options: str) -> dict:
    stats = workdir / f'{name}.json'
    bag = workdir / f'bag_{name}'
    env = dict(os.environ, ROS_DOMAIN_ID=str(160 + len(list(workdir.iterdir())) % 60))
    command = [sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), '--scenario', str(scenario),
               '--bag', str(bag), '--stats', str(stats), *options]
    print(f'[bench] {name}: {" ".join(options) or "defaults"}', flush=True)
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=1800)
    if result.returncode != 0 or not stats.exists():
        print(result.stdout[-3000:], result.stderr[-3000:])
        return {'name': name, 'failed': True}
    figures = json.loads(stats.read_text())
    figures['name'] = name
    figures['bag'] = (bag_complete(bag, int(figures['samples'])) if '--no-record' not in options
                      else '(not recorded)')
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=40.0)
    parser.add_argument('--skip-eight', action='store_true', help='skip the 8-process bank')
    parser.add_argument('--foxglove', action='store_true',
                        help='only realtime runs without and with the live bridge, alternated '
                             '(A B A B): its cost on the 1 kHz path side by side')
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    scenario = workdir / 'elcentro.yaml'
    scenario.write_text(f'duration_s: {args.seconds}\n'
                        'ground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
                        'sensor_noise: {std_m_s: 1.0e-4, seed: 1}\n')
    configurations = [('realtime, 1-node bank', ['--mode', 'realtime']),
                      ('lockstep, 1-node bank', ['--mode', 'lockstep']),
                      ('lockstep, one process', ['--mode', 'lockstep', '--single-process']),
                      ('lockstep, 1 proc + rec. in it', ['--mode', 'lockstep', '--single-process',
                                                         '--recorder-in-process']),
                      ('lockstep, 1 proc, no bag', ['--mode', 'lockstep', '--single-process',
                                                    '--no-record'])]
    if args.foxglove:
        port = str(20000 + os.getpid() % 20000)      # not 8765: other runs may hold it
        configurations = [(f'{mode}, {label} #{i}', ['--mode', mode, *extra])
                          for mode, repeats in (('realtime', (1, 2)), ('lockstep', (1,)))
                          for i in repeats for label, extra in (
                              ('no bridge', []), ('live bridge', ['--foxglove', port]))]
    elif not args.skip_eight:
        configurations += [('realtime, 8-process bank', ['--mode', 'realtime', '--bank', 'eight']),
                           ('lockstep, 8-process bank', ['--mode', 'lockstep', '--bank', 'eight'])]
    rows = [run(f'run{i}', scenario, workdir, *options) | {'label': label}
            for i, (label, options) in enumerate(configurations)]
    print(f'\nwhole graph + recorder, El Centro {args.seconds:g} s, {os.cpu_count()} cores')
    print(f'{"configuration":<26} {"RTF":>6} {"late cmds":>10} {"overruns":>9} '
          f'{"p50 ms":>7} {"p99 ms":>7}  every sample in bag')
    for row in rows:
        if row.get('failed'):
            print(f'{row["label"]:<26} FAILED')
            continue
        p50, p99 = row['latency_p50_ms'], row['latency_p99_ms']
        print(f'{row["label"]:<26} {row["real_time_factor"]:6.2f} {row["late_commands"]:10.0f} '
              f'{row["overruns"]:9.0f} {p50 or float("nan"):7.2f} {p99 or float("nan"):7.2f}  '
              f'{row["bag"]}')
    print('\nCPU seconds per node process (user + system) in the multi-process runs:')
    for row in rows:
        if row.get('cpu_s'):
            print(f'  {row["label"]}: ' + ', '.join(f'{n} {c:.1f}' for n, c in row['cpu_s'].items())
                  + f'  (total {sum(row["cpu_s"].values()) / row["samples"] * 1e3:.2f} ms/sample)')
    print(f'(runs and bags in {workdir})')


if __name__ == '__main__':
    main()
