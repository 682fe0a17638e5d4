#!/usr/bin/env python3
"""Campaign throughput: runs/s on Dask with 1 and 2 workers, against a process pool.

    python benchmarks/bench_campaign.py [--runs 16] [--seconds 4] [--repeat 3]

The same --runs closed-loop runs (El Centro, --seconds long, faults on every component)
go through, one after the other in this one benchmark run:
  - a Dask LocalCluster of 1 worker, then of 2 workers (the campaign's own ``execute``),
  - a plain concurrent.futures ProcessPoolExecutor of 2 processes (same ``run_one``),
each warmed up first (bank designed in every worker) so that only the runs are timed,
the batches interleaved (--repeat rounds; the fastest batch of each counts: the machine
is shared and its load drifts);
then 200 empty tasks through Dask and through the pool (the per-task overhead alone),
and two 20 s runs one after the other in a worker (the cost of a run of the length
campaigns use; the pool's processes get the workers' one BLAS thread too), from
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
from fdi_evaluation.campaign.engine import chain_for, run_one  # noqa: E402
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
    chain_for(*key)
    return os.getpid()


def noop(value):
    return value


def timed_run(run: dict) -> dict:
    """run_one, plus the CPU time its thread got (against its wall time: the CPU share)."""
    start = time.thread_time()
    row = run_one(run)
    row['cpu_s'] = time.thread_time() - start
    return row


def _per_run(rows: list[dict]) -> tuple[float, float]:
    return (sum(r['elapsed_s'] for r in rows) / len(rows),
            sum(r['cpu_s'] for r in rows) / len(rows))


class DaskBackend:
    """A warm local cluster (the campaign's own) running batches through ``execute``."""

    def __init__(self, workers: int, key: tuple[str, str, str]):
        from distributed import Client
        start = time.perf_counter()
        self.cluster = local_cluster(workers)
        self.client = Client(self.cluster)
        self.client.wait_for_workers(workers)
        self.client.run(warm, key)
        self.startup_s = time.perf_counter() - start

    def batch(self, runs: list[dict]) -> tuple[float, float, float]:
        """(wall s, mean wall s and CPU s of a run inside its worker)."""
        rows: list[dict] = []
        start = time.perf_counter()
        lost = execute(self.client, runs, rows.append, engine=timed_run)
        wall = time.perf_counter() - start
        assert not lost and len(rows) == len(runs) and not any(r['error'] for r in rows)
        return (wall, *_per_run(rows))

    def empty_task_ms(self, count: int = 200) -> float:
        start = time.perf_counter()
        self.client.gather(self.client.map(noop, range(count), pure=False))
        return 1e3 * (time.perf_counter() - start) / count

    def rss_mb(self) -> list[float]:
        pids = self.client.run(os.getpid).values()
        return [psutil.Process(pid).memory_info().rss / 2**20 for pid in pids]

    def close(self) -> None:
        self.client.close()
        self.cluster.close()


class PoolBackend:
    """A warm concurrent.futures process pool (spawned, as Dask's workers are)."""

    def __init__(self, workers: int, key: tuple[str, str, str]):
        start = time.perf_counter()
        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context('spawn'),
                                        initializer=warm, initargs=(key,))
        list(self.pool.map(noop, range(workers)))        # every process up and warm
        self.startup_s = time.perf_counter() - start

    def batch(self, runs: list[dict]) -> tuple[float, float, float]:
        start = time.perf_counter()
        rows = list(self.pool.map(timed_run, runs))
        wall = time.perf_counter() - start
        assert len(rows) == len(runs) and not any(r['error'] for r in rows)
        return (wall, *_per_run(rows))

    def empty_task_ms(self, count: int = 200) -> float:
        start = time.perf_counter()
        list(self.pool.map(noop, range(count)))
        return 1e3 * (time.perf_counter() - start) / count

    def close(self) -> None:
        self.pool.shutdown()


