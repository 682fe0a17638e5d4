#!/usr/bin/env python3
"""Soak: a long realtime run without a fault keeps every node's memory flat and loses nothing.

    python benchmarks/bench_soak.py [--seconds 600] [--sample-every 30]

Runs scripts/run_sil.py in realtime mode (its default layout, recorder on; options after
``--`` go to run_sil.py, e.g. ``-- --single-process``: then the run script's own process,
which holds the nodes, is followed as ``one process``) on a
fault-free El Centro-excited scenario of --seconds (the record repeats: a ground motion of
the record's 40 s scaled to 1 m/s^2, then free vibration and noise), reads the resident
memory (RSS) of every node process from /proc every --sample-every seconds, and prints
RSS at start (after the first sample period, once the nodes are warm) and at the end,
the growth per node (target < 20 MB), and whether the bag holds every sample of every
per-sample topic (target: yes), with the run's real-time factor and late commands.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'benchmarks'))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

NODES = ('control_loop', 'simulator', 'controller', 'monitor', 'uio_bank', 'supervisor',
         'recorder')
ONE_PROCESS = 'one process'     # -- --single-process: the run script holds the nodes


def node_pids(run_pid: int) -> dict[str, int]:
    """Node name -> pid of the run script's children, by their command line."""
    found = {}
    for child in Path(f'/proc/{run_pid}/task/{run_pid}/children').read_text().split():
        try:
            command = Path(f'/proc/{child}/cmdline').read_bytes().replace(b'\0', b' ').decode()
        except OSError:
            continue
        for name in NODES:
            if f'/{name} ' in command or command.rstrip().endswith(f'/{name}'):
                found[name] = int(child)
    return found


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> int:
    from bench_graph import bag_complete
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--sample-every', type=float, default=30.0)
    parser.add_argument('run_options', nargs='*', metavar='RUN_SIL_OPTION',
                        help='after --: options for run_sil.py (e.g. -- --rt-priority 0 to '
                             'soak without the FIFO loop)')
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix='bench_soak_'))
    scenario = workdir / 'soak.yaml'
    scenario.write_text(f'description: soak, fault-free, {args.seconds:g} s realtime\n'
                        f'duration_s: {args.seconds}\n'
                        'ground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
                        'sensor_noise: {std_m_s: 1.0e-4, seed: 3}\n')
    bag, stats = workdir / 'bag', workdir / 'stats.json'
    run = subprocess.Popen([sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), '--scenario',
                            str(scenario), '--mode', 'realtime', '--bag', str(bag), '--stats',
                            str(stats), *args.run_options],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True, env=dict(os.environ, ROS_DOMAIN_ID=os.environ.get(
                               'ROS_DOMAIN_ID') or '177'))   # the caller's domain if it has one
    samples: list[tuple[float, dict[str, float]]] = []
    start = time.monotonic()
    while run.poll() is None:
        time.sleep(1.0)
        if time.monotonic() - start >= args.sample_every * (len(samples) + 1):
            pids = node_pids(run.pid)
            if '--single-process' in args.run_options:
                pids[ONE_PROCESS] = run.pid
            samples.append((time.monotonic() - start,
                            {n: rss_mb(p) for n, p in pids.items() if rss_mb(p)}))
    output = run.stdout.read()
    if run.returncode != 0 or not stats.exists():
        print(output[-4000:])
        print(f'soak run failed: exit status {run.returncode}')
        return 1
    figures = json.loads(stats.read_text())
    first, last = samples[0], samples[-1]
    print(f'soak: {figures["simulated_s"]:.0f} s realtime, RTF {figures["real_time_factor"]:.3f}, '
          f'late commands {figures["late_commands"]:.0f} '
          f'({figures["late_commands"] / figures["samples"]:.2%}), '
          f'latency p50/p99 {figures["latency_p50_ms"]:.1f}/{figures["latency_p99_ms"]:.1f} ms'
          + ('' if figures.get('deadline_lateness_p99_ms') is None else
             f', deadlines reached late by p50/p99 {figures["deadline_lateness_p50_ms"]:.2f}/'
             f'{figures["deadline_lateness_p99_ms"]:.2f} ms'))
    head_first, head_last = f'RSS at {first[0]:.0f} s (MB)', f'at {last[0]:.0f} s (MB)'
    print(f'{"node":<12} {head_first:>20} {head_last:>16} {"growth (MB)":>12}  (target < 20 MB)')
    worst = 0.0
    for name in (ONE_PROCESS, *NODES):
        if name in first[1] and name in last[1]:
            growth = last[1][name] - first[1][name]
            worst = max(worst, growth)
            print(f'{name:<12} {first[1][name]:20.1f} {last[1][name]:16.1f} {growth:12.1f}')
    print(f'every sample in the bag: {bag_complete(bag, int(figures["samples"]))}')
    print(f'largest growth {worst:.1f} MB; run and bag in {workdir}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
