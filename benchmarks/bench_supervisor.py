#!/usr/bin/env python3
"""Cost of the supervisor per sample: the node's Supervisor.step and the batch supervise().

    python benchmarks/bench_supervisor.py [--seconds 20] [--repeats 5] [--before REV]

On one El Centro record (shortened to --seconds, robust bank) it prints, side by side and
in CPU time (the machine is shared): ``supervise`` (the offline chain's diagnosis: a
plain loop over ``Supervisor.step``), the same steps called one by one as the node does,
and the calibration's vectorised evaluation (``evaluate_segment``) for scale, with the
simulation and the bank of the same record beside them; us/sample and multiples of real
time (Ts = 1 ms). ``--before REV``: also the supervisor of git revision REV (its
fdi_supervisor package and parameter file), in the same process, and the ratios.
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = 'ros2_ws/src/fdi_supervisor/fdi_supervisor'
CONFIG = 'ros2_ws/src/sil_common/sil_common/config'


def cpu_seconds(function, repeats: int) -> float:
    """The least CPU time of ``repeats`` calls (load on other cores inflates wall time)."""
    best = np.inf
    for _ in range(repeats):
        start = time.process_time()
        function()
        best = min(best, time.process_time() - start)
    return best


def git_files(revision: str, folder: str, target: Path, suffix: str) -> None:
    """Copy the files ``*suffix`` of ``folder`` at git ``revision`` into ``target``."""
    target.mkdir(exist_ok=True)
    names = subprocess.run(['git', 'ls-tree', '--name-only', f'{revision}:{folder}'],
                           cwd=ROOT, check=True, capture_output=True, text=True).stdout.split()
    for name in names:
        if name.endswith(suffix):
            (target / name).write_text(subprocess.run(
                ['git', 'show', f'{revision}:{folder}/{name}'], cwd=ROOT, check=True,
                capture_output=True, text=True).stdout)


def load_before(revision: str, bank):
    """(supervisor module, its config for ``bank``) of fdi_supervisor at ``revision``."""
    from sil_common.parameters import load_parameters
    directory = Path(tempfile.mkdtemp()) / 'fdi_supervisor'
    git_files(revision, PACKAGE, directory, '.py')
    git_files(revision, CONFIG, directory.parent, '.yaml')
    current = {name: module for name, module in sys.modules.items()
               if name.startswith('fdi_supervisor')}
    for name in current:
        del sys.modules[name]
    sys.path.insert(0, str(directory.parent))
    try:
        module = importlib.import_module('fdi_supervisor.supervisor')
    finally:
        sys.path.pop(0)
        for name in [n for n in sys.modules if n.startswith('fdi_supervisor')]:
            del sys.modules[name]
        sys.modules.update(current)
    params = load_parameters(directory.parent / 'sil_params.yaml')
    if hasattr(module, 'make_supervisor_config'):       # calibration files beside it
        config = module.SupervisorConfig.from_parameters(params, bank, [directory.parent])
    else:                                             # constants in the parameter file
        config = module.SupervisorConfig.from_parameters(params, bank, bank.kind,
                                                         bank.n_outputs)
    return module, config


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--before', metavar='REV', help='git revision to compare with')
    args = parser.parse_args()

    from building_sim.scenario import load_scenario
    from fdi_evaluation import closed_loop as offline
    from fdi_supervisor.evaluation import evaluate_segment
    from fdi_supervisor.supervisor import Supervisor, supervise
    from sil_common.parameters import load_parameters
    from uio_bank.runtime import run_bank

    params = load_parameters()
    bank = offline.design(params)
    scenario = load_scenario('elcentro').replace(duration_s=args.seconds)
    simulate_s = cpu_seconds(lambda: offline.simulate(params, scenario), 1)
    run = offline.run(params, bank, scenario)
    sim = run.simulation
    bank_s = cpu_seconds(lambda: run_bank(bank, sim.measurement, sim.command), 1)
    times = [int(t) for t in run.time_ns]
    residuals, y, u = run.residuals, sim.measurement, sim.command
    n = len(times)
    # the calibrated thresholds alone, the uncertainty threshold without and with tracking
    # (the default; docs/supervisor.md "Thresholds matched to the uncertainty")
    config = offline.supervisor_config(
        load_parameters(overrides={'supervisor.uncertainty_threshold': False}), bank)
    config_on = offline.supervisor_config(load_parameters(overrides={
        'supervisor.uncertainty_tracking_time_constant_s': 0.0}), bank)
    config_tracking = offline.supervisor_config(params, bank)
    assert config_tracking.uncertainty.tracking_pole > 0, 'the default tracks'
    from fdi_evaluation.fast_supervisor import supervise_fast

    def node_steps(module, cfg):
        supervisor = module.Supervisor(cfg)
        for k in range(n):
            supervisor.step(times[k], residuals[k], y[k], u[k])

    batch = supervise(config, times, residuals, y, u)
    stepper = Supervisor(config)
    stepped = [stepper.step(times[k], residuals[k], y[k], u[k]) for k in range(n)]
    same = all(np.array_equal(d.evaluation, batch.evaluation[k], equal_nan=True)
               and np.array_equal(d.threshold, batch.threshold[k], equal_nan=True)
               and [s.level for s in d.statuses] == list(batch.levels[k])
               for k, d in enumerate(stepped))
    batch_s = cpu_seconds(lambda: supervise(config, times, residuals, y, u), args.repeats)
    node_s = cpu_seconds(lambda: node_steps(sys.modules['fdi_supervisor.supervisor'], config),
                         args.repeats)
    on_batch_s = cpu_seconds(lambda: supervise(config_on, times, residuals, y, u), args.repeats)
    on_node_s = cpu_seconds(
        lambda: node_steps(sys.modules['fdi_supervisor.supervisor'], config_on), args.repeats)
    tracking_s = cpu_seconds(lambda: supervise(config_tracking, times, residuals, y, u),
                             args.repeats)
    tracking_node_s = cpu_seconds(
        lambda: node_steps(sys.modules['fdi_supervisor.supervisor'], config_tracking),
        args.repeats)
    supervise_fast(config_tracking, times, residuals, y, u)     # compile once
    fast_s = cpu_seconds(lambda: supervise_fast(config, times, residuals, y, u), args.repeats)
    fast_tracking_s = cpu_seconds(
        lambda: supervise_fast(config_tracking, times, residuals, y, u), args.repeats)
    rows = [('supervise, calibrated thresholds', batch_s),
            ('Supervisor.step one by one (node), calibrated', node_s),
            ('supervise, uncertainty threshold on', on_batch_s),
            ('Supervisor.step one by one, uncertainty threshold on', on_node_s),
            ('supervise, uncertainty threshold and tracking (default)', tracking_s),
            ('Supervisor.step one by one, tracking (default, node)', tracking_node_s),
            ('supervise_fast (campaigns), calibrated thresholds', fast_s),
            ('supervise_fast (campaigns), tracking (default)', fast_tracking_s),
            ('evaluate_segment (vectorised J, e; calibration)',
             cpu_seconds(lambda: evaluate_segment(config.evaluation, residuals, y, u),
                         args.repeats)),
            ('simulate (plant + LQR) of the record', simulate_s),
            ('run_bank (8 UIOs) of the record', bank_s)]
    if args.before:
        module, old_config = load_before(args.before, bank)
        old_batch_s = cpu_seconds(lambda: module.supervise(old_config, times, residuals, y, u),
                                  args.repeats)
        old_node_s = cpu_seconds(lambda: node_steps(module, old_config), args.repeats)
        # REV's own parameter file: its default supervisor, beside this one's default
        rows[6:6] = [(f'supervise at {args.before} (its default)', old_batch_s),
                     (f'Supervisor.step one by one at {args.before} (its default)', old_node_s)]
    print(f'{args.seconds:g} s El Centro record, robust bank, {n} samples; CPU time, least '
          f'of {args.repeats}')
    print(f'{"":50s} {"s":>7} {"us/sample":>10} {"x real time":>12}')
    for label, seconds in rows:
        print(f'{label:50s} {seconds:7.3f} {seconds / n * 1e6:10.1f} '
              f'{args.seconds / seconds:12.0f}')
    print(f'ratio uncertainty threshold on / off: supervise {on_batch_s / batch_s:.2f}, '
          f'node step {on_node_s / node_s:.2f}; '
          f'with tracking: supervise {tracking_s / batch_s:.2f}, node step '
          f'{tracking_node_s / node_s:.2f}, supervise_fast {fast_tracking_s / fast_s:.2f}')
    if args.before:
        print(f'ratio now / {args.before}, each with its default parameters: supervise '
              f'{tracking_s / old_batch_s:.2f}, node step {tracking_node_s / old_node_s:.2f}')
    print(f'supervise equals the node steps sample by sample (J, Th, levels): {same}')
    return 0 if same else 1


if __name__ == '__main__':
    raise SystemExit(main())
