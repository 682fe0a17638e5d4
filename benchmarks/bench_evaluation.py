"""Evaluation benchmark of the supervisor: paper bank and robust bank side by side.

    python benchmarks/bench_evaluation.py [--seeds 20] [--out docs]

For each scenario: detected / isolated to the right component, delays, false alarms;
per component the minimum fault detected and isolated within 0.5 s during El Centro;
false alarms over fault-free El Centro runs (noise seeds x stiffness -5 %, 0, +5 %).
Writes docs/evaluation.md and docs/evaluation.png (offline cores, no ROS graph).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from building_sim.faults import Fault  # noqa: E402
from building_sim.scenario import load_scenario  # noqa: E402
from fdi_evaluation import closed_loop as offline  # noqa: E402
from fdi_evaluation.scoring import score_diagnosis  # noqa: E402
from sil_common.parameters import load_parameters  # noqa: E402

BANKS = ('paper', 'robust')
COMPONENTS = [f'actuator_{i}' for i in (1, 2, 3)] + [f'sensor_{j}' for j in (1, 2, 3)]
STRONG_S, QUIET_S = 3.0, 3.0          # fault onsets: El Centro strong motion / quiet
SMALL = {'sensor': 0.002, 'actuator': 1.0e3}
LADDER = {'sensor': [5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 0.1, 0.5, 4.0],
          'actuator': [3e2, 1e3, 3e3, 1e4, 3e4, 1e5, 5e5, 2e6]}
BENCH_SEED = 1          # noise seeds 1..N; the calibration used 1000 and up
_BANKS: dict = {}


def bank_for(kind):
    if kind not in _BANKS:
        params = load_parameters(overrides={'uio.bank': kind})
        _BANKS[kind] = (params, offline.design(params))
    return _BANKS[kind]


def kind_of(component):
    return component.split('_')[0]


def fault(component, start, magnitude):
    return Fault(component, 'bias' if kind_of(component) == 'sensor' else 'additive',
                 start, magnitude)


def score(kind, scenario):
    """One run: dict of detection/isolation outcome against the injected fault."""
    warnings.filterwarnings('ignore')
    params, bank = bank_for(kind)
    run = offline.run(params, bank, scenario)
    record = offline.diagnose(params, bank, run)
    first = scenario.faults[0] if scenario.faults else None
    s = score_diagnosis(record, first and first.component, first and first.start_s)
    return {'false_alarm': s.false_alarm, 'false_isolation': s.wrong_isolation,
            'detected': s.detected, 'isolated': s.isolated,
            'detection_delay_s': s.detection_delay_s, 'isolation_delay_s': s.isolation_delay_s}


def scenarios():
    base = {'paper_sensor_fault': load_scenario('paper_sensor_fault'),
            'paper_actuator_fault': load_scenario('paper_actuator_fault'),
            'paper_sinusoid': load_scenario('paper_sinusoid'),
            'elcentro': load_scenario('elcentro')}
    ec = load_scenario('elcentro').replace(duration_s=STRONG_S + 4.0)
    quiet = load_scenario('fault_free').replace(duration_s=QUIET_S + 4.0)
    for c in COMPONENTS:
        m = SMALL[kind_of(c)]
        base[f'{c} {m:g} in El Centro'] = ec.replace(faults=(fault(c, STRONG_S, m),))
        base[f'{c} {m:g} quiet'] = quiet.replace(faults=(fault(c, QUIET_S, m),))
    return base


def minimum_fault(kind, component):
    ec = load_scenario('elcentro').replace(duration_s=STRONG_S + 2.0)
    for magnitude in LADDER[kind_of(component)]:
        r = score(kind, ec.replace(faults=(fault(component, STRONG_S, magnitude),)))
        if r['isolated'] and r['isolation_delay_s'] <= 0.5 and not r['false_isolation']:
            return magnitude
    return None


def fault_free(kind, seed, stiffness):
    ec = load_scenario('elcentro')
    scenario = ec.replace(sensor_noise=dataclasses.replace(ec.sensor_noise, seed=seed),
                          model_mismatch=dataclasses.replace(ec.model_mismatch,
                                                             stiffness_scale=stiffness))
    return score(kind, scenario)


def _yn(flag):
    return 'y' if flag else 'n'


def _ms(value):
    return '-' if value is None else f'{1e3 * value:.0f}'


def figure(path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(8, 2, figsize=(12, 14), sharex=True)
    scenario = load_scenario('elcentro').replace(
        duration_s=STRONG_S + 2.0, faults=(fault('sensor_2', STRONG_S, 0.02),))
    for col, kind in enumerate(BANKS):
        params, bank = bank_for(kind)
        run = offline.run(params, bank, scenario)
        record = offline.diagnose(params, bank, run)
        t = record.time_ns / 1e9
        for i in range(8):
            ax = axes[i, col]
            ax.semilogy(t, np.maximum(record.evaluation[:, i], 1e-3), lw=0.7, label='J')
            ax.semilogy(t, record.threshold[:, i], 'r', lw=0.9, label='Th')
            ax.axvline(STRONG_S, color='k', ls=':', lw=0.8)
            alarms = np.nonzero(record.alarms[:, i])[0]
            if alarms.size:
                ax.plot(t[alarms], record.evaluation[alarms, i], 'r.', ms=1)
            ax.set_ylabel(f'obs {i + 1}')
        axes[0, col].set_title(f'{kind} bank: sensor_2 bias 0.02 m/s at {STRONG_S} s, '
                               f'El Centro')
    axes[0, 0].legend(loc='upper left')
    axes[-1, 0].set_xlabel('time (s)')
    axes[-1, 1].set_xlabel('time (s)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=20)
    parser.add_argument('--out', default='docs')
    args = parser.parse_args(argv)
    warnings.filterwarnings('ignore')
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    start = time.monotonic()
    named = scenarios()
    with ProcessPoolExecutor(max_workers=2) as pool:
        runs = {(k, name): pool.submit(score, k, s) for name, s in named.items()
                for k in BANKS}
        minimum = {(k, c): pool.submit(minimum_fault, k, c) for c in COMPONENTS for k in BANKS}
        free = {(k, seed, st): pool.submit(fault_free, k, seed, st)
                for k in BANKS for seed in range(BENCH_SEED, BENCH_SEED + args.seeds)
                for st in (0.95, 1.0, 1.05)}
        runs = {key: f.result() for key, f in runs.items()}
        minimum = {key: f.result() for key, f in minimum.items()}
        free = {key: f.result() for key, f in free.items()}
    lines = ['# Supervisor evaluation benchmark', '',
             f'`python benchmarks/bench_evaluation.py` ({time.monotonic() - start:.0f} s on '
             f'2 cores). Delays in ms from fault onset; "det/iso" = detected / isolated to '
             f'the right component; FA = alarm before onset or a wrong component isolated. '
             f'Onsets at {STRONG_S} s (El Centro strong motion) and {QUIET_S} s (quiet); '
             f'small faults: sensor bias {SMALL["sensor"]} m/s, damper force '
             f'{SMALL["actuator"]:g} N, noise std 1e-4 m/s.', '',
             '| scenario | ' + ' | '.join(f'{k}: det/iso | {k}: delay det/iso ms | {k}: FA'
                                          for k in BANKS) + ' |',
             '|---|' + '---|---|---|' * len(BANKS)]
    for name in named:
        cells = []
        for k in BANKS:
            r = runs[(k, name)]
            cells += [f'{_yn(r["detected"])}/{_yn(r["isolated"])}',
                      f'{_ms(r["detection_delay_s"])}/{_ms(r["isolation_delay_s"])}',
                      _yn(r['false_alarm'] or r['false_isolation'])]
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    lines += ['', '## Minimum fault detected and isolated within 0.5 s (onset in El Centro '
              'strong motion)', '', '| component | unit | ' + ' | '.join(BANKS) + ' |',
              '|---|---|' + '---|' * len(BANKS)]
    for c in COMPONENTS:
        unit = 'm/s (bias)' if kind_of(c) == 'sensor' else 'N (force)'
        top = LADDER[kind_of(c)][-1]
        cells = [f'not reached (ladder up to {top:g})' if minimum[(k, c)] is None
                 else f'{minimum[(k, c)]:g}' for k in BANKS]
        lines.append(f'| {c} | {unit} | ' + ' | '.join(cells) + ' |')
    lines += ['', f'## Fault-free El Centro (40 s): {args.seeds} noise seeds x stiffness '
              '0.95 / 1.00 / 1.05', '', '| bank | runs | runs with a false alarm | '
              'runs with a false isolation |', '|---|---|---|---|']
    for k in BANKS:
        rs = [v for key, v in free.items() if key[0] == k]
        lines.append(f'| {k} | {len(rs)} | {sum(r["false_alarm"] for r in rs)} | '
                     f'{sum(r["false_isolation"] for r in rs)} |')
    for k in BANKS:
        bad = [key[1:] for key, v in free.items() if key[0] == k and
               (v['false_alarm'] or v['false_isolation'])]
        if bad:
            lines.append(f'\n{k}: false alarms in (seed, stiffness) {bad}')
    figure(out / 'evaluation.png')
    lines += ['', '![J_i and Th_i of both banks](evaluation.png)', '']
    text = '\n'.join(lines)
    (out / 'evaluation.md').write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
