"""The semi-active (MR) building on the graph: the contract's MR fields, the controller
node's law, the refusal of a building the contract cannot carry, and a lockstep run of all
five nodes + recorder (scripts/run_sil.py with the shipped MR parameter override) whose bag
equals the offline chain's bag (fdi_evaluation.simulated_bag) sample by sample."""

from __future__ import annotations

import copy
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from building_variants import FIVE_STORY

from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop
from fdi_evaluation.bag_analysis import analyze_bag, load_record
from fdi_evaluation.simulated_bag import write_simulated_bag
from fdi_supervisor.supervisor import supervise
from lqr_controller.clipped_optimal import ClippedOptimalController, clipped_optimal_voltage
from sil_bag.reader import read_bag, read_joint_states
from sil_bag.topics import contract_topics
from sil_common import cdr, contract, mr_damper
from sil_common.model import load_model
from sil_common.mr_damper import DamperSettings
from sil_common.parameters import ParameterError, default_parameter_file, load_parameters

ROOT = Path(__file__).resolve().parent.parent
MR_FILE = default_parameter_file().parent / 'sil_params_mr.yaml'
MR = load_parameters(MR_FILE)
V_MAX = DamperSettings.from_parameters(MR).parameters.voltage_max_V
BIAS_N = 500.0
SCENARIO = f"""\
description: MR dampers, El Centro, damper 2's driver fails at 1.2 s, load cell 3 biased
  from 1.8 s (MR graph test)
duration_s: 2.5
ground_motion: {{kind: elcentro, peak_m_s2: 1.0}}
sensor_noise: {{std_m_s: 1.0e-4, seed: 11, load_cell_std_N: 10.0}}
faults:
  - {{component: actuator_2, kind: driver_failure, start_s: 1.2}}
  - {{component: load_cell_3, kind: bias, start_s: 1.8, magnitude: {BIAS_N}}}
"""
N_SAMPLES = 2500
EXACT = [contract.MEASUREMENT, contract.COMMAND, contract.STATE,
         contract.GROUND_ACCELERATION]


# -- the contract's MR fields -----------------------------------------------------------------
def test_the_shipped_override_selects_the_mr_building_and_its_scenario():
    assert (MR['building.actuator'], MR['controller.kind']) == ('mr', 'clipped_optimal')
    assert load_parameters()['building.actuator'] == 'ideal'       # the paper stays default
    scenario = load_scenario(MR['simulator.scenario'])
    assert scenario.needs_mr_dampers and not load_scenario('elcentro').needs_mr_dampers
    assert [(f.component, f.kind) for f in scenario.faults] == [('actuator_2', 'driver_failure')]
    from building_sim.simulation import BuildingSimulator
    with pytest.raises(ValueError, match='driver_failure needs MR dampers'):
        BuildingSimulator(load_parameters(), scenario)       # the ideal building refuses it


def test_ideal_actuator_messages_keep_their_bytes():
    """No load cells, no voltages: the encoders make the bytes the graph made before."""
    old_measurement = cdr.JointStateEncoder(contract.story_names(3), n_velocity=3)
    old_command = cdr.JointStateEncoder(contract.damper_names(3), n_effort=3)
    y, u = [1e-3, -2e-3, 3e-3], [10.0, -20.0, 5.0]
    assert contract.measurement_encoder(3).encode(7, velocity=y) == old_measurement.encode(
        7, velocity=y)
    assert contract.command_encoder(3).encode(7, effort=u) == old_command.encode(7, effort=u)


def test_mr_fields_decode_to_what_was_encoded():
    y, f, v = [1e-3, -2e-3, 3e-3], [800.0, -60.0, 5e3], [2.25, 0.0, 2.25]
    measurement = cdr.decode_joint_state(
        contract.measurement_encoder(3, 3).encode(9, velocity=y, effort=f))
    command = cdr.decode_joint_state(
        contract.command_encoder(3, voltages=True).encode(9, position=v, effort=f))
    assert measurement.names == tuple(contract.story_names(3))
    assert list(measurement.velocity) == y and list(measurement.effort) == f
    assert command.names == tuple(contract.damper_names(3))
    assert list(command.position) == v and list(command.effort) == f


