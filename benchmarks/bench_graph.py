#!/usr/bin/env python3
"""The whole graph at 1 kHz: real time, lockstep, one-node vs eight-process bank.

    python benchmarks/bench_graph.py [--seconds 40] [--skip-eight] [--only NAME ...]

Runs scripts/run_sil.py on El Centro at 1 m/s^2 (shortened to --seconds) in each
configuration, one after the other in one run, and prints side by side: real-time
factor, late commands and overruns of the simulator, latency from measurement to
diagnosis (p50, p99; measured in the run script's process), whether the bag holds every
sample of every per-sample topic, and the node CPU per sample (sum over the node
processes). Targets (docs/performance.md): realtime, every node its own process,
recorder on: RTF >= 0.99, 0 samples missing, late commands <= 0.5 %, latency p99 <=
20 ms; lockstep separate processes >= 1.5x, one process + recorder process >= 2.5x, one
process without a bag >= 5x; eight-process bank lockstep >= 0.5x; node CPU <= 1.0 ms per
sample. The separate-process rows run the default layouts: the simulator and the
controller in the control loop process (``lqr_controller control_loop``); in lockstep the
bank and the supervisor share one monitor process (``fdi_supervisor monitor``), in
realtime they run in a process each; beside the main two, the other layouts (``every node
apart``, ``no loop process``, ``monitor process``, ``separate bank, supervisor``).
Each one-process configuration (the nodes of the process hand each other the bytes by
the local bus, the default) is followed by itself with ``--no-local-bus`` (``DDS in
process``: every delivery through DDS, the default before). The eight-process bank
(eight residual topics, the old contract's deliveries per sample for the bank's output)
runs in the same run as the reference, and so do the main configurations with every node
on rclpy's EventsExecutor (``[events]``: the loop before sil_common.ros.SampleLoop).
The main configurations and the one-process ones are each followed by themselves with the
compiled cores (``compiled``: run_sil --compiled, ``compiled_cores: true``).
Each row has the 1-minute load average of the shared machine (mean of start and end).
``--foxglove``: realtime (twice) and lockstep without and with the live bridge (run_sil
--foxglove), alternated, so its cost is read side by side.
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
EVENTS = '[events]'          # marks a configuration run with SIL_EXECUTOR=events
ENV = 'env:'                 # 'env:NAME=VALUE' in a configuration's options: its environment
# rerun with the previous executor, side by side
BEFORE = ('realtime, 1-node bank', 'lockstep, 1-node bank', 'lockstep, 1 proc, no bag')
NO_LOCAL_BUS = 'DDS in process'    # marks a one-process configuration run with --no-local-bus
COMPILED = 'compiled'      # marks a configuration run with --compiled (run_sil)
WITH_COMPILED = ('realtime, 1-node bank', 'realtime, monitor process', 'lockstep, 1-node bank',
                 'lockstep, one process', 'lockstep, 1 proc, no bag')



def bag_complete(bag: Path, samples: int) -> str:
    """'yes' if every per-sample topic of the bag has every stamp 0..N-1 exactly once."""
    from sil_bag.reader import read_bag
    from sil_bag.topics import per_sample_topics, stamp_ns_of_cdr
    recorded = read_bag(bag)
    topics = sorted(per_sample_topics(64) & set(recorded.types))
    expected = set(range(samples))
    lost = {}
    for topic in topics:
        stamps = {stamp_ns_of_cdr(d) // 1_000_000 for d in recorded.raw(topic).data}
        if stamps != expected or len(recorded.raw(topic)) != samples:
            lost[topic] = samples - len(stamps & expected)
    return (f'yes ({len(topics)} topics)' if not lost
            else 'NO: ' + ', '.join(f'{t} -{n}' for t, n in lost.items()))


def run(name: str, scenario: Path, workdir: Path, *options: str, executor: str = '',
        checkout: Path = ROOT, environment: dict | None = None) -> dict:
    """One run_sil.py run; ``checkout``: the tree whose scripts/run_sil.py runs, in that
    tree's environment (its scripts/env.sh) when it is not this one."""
    stats = workdir / f'{name}.json'
    bag = workdir / f'bag_{name}'
    # the caller's own domain when it has one (several engineers benchmark at once)
    domain = os.environ.get('ROS_DOMAIN_ID') or str(160 + len(list(workdir.iterdir())) % 60)
    env = dict(os.environ, ROS_DOMAIN_ID=domain)
    if executor:
        env['SIL_EXECUTOR'] = executor
    env.update(environment or {})
    command = [sys.executable, str(checkout / 'scripts' / 'run_sil.py'), '--scenario',
               str(scenario), '--bag', str(bag), '--stats', str(stats), *options]
    if checkout != ROOT:
        env.pop('PYTHONPATH', None)
        command = ['bash', '-c', f'source {checkout}/scripts/env.sh >/dev/null && '
                   f'export ROS_DOMAIN_ID={domain} && exec python '
                   + ' '.join(command[1:])]
    load = os.getloadavg()[0]
    print(f'[bench] {name}: {" ".join(options) or "defaults"}'
          + (f' SIL_EXECUTOR={executor}' if executor else '')
          + ''.join(f' {k}={v}' for k, v in (environment or {}).items())
          + (f' ({checkout})' if checkout != ROOT else '') + f' (load {load:.1f})', flush=True)
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=1800)
    if result.returncode != 0 or not stats.exists():
        print(result.stdout[-3000:], result.stderr[-3000:])
        return {'name': name, 'failed': True, 'load': load}
    figures = json.loads(stats.read_text())
    figures['name'] = name
    # another graph in the same domain (a shared machine) shows as time resets in the
    # nodes' logs (run_sil's output in one process): such a run measures two graphs
    logs = [result.stdout] + [p.read_text() for p in (workdir / f'bag_{name}_logs').glob('*.log')]
    figures['time_resets'] = sum(log.count('time reset') for log in logs)
    figures['load'] = (load + os.getloadavg()[0]) / 2       # 1-min average, start and end
    figures['bag'] = (bag_complete(bag, int(figures['samples'])) if '--no-record' not in options
                      else '(not recorded)')
    return figures


