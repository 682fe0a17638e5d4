#!/usr/bin/env python3
"""Episodes that end: how exactly the supervisor reports a sensor bias that stops.

    python benchmarks/bench_episodes.py [--banks robust paper]

For every sensor and bias size, a bias on for 1 s in a quiet building (from 1 s) and for
2 s in El Centro's strong motion (from 3 s), run on the compiled chain (equal to the
node's decisions, tests/test_fast_chain.py): the isolation delay, the reported
onset_time against the truth, end_time - the fault's end (the residual's decay after
the bias is removed: the alarms last that long), the episode count, wrong isolations.
"""

from __future__ import annotations

import argparse

import numpy as np

from building_sim.faults import Fault
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_evaluation.fast_chain import FastChain
from fdi_supervisor.supervisor import ERROR, WARN
from sil_common.parameters import load_parameters

SIZES_M_S = (0.005, 0.01, 0.02, 0.05, 4.0)
CASES = (('fault_free', 1.0, 2.0), ('elcentro', 3.0, 5.0))    # ground, start s, end s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--banks', nargs='+', default=['robust', 'paper'])
    args = parser.parse_args()
    params = load_parameters()
    print('bank    ground      sensor    size m/s  isolated after  onset err  end lag  '
          'episodes  wrong')
    for kind in args.banks:
        bank_params = dict(params, **{'uio.bank': kind})
        chain = FastChain(bank_params, closed_loop.design(bank_params))
        components = chain.supervisor.components
        for ground, start_s, end_s in CASES:
            for sensor in [name for name in components if name.startswith('sensor_')]:
                for size in SIZES_M_S:
                    fault = Fault(sensor, 'bias', start_s, size, end_s)
                    scenario = load_scenario(ground).replace(duration_s=end_s + 3.0,
                                                             faults=(fault,))
                    _, _, diagnosis = chain.run(scenario)
                    print(f'{kind:7s} {ground:11s} {sensor:9s} {size:8g}  '
                          + row(diagnosis, sensor, start_s, end_s, components))
    return 0


def row(diagnosis, sensor, start_s, end_s, components) -> str:
    time_s = diagnosis.time_ns / 1e9
    column = diagnosis.status_names.index(sensor)
    wrong = [name for name in components if name != sensor and (
        diagnosis.levels[:, diagnosis.status_names.index(name)] == ERROR).any()]
    errors = np.flatnonzero(diagnosis.levels[:, column] == ERROR)
    if errors.size == 0:
        return f'{"not isolated":>14s}  {"":9s}  {"":7s}  {"":8s}  {wrong or ""}'
    ended = [dict(statuses[column].values) for _, statuses in diagnosis.changes
             if statuses[column].level == WARN and 'end_time' in dict(statuses[column].values)]
    delay = f'{(time_s[errors[0]] - start_s) * 1e3:11.0f} ms'
    if not ended:
        return f'{delay}  {"":9s}  {"ERROR to the end":>16s}  {wrong or ""}'
    values = ended[-1]
    onset_error = (float(values['onset_time']) - start_s) * 1e3
    lag = float(values['end_time']) - end_s
    return (f'{delay}  {onset_error:6.0f} ms  {lag:5.2f} s  {values["episodes"]:>8s}  '
            f'{wrong or ""}')


if __name__ == '__main__':
    raise SystemExit(main())
