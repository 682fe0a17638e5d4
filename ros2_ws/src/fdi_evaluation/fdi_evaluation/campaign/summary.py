"""A campaign's summary from its results table alone: Markdown tables and PNG figures.

Per group, bank, component and fault kind, against the fault size: the probability that
the fault is detected (an alarm at or after its onset), isolated (its component
diagnosed ERROR at or after the onset) and *isolated in time* (isolated within
``isolation_deadline_s`` of the onset with no other component ever diagnosed ERROR),
delay percentiles, wrong isolations and false alarms (an alarm before the onset); the
smallest size isolated in time in at least ``probability`` of its runs; fault-free runs
by base scenario: false alarms and wrong isolations. Runs that raised are counted apart
and left out of every probability.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

# what a fault's magnitude is, per kind (building_sim.faults)
SIZE_UNITS = {'bias': 'm/s', 'drift': 'm/s per s', 'gain': 'x reading',
              'intermittent': 'm/s', 'additive': 'N', 'loss_of_effectiveness': 'fraction',
              'mr_degradation': 'fraction', 'stuck_voltage': 'V'}


def severity(kind: str, size: float) -> float:
    """How far a fault of this size is from no fault: ``size`` itself, but for a gain
    ``|1 - gain|`` (a gain of 0.5 is a larger fault than 0.95, and 1.05 one as large)."""
    return abs(1.0 - size) if kind == 'gain' else size


def _component_order(name: str) -> tuple[str, int]:
    kind, _, number = name.rpartition('_')
    return kind, int(number) if number.isdigit() else 0


def _percentiles(values: list[float], percentiles: Sequence[float]) -> str:
    if not values:
        return '-'
    return '/'.join(f'{1e3 * v:.0f}' for v in np.percentile(values, list(percentiles)))


def in_time(row: Mapping[str, Any], deadline_s: float) -> bool:
    """Isolated within the deadline, and no other component ever isolated."""
    return bool(row['isolated']) and row['isolation_delay_s'] <= deadline_s + 1e-9 \
        and not row['wrong_isolation']


def _size(row: Mapping[str, Any]) -> float:
    value = row['fault_magnitude']
    return math.nan if value is None else float(value)


def _size_text(size: float) -> str:
    return '-' if math.isnan(size) else f'{size:g}'


class Cell:
    """Counts over the runs of one (group, bank, component, kind, size)."""

    def __init__(self, rows: list[Mapping[str, Any]], deadline_s: float):
        self.runs = len(rows)
        self.detected = sum(bool(r['detected']) for r in rows)
        self.isolated = sum(bool(r['isolated']) for r in rows)
        self.in_time = sum(in_time(r, deadline_s) for r in rows)
        self.wrong = sum(bool(r['wrong_isolation']) for r in rows)
        self.false_alarms = sum(bool(r['false_alarm']) for r in rows)
        self.detection_delays = [r['detection_delay_s'] for r in rows if r['detected']]
        self.isolation_delays = [r['isolation_delay_s'] for r in rows if r['isolated']]

    def probability(self, count: int) -> float:
        return count / self.runs if self.runs else math.nan


def summarise(rows: list[Mapping[str, Any]], metadata: Mapping[str, Any]
              ) -> tuple[str, dict[str, dict]]:
    """(Markdown text, {group: {(bank, component, kind): {size: Cell}}}) of a table."""
    metrics = metadata['metrics']
    deadline = float(metrics['isolation_deadline_s'])
    target = float(metrics['probability'])
    percentiles = metrics['delay_percentiles']
    p_names = '/'.join(f'p{p:g}' for p in percentiles)
    failed = [r for r in rows if r['error']]
    good = [r for r in rows if not r['error']]
    planned = metadata.get('planned')
    lines = [f'# Campaign {metadata.get("name", "")}', '']
    if metadata.get('description'):
        lines += [metadata['description'], '']
    missing = '' if planned is None or planned == len(rows) else \
        f', **{planned - len(rows)} of {planned} planned runs not done** (rerun with --resume)'
    lines += [f'{len(rows)} runs, {len(failed)} raised (left out of the probabilities)'
              f'{missing}. "Isolated in time": the injected component diagnosed ERROR within '
              f'{deadline:g} s of the onset and no other component ever diagnosed ERROR. '
              f'Delays in ms from the onset ({p_names} over the runs detected / isolated). '
              'False alarm: an alarm (fdi WARN or ERROR) before the onset.', '']
    cells: dict[str, dict] = {}
    groups = sorted({r['group'] for r in rows})
    for group in groups:
        faulty: dict[tuple, dict[float, list]] = defaultdict(lambda: defaultdict(list))
        free: dict[tuple, list] = defaultdict(list)
        for r in good:
            if r['group'] != group:
                continue
            if r['fault_component'] is None:
                free[(r['bank'], r['scenario'])].append(r)
            else:
                faulty[(r['bank'], r['fault_component'], r['fault_kind'])][_size(r)].append(r)
        keys = sorted(faulty, key=lambda k: (k[0], _component_order(k[1]), k[2]))
        group_cells = {key: {size: Cell(faulty[key][size], deadline)
                             for size in sorted(faulty[key])} for key in keys}
        cells[group] = group_cells
        if len(groups) > 1:
            lines += [f'## Group {group}', '']
        if keys:
            lines += [f'| bank | component | kind | size | runs | detected | isolated | '
                      f'isolated in time | detection delay {p_names} | isolation delay '
                      f'{p_names} | wrong isolations | false alarms |',
                      '|---|---|---|---|---|---|---|---|---|---|---|---|']
            for key in keys:
                bank, component, kind = key
                unit = SIZE_UNITS.get(kind, '')
                for size, cell in group_cells[key].items():
                    lines.append(
                        f'| {bank} | {component} | {kind} | {_size_text(size)}'
                        f'{" " + unit if unit and not math.isnan(size) else ""} | '
                        f'{cell.runs} | {cell.probability(cell.detected):.2f} | '
                        f'{cell.probability(cell.isolated):.2f} | '
                        f'{cell.probability(cell.in_time):.2f} | '
                        f'{_percentiles(cell.detection_delays, percentiles)} | '
                        f'{_percentiles(cell.isolation_delays, percentiles)} | '
                        f'{cell.wrong} | {cell.false_alarms} |')
            lines += ['', f'Smallest size isolated in time (within {deadline:g} s, no wrong '
                      f'isolation) in at least {100 * target:g} % of its runs:', '',
                      '| bank | component | kind | smallest size | largest size tried |',
                      '|---|---|---|---|---|']
            for key in keys:
                sized = {s: c for s, c in group_cells[key].items() if not math.isnan(s)}
                if not sized:
                    continue
                by_severity = sorted(sized, key=lambda s, kind=key[2]: severity(kind, s))
                found = next((s for s in by_severity
                              if sized[s].probability(sized[s].in_time) >= target - 1e-12),
                             None)
                unit = SIZE_UNITS.get(key[2], '')
                lines.append(f'| {key[0]} | {key[1]} | {key[2]} | '
                             f'{"not reached" if found is None else f"{found:g} {unit}"} | '
                             f'{by_severity[-1]:g} {unit} |')
            lines.append('')
        if free:
            lines += ['Fault-free runs:', '', '| bank | scenario | runs | runs with a false '
                      'alarm | runs with a wrong isolation | components isolated | peak '
                      'drift (mm, max) |', '|---|---|---|---|---|---|---|']
            for (bank, scenario), runs in sorted(free.items()):
                named = sorted({c for r in runs for c in (r['wrong_components'] or '').split(',')
                                if c}, key=_component_order)
                lines.append(f'| {bank} | {scenario} | {len(runs)} | '
                             f'{sum(bool(r["false_alarm"]) for r in runs)} | '
                             f'{sum(bool(r["wrong_isolation"]) for r in runs)} | '
                             f'{", ".join(named) or "-"} | '
                             f'{1e3 * max(r["peak_drift_m"] for r in runs):.1f} |')
            lines.append('')
    if failed:
        texts: dict[str, int] = defaultdict(int)
        for r in failed:
            texts[r['error']] += 1
        lines += ['## Runs that raised', '', '| runs | error |', '|---|---|']
        lines += [f'| {count} | {text} |' for text, count in
                  sorted(texts.items(), key=lambda item: -item[1])]
        lines.append('')
    return '\n'.join(lines), cells


def _size_label(kind: str) -> str:
    return '|1 - gain|' if kind == 'gain' else SIZE_UNITS.get(kind, '')


def plot_probabilities(cells: Mapping[str, dict], metadata: Mapping[str, Any],
                       folder: Path) -> list[Path]:
    """One PNG per group with sized faults: a row of panels per fault kind, a panel per
    component, the probability of detection and of isolation in time against the
    fault's severity (``severity``), one line per bank."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    deadline = float(metadata['metrics']['isolation_deadline_s'])
    paths = []
    for group, group_cells in cells.items():
        sized = {key: {s: c for s, c in by_size.items() if not math.isnan(s)}
                 for key, by_size in group_cells.items()}
        sized = {key: by_size for key, by_size in sized.items() if len(by_size) > 1}
        if not sized:
            continue
        kinds = sorted({key[2] for key in sized})
        panels = {kind: sorted({key[1] for key in sized if key[2] == kind},
                               key=_component_order) for kind in kinds}
        columns = max(len(names) for names in panels.values())
        fig, axes = plt.subplots(len(kinds), columns,
                                 figsize=(3.6 * columns, 2.7 * len(kinds)), squeeze=False)
        for row, kind in enumerate(kinds):
            for column in range(columns):
                ax = axes[row, column]
                if column >= len(panels[kind]):
                    ax.axis('off')
                    continue
                component = panels[kind][column]
                for (bank, name, fault_kind), by_size in sized.items():
                    if name != component or fault_kind != kind:
                        continue
                    order = sorted(by_size, key=lambda s, kind=kind: severity(kind, s))
                    sizes = np.array([severity(kind, s) for s in order])
                    iso = [by_size[s].probability(by_size[s].in_time) for s in order]
                    det = [by_size[s].probability(by_size[s].detected) for s in order]
                    line, = ax.plot(sizes, iso, 'o-', ms=3,
                                    label=f'{bank}: isolated <= {deadline:g} s')
                    ax.plot(sizes, det, 's--', ms=3, color=line.get_color(), alpha=0.5,
                            label=f'{bank}: detected')
                    if sizes.min() > 0 and sizes.max() / sizes.min() > 10:
                        ax.set_xscale('log')
                ax.set_title(f'{component} {kind}', fontsize=9)
                ax.set_xlabel(f'fault size ({_size_label(kind)})', fontsize=8)
                ax.set_ylim(-0.05, 1.05)
                ax.grid(alpha=0.3)
                ax.tick_params(labelsize=7)
                if column == 0:
                    ax.set_ylabel('probability', fontsize=8)
                    ax.legend(fontsize=6, loc='lower right')
        fig.suptitle(f'campaign {metadata.get("name", "")}, group {group}')
        fig.tight_layout()
        path = folder / f'probability_{group}.png'
        fig.savefig(path, dpi=80)
        plt.close(fig)
        paths.append(path)
    return paths