def serial_costs(short_s: float, long_s: float, rounds: int = 3) -> tuple[float, float]:
    """Fastest wall time (s) of a short and of a long run, one after the other,
    alternated ``rounds`` times (the load drifts)."""
    short, long = plan(1, short_s)[0], plan(1, long_s)[0]
    run_one(short)                                      # bank design, imports
    best = [float('inf'), float('inf')]
    for _ in range(rounds):
        for i, run in enumerate((short, long)):
            start = time.perf_counter()
            run_one(run)
            best[i] = min(best[i], time.perf_counter() - start)
    return best[0], best[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=16)
    parser.add_argument('--seconds', type=float, default=4.0, help='length of each run (s)')
    parser.add_argument('--repeat', type=int, default=3,
                        help='batches per configuration, interleaved; the fastest counts')
    args = parser.parse_args(argv)
    os.chdir(tempfile.mkdtemp())           # Dask's scratch space
    runs = plan(args.runs, args.seconds)
    key = (runs[0]['parameters'], runs[0]['parameters_sha256'], runs[0]['bank'])
    import dask
    import distributed  # noqa: F401 - loads the distributed.* config
    # Dask's nannies start workers with one BLAS/OpenMP thread each; the pool's processes
    # get the same (with the default 2 threads each on 2 cores a run took ~2x as long)
    os.environ.update({key: str(value) for key, value in
                       dask.config.get('distributed.nanny.pre-spawn-environ').items()})
    load_before = os.getloadavg()
    backends = {'dask1': DaskBackend(1, key), 'dask2': DaskBackend(2, key),
                'pool2': PoolBackend(2, key)}
    walls: dict[str, list[tuple[float, float, float]]] = {name: [] for name in backends}
    try:
        for _ in range(args.repeat):       # interleaved: the machine's load drifts
            for name, backend in backends.items():
                walls[name].append(backend.batch(runs))
        empty = {name: backend.empty_task_ms() for name, backend in backends.items()}
        rss = backends['dask1'].rss_mb() + backends['dask2'].rss_mb()
        # one run after the other in a worker (one BLAS thread, as in a campaign)
        client = backends['dask1'].client
        per_run_short, per_run_long = client.submit(serial_costs, args.seconds, CAMPAIGN_RUN_S,
                                                    pure=False).result()
    finally:
        for backend in backends.values():
            backend.close()
    load_after = os.getloadavg()

    best_batch = {name: min(w) for name, w in walls.items()}    # least disturbed batch
    best = {name: batch[0] for name, batch in best_batch.items()}
    rate = {name: len(runs) / wall for name, wall in best.items()}
    scaling = rate['dask2'] / rate['dask1']
    overhead_ms = 1e3 * (best['dask2'] - best['pool2']) / len(runs)
    # 2 workers finish rate['dask2'] short runs per second; a 20 s run costs what
    # long_per_short short ones do (measured back to back in one worker)
    long_per_short = per_run_long / per_run_short
    projected_h = CAMPAIGN_RUNS * long_per_short / rate['dask2'] / 3600
    print(f'{len(runs)} runs of {args.seconds:g} s (El Centro, faults on every component), '
          f'load average {load_before[0]:.1f} before, {load_after[0]:.1f} after '
          f'({os.cpu_count()} cores)')
    print(f'{"":<26}{"runs/s":>7}{"best wall s":>12}{"all walls s":>16}{"run wall s":>11}'
          f'{"run CPU s":>10}{"start s":>8}{"empty task ms":>14}')
    for name, label in (('dask1', 'Dask, 1 worker'), ('dask2', 'Dask, 2 workers'),
                        ('pool2', 'ProcessPool, 2 processes')):
        _, run_wall, run_cpu = best_batch[name]
        print(f'{label:<26}{rate[name]:>7.2f}{best[name]:>12.2f}'
              f'{" ".join(f"{w[0]:.2f}" for w in walls[name]):>16}{run_wall:>11.3f}'
              f'{run_cpu:>10.3f}{backends[name].startup_s:>8.2f}{empty[name]:>14.2f}')
    cores = {name: workers * best_batch[name][2] / best_batch[name][1] for name, workers in
             (('dask1', 1), ('dask2', 2), ('pool2', 2))}
    print(f'scaling 2 workers / 1 worker: {scaling:.2f}x (target >= 1.8x); cores the '
          f'machine gave the runs (CPU s / wall s of a run x workers): '
          f'{cores["dask1"]:.2f} with 1 worker, {cores["dask2"]:.2f} with 2 '
          f'(pool {cores["pool2"]:.2f})')
    print(f'Dask against the process pool, 2 workers: {rate["dask2"] / rate["pool2"]:.2f}x '
          f'the pool\'s runs/s; {overhead_ms:+.1f} ms per run '
          f'({empty["dask2"]:.2f} vs {empty["pool2"]:.2f} ms per empty task)')
    print(f'memory per worker (RSS after the runs): {", ".join(f"{m:.0f}" for m in rss)} MB')
    print(f'one run at a time in a worker: {per_run_short:.3f} s for {args.seconds:g} s, '
          f'{per_run_long:.3f} s for {CAMPAIGN_RUN_S:g} s '
          f'({CAMPAIGN_RUN_S / per_run_long:.0f}x real time)')
    # on 2 cores of its own a campaign runs at the CPU cost of its runs
    free_h = CAMPAIGN_RUNS * long_per_short * best_batch['dask2'][2] / 2 / 3600
    verdict = 'met' if projected_h < 1 else \
        f'MISSED: the run engine needs a {projected_h:.1f}x speed-up'
    print(f'projected {CAMPAIGN_RUNS} runs of {CAMPAIGN_RUN_S:g} s on 2 workers: '
          f'{projected_h:.2f} h (= {CAMPAIGN_RUNS} x {long_per_short:.2f} / '
          f'{rate["dask2"]:.2f} runs/s); target < 1 h: {verdict}')
    print(f'the same on 2 free cores, from the CPU time of a run: {free_h:.2f} h '
          f'(= {CAMPAIGN_RUNS} x {long_per_short:.2f} x {best_batch["dask2"][2]:.3f} s / 2)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
