"""The one place the tests reach the offline chain for the golden fingerprints, so that
moving the chain between packages changes this file only."""

from __future__ import annotations

import functools

import numpy as np


@functools.cache
def shipped_reference_run(scenario_name: str):
    """(run, diagnosis) of the Python chain (closed_loop.run + diagnose, the cores the
    nodes call) on a shipped scenario with the shipped parameters; computed once per test
    process, for the golden fingerprints and the compiled chain's comparison alike (the
    record is 20-40 s at 1 kHz: seconds of Python each time). Callers must not modify it."""
    from building_sim.scenario import load_scenario
    from fdi_evaluation import closed_loop as offline
    from sil_common.parameters import load_parameters

    params = load_parameters()
    bank = offline.design(params)
    run = offline.run(params, bank, load_scenario(scenario_name))
    return run, offline.diagnose(params, bank, run)


def closed_loop_streams(scenario_name: str) -> dict[str, np.ndarray]:
    """Every per-sample stream of the shipped scenario's run, by name."""
    run, diagnosis = shipped_reference_run(scenario_name)
    sim = run.simulation
    changes = np.array([(k, i, s.level) for k, statuses in diagnosis.changes
                        for i, s in enumerate(statuses)], dtype=np.int64).reshape(-1, 3)
    messages = '\n'.join(f'{k} {s.name} {s.message} {sorted(s.values)}'
                         for k, statuses in diagnosis.changes for s in statuses)
    return {
        'measurement': sim.measurement, 'command': sim.command,
        'applied_force': sim.applied_force, 'state': sim.state,
        'ground_acceleration': sim.ground_acceleration, 'residuals': run.residuals,
        'levels': diagnosis.levels, 'evaluation': diagnosis.evaluation,
        'threshold': diagnosis.threshold, 'alarms': diagnosis.alarms,
        'diagnosis_changes': changes,
        'diagnosis_messages': np.frombuffer(messages.encode(), dtype=np.uint8),
    }
