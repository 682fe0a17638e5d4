#!/usr/bin/env python3
"""sil_common.cdr per message: this checkout against another one's, in one process.

    python benchmarks/bench_codec.py [--baseline DIR] [--repeats 20000] [--rounds 5]

The graph's decodings (the bank's measurement and command, the supervisor's residuals,
the MR measurement's two fields) and encodings, each timed in us per message with
``timeit`` (best of --rounds), alternately with the ``sil_common/cdr.py`` of ``DIR``
(a checkout, e.g. the commit before a change; imported under another name), with the
ratio. Every decoding of both modules is checked equal first.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import timeit
from pathlib import Path

import numpy as np

from sil_common import cdr, contract

CDR_PATH = Path('ros2_ws/src/sil_common/sil_common/cdr.py')


def load_baseline(checkout: Path):
    spec = importlib.util.spec_from_file_location('baseline_cdr', checkout / CDR_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cases(n_stories: int = 3, n_dampers: int = 3, n_observers: int = 8):
    """(label, bytes, fields) of the 1 kHz streams of the shipped building."""
    rng = np.random.default_rng(1)
    stories, dampers = contract.story_names(n_stories), contract.damper_names(n_dampers)
    measurement = cdr.JointStateEncoder(stories, n_velocity=n_stories).encode(
        123_000_000, velocity=rng.standard_normal(n_stories).tolist())
    mr = cdr.JointStateEncoder(stories, n_velocity=n_stories, n_effort=n_dampers).encode(
        123_000_000, velocity=rng.standard_normal(n_stories).tolist(),
        effort=rng.standard_normal(n_dampers).tolist())
    command = cdr.JointStateEncoder(dampers, n_effort=n_dampers).encode(
        123_000_000, effort=rng.standard_normal(n_dampers).tolist())
    names = contract.residual_names(n_observers, n_stories)
    residuals = cdr.JointStateEncoder(names, n_velocity=len(names)).encode(
        123_000_000, velocity=rng.standard_normal(len(names)).tolist())
    return [('measurement velocity', measurement, ('velocity',)),
            ('command effort', command, ('effort',)),
            ('residuals velocity (8 x 3)', residuals, ('velocity',)),
            ('MR measurement velocity+effort', mr, ('velocity', 'effort'))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--baseline', type=Path, default=None, help='checkout to compare')
    parser.add_argument('--repeats', type=int, default=20000)
    parser.add_argument('--rounds', type=int, default=5)
    args = parser.parse_args()
    modules = {'this': cdr}
    if args.baseline:
        modules['baseline'] = load_baseline(args.baseline.resolve())
    rows = []
    for label, data, fields in cases():
        results = [m.joint_state_arrays(data, fields) for m in modules.values()]
        for stamp, arrays, problem in results[1:]:          # the same decoding
            assert (stamp, problem) == results[0][::2], label
            assert all(np.array_equal(a, b) for a, b in zip(arrays, results[0][1],
                                                             strict=True)), label
        times = {name: float('inf') for name in modules}
        for _ in range(args.rounds):                         # alternated: the load drifts
            for name, module in modules.items():
                t = timeit.timeit(lambda m=module, d=data, f=fields: m.joint_state_arrays(d, f),
                                  number=args.repeats)
                times[name] = min(times[name], t / args.repeats * 1e6)
        rows.append((f'decode {label}', times))
    encoder_args = (contract.residual_names(8, 3), 0, 24)
    values = np.random.default_rng(2).standard_normal(24).tolist()
    encoders = {name: m.JointStateEncoder(*encoder_args) for name, m in modules.items()}
    encoded = {name: e.encode(5, velocity=values) for name, e in encoders.items()}
    assert len(set(encoded.values())) == 1, 'encoders disagree'
    times = {name: float('inf') for name in modules}
    for _ in range(args.rounds):
        for name, encoder in encoders.items():
            t = timeit.timeit(lambda e=encoder: e.encode(5, velocity=values),
                              number=args.repeats)
            times[name] = min(times[name], t / args.repeats * 1e6)
    rows.append(('encode residuals (8 x 3)', times))
    print(f'sil_common.cdr, us per message (best of {args.rounds} x {args.repeats}), '
          f'load {os.getloadavg()[0]:.1f}')
    print(f'{"":<40}' + ''.join(f'{n:>10}' for n in modules) + ('     ratio' if args.baseline
                                                               else ''))
    for label, times in rows:
        line = f'{label:<40}' + ''.join(f'{times[n]:10.2f}' for n in modules)
        if args.baseline:
            line += f'  {times["baseline"] / times["this"]:7.2f}x'
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
