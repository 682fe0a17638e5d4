#!/usr/bin/env python3
"""What the sequential test (CUSUM) costs: the supervisor with it off and on, side by side.

    python benchmarks/bench_sequential.py [--seconds 20] [--repeats 3]

On one El Centro record (robust bank, shortened to --seconds) it prints, in CPU time (the
machine is shared) and us/sample: the compiled supervisor (``supervise_fast``) and the
per-sample ``supervise`` with the test off, the same with it on (``supervise_fast`` routes
a record to ``supervise`` then), and a whole compiled-chain run (simulation + bank +
supervisor: what a campaign run costs) off and on, with the ratios.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from bench_supervisor import cpu_seconds  # the one CPU-time helper of the benchmarks


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    warnings.filterwarnings('ignore')

    from building_sim.scenario import load_scenario
    from fdi_evaluation import closed_loop as offline
    from fdi_evaluation.fast_chain import FastChain
    from fdi_evaluation.fast_supervisor import supervise_fast
    from fdi_supervisor.supervisor import supervise
    from sil_common.parameters import load_parameters

    scenario = load_scenario('elcentro').replace(duration_s=args.seconds)
    figures = {}
    for name, on in (('off', False), ('on', True)):
        params = load_parameters(None, {'uio.bank': 'robust', 'supervisor.sequential_test': on})
        bank = offline.design(params)
        config = offline.supervisor_config(params, bank)
        chain = FastChain(params, bank, config)
        chain.run(scenario)                              # compile / load the kernels
        sim, residuals, _ = chain.run(scenario)
        record = (config, np.round(sim.time_s * 1e9).astype(np.int64), residuals,
                  sim.measurement, sim.command)
        figures[f'supervise_fast {name}'] = cpu_seconds(lambda r=record: supervise_fast(*r),
                                                        args.repeats)
        figures[f'supervise {name}'] = cpu_seconds(lambda r=record: supervise(*r),
                                                   args.repeats)
        figures[f'chain run {name}'] = cpu_seconds(lambda c=chain: c.run(scenario),
                                                   args.repeats)
    n = round(args.seconds * 1000)
    print(f'{n} samples (El Centro, robust bank), CPU time, least of {args.repeats}:')
    for key, seconds in figures.items():
        print(f'  {key:20s} {seconds:7.3f} s  {1e6 * seconds / n:7.2f} us/sample')
    print(f'  per-sample supervise on / off:      '
          f'{figures["supervise on"] / figures["supervise off"]:.2f}x')
    print(f'  supervise_fast on / off:            '
          f'{figures["supervise_fast on"] / figures["supervise_fast off"]:.1f}x')
    print(f'  compiled-chain run on / off:        '
          f'{figures["chain run on"] / figures["chain run off"]:.1f}x')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