@pytest.mark.parametrize('n_dampers', [1, 2, 4])
def test_a_load_cell_count_other_than_one_per_story_is_a_one_line_error(n_dampers):
    with pytest.raises(ValueError, match=r'one damper per story \(m = n\).*n = 3 stories and '
                                         f'm = {n_dampers} dampers') as error:
        contract.measurement_encoder(3, n_dampers)
    assert '\n' not in str(error.value)


def _nested(flat: dict) -> dict:
    tree: dict = {}
    for key, value in flat.items():
        *path, leaf = key.split('.')
        node = tree
        for part in path:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def test_mr_five_story_three_damper_building_is_refused_offline_and_by_run_sil(tmp_path):
    overrides = {**FIVE_STORY, 'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'}
    params_file = tmp_path / 'five_mr.yaml'
    params_file.write_text(yaml.safe_dump({'/**': {'ros__parameters': _nested(overrides)}}))
    scenario = load_scenario('elcentro').replace(duration_s=0.1)
    with pytest.raises(ValueError, match='one damper per story'):
        write_simulated_bag(tmp_path / 'bag', load_parameters(params_file), scenario)
    run = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), '--params',
                          str(params_file), '--scenario', 'elcentro', '--no-record'],
                         text=True, capture_output=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        'error: MR dampers on the graph need one damper per story (m = n): '
        '/building/measurement carries the load-cell forces in effort, one per story name; '
        'this building has n = 5 stories and m = 3 dampers']


# -- the controller node in MR mode -------------------------------------------------------------
class Published(list):
    def publish(self, data):
        self.append(data)


@pytest.fixture
def ros():
    from ros_harness import ros_graph
    with ros_graph('building.actuator:=mr', 'controller.kind:=clipped_optimal') as executor:
        yield executor


def test_controller_node_sends_voltages_and_desired_forces_of_the_clipped_optimal_law(ros):
    """Load cells at half the desired force (dampers 1, 2: the force should grow, V_max)
    and against it (damper 3: 0 V); the node's answers equal the core's, field by field."""
    from lqr_controller.nodes.controller import ControllerNode
    node = ControllerNode()
    node.publisher = Published()
    reference = ClippedOptimalController.from_parameters(MR, load_model(MR)[1], V_MAX)
    ys = np.random.default_rng(5).standard_normal((4, 3)) * 1e-2
    encoder = contract.measurement_encoder(3, 3)
    expected = []
    for k in range(3):
        # f_c,k does not depend on f_k (it predicts sample k+1): peek at it on a copy
        desired = copy.deepcopy(reference).lqr.step(ys[k], applied_force=np.zeros(3))
        assert np.all(np.abs(desired) > 0)
        load_cells = desired * [0.5, 0.5, -1.0]
        node.on_measurement(encoder.encode(k * 10**6, velocity=ys[k], effort=load_cells))
        expected.append((reference.step(ys[k], load_cells), reference.desired_force.copy()))
        np.testing.assert_array_equal(expected[-1][0], [V_MAX, V_MAX, 0.0])
    # a measurement without its load cells (an ideal-actuator simulator) is refused, and
    # one with a NaN load cell
    node.on_measurement(contract.measurement_encoder(3).encode(3 * 10**6, velocity=ys[3]))
    node.on_measurement(encoder.encode(3 * 10**6, velocity=ys[3], effort=[np.nan, 0, 0]))
    assert node.rejected == 2 and len(node.publisher) == 3
    for data, (voltage, desired) in zip(node.publisher, expected, strict=True):
        command = cdr.decode_joint_state(data)
        np.testing.assert_array_equal(command.position, voltage)
        np.testing.assert_array_equal(command.effort, desired)
    node.destroy_node()


