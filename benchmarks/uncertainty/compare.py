"""Table of a reduced campaign beside the baseline map (issue 12 point 2).

    python benchmarks/uncertainty/compare.py RUNS.parquet BASELINE.parquet [GROUP]

Per (component, kind, size) of RUNS (robust bank): runs, detected, isolated within 1 s
with no wrong name ("in time"), isolation delay p50/p95 (ms), wrong isolations, for both
tables on the same cells (the baseline restricted to the same group, bank and seeds).
Fault-free rows: runs with an alarm, with a component ERROR.
"""

import sys
from collections import defaultdict

import numpy as np
import pyarrow.parquet as pq

DEADLINE_S = 1.0


def cells(rows, group):
    table = defaultdict(list)
    for row in rows:
        if row['bank'] != 'robust' or (group and row['group'] != group):
            continue
        key = (row['fault_component'], row['fault_kind'], row['fault_magnitude'])
        table[key].append(row)
    return table


def figures(rows):
    if rows[0]['fault_component'] is None:
        alarms = sum(bool(r['false_alarm']) for r in rows)
        wrong = sum(bool(r['wrong_isolation']) for r in rows)
        return f'{len(rows)} | alarm in {alarms} | - | - | {wrong}'
    detected = np.mean([bool(r['detected']) for r in rows])
    in_time = [r for r in rows if r['isolated'] and r['isolation_delay_s'] is not None
               and r['isolation_delay_s'] <= DEADLINE_S and not r['wrong_isolation']]
    delays = [1e3 * r['isolation_delay_s'] for r in in_time]
    delay = (f'{np.percentile(delays, 50):.0f}/{np.percentile(delays, 95):.0f}'
             if delays else '-')
    wrong = sum(bool(r['wrong_isolation']) for r in rows)
    return f'{len(rows)} | {detected:.2f} | {len(in_time) / len(rows):.2f} | {delay} | {wrong}'


def main():
    runs = pq.read_table(sys.argv[1]).to_pylist()
    baseline = pq.read_table(sys.argv[2]).to_pylist() if len(sys.argv) > 2 else []
    group = sys.argv[3] if len(sys.argv) > 3 else None
    seeds = {r['noise_seed'] for r in runs}
    stiffness = {r['stiffness_scale'] for r in runs}
    mine = cells(runs, None)
    base = cells([r for r in baseline if r['noise_seed'] in seeds
                  and r['stiffness_scale'] in stiffness], group)
    print('| component | kind | size | runs | detected | in 1 s | delay p50/p95 ms | wrong '
          '| baseline: runs | detected | in 1 s | delay | wrong |')
    print('|' + '---|' * 14)
    for key in sorted(mine, key=lambda k: tuple('' if v is None else str(v) for v in k)):
        other = figures(base[key]) if key in base else '- | - | - | - | -'
        name = ('fault-free | - | -' if key[0] is None else ' | '.join(
            '-' if v is None else f'{v:g}' if isinstance(v, float) else str(v) for v in key))
        print(f'| {name} | {figures(mine[key])} | {other} |')


if __name__ == '__main__':
    main()
