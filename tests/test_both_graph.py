"""``uio.bank: both`` on the graph: a lockstep run of the five nodes + recorder
(scripts/run_sil.py with a parameter override selecting both banks) in a quiet building
with a sensor-1 bias. The bank node publishes the 16 rows (robust observers 1..8, the
paper's 9..16) in /uio/residuals, equal to the offline chain's; the supervisor node takes
them and names sensor_1, as the offline chain's bag decides."""

from __future__ import annotations

import numpy as np
import pytest
from ros_harness import sample_decisions

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_evaluation.simulated_bag import write_simulated_bag
from sil_bag.reader import read_bag, read_joint_states
from sil_common import contract
from sil_common.parameters import load_parameters

OVERRIDE = """\
/**:
  ros__parameters:
    uio:
      bank: both
"""
SCENARIO = """\
description: a building at rest, sensor 1 biased 20 mm/s from 1 s (both-banks graph test)
duration_s: 2.0
ground_motion: {kind: none}
sensor_noise: {std_m_s: 1.0e-4, seed: 5}
faults:
  - {component: sensor_1, kind: bias, start_s: 1.0, magnitude: 0.02}
"""


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp('both_graph')
    (folder / 'both.yaml').write_text(OVERRIDE)
    (folder / 'quiet.yaml').write_text(SCENARIO)
    params = load_parameters(folder / 'both.yaml')
    scenario = load_scenario(folder / 'quiet.yaml')
    from ros_harness import record_graph
    run = record_graph(folder / 'graph', '--params', str(folder / 'both.yaml'),
                       '--scenario', str(folder / 'quiet.yaml'))
    offline = write_simulated_bag(folder / 'offline', params, scenario)
    chain = closed_loop.run(params, closed_loop.design(params), scenario)
    return run.stdout, read_bag(folder / 'graph'), read_bag(offline), chain


def test_the_bank_node_publishes_both_banks_rows(runs):
    _, graph, _, chain = runs
    node = read_joint_states(graph.raw(contract.RESIDUALS))
    assert chain.residuals.shape == (2000, 16, 3)
    assert list(node.names) == contract.residuals_message_names(16, 3, 3)
    rows, _ = contract.residual_rows(node.names, node.velocity)
    assert rows.shape == chain.residuals.shape
    scale = np.abs(chain.residuals).max(axis=(0, 2))
    assert np.all(np.abs(rows - chain.residuals).max(axis=(0, 2)) <= 1e-9 * scale + 1e-18)
    assert np.abs(rows[:, 15]).max() < 1e-12 < np.abs(rows[:, 8]).max()   # 16: blind


def test_the_supervisor_node_names_sensor_1_as_the_offline_chain(runs):
    stdout, graph, offline, _ = runs
    # (sample_decisions: without the watchdog's STALE of a loaded machine and the
    # republished decision after it)
    node, expected = sample_decisions(graph, offline)
    assert len(expected) > 10
    assert [(s, [row[:3] for row in st]) for s, st in node] == \
        [(s, [row[:3] for row in st]) for s, st in expected]
    assert expected[-1][1][-1][2].startswith('fault isolated: sensor_1 (onset 1.0')
    row = [line.split() for line in stdout.splitlines() if line.startswith('sensor_1 ')]
    assert row and row[0][-1] == 'isolated'