def test_simulator_node_applies_the_command_s_position_as_volts(tmp_path):
    """Volts from ``position`` drive the dampers (``effort`` is only the record); a
    command without voltages (a controller for ideal actuators) is refused, not applied."""
    from ros_harness import ros_graph

    from building_sim.nodes.simulator import SimulatorNode
    from building_sim.simulation import BuildingSimulator
    scenario = tmp_path / 'short.yaml'
    scenario.write_text('duration_s: 0.01\nground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
                        'sensor_noise: {std_m_s: 1.0e-4, seed: 1, load_cell_std_N: 10.0}\n')
    voltages = [[V_MAX, 0.0, 1.0], [0.0, V_MAX, 2.0]]
    with ros_graph('building.actuator:=mr', 'controller.kind:=clipped_optimal',
                   f'simulator.scenario:={scenario}'):
        node = SimulatorNode()
        node.start()
        encoder = contract.command_encoder(3, voltages=True)
        node.on_command(contract.command_encoder(3).encode(0, effort=[1e4, 1e4, 1e4]))
        assert node.undecodable == 1 and node.sim.index == 0
        for k, voltage in enumerate(voltages):
            node.on_command(encoder.encode(k * 10**6, position=voltage, effort=[9e9] * 3))
        assert node.sim.index == 2
        reference = BuildingSimulator(MR, load_scenario(scenario))
        for voltage in voltages:
            reference.sample()
            reference.advance(np.array(voltage))
        np.testing.assert_array_equal(node.sim.state, reference.state)
        np.testing.assert_array_equal(node.sim.damper_state.u_V, reference.damper_state.u_V)
        assert np.all(reference.damper_state.u_V[[0, 1]] > 0)     # the volts did act
        node.destroy_node()


# -- the bank and supervisor nodes in MR mode: the damper-aware monitor -----------------------
@pytest.fixture(scope='module')
def short_mr():
    """0.3 s of the shipped MR scenario offline, with the extended residuals and decisions."""
    design = closed_loop.design(MR)
    scenario = load_scenario(MR['simulator.scenario']).replace(duration_s=0.3)
    chain = closed_loop.run(MR, design, scenario)
    sim = chain.simulation
    batch = supervise(closed_loop.supervisor_config(MR, design), chain.time_ns,
                      chain.residuals, sim.measurement, sim.measured_force)
    return design, chain, batch


def _deliver(node, topic: str, data: bytes) -> None:
    """Through the node's own subscription callback of ``topic``."""
    (subscription,) = [s for s in node.subscriptions if s.topic_name == topic]
    subscription.callback(data)


def test_bank_node_runs_the_extended_residuals_on_load_cells_and_voltages(ros, short_mr):
    """Residuals = the offline chain's (bank on the measured forces by the batch recursion,
    damper models fed the voltages): n_obs + m rows per message; a measurement without its
    load cells is counted invalid; the eight-node form is refused in one line."""
    from uio_bank.nodes.bank import UioBankNode
    design, chain, _ = short_mr
    sim = chain.simulation
    node = UioBankNode()
    node.publishers_ = [Published()]
    measurement, command = contract.measurement_encoder(3, 3), contract.command_encoder(3, True)
    for k, t in enumerate(chain.time_ns.tolist()):
        _deliver(node, contract.MEASUREMENT, measurement.encode(
            t, velocity=sim.measurement[k], effort=sim.measured_force[k]))
        _deliver(node, contract.COMMAND, command.encode(
            t, position=sim.command[k], effort=sim.desired_force[k]))
    end = int(chain.time_ns[-1]) + 10**6
    _deliver(node, contract.MEASUREMENT,
             contract.measurement_encoder(3).encode(end, velocity=sim.measurement[-1]))
    assert node.pairer.counters.invalid == 1
    published = [cdr.decode_joint_state(d) for d in node.publishers_[0]]
    assert [m.stamp_ns for m in published] == chain.time_ns.tolist()
    assert {m.names for m in published} == {tuple(contract.residuals_message_names(
        design.n_observers, 3, 3))}
    carried = np.array([m.velocity for m in published])
    got = carried[:, :design.n_observers * 3].reshape(chain.residuals.shape)
    # then y_k and the bank's known input, the load cells, as received
    np.testing.assert_array_equal(carried[:, design.n_observers * 3:],
                                  np.hstack([sim.measurement, sim.measured_force]))
    scale = np.abs(chain.residuals).max(axis=(0, 2))
    assert np.all(np.abs(got - chain.residuals).max(axis=(0, 2)) <= 1e-9 * scale + 1e-18)
    node.destroy_node()


