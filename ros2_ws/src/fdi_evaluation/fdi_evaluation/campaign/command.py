"""The campaign command: a spec's runs on Dask, a results table and its summary.

    campaign SPEC.yaml -o DIR [--workers N | --scheduler ADDR] [--resume]
    campaign --summarise DIR

Runs go to a local cluster of ``N`` worker processes (default: the cores), listening on
127.0.0.1 only, or to the Dask scheduler at ``ADDR`` (``tcp://host:8786``). Every finished
run is in ``DIR/journal.jsonl`` before the next is taken; at the end (or on Ctrl-C) the
journal is compacted to ``DIR/runs.parquet`` and summarised into ``DIR/summary.md`` and
``DIR/probability_<group>.png``. ``--resume`` runs only the planned runs the journal lacks.
Bad input is one line ``error: ...`` and exit status 2; Ctrl-C exits 130, runs lost with
a worker 1.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

from fdi_evaluation.campaign.engine import chain_for, run_one
from fdi_evaluation.campaign.spec import Campaign, SpecError, load_spec
from fdi_evaluation.campaign.spec import spec_path as spec_file
from fdi_evaluation.campaign.store import (
    JOURNAL,
    Journal,
    StoreError,
    read_journal,
    read_plan,
    read_table,
    write_plan,
    write_table,
)
from fdi_evaluation.campaign.summary import plot_probabilities, summarise
from sil_common.parameters import ParameterError

LOOPBACK = '127.0.0.1'
EXIT_INTERRUPTED = 130
EXIT_LOST = 1
TASK_PREFIX = 'campaign-run-'


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:          # not on Linux
        return os.cpu_count() or 1


def local_cluster(n_workers: int, **settings: Any):
    """A LocalCluster of ``n_workers`` single-threaded processes, everything it opens
    (scheduler and its HTTP server, nannies, workers) bound to 127.0.0.1, no dashboard.

    Ctrl-C is the command's alone: a terminal sends SIGINT to the whole process group, and
    a worker that took it would die mid-run with a traceback. The cluster's event-loop
    thread, started here, inherits SIGINT blocked and so does every worker process it
    spawns (at start and when a nanny restarts a dead worker: the mask survives fork and
    exec); the main thread keeps receiving it. multiprocessing's resource tracker is
    started first: starting it from the loop thread would unblock SIGINT there."""
    from multiprocessing import resource_tracker

    from distributed import LocalCluster
    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        # no dashboard; the scheduler's HTTP server (health, metrics) still starts, on a
        # free loopback port instead of 8787 (another user's cluster may hold that)
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                            host=LOOPBACK, dashboard_address=None,
                            scheduler_kwargs={'dashboard_address': f'{LOOPBACK}:0'},
                            # CRITICAL: at Ctrl-C the workers log the closed scheduler as
                            # ERRORs with tracebacks (seen in CI); a run's own failure
                            # reaches the campaign as its future's exception, not a log
                            silence_logs=settings.pop('silence_logs', logging.CRITICAL),
                            **settings)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    from distributed import Client
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout='20s')
        except (OSError, TimeoutError) as error:
            raise OSError(f'--scheduler {scheduler}: cannot connect ({error})') from None
        try:
            yield client
        finally:
            client.close(timeout=10)
        return
    cluster = local_cluster(workers)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close(timeout=10)
        cluster.close(timeout=20)


def execute(client, runs: Sequence[Mapping[str, Any]], on_row: Callable[[dict], None],
            engine: Callable[[Mapping[str, Any]], dict] = run_one) -> list[tuple[str, str]]:
    """Run ``runs`` on ``client``, calling ``on_row`` with each finished row as it comes.

    Returns (run id, problem) of the runs that produced no row (their worker died more
    often than Dask retries, or the cluster went away): not in the journal, so a resume
    runs them again."""
    from distributed import as_completed
    futures = client.map(engine, runs, key=[TASK_PREFIX + run['run_id'] for run in runs])
    lost: list[tuple[str, str]] = []
    try:
        for future in as_completed(futures):
            if future.status == 'finished':
                on_row(future.result())
            else:
                error = future.exception()
                text = str(error).splitlines()[0] if str(error) else ''
                lost.append((future.key[len(TASK_PREFIX):], f'{type(error).__name__}: {text}'))
            future.release()
    except BaseException:
        client.cancel(futures)
        raise
    return lost


def _check_banks(campaign: Campaign) -> None:
    """Make each (parameter file, bank) chain once here, so a missing calibration is one
    error before the campaign instead of a table of failed runs (and the compiled kernels
    are in numba's cache before the workers start)."""
    for key in sorted({(r['parameters'], r['parameters_sha256'], r['bank'])
                       for r in campaign.runs}):
        chain_for(*key)


def _metadata(campaign: Campaign, spec_path: Path) -> dict[str, Any]:
    return {'name': campaign.name, 'description': campaign.description,
            'spec': str(spec_path.resolve()),
            'spec_sha256': hashlib.sha256(spec_path.read_bytes()).hexdigest(),
            'planned': len(campaign.runs), 'metrics': campaign.metrics}


def write_summary(folder: Path, rows: list[dict], metadata: Mapping[str, Any]) -> str:
    text, cells = summarise(rows, metadata)
    figures = plot_probabilities(cells, metadata, folder)
    if figures:
        text += '\n' + '\n'.join(f'![{p.stem}]({p.name})' for p in figures) + '\n'
    (folder / 'summary.md').write_text(text)
    return text


def run_campaign(spec_path: Path, folder: Path, resume: bool, workers: int | None = None,
                 scheduler: str | None = None, client=None, progress: bool = True) -> int:
    """The command without its argument parsing; ``client``: an existing Dask client."""
    spec_path = spec_file(spec_path)
    campaign = load_spec(spec_path)
    folder.mkdir(parents=True, exist_ok=True)
    journal_path = folder / JOURNAL
    if journal_path.exists() and not resume:
        count = len(read_journal(journal_path))
        raise StoreError(f'{folder}: holds a campaign ({count} runs done): --resume to '
                         'continue it, or another -o DIR')
    planned = {run['run_id'] for run in campaign.runs}
    journal = Journal(folder)
    try:
        stray = journal.done - planned
        if stray:
            raise StoreError(f'{folder}: {len(stray)} runs done there are not in {spec_path} '
                             '(the spec or a file it names changed): use another -o DIR')
        metadata = _metadata(campaign, spec_path)
        write_plan(folder, metadata)
        todo = [run for run in campaign.runs if run['run_id'] not in journal.done]
        interrupted, lost = False, []
        if todo:
            _check_banks(campaign)
            print(f'campaign {campaign.name}: {len(campaign.runs)} runs, '
                  f'{len(campaign.runs) - len(todo)} already done, {len(todo)} to run on '
                  + (f'{scheduler}' if scheduler else 'the given client' if client is not None
                     else f'{workers} local worker(s)'), file=sys.stderr)
            from tqdm import tqdm
            start = time.monotonic()
            try:
                with nullcontext(client) if client is not None else \
                        dask_client(workers, scheduler) as active:
                    with tqdm(total=len(campaign.runs), initial=len(campaign.runs) - len(todo),
                              unit='run', desc=campaign.name, file=sys.stderr, smoothing=0.1,
                              mininterval=0.5, disable=not progress, dynamic_ncols=True) as bar:

                        def on_row(row: dict) -> None:
                            journal.append(row)
                            bar.update(1)

                        lost = execute(active, todo, on_row)
            except KeyboardInterrupt:
                interrupted = True
            print(f'{len(journal.rows)} of {len(campaign.runs)} runs done '
                  f'({time.monotonic() - start:.1f} s this session)', file=sys.stderr)
        else:
            print(f'campaign {campaign.name}: all {len(campaign.runs)} runs already done',
                  file=sys.stderr)
    finally:
        journal.close()
    rows = read_journal(journal_path)
    table = write_table(folder, rows, metadata)
    print(write_summary(folder, rows, metadata))
    print(f'table: {table}\nsummary: {folder / "summary.md"}', file=sys.stderr)
    if interrupted:
        print(f'interrupted: {len(rows)} of {len(campaign.runs)} runs done; rerun with '
              '--resume to finish', file=sys.stderr)
        return EXIT_INTERRUPTED
    if lost:
        print(f'{len(lost)} runs lost their worker and have no row (first: {lost[0][1]}); '
              'rerun with --resume', file=sys.stderr)
        return EXIT_LOST
    return 0


def summarise_folder(folder: Path) -> int:
    """``--summarise``: the summary of a campaign folder rebuilt from its table (compacted
    from the journal first if a killed command left rows only there)."""
    plan = read_plan(folder)
    journal_rows = read_journal(folder / JOURNAL)
    if plan is not None and journal_rows:
        try:
            table_rows, _ = read_table(folder)
        except StoreError:
            table_rows = []
        if len(journal_rows) != len(table_rows):
            write_table(folder, journal_rows, plan)
    rows, metadata = read_table(folder)
    print(write_summary(folder, rows, metadata))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='campaign', description='Fault-injection campaign: every run of a spec\'s grid '
        'through the offline closed loop, on a local Dask cluster or a scheduler.')
    parser.add_argument('spec', nargs='?', help='campaign spec (YAML); see docs/campaigns.md')
    parser.add_argument('-o', '--output', metavar='DIR', help='folder of the results')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--workers', type=int, metavar='N', default=None,
                       help=f'local worker processes (default: the cores, {default_workers()})')
    where.add_argument('--scheduler', metavar='ADDR', default=None,
                       help='address of a running Dask scheduler, e.g. tcp://host:8786')
    parser.add_argument('--resume', action='store_true',
                        help='continue the campaign in DIR: run only the runs it lacks')
    parser.add_argument('--summarise', metavar='DIR', default=None,
                        help='rebuild DIR/summary.md and its figures from DIR/runs.parquet')
    options = parser.parse_args(argv)
    try:
        if options.summarise is not None:
            if options.spec or options.output or options.resume:
                raise ValueError('--summarise DIR takes no spec, -o or --resume')
            return summarise_folder(Path(options.summarise))
        if options.spec is None or options.output is None:
            raise ValueError('give SPEC.yaml -o DIR (or --summarise DIR)')
        workers = options.workers if options.workers is not None else default_workers()
        if workers < 1:
            raise ValueError(f'--workers {workers}: need at least 1')
        return run_campaign(Path(options.spec), Path(options.output), options.resume,
                            workers=workers, scheduler=options.scheduler)
    except (SpecError, StoreError, ParameterError, ValueError, OSError) as error:
        text = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f'error: {text}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:       # before any run started (loading, cluster start-up)
        print('interrupted before any run finished', file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == '__main__':
    sys.exit(main())
