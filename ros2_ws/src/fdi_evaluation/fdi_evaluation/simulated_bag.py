"""The bag the node graph would record of a scenario, made offline; no rclpy.

The offline cores (simulate, run_bank, supervise) produce every contract stream of a
scenario; the messages are made by the same builders as the nodes' (``sil_common.cdr``
encoders fed by ``sil_common.contract``: status names, levels, messages, J_i/Th_i values,
publication rates), so a graph-recorded bag and this bag carry the same messages
(tests/test_bag_contract.py compares them topic by topic). Used for the README's figures
from the shipped scenarios, for the analysis benchmark and by the tests.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sil_bag.topics import contract_topics
from sil_bag.writer import BagWriter
from sil_common import cdr, contract
from sil_common.model import load_model
from sil_common.mr_damper import ACTUATORS
from sil_common.parameters import get_str


def write_simulated_bag(path: Path | str, params: Mapping[str, Any], scenario, *,
                        overwrite: bool = False, residuals: str = 'merged') -> Path:
    """Simulate ``scenario`` in closed loop with the monitor and write its bag.

    ``residuals``: ``'merged'`` records /uio/residuals (the one-node bank), ``'split'``
    /uio/residual_1..N (the eight-node form). With MR dampers the monitor is the
    damper-aware one (``closed_loop.design``: an ExtendedDesign), its /uio/residuals of
    n_obs + m observers (the damper rows last, their value in column story_1), the merged
    form only, as on the graph."""
    from fdi_evaluation.closed_loop import design, diagnose, run, supervisor_input

    _, model = load_model(params)
    if get_str(params, 'building.actuator', ACTUATORS) == 'mr':   # before simulating
        contract.check_load_cells(model.n_outputs, model.n_inputs)
        if residuals != 'merged':
            raise ValueError("residuals='split' (the eight-node form) needs ideal actuators: "
                             'with MR dampers the graph runs the one-node bank')
    bank = design(params)
    closed_loop = run(params, bank, scenario)
    diagnosis = diagnose(params, bank, closed_loop)
    sim = closed_loop.simulation
    n, m = sim.measurement.shape[1], sim.command.shape[1]
    n_obs = closed_loop.residuals.shape[1]     # MR: the bank's observers + the damper rows
    stories = contract.story_names(n)
    # MR dampers: load cells in the measurement's effort, voltages in the command's
    # position, the desired force in its effort (docs/interfaces.md)
    voltages = sim.desired_force is not None
    measurement_bytes = contract.measurement_encoder(n, sim.measured_force.shape[1])
    state_bytes = contract.state_encoder(n, m)
    command_bytes = contract.command_encoder(m, voltages)
    command_force = sim.command_force
    ground_bytes = cdr.AccelStampedEncoder()
    if residuals == 'merged':
        # with the inputs the bank computed them from, as the bank node publishes them
        known_input = supervisor_input(sim)
        merged_bytes = contract.residuals_encoder(n_obs, n, m)
    else:
        encoder = cdr.JointStateEncoder(stories, n_velocity=n)
        residual_writers = [(topic, encoder, o) for o, topic in
                            enumerate(contract.residual_topics(n_obs))]
    changes = dict(diagnosis.changes)
    current = None
    last_truth = None
    # the simulator publishes sample k with the forces applied up to t_k (over
    # [t_k-1, t_k)): the command answering y_k is not known yet
    applied_before = np.vstack([np.zeros((1, m)), sim.applied_force[:-1]])
    time_ns = closed_loop.time_ns
    with BagWriter(path, contract_topics(n_obs, residuals=residuals), overwrite=overwrite,
                   custom_data={'scenario': str(getattr(scenario, 'name', ''))}) as writer:
        for k, t in enumerate(time_ns):
            t = int(t)
            writer.write(contract.MEASUREMENT, t,
                         measurement_bytes.encode(t, velocity=sim.measurement[k].tolist(),
                                                  effort=sim.measured_force[k].tolist()))
            writer.write(contract.GROUND_ACCELERATION, t, ground_bytes.encode(
                t, (float(sim.ground_acceleration[k]), 0.0, 0.0)))
            state = sim.state[k].tolist()
            writer.write(contract.STATE, t, state_bytes.encode(
                t, position=state[:n], velocity=state[n:], effort=applied_before[k].tolist()))
            truth = {name: bool(active[k]) for name, active in sim.fault_active.items()}
            if contract.truth_due(k, truth != last_truth):
                writer.write(contract.FAULT_TRUTH, t, cdr.encode_diagnostic_array(
                    t, contract.fault_truth_statuses(truth)))
                last_truth = truth
            writer.write(contract.COMMAND, t, command_bytes.encode(
                t, position=sim.command[k].tolist() if voltages else (),
                effort=command_force[k].tolist()))
            if residuals == 'merged':
                writer.write(contract.RESIDUALS, t, merged_bytes.encode(t, velocity=[
                    *closed_loop.residuals[k].ravel().tolist(), *sim.measurement[k].tolist(),
                    *known_input[k].tolist()]))
            else:
                for topic, encoder, rows in residual_writers:
                    writer.write(topic, t, encoder.encode(
                        t, velocity=closed_loop.residuals[k, rows].ravel().tolist()))
            changed = k in changes
            if changed:
                current = changes[k]
            if current is not None and contract.diagnosis_due(k, changed):
                writer.write(contract.DIAGNOSIS, t, cdr.encode_diagnostic_array(
                    t, contract.diagnosis_statuses(current, diagnosis.evaluation[k],
                                                   diagnosis.threshold[k])))
    return Path(path)