def test_the_eight_node_form_is_refused_with_mr_dampers_in_one_line():
    """Its per-observer topics have no place for the damper rows: the observer node and a
    split-input supervisor refuse (run_sil.py --bank eight too, before any node starts)."""
    from ros_harness import ros_graph

    from fdi_supervisor.nodes.supervisor import SupervisorNode
    from uio_bank.nodes.observer import UioObserverNode
    with ros_graph('building.actuator:=mr', 'controller.kind:=clipped_optimal', 'observer:=5',
                   'supervisor.residual_input:=split'):
        for node, words in ((UioObserverNode, 'eight-node form'), (SupervisorNode, 'split')):
            with pytest.raises(ParameterError, match=words) as error:
                node()
            assert '\n' not in str(error.value)
    run = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), '--params',
                          str(MR_FILE), '--bank', 'eight', '--no-record'],
                         text=True, capture_output=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        'error: --bank eight: the eight-node form runs ideal actuators only; with MR dampers '
        'the one-node bank runs the damper-aware monitor (--bank one)']


@pytest.mark.parametrize('excitation_input', ['residuals', 'topics'])
def test_supervisor_node_takes_e_u_from_the_load_cells(short_mr, excitation_input):
    """The config of the extended design, e_u = the load cells: carried by /uio/residuals
    (the default, one subscription) or read from /building/measurement (``topics``: two
    subscriptions, no /control/command). Every sample's J_i, Th_i and statuses equal the
    batch supervisor's on (residuals, y, load cells); a sample without load cells is STALE."""
    from ros_harness import ros_graph

    from fdi_supervisor.nodes.supervisor import SupervisorNode
    _, chain, batch = short_mr
    carried = excitation_input == 'residuals'
    with ros_graph('building.actuator:=mr', 'controller.kind:=clipped_optimal',
                   f'supervisor.excitation_input:={excitation_input}'):
        node = SupervisorNode()
        node.publisher = Published()
        _check_load_cell_supervisor(node, chain, batch, carried)
        node.destroy_node()


