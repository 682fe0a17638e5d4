"""The engine of a campaign: one run spec in, one results row out (:func:`run_one`).

Everything a campaign computes goes through :func:`run_one`, so a faster chain (compiled,
or many runs stepped as arrays) replaces this module's body and nothing else. Today it is
the compiled offline chain :class:`fdi_evaluation.fast_chain.FastChain` (the same
decisions at the same samples as :mod:`fdi_evaluation.closed_loop`, which steps the nodes'
cores; streams equal to rounding, tests/test_fast_chain.py), scored by
:func:`fdi_evaluation.scoring.score_diagnosis`.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fdi_evaluation import closed_loop
from fdi_evaluation.campaign.spec import file_sha256, parameter_set_sha256, scenario_of
from fdi_evaluation.fast_chain import FastChain
from fdi_evaluation.scoring import score_diagnosis
from sil_common.parameters import load_parameters

# score columns and their types (None in a row whose run raised)
SCORE_COLUMNS = {
    'error': 'string',                       # '' or the exception of a run that raised
    'detected': 'bool', 'detection_time_s': 'double', 'detection_delay_s': 'double',
    'isolated': 'bool', 'isolation_time_s': 'double', 'isolation_delay_s': 'double',
    'isolated_component': 'string', 'isolated_component_time_s': 'double',
    'wrong_isolation': 'bool', 'wrong_components': 'string',
    'false_alarm': 'bool', 'first_alarm_time_s': 'double',
    'peak_drift_m': 'double', 'peak_velocity_m_s': 'double', 'peak_force_N': 'double',
    'elapsed_s': 'double',                   # wall time of the run in its worker
}
TIMING_COLUMNS = ('elapsed_s',)

_BANKS: dict[tuple[str, str, str], FastChain] = {}


class FileChangedError(RuntimeError):
    """A file of the run is not the one the campaign was planned with."""


def chain_for(parameters: str, parameters_sha256: str, bank: str) -> FastChain:
    """The compiled chain of a parameter file and bank kind, made once per process."""
    key = (parameters, parameters_sha256, bank)
    if key not in _BANKS:
        params = load_parameters(parameters or None, {'uio.bank': bank})
        if parameter_set_sha256(parameters or None) != parameters_sha256:
            raise FileChangedError(f'{parameters or "the shipped parameter file"} or its '
                                   'calibration changed since the campaign was planned '
                                   '(or differs on this worker)')
        design = closed_loop.design(params)
        dirs = [Path(parameters).parent] if parameters else []
        _BANKS[key] = FastChain(params, design,
                                closed_loop.supervisor_config(params, design, dirs))
    return _BANKS[key]


def run_one(run_spec: Mapping[str, Any]) -> dict[str, Any]:
    """The results row of one run: its spec's columns, then :data:`SCORE_COLUMNS`.

    A run that raises is a row too, with ``error`` its exception's first line."""
    start = time.perf_counter()
    row = dict(run_spec)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            row |= _scores(run_spec)
    except Exception as error:  # noqa: BLE001 - a failed run is a result, not a crash
        text = str(error).splitlines()[0] if str(error) else ''
        row |= dict.fromkeys(SCORE_COLUMNS)
        row['error'] = f'{type(error).__name__}: {text}'
    row['elapsed_s'] = time.perf_counter() - start
    return row


def _scores(run_spec: Mapping[str, Any]) -> dict[str, Any]:
    chain = chain_for(run_spec['parameters'], run_spec['parameters_sha256'], run_spec['bank'])
    if run_spec['ground_motion_kind'] == 'csv' and \
            file_sha256(run_spec['ground_motion_file']) != run_spec['ground_motion_sha256']:
        raise FileChangedError(f'{run_spec["ground_motion_file"]}: changed since the campaign '
                               'was planned (or differs on this worker)')
    scenario = scenario_of(run_spec)
    simulation, _, diagnosis = chain.run(scenario)
    fault = scenario.faults[0] if scenario.faults else None
    score = score_diagnosis(diagnosis, fault.component if fault else None,
                            fault.start_s if fault else None)
    n = simulation.state.shape[1] // 2          # state: [drifts (m), velocities (m/s)]
    state = simulation.state
    return {
        'error': '',
        'detected': score.detected if fault else None,
        'detection_time_s': score.detection_time_s,
        'detection_delay_s': score.detection_delay_s,
        'isolated': score.isolated if fault else None,
        'isolation_time_s': score.isolation_time_s,
        'isolation_delay_s': score.isolation_delay_s,
        'isolated_component': score.isolated_component,
        'isolated_component_time_s': score.isolated_component_time_s,
        'wrong_isolation': score.wrong_isolation,
        'wrong_components': ','.join(score.wrong_components),
        'false_alarm': score.false_alarm,
        'first_alarm_time_s': score.first_alarm_s,
        'peak_drift_m': float(np.max(np.abs(state[:, :n]))),
        'peak_velocity_m_s': float(np.max(np.abs(state[:, n:]))),
        'peak_force_N': float(np.max(np.abs(simulation.applied_force))),
    }