def per_sample_ms(cpu: dict | None, samples: float) -> float:
    return sum(cpu.values()) / samples * 1e3 if cpu else float('nan')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=40.0)
    parser.add_argument('--skip-eight', action='store_true', help='skip the 8-process bank')
    parser.add_argument('--repeat', type=int, default=1,
                        help='run the chosen configurations this many times, interleaved')
    parser.add_argument('--only', nargs='+', default=None,
                        help='run only the configurations whose label contains one of these')
    parser.add_argument('--skip-events', action='store_true',
                        help='skip the [events] reruns on rclpy\'s EventsExecutor')
    parser.add_argument('--baseline', type=Path, default=None,
                        help='another checkout (built; with this scripts/run_sil.py and '
                             'summary.py copied in, for the running-part CPU): each '
                             'configuration runs here, then there, alternated')
    parser.add_argument('--foxglove', action='store_true',
                        help='only realtime runs without and with the live bridge, alternated '
                             '(A B A B): its cost on the 1 kHz path side by side')
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    scenario = workdir / 'elcentro.yaml'
    scenario.write_text(f'duration_s: {args.seconds}\n'
                        'ground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
                        'sensor_noise: {std_m_s: 1.0e-4, seed: 1}\n')
    # the defaults first (lockstep: the monitors niced), then each scheduling and collector
    # lever beside them, side by side
    configurations = [('realtime, 1-node bank', ['--mode', 'realtime']),
                      # the simulator and the controller a process each (the default before
                      # the control loop process): every node its own process
                      ('realtime, every node apart', ['--mode', 'realtime',
                                                      '--no-loop-process']),
                      # the bank and the supervisor: a process each in realtime (the
                      # default), one monitor process in lockstep (the default); beside each,
                      # the other layout
                      ('realtime, monitor process', ['--mode', 'realtime', '--monitor-process']),
                      ('realtime, FIFO loop', ['--mode', 'realtime', '--rt-priority', '10']),
                      ('realtime, monitors nice 10 only', ['--mode', 'realtime',
                                                          '--monitor-nice', '10']),
                      ('realtime, no GC freeze', ['--mode', 'realtime', 'env:SIL_GC_FREEZE=0']),
                      ('lockstep, 1-node bank', ['--mode', 'lockstep']),
                      ('lockstep, no loop process', ['--mode', 'lockstep', '--no-loop-process']),
                      ('lockstep, separate bank, supervisor', ['--mode', 'lockstep',
                                                               '--no-monitor-process']),
                      ('lockstep, FIFO loop', ['--mode', 'lockstep', '--rt-priority', '10']),
                      ('lockstep, no nice', ['--mode', 'lockstep', '--monitor-nice', '0']),
                      ('lockstep, one process', ['--mode', 'lockstep', '--single-process']),
                      ('realtime, one process', ['--mode', 'realtime', '--single-process']),
                      ('lockstep, 1 proc + rec. in it', ['--mode', 'lockstep', '--single-process',
                                                         '--recorder-in-process']),
                      ('lockstep, 1 proc, no bag', ['--mode', 'lockstep', '--single-process',
                                                    '--no-record'])]
    # each one-process configuration again right after itself without the local bus
    # (--no-local-bus): side by side
    configurations = [row for label, options in configurations for row in
                      [(label, options)] + ([(f'{label}, {NO_LOCAL_BUS}',
                                                  options + ['--no-local-bus'])]
                                            if '--single-process' in options else [])]
    # the compiled cores (run_sil --compiled) right after their Python counterpart, where
    # the issue's targets are
    configurations = [row for label, options in configurations for row in
                      [(label, options)] + ([(f'{label}, {COMPILED}', options + ['--compiled'])]
                                            if label in WITH_COMPILED else [])]
    # the previous loop (rclpy's EventsExecutor in every node) in the same run, each right
    # after its counterpart (the shared machine's load drifts over a run)
    configurations = [row for label, options in configurations for row in
                      [(label, options)] + ([(f'{label} [events]', options + [EVENTS])]
                                            if label in BEFORE and not args.skip_events
                                            else [])]
    if args.foxglove:
        port = str(20000 + os.getpid() % 20000)      # not 8765: other runs may hold it
        configurations = [(f'{mode}, {label} #{i}', ['--mode', mode, *extra])
                          for mode, repeats in (('realtime', (1, 2)), ('lockstep', (1,)))
                          for i in repeats for label, extra in (
                              ('no bridge', []), ('live bridge', ['--foxglove', port]))]
    elif not args.skip_eight:
        configurations += [('realtime, 8-process bank', ['--mode', 'realtime', '--bank', 'eight']),
                           ('lockstep, 8-process bank', ['--mode', 'lockstep', '--bank', 'eight'])]
    if args.only:
        configurations = [c for c in configurations if any(o in c[0] for o in args.only)]
    if args.repeat > 1:      # A B A B ...: the machine's speed drifts over a run
        configurations = [(f'{label} #{i}', options) for i in range(1, args.repeat + 1)
                          for label, options in configurations]
    checkouts = [('', ROOT)] + ([(' [baseline]', args.baseline.resolve())] if args.baseline
                                else [])
    rows = [run(f'run{i}{"b" if suffix else ""}', scenario, workdir,
                *[o for o in options if o != EVENTS and not o.startswith(ENV)],
                executor='events' if EVENTS in options else '', checkout=checkout,
                environment=dict(o[len(ENV):].split('=', 1) for o in options
                                 if o.startswith(ENV)))
            | {'label': label + suffix}
            for i, (label, options) in enumerate(configurations)
            for suffix, checkout in checkouts]
    print(f'\nwhole graph + recorder, El Centro {args.seconds:g} s, {os.cpu_count()} cores; '
          '[events]: every node on rclpy\'s EventsExecutor (SIL_EXECUTOR=events), the others '
          'on sil_common.ros.SampleLoop; "dl p99": realtime, how late the simulator reached '
          'its deadlines, p99 in ms (50 us bins)')
    print(f'{"configuration":<37} {"load":>4} {"RTF":>5} {"late cmds":>13} {"overruns":>8} '
          f'{"p50 ms":>7} {"p99 ms":>7} {"dl p99":>6} {"CPU ms/sample":>13} {"running":>7}  '
          'every sample in bag')
    for row in rows:
        if row.get('failed'):
            print(f'{row["label"]:<37} {row["load"]:4.1f} FAILED')
            continue
        p50, p99 = row['latency_p50_ms'], row['latency_p99_ms']
        per_sample = per_sample_ms(row.get('cpu_s'), row['samples'])
        running = per_sample_ms(row.get('running_cpu_s'), row['samples'])
        late = f'{row["late_commands"]:.0f} ({row["late_commands"] / row["samples"]:.1%})'
        lateness = row.get('deadline_lateness_p99_ms')
        lateness = '-' if lateness is None else f'{lateness:.2f}'
        if row.get('time_resets'):
            row['bag'] += f' [{row["time_resets"]} time resets: another graph in the domain?]'
        print(f'{row["label"]:<37} {row["load"]:4.1f} {row["real_time_factor"]:5.2f} '
              f'{late:>13} {row["overruns"]:8.0f} {p50 or float("nan"):7.2f} '
              f'{p99 or float("nan"):7.2f} {lateness:>6} {per_sample:13.2f} {running:7.2f}  '
              f'{row["bag"]}')
    for key, main_key, what in (
            ('cpu_s', 'main_thread_cpu_s', 'whole process life, start-up included'),
            ('running_cpu_s', 'running_main_thread_cpu_s',
             'from the first sample to the end of the run: "running"')):
        print(f'\nCPU per node process (user + system, us per sample; {what}; "one '
              'process": the whole one-process graph, its "running" from sample 0 to the '
              'last); in brackets its main (Python) thread, the rest is Fast DDS\'s threads:')
        for row in rows:
            if row.get(key):
                main = row.get(main_key) or {}
                print(f'  {row["label"]}: ' + ', '.join(
                    f'{n} {c / row["samples"] * 1e6:.0f}'
                    + (f' [{main[n] / row["samples"] * 1e6:.0f}]' if n in main else '')
                    for n, c in row[key].items())
                    + f'  (total {per_sample_ms(row[key], row["samples"]):.2f} ms/sample)')
    print(f'(runs and bags in {workdir})')


if __name__ == '__main__':
    main()
