"""Monitoring the MR building: bank on the load cells + damper-model residuals, isolated
over the extended structure (docs/mr_damper.md, "Monitoring").

    python benchmarks/bench_mr_monitoring.py [--seeds 20] [--fault-seeds 3] [--workers 2]
        [--duration-s 12] [--onsets 3.0]

Fault-free: El Centro at 1 m/s^2, velocity noise 1e-4 m/s, load cells 10 N, seeds 1..S x
stiffness 0.95 / 1.00 / 1.05 (calibration used seeds 1000+): runs with a false isolation
(target 0) and with any alarm. Faults (stiffness 1.00, onset in the strong motion, each
damper): 50 % MR degradation, driver failure, stuck at V_max, load-cell bias of 5 % of the
damper's capacity (at V_max, 0.1 m/s); velocity-sensor bias 0.01 m/s, beside the ideal
building's robust bank on the same faults (today). Per fault: isolated to the right
component (so the right kind: actuator_i = damper, load_cell_i = load cell) within 1 s of
the onset, the delay, and any wrong isolation, with the pattern of a miss.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import time
import warnings

import numpy as np

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop as offline
from fdi_supervisor.supervisor import ERROR, WARN
from sil_common.parameters import get_float, load_parameters
from uio_bank.damper_residual import capacity_N

MR = {'building.actuator': 'mr', 'controller.kind': 'clipped_optimal', 'uio.bank': 'robust'}
IDEAL = {'uio.bank': 'robust'}
_CACHE: dict = {}


def _setup(overrides):
    key = tuple(sorted(overrides.items()))
    if key not in _CACHE:
        params = dict(load_parameters(), **overrides)
        bank = offline.design(params)
        _CACHE[key] = params, bank, offline.supervisor_config(params, bank)
    return _CACHE[key]


def _scenario(seed, stiffness, faults, duration_s, mr):
    base = load_scenario('elcentro').replace(duration_s=duration_s)
    params = _setup(MR)[0]
    noise = dataclasses.replace(base.sensor_noise, seed=seed, load_cell_std_N=get_float(
        params, 'uio.damper_residual.load_cell_noise_std_N') if mr else 0.0)
    mismatch = dataclasses.replace(base.model_mismatch, stiffness_scale=stiffness)
    return base.replace(sensor_noise=noise, model_mismatch=mismatch, faults=tuple(faults))


def one_run(job):
    """(job, outcome) of one run: the first isolation after the onset, wrong ones, alarms."""
    label, mr, seed, stiffness, faults, duration_s, onset = job
    params, bank, config = _setup(MR if mr else IDEAL)
    run = offline.run(params, bank, _scenario(seed, stiffness, faults, duration_s, mr))
    diagnosis = offline.diagnose(params, bank, run)
    time_s = diagnosis.time_ns / 1e9
    levels = diagnosis.levels
    names = diagnosis.status_names
    components = config.components
    target = faults[0].component if faults else None
    errors = {name: diagnosis.first_time_s(name, ERROR) for name in components}
    wrong = sorted(name for name, t in errors.items() if t is not None and name != target)
    summary = levels[:, names.index('fdi')]
    warned = (summary == WARN) | (summary == ERROR)        # not STALE (the warm-up)
    alarm = np.flatnonzero(warned)
    after = np.flatnonzero(warned & (time_s >= (onset or 0.0) - 1e-9))
    pattern = ''
    if target is not None and errors.get(target) is None and after.size:
        k = min(after[0] + int(round(1.0 / 1e-3)), len(time_s) - 1)
        pattern = diagnosis.statuses_at(k)[-1].message
    return job, dict(
        isolated_s=None if target is None or errors[target] is None
        else errors[target] - onset,
        detected_s=None if after.size == 0 else float(time_s[after[0]] - (onset or 0.0)),
        wrong=wrong, any_alarm=bool(alarm.size), pattern=pattern)


def fault_jobs(args):
    params = _setup(MR)[0]
    from uio_bank.damper_residual import damper_residual_from_parameters
    design = damper_residual_from_parameters(params)
    v_max = design.parameters.voltage_max_V
    bias = 0.05 * capacity_N(design, v_max)
    m = design.n_dampers
    p = design.n_outputs
    jobs = []
    for onset in args.onsets:
        for seed in range(1, args.fault_seeds + 1):
            for i in range(1, m + 1):
                damper, cell = f'actuator_{i}', f'load_cell_{i}'
                for label, fault in (
                        ('MR degradation 50 %', Fault(damper, 'mr_degradation', onset, 0.5)),
                        ('driver failure', Fault(damper, 'driver_failure', onset)),
                        ('stuck at V_max', Fault(damper, 'stuck_voltage', onset, v_max)),
                        (f'load-cell bias {bias:.0f} N', Fault(cell, 'bias', onset, bias))):
                    jobs.append((label, True, seed, 1.0, (fault,), onset + 3.0, onset))
            for j in range(1, p + 1):
                for mr in (True, False):
                    jobs.append(('sensor bias 0.01 m/s' + ('' if mr else ' (ideal, today)'), mr,
                                 seed, 1.0, (Fault(f'sensor_{j}', 'bias', onset, 0.01),),
                                 onset + 3.0, onset))
    return jobs, bias


def step_cost_us(samples: int = 2000) -> tuple[float, float]:
    """Process time per sample (us) of the per-sample cores a node calls: the damper-model
    residuals alone, and bank + damper residuals (ExtendedResiduals.step), best of 3."""
    from uio_bank.damper_residual import DamperResidual
    from uio_bank.extended import ExtendedResiduals
    params, design, _ = _setup(MR)
    run = offline.simulate(params, _scenario(1, 1.0, (), samples / 1000.0, True))
    y, f, v = run.measurement, run.measured_force, run.command
    costs = []
    for make in (lambda: DamperResidual(design.damper), lambda: ExtendedResiduals(design)):
        best = np.inf
        for _ in range(3):
            core = make()
            t0 = time.process_time()
            for k in range(samples):
                core.step(y[k], f[k], v[k])
            best = min(best, time.process_time() - t0)
        costs.append(1e6 * best / samples)
    return costs[0], costs[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=20)
    parser.add_argument('--fault-seeds', type=int, default=3)
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--duration-s', type=float, default=12.0)
    parser.add_argument('--onsets', type=float, nargs='+', default=[3.0])
    parser.add_argument('--verbose', action='store_true', help='a line per run as it ends')
    args = parser.parse_args(argv)
    warnings.filterwarnings('ignore', module='scipy')
    start = time.time()
    free = [('fault-free', True, seed, k, (), args.duration_s, None)
            for k in (0.95, 1.0, 1.05) for seed in range(1, args.seeds + 1)]
    faults, bias = fault_jobs(args)
    with multiprocessing.get_context('fork').Pool(args.workers) as pool:
        results = []
        for done, result in enumerate(pool.imap(one_run, faults + free), start=1):
            results.append(result)
            if args.verbose:
                (label, _, seed, stiffness, fault, _, _), outcome = result
                print(f'  {done}/{len(free) + len(faults)} {time.time() - start:.0f} s: {label} '
                      f'{fault[0].component if fault else ""} seed {seed} k {stiffness}: '
                      f'{outcome}', flush=True)
    wall = time.time() - start
    print(f'{len(results)} runs in {wall:.0f} s on {args.workers} workers\n')
    print('| fault-free, stiffness | runs | false isolations | runs with an alarm |')
    print('|---|---|---|---|')
    for k in (0.95, 1.0, 1.05):
        rows = [o for j, o in results if j[0] == 'fault-free' and j[3] == k]
        print(f'| {k:.2f} | {len(rows)} | {sum(bool(o["wrong"]) for o in rows)} | '
              f'{sum(o["any_alarm"] for o in rows)} |')
    print('\n| fault | component | isolated right within 1 s | delay ms (median, max) | '
          'detected ms (median) | wrong isolations | misses: pattern at onset + 1 s |')
    print('|---|---|---|---|---|---|---|')
    groups: dict = {}
    for job, outcome in results:
        if job[0] != 'fault-free':
            groups.setdefault((job[0], job[4][0].component), []).append(outcome)
    for (label, component), rows in groups.items():
        delays = [o['isolated_s'] for o in rows if o['isolated_s'] is not None
                  and o['isolated_s'] <= 1.0]
        detected = [o['detected_s'] for o in rows if o['detected_s'] is not None]
        wrong = sorted({w for o in rows for w in o['wrong']})
        misses = sorted({o['pattern'] for o in rows if o['isolated_s'] is None
                         or o['isolated_s'] > 1.0})
        delay_text = (f'{1e3 * np.median(delays):.0f}, {1e3 * max(delays):.0f}' if delays
                      else '-')
        det_text = f'{1e3 * np.median(detected):.0f}' if detected else '-'
        print(f'| {label} | {component} | {len(delays)}/{len(rows)} | {delay_text} | {det_text} '
              f'| {", ".join(wrong) or 0} | {"; ".join(misses)[:160]} |')
    print(f'\nload-cell bias = 5 % of the capacity at V_max and 0.1 m/s = {bias:.0f} N')
    damper_us, extended_us = step_cost_us()
    print(f'per-sample cost (process time, best of 3): damper-model residuals {damper_us:.0f} us,'
          f' bank + damper residuals {extended_us:.0f} us')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