def _check_load_cell_supervisor(node, chain, batch, carried: bool) -> None:
    sim = chain.simulation
    topics = {s.topic_name for s in node.subscriptions} & set(contract_topics(0, clock=True))
    assert topics == ({contract.RESIDUALS} if carried
                      else {contract.RESIDUALS, contract.MEASUREMENT})
    n_rows = chain.residuals.shape[1]
    residual_bytes = (contract.residuals_encoder(n_rows, 3, 3) if carried else
                      cdr.JointStateEncoder(contract.residual_names(n_rows, 3),
                                            n_velocity=n_rows * 3))
    measurement = contract.measurement_encoder(3, 3)

    def deliver(t: int, k: int, load_cells) -> None:
        if carried:      # no load cells: NaN in their place (the encoder keeps sizes)
            _deliver(node, contract.RESIDUALS, residual_bytes.encode(t, velocity=[
                *chain.residuals[k].ravel(), *sim.measurement[k],
                *(load_cells if len(load_cells) else [np.nan] * 3)]))
            return
        _deliver(node, contract.RESIDUALS, residual_bytes.encode(
            t, velocity=chain.residuals[k].ravel()))
        _deliver(node, contract.MEASUREMENT, (measurement if len(load_cells) else
                                              contract.measurement_encoder(3)).encode(
            t, velocity=sim.measurement[k], effort=load_cells))

    evaluated = 0
    for k, t in enumerate(chain.time_ns.tolist()):
        deliver(t, k, sim.measured_force[k])
        assert node.samples == k + 1
        decided = node.last_diagnosis
        np.testing.assert_array_equal(decided.evaluation, batch.evaluation[k])
        np.testing.assert_array_equal(decided.threshold, batch.threshold[k])
        assert decided.statuses == batch.statuses_at(k), k
        evaluated += bool(np.isfinite(decided.evaluation).all())
    assert evaluated > 100
    end = int(chain.time_ns[-1]) + 10**6
    deliver(end, -1, [])        # no load cells
    assert node.samples == len(chain.time_ns) + 1
    assert node.last_diagnosis.statuses[-1].level == contract.STALE


# -- the lockstep graph against the offline chain ----------------------------------------------
@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp('mr_graph')
    scenario = folder / 'mr.yaml'
    scenario.write_text(SCENARIO)
    graph = folder / 'graph'
    from ros_harness import record_graph
    run = record_graph(graph, '--params', str(MR_FILE), '--scenario', str(scenario))
    offline = write_simulated_bag(folder / 'offline', MR, load_scenario(scenario))
    bank = closed_loop.design(MR)
    chain = closed_loop.run(MR, bank, load_scenario(scenario))
    return run.stdout, read_bag(graph), read_bag(offline), chain, graph


def test_the_same_topics_and_nothing_lost(runs):
    _, graph, offline, *_ = runs
    assert graph.types == offline.types
    for topic in EXACT + [contract.RESIDUALS]:
        assert len(graph.raw(topic)) == len(offline.raw(topic)) == N_SAMPLES, topic


@pytest.mark.parametrize('topic', EXACT)
def test_per_sample_streams_are_byte_identical(runs, topic):
    _, graph, offline, *_ = runs
    assert list(graph.raw(topic).log_time_ns) == list(offline.raw(topic).log_time_ns)
    assert graph.raw(topic).data == offline.raw(topic).data


def test_the_bag_holds_the_offline_chain_s_mr_streams(runs):
    """The graph's fields against the offline SimulationRecord, sample by sample."""
    _, graph, _, chain, _ = runs
    sim = chain.simulation
    measurement = read_joint_states(graph.raw(contract.MEASUREMENT))
    command = read_joint_states(graph.raw(contract.COMMAND))
    state = read_joint_states(graph.raw(contract.STATE))
    np.testing.assert_array_equal(measurement.velocity, sim.measurement)
    np.testing.assert_array_equal(measurement.effort, sim.measured_force)
    np.testing.assert_array_equal(command.position, sim.command)          # volts
    np.testing.assert_array_equal(command.effort, sim.desired_force)      # newtons
    np.testing.assert_array_equal(state.effort[1:], sim.applied_force[:-1])
    # the voltages are the law on the bag's own desired and measured forces
    np.testing.assert_array_equal(command.position, clipped_optimal_voltage(
        command.effort, measurement.effort, V_MAX))
    assert 0.05 < np.mean(command.position[:, 0] > 0) < 0.95


def test_load_cells_read_the_applied_force_plus_their_fault(runs):
    """The load cell at t_k reads the force applied over [t_k, t_k+1) (the state's effort
    at k+1) + 10 N noise, and + 500 N on load cell 3 from 1.8 s."""
    _, graph, *_ = runs
    measured = read_joint_states(graph.raw(contract.MEASUREMENT)).effort[:-1]
    applied = read_joint_states(graph.raw(contract.STATE)).effort[1:]
    error = measured - applied
    onset = 1800
    assert np.abs(applied).max() > 5e3                     # the dampers work
    assert np.all(np.abs(error[:, :2]) < 60) and np.all(np.abs(error[:onset, 2]) < 60)
    assert np.std(error[:onset]) == pytest.approx(10.0, rel=0.1)
    assert np.mean(error[onset:, 2]) == pytest.approx(BIAS_N, abs=2.0)


