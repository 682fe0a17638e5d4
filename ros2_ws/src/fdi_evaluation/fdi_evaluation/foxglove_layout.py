"""The Foxglove layout of a run (docs/foxglove_layout.json), made from the parameter file.

    python -m fdi_evaluation.foxglove_layout [OUTPUT] [--params FILE]

Panels (docs/watching.md): one Plot per observer of its evaluation J_i against its
threshold Th_i (the summary values of /fdi/diagnosis); a Plot of the inter-story
velocities, measured and true; a Plot of the damper forces, commanded and applied; a State
Transitions panel of each component's diagnosis level beside the level injected
(/building/fault_truth); a Diagnostics summary of /diagnostics. The same layout opens a
recorded bag and the live view (``foxglove`` executable): the topics, types and schemas are
the same. The numbers of stories, dampers and observers come from the parameter file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from sil_common import contract
from sil_common.diagnostics import DIAGNOSTICS_TOPIC

SUMMARY = 'fdi'


def _panel_path(value: str, label: str) -> dict[str, Any]:
    return {'value': value, 'label': label, 'enabled': True, 'timestampMethod': 'receiveTime'}


def _plot(title: str, paths: list[dict]) -> dict[str, Any]:
    return {'foxglovePanelTitle': title, 'paths': paths, 'showXAxisLabels': True,
            'showYAxisLabels': True, 'showLegend': True, 'legendDisplay': 'floating',
            'showPlotValuesInLegend': True, 'isSynced': True, 'xAxisVal': 'timestamp',
            'sidebarDimension': 240}


def _split(ids: list[str], direction: str) -> Any:
    """A mosaic tree of ``ids``, halved recursively, alternating row and column."""
    if len(ids) == 1:
        return ids[0]
    half = (len(ids) + 1) // 2
    other = 'column' if direction == 'row' else 'row'
    return {'first': _split(ids[:half], other), 'second': _split(ids[half:], other),
            'direction': direction, 'splitPercentage': round(100 * half / len(ids), 1)}


def evaluation_path(kind: str, observer: int) -> str:
    """Message path of J_i or Th_i (``kind``) on /fdi/diagnosis (strings, plotted as numbers)."""
    return (f'{contract.DIAGNOSIS}.status[:]{{name=="{SUMMARY}"}}'
            f'.values[:]{{key=="{kind}_{observer}"}}.value')


def level_path(topic: str, component: str) -> str:
    return f'{topic}.status[:]{{name=="{component}"}}.level'


def foxglove_layout(n_stories: int, n_dampers: int, n_observers: int,
                    components: list[str]) -> dict[str, Any]:
    """The layout for a building of ``n_stories`` and ``n_dampers`` monitored by
    ``n_observers`` observers; ``components`` are the diagnosed status names
    (actuator_i, sensor_j, ground_motion)."""
    config: dict[str, Any] = {}
    evaluation = []
    for i in range(1, n_observers + 1):
        key = f'Plot!evaluation{i}'
        config[key] = _plot(f'observer {i}: J_{i} against Th_{i}', [
            _panel_path(evaluation_path('J', i), f'J_{i} evaluation'),
            _panel_path(evaluation_path('Th', i), f'Th_{i} threshold')])
        evaluation.append(key)
    config['Plot!velocities'] = _plot('inter-story velocities (m/s)', [
        _panel_path(f'{topic}.velocity[{j}]', f'{what} story {j + 1}')
        for topic, what in ((contract.MEASUREMENT, 'measured'), (contract.STATE, 'true'))
        for j in range(n_stories)])
    config['Plot!forces'] = _plot('damper forces (N)', [
        _panel_path(f'{topic}.effort[{i}]', f'{what} damper {i + 1}')
        for topic, what in ((contract.COMMAND, 'commanded'), (contract.STATE, 'applied'))
        for i in range(n_dampers)])
    config['StateTransitions!levels'] = {
        'foxglovePanelTitle': 'diagnosis level per component (0 OK 1 WARN 2 ERROR 3 STALE)',
        'isSynced': True, 'showPoints': False,
        'paths': [_panel_path(level_path(contract.DIAGNOSIS, c), f'{c} diagnosed')
                  for c in [*components, SUMMARY]]
        + [_panel_path(level_path(contract.FAULT_TRUTH, c), f'{c} injected')
           for c in components]}
    config['DiagnosticSummary!health'] = {
        'foxglovePanelTitle': 'graph health (/diagnostics)', 'topicToRender': DIAGNOSTICS_TOPIC,
        'pinnedIds': [], 'hardwareIdFilter': '', 'sortByLevel': True, 'minLevel': 0}
    right = ['Plot!velocities', 'Plot!forces', 'StateTransitions!levels',
             'DiagnosticSummary!health']
    layout = {'first': _split(evaluation, 'column'), 'second': _split(right, 'column'),
              'direction': 'row', 'splitPercentage': 45}
    return {'configById': config, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1}, 'layout': layout}


def layout_for_parameters(params) -> dict[str, Any]:
    from uio_bank.bank import bank_from_parameters, fault_names
    bank = bank_from_parameters(params)
    return foxglove_layout(bank.n_outputs, bank.n_inputs, len(bank.usable),
                           list(fault_names(bank.n_inputs, bank.n_outputs)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('output', type=Path, nargs='?', default=Path('docs/foxglove_layout.json'))
    parser.add_argument('--params', type=Path, default=None, help='parameter file')
    args = parser.parse_args(argv)
    from sil_common.parameters import ParameterError, load_parameters
    try:
        layout = layout_for_parameters(load_parameters(args.params))
        args.output.write_text(json.dumps(layout, indent=2) + '\n')
    except (ParameterError, OSError) as error:
        print(f'error: {error}')
        return 2
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
