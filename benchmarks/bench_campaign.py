#!/usr/bin/env python3
"""Campaign throughput: runs/s on Dask with 1 and 2 workers, against a process pool.

    python benchmarks/bench_campaign.py [--runs 20] [--seconds 4]

The same --runs closed-loop runs (El Centro, --seconds long, faults on every component)
go through, one after the other in this one benchmark run:
  - a Dask LocalCluster of 1 worker, then of 2 workers (the campaign's own ``execute``),
  - a plain concurrent.futures ProcessPoolExecutor of 2 processes (same ``run_one``),
each warmed up first (bank designed in every worker) so that only the runs are timed;
then 200 empty tasks through Dask and through the pool (the per-task overhead alone),
and two 20 s runs in this process (the cost of a run of the length campaigns use), from
which the time of a 10,000-run campaign of 20 s runs on 2 workers is projected.
Targets (issue 13): scaling 2 workers / 1 worker >= 1.8x; 10,000 runs < 1 h on 2 workers.
The machine's load average is printed beside the figures: it is shared.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import psutil  # noqa: E402

from fdi_evaluation.campaign.command import execute, local_cluster  # noqa: E402
from fdi_evaluation.campaign.engine import bank_for, run_one  # noqa: E402
from fdi_evaluation.campaign.spec import parse_spec  # noqa: E402

CAMPAIGN_RUNS = 10_000
CAMPAIGN_RUN_S = 20.0


def plan(runs: int, seconds: float) -> list[dict]:
    seeds = max(1, -(-runs // 12))
    spec = (f'scenario: elcentro\nduration_s: {seconds}\nbank: robust\n'
            f'sensor_noise: {{seed: {{first: 1, count: {seeds}}}}}\nfaults:\n'
            f'  - {{component: sensors, kind: bias, magnitude: [0.01, 0.1], '
            f'start_s: {seconds / 2}}}\n'
            f'  - {{component: actuators, kind: additive, magnitude: [1.0e+4, 1.0e+5], '
            f'start_s: {seconds / 2}}}\n')
    return list(parse_spec(spec, 'bench.yaml').runs[:runs])


def warm(key: tuple[str, str, str]) -> int:
    bank_for(*key)
    return os.getpid()


def noop(value):
    return value


def dask_runs(runs: list[dict], workers: int) -> dict:
    from distributed import Client
    start = time.perf_counter()
    with local_cluster(workers) as cluster, Client(cluster) as client:
        client.wait_for_workers(workers)
        key = (runs[0]['parameters'], runs[0]['parameters_sha256'], runs[0]['bank'])
        client.run(warm, key)
        startup = time.perf_counter() - start
        rows: list[dict] = []
        start = time.perf_counter()
        lost = execute(client, runs, rows.append)
        wall = time.perf_counter() - start
        pids = [info['pid'] for info in client.run(lambda: {'pid': os.getpid()}).values()]
        rss = [psutil.Process(pid).memory_info().rss for pid in pids]
        start = time.perf_counter()
        futures = client.map(noop, range(200), pure=False)
        client.gather(futures)
        empty = time.perf_counter() - start
    assert not lost and len(rows) == len(runs) and not any(r['error'] for r in rows), lost
    return {'wall_s': wall, 'startup_s': startup, 'rss_mb': [r / 2**20 for r in rss],
            'empty_task_ms': 1e3 * empty / 200,
            'busy_s': sum(r['elapsed_s'] for r in rows)}


def pool_runs(runs: list[dict], workers: int) -> dict:
    key = (runs[0]['parameters'], runs[0]['parameters_sha256'], runs[0]['bank'])
    context = multiprocessing.get_context('spawn')      # as Dask's workers are started
    start = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=context, initializer=warm,
                             initargs=(key,)) as pool:
        list(pool.map(noop, range(workers)))             # every process up and warm
        startup = time.perf_counter() - start
        start = time.perf_counter()
        rows = list(pool.map(run_one, runs))
        wall = time.perf_counter() - start
        start = time.perf_counter()
        list(pool.map(noop, range(200)))
        empty = time.perf_counter() - start
    assert len(rows) == len(runs) and not any(r['error'] for r in rows)
    return {'wall_s': wall, 'startup_s': startup, 'empty_task_ms': 1e3 * empty / 200,
            'busy_s': sum(r['elapsed_s'] for r in rows)}


def serial_run_s(seconds: float, count: int = 2) -> float:
    runs = plan(count, seconds)
    run_one(runs[0])                                    # bank design, imports
    start = time.perf_counter()
    for run in runs:
        run_one(run)
    return (time.perf_counter() - start) / count


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--seconds', type=float, default=4.0, help='length of each run (s)')
    args = parser.parse_args(argv)
    os.chdir(tempfile.mkdtemp())           # Dask's scratch space
    runs = plan(args.runs, args.seconds)
    load_before = os.getloadavg()
    one = dask_runs(runs, 1)
    two = dask_runs(runs, 2)
    pool = pool_runs(runs, 2)
    per_run_short = serial_run_s(args.seconds)
    per_run_long = serial_run_s(CAMPAIGN_RUN_S)
    load_after = os.getloadavg()

    rate = {name: len(runs) / r['wall_s'] for name, r in
            (('dask1', one), ('dask2', two), ('pool2', pool))}
    scaling = rate['dask2'] / rate['dask1']
    overhead_ms = 1e3 * (two['wall_s'] - pool['wall_s']) / len(runs)
    # a 20 s run costs per_run_long serially; 2 workers finish runs at rate['dask2'] of
    # runs costing per_run_short: their parallelism is rate * per_run_short
    parallelism = rate['dask2'] * per_run_short
    projected_h = CAMPAIGN_RUNS * per_run_long / parallelism / 3600
    print(f'{len(runs)} runs of {args.seconds:g} s (El Centro, faults on every component), '
          f'load average {load_before[0]:.1f} before, {load_after[0]:.1f} after '
          f'({os.cpu_count()} cores)')
    print(f'{"":<26}{"runs/s":>8}{"wall s":>9}{"start s":>9}{"empty task ms":>15}')
    for name, label, r in (('dask1', 'Dask, 1 worker', one), ('dask2', 'Dask, 2 workers', two),
                           ('pool2', 'ProcessPool, 2 processes', pool)):
        print(f'{label:<26}{rate[name]:>8.2f}{r["wall_s"]:>9.2f}{r["startup_s"]:>9.2f}'
              f'{r["empty_task_ms"]:>15.2f}')
    print(f'scaling 2 workers / 1 worker: {scaling:.2f}x (target >= 1.8x)')
    print(f'Dask against the process pool, 2 workers: {rate["dask2"] / rate["pool2"]:.2f}x '
          f'the pool\'s runs/s; {overhead_ms:+.1f} ms per run '
          f'({two["empty_task_ms"]:.2f} vs {pool["empty_task_ms"]:.2f} ms per empty task)')
    print(f'memory per worker (RSS after the runs): '
          f'{", ".join(f"{m:.0f}" for m in one["rss_mb"] + two["rss_mb"])} MB')
    print(f'one run in this process: {per_run_short:.3f} s for {args.seconds:g} s, '
          f'{per_run_long:.3f} s for {CAMPAIGN_RUN_S:g} s '
          f'({CAMPAIGN_RUN_S / per_run_long:.0f}x real time)')
    verdict = 'met' if projected_h < 1 else \
        f'MISSED: the run engine needs a {projected_h:.1f}x speed-up'
    print(f'projected {CAMPAIGN_RUNS} runs of {CAMPAIGN_RUN_S:g} s on 2 workers: '
          f'{projected_h:.2f} h (parallelism {parallelism:.2f}); target < 1 h: {verdict}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