def _replayed_forces(state: np.ndarray, voltage: np.ndarray) -> np.ndarray:
    """The applied forces (N) rebuilt from the bag's truth (drifts, velocities) and the
    voltages the dampers got: the documented plant timing (docs/mr_damper.md), G = I."""
    settings = DamperSettings.from_parameters(MR)
    p = dataclasses.replace(settings.parameters, x0=0.0)     # preload balanced at install
    damper, n, forces = mr_damper.rest_state(3), 3, []
    for k in range(len(state) - 1):
        s0, s1 = state[k], state[k + 1]
        forces.append(-mr_damper.damper_force(p, damper, s0[:n], s0[n:]))
        damper = mr_damper.advance(p, damper, s0[:n], s1[:n], s0[n:], s1[n:], voltage[k],
                                   1e-3, settings.substeps)
    return np.array(forces)


def test_the_failed_driver_leaves_damper_2_at_0_v_whatever_the_command(runs):
    """The simulator node applies the command's position as volts, and damper 2's driver
    outputs 0 V from 1.2 s: the bag's applied forces are the damper model fed the bag's
    motion with those voltages, not with the commanded ones."""
    _, graph, *_ = runs
    command = read_joint_states(graph.raw(contract.COMMAND)).position
    state = read_joint_states(graph.raw(contract.STATE))
    truth = np.hstack([state.position, state.velocity])
    applied = state.effort[1:]                      # over [t_k, t_k+1), k = 0..N-2
    driven = command.copy()
    driven[1200:, 1] = 0.0
    np.testing.assert_allclose(_replayed_forces(truth, driven), applied, rtol=1e-9, atol=1e-6)
    assert command[1200:, 1].max() == V_MAX          # the controller still asked for field
    as_commanded = _replayed_forces(truth, command)
    assert np.abs(as_commanded[1300:, 1] - applied[1300:, 1]).max() > 1e3


def test_residuals_and_diagnoses_equal_the_offline_chain(runs):
    """The bank and supervisor nodes run the damper-aware monitor of the offline chain (the
    bank on the load cells, a damper-model residual per damper fed the voltages, e_u = the
    load cells): their residuals equal the offline chain's to rounding, the damper rows
    last (observer_<n_obs+i>) with their value in column story_1."""
    _, graph, offline, chain, _ = runs
    node = read_joint_states(graph.raw(contract.RESIDUALS))
    n_rows, p = chain.residuals.shape[1:]
    n_bank = contract.n_observers(3, 3)
    assert n_rows == n_bank + 3
    assert list(node.names) == contract.residuals_message_names(n_rows, p, 3)
    rows, inputs = contract.residual_rows(node.names, node.velocity)
    assert rows.shape == chain.residuals.shape
    # y_k and the bank's known input, the load cells, bit for bit the offline chain's
    assert np.array_equal(inputs, np.hstack([chain.simulation.measurement,
                                             chain.simulation.measured_force]))
    assert np.all(rows[:, n_bank:, 1:] == 0) and np.abs(rows[:, n_bank:, 0]).max() > 100
    scale = np.abs(chain.residuals).max(axis=(0, 2))
    difference = np.abs(rows - chain.residuals)
    assert np.all(difference.max(axis=(0, 2)) <= 1e-9 * scale + 1e-18)
    # not the wall-clock watchdog's STALE (a graph stalled under load, the run's end) nor
    # the republish after it (checked there to be the offline decision in force)
    from ros_harness import sample_decisions
    node_decisions, expected = sample_decisions(graph, offline)

    def rows(decisions):
        return [(stamp, [row[:3] for row in statuses]) for stamp, statuses in decisions]
    assert len(expected) > 20 and rows(node_decisions) == rows(expected)
    truth = [cdr.decode_diagnostic_array(d) for d in graph.raw(contract.FAULT_TRUTH).data]
    assert truth == [cdr.decode_diagnostic_array(d)
                     for d in offline.raw(contract.FAULT_TRUTH).data]
    levels = {stamp: {s.name: s.level for s in statuses} for stamp, statuses in truth}
    assert levels[1_800_000_000]['load_cell_3'] == contract.ERROR
    assert levels[1_200_000_000]['actuator_2'] == contract.ERROR


