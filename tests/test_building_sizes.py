"""Other buildings through the whole chain: a 2-story 2-damper (paper bank: the robust one
does not exist for two sensors, docs/uio.md) and a 5-story 3-damper building (robust bank).
For each: a parameter file with its own calibration (``calibrate`` beside it), the offline
chain, and the node graph in lockstep (scripts/run_sil.py), whose bag must hold the
offline chain's per-sample streams byte for byte and its residuals to rounding, with the
bank size, topic names and diagnosis statuses following from the parameter file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from building_variants import FIVE_STORY, TWO_STORY
from ros_harness import record_graph

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_evaluation.calibrate_command import main as calibrate_main
from sil_bag.reader import read_bag, read_joint_states
from sil_common import cdr, contract
from sil_common.parameters import default_parameter_file, load_parameters

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = """\
description: El Centro, a sensor 2 bias from 1 s (building sizes test)
duration_s: 1.5
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 3}
faults:
  - {component: sensor_2, kind: bias, start_s: 1.0, magnitude: 0.5}
"""
BUILDINGS = {'two_story': (TWO_STORY, 'paper', 2, 2), 'five_story': (FIVE_STORY, 'robust', 5, 3)}


def _parameter_file(folder: Path, overrides: dict, bank: str) -> Path:
    """The shipped parameter file with the building's keys and bank replaced."""
    document = yaml.safe_load(default_parameter_file().read_text())
    section = document['/**']['ros__parameters']
    for key, value in {**overrides, 'uio.bank': bank}.items():
        node = section
        *parents, leaf = key.split('.')
        for parent in parents:
            node = node[parent]
        node[leaf] = value
    path = folder / 'params.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.fixture(scope='module', params=sorted(BUILDINGS))
def building(request, tmp_path_factory):
    overrides, bank, n, m = BUILDINGS[request.param]
    folder = tmp_path_factory.mktemp(request.param)
    params_file = _parameter_file(folder, overrides, bank)
    # a short calibration of this building's bank, beside its parameter file
    assert calibrate_main(['--params-file', str(params_file), '--bank', bank, '--runs', '1',
                           '--duration-s', '3']) == 0
    assert (folder / f'calibration_{bank}.yaml').exists()
    scenario = folder / 'scenario.yaml'
    scenario.write_text(SCENARIO)
    bag = folder / 'graph'
    record_graph(bag, '--params', str(params_file), '--scenario', str(scenario))
    params = load_parameters(params_file)
    chain = closed_loop.design(params)
    offline = closed_loop.run(params, chain, load_scenario(scenario))
    diagnosis = closed_loop.diagnose(params, chain, offline, [folder])
    return n, m, read_bag(bag), offline, diagnosis


def test_sizes_follow_from_the_parameter_file(building):
    n, m, bag, offline, _ = building
    assert offline.simulation.measurement.shape[1] == n
    assert offline.simulation.command.shape[1] == m
    assert offline.residuals.shape[1:] == (contract.n_observers(m, n), n)
    residuals = read_joint_states(bag.raw(contract.RESIDUALS))
    assert residuals.names == contract.residuals_message_names(contract.n_observers(m, n), n, m)


def test_graph_streams_equal_the_offline_chain(building):
    n, m, bag, offline, _ = building
    sim = offline.simulation
    measurement = read_joint_states(bag.raw(contract.MEASUREMENT))
    command = read_joint_states(bag.raw(contract.COMMAND))
    assert len(measurement.stamp_ns) == len(sim.time_s) == 1500
    assert np.array_equal(measurement.velocity, sim.measurement)     # bit for bit
    assert np.array_equal(command.effort, sim.command)
    states = read_joint_states(bag.raw(contract.RESIDUALS))
    residuals, inputs = contract.residual_rows(states.names, states.velocity)
    # the inputs they carry: the measurement and command recorded, bit for bit
    assert np.array_equal(inputs, np.hstack([measurement.velocity, command.effort]))
    expected = offline.residuals
    # to rounding, amplified: r = y - C x_hat differs by the rounding of the observer's
    # largest terms (its gains against masses of 1e6 kg), not of r itself. Measured on an
    # AMD machine (OpenBLAS's Haswell kernels), the node's per-sample step against the
    # offline whole-record run: up to 3e-13 m/s before the 0.5 m/s sensor bias, 1.45e-9
    # after it (observer 5), and 1e-20 on an output observer 2 decouples (its maximum
    # 3e-18); on the previous machine within 1e-9 of each output's own maximum
    scale = np.abs(sim.measurement).max() + np.abs(expected).max(axis=(0, 2), keepdims=True)
    difference = np.abs(residuals.reshape(expected.shape) - expected)
    assert np.all(difference <= 1e-8 * scale)


def test_graph_diagnoses_equal_the_offline_chain(building):
    n, m, bag, _, diagnosis = building
    names = contract.component_names(n, m) + [contract.GROUND_MOTION, contract.MODEL_MISMATCH,
                                               contract.SUMMARY]
    assert diagnosis.status_names == names
    index = {int(t): k for k, t in enumerate(diagnosis.time_ns)}
    compared = 0
    for data in bag.raw(contract.DIAGNOSIS).data:
        stamp, statuses = cdr.decode_diagnostic_array(data)
        if statuses[-1].message.startswith(contract.WATCHDOG_MESSAGES):
            continue
        k = index[stamp]
        assert [s.name for s in statuses] == names
        assert [s.level for s in statuses] == list(diagnosis.levels[k]), stamp
        compared += 1
    assert compared >= 15
