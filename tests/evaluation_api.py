"""The one place the tests reach the offline chain for the golden fingerprints, so that
moving the chain between packages changes this file only."""

from __future__ import annotations

import numpy as np


def closed_loop_streams(scenario_name: str) -> dict[str, np.ndarray]:
    from building_sim.scenario import load_scenario
    from fdi_evaluation import closed_loop as offline
    from sil_common.parameters import load_parameters

    params = load_parameters()
    bank = offline.design(params)
    run = offline.run(params, bank, load_scenario(scenario_name))
    diagnosis = offline.diagnose(params, bank, run)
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