def test_the_run_summary_shows_the_diagnosis_and_the_bag_reads_back(runs):
    """The damper-aware diagnosis, as the offline chain decides it: damper 2's driver
    failure isolated (its first ERROR sample); the isolated damper fault stays ERROR until
    reset, so the later load-cell bias is not named (the offline chain names it neither)."""
    stdout, _, offline, chain, path = runs
    diagnosis = closed_loop.diagnose(MR, closed_loop.design(MR), chain)
    isolated_s = diagnosis.first_time_s('actuator_2', contract.ERROR)
    assert isolated_s is not None and 1.2 < isolated_s < 1.2 + 1.0     # within the 1 s target
    assert diagnosis.first_time_s('load_cell_3', contract.ERROR) is None
    rows = {line.split()[0]: line.split() for line in stdout.splitlines()
            if line.startswith(('actuator_2 ', 'load_cell_3 '))}
    assert rows['actuator_2'][1:4] == ['1.200', f'{isolated_s:.3f}', f'{isolated_s - 1.2:.3f}s']
    assert rows['actuator_2'][-1] == 'isolated'
    assert rows['load_cell_3'][1:3] == ['1.800', '-'] and rows['load_cell_3'][-1] == 'MISSED'
    _, statuses = cdr.decode_diagnostic_array(offline.raw(contract.DIAGNOSIS).data[-1])
    assert statuses[-1].message.startswith('fault isolated: actuator_2 (onset ')
    assert (f'last decision (t = 2.499 s): ERROR - {statuses[-1].message}'
            in stdout.splitlines())
    record = load_record(path)
    np.testing.assert_array_equal(record.measured_force, chain.simulation.measured_force)
    np.testing.assert_array_equal(record.voltage, chain.simulation.command)
    np.testing.assert_array_equal(record.command, chain.simulation.desired_force)


def test_analyze_recomputes_the_graph_bag_with_the_damper_aware_monitor(runs, tmp_path):
    """fdi_evaluation analyze on the MR bag: the extended residuals and the decisions from
    the bag's own streams (load cells, voltages) equal what the graph recorded; an ideal
    building's bag analysed with the MR parameters is a one-line error."""
    _, graph, _, chain, path = runs
    analysis, _ = analyze_bag(path, MR)
    assert analysis.residuals.shape == chain.residuals.shape
    states = read_joint_states(graph.raw(contract.RESIDUALS))
    recorded, _ = contract.residual_rows(states.names, states.velocity)
    assert recorded.shape == chain.residuals.shape
    scale = np.abs(recorded).max(axis=(0, 2))
    assert np.all(analysis.residual_difference <= 1e-9 * scale + 1e-18)
    assert analysis.levels_compared > 100 and analysis.level_mismatches == 0
    assert analysis.diagnosed == analysis.diagnosed_in_bag
    assert set(analysis.diagnosed) == {'actuator_2'}
    ideal = write_simulated_bag(tmp_path / 'ideal', load_parameters(),
                                load_scenario('elcentro').replace(duration_s=0.05))
    with pytest.raises(ValueError, match='no load-cell forces') as error:
        analyze_bag(ideal, MR)
    assert '\n' not in str(error.value)
