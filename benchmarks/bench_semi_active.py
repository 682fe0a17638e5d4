#!/usr/bin/env python3
"""Semi-active control with MR dampers: the comparison table, the damper's CPU cost per
sample, and the model paper's hysteresis loops.

    python benchmarks/bench_semi_active.py [--seconds 20] [--force-scale S]
        [--state-weight Q] [--load-cell-std 10] [--figure docs/figures/mr_damper_loops.png]
        [--cost-only] [--graph SECONDS]

Table (issue 11): El Centro at 1 m/s^2 and the paper's 2 Hz sinusoid; uncontrolled,
passive-off (0 V), passive-on (V_max), clipped-optimal and the ideal active LQR (the
clipped-optimal's LQR driving ideal actuators); peak and RMS drift, inter-story velocity
and absolute floor acceleration per story, peak damper force. Target: clipped-optimal at
least 30 % below uncontrolled in peak drift on every story, and at least as good as
passive-on on peak drift with less force. Cost: the damper step (model only, and the whole
plant step with and without MR dampers) in CPU us per sample, measured side by side; the
per-sample work of the simulator and controller nodes without DDS (plant step + CDR bytes;
decoding + law + CDR bytes), ideal against MR; with ``--graph`` the lockstep graph
(scripts/run_sil.py, five nodes + recorder) of the same El Centro run with each building,
CPU per node per sample. ``--cost-only`` skips the table and the loops (~20 s).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from building_sim.scenario import SensorNoise, load_scenario
from building_sim.simulation import BuildingSimulator, SimulationRecord
from fdi_evaluation.closed_loop import simulate
from lqr_controller.command_law import CommandLaw
from sil_common import cdr, contract, mr_damper
from sil_common.model import BuildingModel, load_model
from sil_common.parameters import default_parameter_file, load_parameters

ROOT = Path(__file__).resolve().parent.parent
MR_FILE = default_parameter_file().parent / 'sil_params_mr.yaml'
BUILDINGS = {'ideal': {'building.actuator': 'ideal', 'controller.kind': 'lqr'},
             'mr': {'building.actuator': 'mr', 'controller.kind': 'clipped_optimal'}}

STRATEGIES = ('uncontrolled', 'passive_off', 'passive_on', 'clipped_optimal', 'active_lqr')
SCENARIOS = ('elcentro', 'paper_sinusoid')
BUDGET_US = 1000.0          # the 1 kHz graph's whole budget per sample


def absolute_acceleration(model: BuildingModel, record: SimulationRecord) -> np.ndarray:
    """Floor accelerations (m/s^2) in an inertial frame: -M^-1 (K q + C q' + L_u u)."""
    n = model.n_stories
    to_floors = np.linalg.inv(model.drift_transform[:n, :n])
    q, qdot = record.state[:, :n] @ to_floors.T, record.state[:, n:] @ to_floors.T
    forces = (q @ model.stiffness.T + qdot @ model.damping.T
              + record.applied_force @ model.damper_location.T)
    return -forces @ np.linalg.inv(model.mass).T


def run(params, scenario, strategy):
    if strategy == 'uncontrolled':
        return simulate(params, scenario, lambda y: np.zeros(params_m(params)))
    if strategy == 'active_lqr':      # the clipped-optimal's LQR, forces applied exactly
        return simulate({**params, 'building.actuator': 'ideal', 'controller.kind': 'lqr',
                         'controller.state_weight':
                             params['controller.clipped_optimal.state_weight'],
                         'controller.input_weight':
                             params['controller.clipped_optimal.input_weight']}, scenario)
    return simulate({**params, 'building.actuator': 'mr', 'controller.kind': strategy}, scenario)


def params_m(params) -> int:
    return load_model(params)[0].n_dampers


def story(values, fmt='.2f') -> str:
    return ' / '.join(f'{v:{fmt}}' for v in values)


def table(params, seconds: float, load_cell_std_N: float) -> dict:
    model, _ = load_model(params)
    results = {}
    print('| scenario | strategy | peak drift mm | vs uncontr. | RMS drift mm | peak vel. m/s '
          '| RMS vel. m/s | peak abs. acc. m/s^2 | RMS abs. acc. m/s^2 | peak force kN |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for name in SCENARIOS:
        scenario = load_scenario(name)
        scenario = scenario.replace(duration_s=min(seconds, scenario.duration_s),
                                    sensor_noise=SensorNoise(scenario.sensor_noise.std_m_s,
                                                             scenario.sensor_noise.seed,
                                                             load_cell_std_N))
        for strategy in STRATEGIES:
            record = run(params, scenario, strategy)
            n = model.n_stories
            drift, velocity = record.state[:, :n], record.state[:, n:]
            acceleration = absolute_acceleration(model, record)
            peak = np.abs(drift).max(axis=0)
            results[name, strategy] = {'peak_drift': peak,
                                       'force': np.abs(record.applied_force).max()}
            base = results[name, 'uncontrolled']['peak_drift']
            reduction = 100 * (1 - peak / base)
            rms = lambda a: np.sqrt(np.mean(a**2, axis=0))  # noqa: E731
            print(f'| {name} | {strategy} | {story(1e3 * peak)} | {story(reduction, ".0f")} % '
                  f'| {story(1e3 * rms(drift))} | {story(np.abs(velocity).max(0), ".3f")} '
                  f'| {story(rms(velocity), ".3f")} | {story(np.abs(acceleration).max(0))} '
                  f'| {story(rms(acceleration))} '
                  f'| {results[name, strategy]["force"] / 1e3:.2f} |')
    print()
    for name in SCENARIOS:
        co, on = results[name, 'clipped_optimal'], results[name, 'passive_on']
        base = results[name, 'uncontrolled']['peak_drift']
        reduction = 100 * (1 - co['peak_drift'] / base)
        versus_on = 100 * (co['peak_drift'] / on['peak_drift'] - 1)
        print(f'{name}: clipped-optimal peak drift {story(reduction, ".1f")} % below '
              f'uncontrolled (target >= 30 % on every story: '
              f'{"met" if np.all(reduction >= 30) else "MISSED"}); '
              f'{story(versus_on, "+.1f")} % against passive-on (target <= 0: '
              f'{"met" if np.all(versus_on <= 0) else "MISSED"}); peak force '
              f'{co["force"] / 1e3:.2f} kN against passive-on {on["force"] / 1e3:.2f} kN '
              f'({"less" if co["force"] < on["force"] else "NOT less"})')
    return results


def cpu_cost(params) -> None:
    """CPU us per sample (process time, best of 5 repeats): the damper model alone, and the
    plant step (sample + advance) with ideal and with MR actuators, same El Centro motion."""
    settings = mr_damper.DamperSettings.from_parameters(params)
    p = settings.parameters
    scenario = load_scenario('elcentro').replace(duration_s=3.0)
    motion = simulate(params, scenario, lambda y: np.zeros(params_m(params))).state
    n = motion.shape[1] // 2
    x, xdot = motion[:, :n], motion[:, n:]
    voltage = np.full(n, p.voltage_max_V)

    def damper_only(substeps):
        state = mr_damper.rest_state(n)
        for k in range(x.shape[0] - 1):
            mr_damper.damper_force(p, state, x[k], xdot[k])
            state = mr_damper.advance(p, state, x[k], x[k + 1], xdot[k], xdot[k + 1], voltage,
                                      1e-3, substeps)

    def plant(actuator):
        simulator = BuildingSimulator({**params, 'building.actuator': actuator}, scenario)
        command = voltage if actuator == 'mr' else np.zeros(n)
        while not simulator.done:
            simulator.sample()
            simulator.advance(command)

    def best(function, *args):
        times = []
        for _ in range(5):
            start = time.process_time()
            function(*args)
            times.append(time.process_time() - start)
        return min(times) / (x.shape[0] - 1) * 1e6

    print(f'\nCPU per sample ({n} dampers, best of 5 x {x.shape[0]} samples, process time):')
    for substeps in sorted({1, settings.substeps, 2 * settings.substeps}):
        mark = '  <- damper.substeps' if substeps == settings.substeps else ''
        print(f'  damper model (force + advance), {substeps} sub-steps: '
              f'{best(damper_only, substeps):6.1f} us{mark}')
    ideal, mr = best(plant, 'ideal'), best(plant, 'mr')
    print(f'  plant step, ideal actuators: {ideal:6.1f} us;  with MR dampers: {mr:6.1f} us '
          f'({mr / ideal:.1f}x, +{mr - ideal:.0f} us = {100 * (mr - ideal) / BUDGET_US:.0f} % '
          f'of the 1 ms budget per sample)')


def best_us(function, samples: int, repeats: int = 5) -> float:
    """Least process time of ``repeats`` calls, per sample (us)."""
    times = []
    for _ in range(repeats):
        start = time.process_time()
        function()
        times.append(time.process_time() - start)
    return min(times) / samples * 1e6


def simulator_node_work(params, scenario, commands: list[bytes], mr: bool) -> None:
    """The simulator node's per-sample work without DDS: plant step, measurement (with the
    load cells) and state bytes, the command decoded (volts or newtons)."""
    simulator = BuildingSimulator(params, scenario)
    n, m = simulator.model.n_stories, simulator.model.n_dampers
    measurement_bytes = contract.measurement_encoder(n, m if mr else 0)
    state_bytes = contract.state_encoder(n, m)
    field = contract.COMMAND_VOLTAGE_FIELD if mr else contract.COMMAND_FORCE_FIELD
    applied = np.zeros(m)
    for data in commands:
        sample = simulator.sample()
        state = sample.state.tolist()
        measurement_bytes.encode(sample.time_ns, velocity=sample.measurement.tolist(),
                                 effort=sample.measured_force.tolist())
        state_bytes.encode(sample.time_ns, position=state[:n], velocity=state[n:],
                           effort=applied.tolist())
        _, command, _ = cdr.joint_state_values(data, field)
        applied = simulator.advance(command).copy()


def controller_node_work(params, measurements: list[bytes], mr: bool) -> None:
    """The controller node's per-sample work without DDS: decoding, law, command bytes."""
    model = load_model(params)[1]
    law = CommandLaw.from_parameters(params, model)
    command_bytes = contract.command_encoder(model.n_inputs, voltages=mr)
    fields = ('velocity', 'effort') if mr else ('velocity',)
    for data in measurements:
        stamp, arrays, _ = cdr.joint_state_arrays(data, fields)
        y, *rest = arrays
        command = law.step(y, rest[0] if rest else y[:0])
        command_bytes.encode(stamp, position=() if command.voltage_V is None
                             else command.voltage_V.tolist(), effort=command.force_N.tolist())


def node_cost(params) -> None:
    """The simulator's and the controller's per-sample work with each building (the
    inputs are the messages of the offline closed loop of the same run)."""
    scenario = load_scenario('elcentro').replace(duration_s=3.0)
    figures = {}
    for building, overrides in BUILDINGS.items():
        p = {**params, **overrides}
        mr = building == 'mr'
        record = simulate(p, scenario)
        n, m = record.measurement.shape[1], record.command.shape[1]
        command_bytes = contract.command_encoder(m, voltages=mr)
        measurement_bytes = contract.measurement_encoder(n, m if mr else 0)
        commands = [command_bytes.encode(k, position=record.command[k] if mr else (),
                                         effort=record.command_force[k])
                    for k in range(record.time_s.size)]
        measurements = [measurement_bytes.encode(k, velocity=record.measurement[k],
                                                 effort=record.measured_force[k])
                        for k in range(record.time_s.size)]
        samples = record.time_s.size
        figures[building] = (
            best_us(lambda p=p, c=commands, mr=mr: simulator_node_work(p, scenario, c, mr),
                    samples),
            best_us(lambda p=p, y=measurements, mr=mr: controller_node_work(p, y, mr), samples))
    (sim_ideal, ctl_ideal), (sim_mr, ctl_mr) = figures['ideal'], figures['mr']
    print(f'\nPer-sample work of the nodes without DDS (best of 5 x {samples} samples):')
    print(f'  simulator node (plant step + bytes): ideal {sim_ideal:6.1f} us, MR {sim_mr:6.1f} us '
          f'(+{sim_mr - sim_ideal:.0f} us, {100 * (sim_mr - sim_ideal) / BUDGET_US:.0f} % of 1 ms)')
    print(f'  controller node (decode + law + bytes): LQR {ctl_ideal:6.1f} us, clipped-optimal '
          f'{ctl_mr:6.1f} us (+{ctl_mr - ctl_ideal:.0f} us)')


def graph_cost(seconds: float) -> None:
    """The lockstep graph (five nodes + recorder) on the same El Centro run with each
    building: CPU per node per sample (us) and the real-time factor, side by side."""
    scenario = load_scenario('elcentro').replace(duration_s=seconds)
    rows = {}
    with tempfile.TemporaryDirectory() as folder:
        scenario_file = Path(folder) / 'elcentro.yaml'
        scenario_file.write_text(
            f'description: El Centro, {seconds:g} s (bench_semi_active --graph)\n'
            f'duration_s: {seconds}\n'
            'ground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
            'sensor_noise: {std_m_s: 1.0e-4, seed: 7, load_cell_std_N: 10.0}\n')
        for building in BUILDINGS:
            stats = Path(folder) / f'{building}.json'
            command = [sys.executable, str(ROOT / 'scripts' / 'run_sil.py'), '--scenario',
                       str(scenario_file), '--bag', str(Path(folder) / building),
                       '--stats', str(stats)]
            if building == 'mr':
                command += ['--params', str(MR_FILE)]
            run = subprocess.run(command, text=True, capture_output=True, timeout=600,
                                 env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
            if run.returncode != 0:
                print(f'  {building}: run_sil failed ({run.returncode}): '
                      f'{run.stderr.strip().splitlines()[-1:]}')
                return
            rows[building] = json.loads(stats.read_text())
    samples = round(scenario.duration_s * 1000)
    print(f'\nLockstep graph, El Centro {seconds:g} s ({samples} samples), CPU per node per '
          'sample (us):')
    nodes = list(rows['ideal']['cpu_s'])
    print(f'  {"node":<12} {"ideal":>8} {"MR":>8} {"MR - ideal":>11}')
    for node in nodes:
        ideal, mr = (1e6 * rows[b]['cpu_s'].get(node, float('nan')) / samples for b in rows)
        print(f'  {node:<12} {ideal:8.0f} {mr:8.0f} {mr - ideal:+11.0f}')
    total = {b: 1e6 * sum(rows[b]['cpu_s'].values()) / samples for b in rows}
    print(f'  {"all":<12} {total["ideal"]:8.0f} {total["mr"]:8.0f} '
          f'{total["mr"] - total["ideal"]:+11.0f}')
    print(f'  real-time factor (lockstep, as fast as the graph goes): ideal '
          f'{rows["ideal"].get("real_time_factor", float("nan")):.2f}, MR '
          f'{rows["mr"].get("real_time_factor", float("nan")):.2f}')


def loops(figure: Path | None) -> None:
    """The model paper's test: 2.5 Hz, 1.5 cm sine at 0, 0.75, 1.5, 2.25 V (prototype
    parameters as published, 4th cycle from rest), force against displacement and velocity."""
    p = mr_damper.published_parameters()
    omega, amplitude, ts = 2 * np.pi * 2.5, 0.015, 1e-4
    t = np.arange(0, 1.6 + ts / 2, ts)
    x, xdot = amplitude * np.sin(omega * t), amplitude * omega * np.cos(omega * t)
    last = t >= 1.2
    curves = {}
    print('\nModel paper loops (2.5 Hz, 1.5 cm; published device): peak force')
    for voltage in (0.0, 0.75, 1.5, 2.25):
        state = mr_damper.MrDamperState(np.zeros(1), np.zeros(1), np.array([voltage]))
        force = [mr_damper.damper_force(p, state, x[:1], xdot[:1])[0]]
        for k in range(t.size - 1):
            state = mr_damper.advance(p, state, x[k:k + 1], x[k + 1:k + 2], xdot[k:k + 1],
                                      xdot[k + 1:k + 2], np.array([voltage]), ts, 1)
            force.append(mr_damper.damper_force(p, state, x[k + 1:k + 2], xdot[k + 1:k + 2])[0])
        force = np.array(force)
        curves[voltage] = force[last]
        print(f'  {voltage:4.2f} V: max {force[last].max():7.0f} N, min {force[last].min():7.0f} N')
    if figure is None:
        return
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax_x, ax_v) = plt.subplots(1, 2, figsize=(10, 4))
    for voltage, force in curves.items():
        ax_x.plot(100 * x[last], force, label=f'{voltage:g} V')
        ax_v.plot(100 * xdot[last], force, label=f'{voltage:g} V')
    ax_x.set(xlabel='displacement (cm)', ylabel='force (N)', title='force-displacement')
    ax_v.set(xlabel='velocity (cm/s)', ylabel='force (N)', title='force-velocity')
    for ax in (ax_x, ax_v):
        ax.grid(True, alpha=0.3)
        ax.axhline(0, color='k', lw=0.5)
    ax_v.legend(loc='upper left')
    fig.suptitle('Modified Bouc-Wen model, Spencer et al. 1997 parameters: '
                 '2.5 Hz, 1.5 cm sine, constant voltage')
    fig.tight_layout()
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=120)
    print(f'  wrote {figure}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0,
                        help='length of each run (default: the scenarios\' 20 s)')
    parser.add_argument('--force-scale', type=float, help='override damper.force_scale')
    parser.add_argument('--state-weight', type=float,
                        help='override controller.clipped_optimal.state_weight')
    parser.add_argument('--load-cell-std', type=float, default=10.0,
                        help='load-cell noise std (N) of the runs (default 10)')
    parser.add_argument('--figure', type=Path, help='write the loops figure here')
    parser.add_argument('--cost-only', action='store_true',
                        help='only the CPU figures (no table, no loops)')
    parser.add_argument('--graph', type=float, metavar='SECONDS', default=None,
                        help='also run the lockstep graph this long with each building')
    args = parser.parse_args()
    if not args.seconds > 0 or args.load_cell_std < 0:
        parser.error('--seconds must be positive and --load-cell-std not negative')
    params = load_parameters()
    if args.force_scale is not None:
        params['damper.force_scale'] = args.force_scale
    if args.state_weight is not None:
        params['controller.clipped_optimal.state_weight'] = args.state_weight
    try:
        settings = mr_damper.DamperSettings.from_parameters(params)
        if not params['controller.clipped_optimal.state_weight'] > 0:
            raise ValueError('--state-weight must be positive')
    except ValueError as error:
        parser.error(str(error))
    print(f'damper: {settings.model} x {settings.force_scale:g}, {settings.substeps} sub-steps;'
          f' clipped-optimal Q = {params["controller.clipped_optimal.state_weight"]:g} I, '
          f'R = {params["controller.clipped_optimal.input_weight"]:g} I; load cells '
          f'{args.load_cell_std:g} N\n')
    if args.graph is not None and not args.graph > 0:
        parser.error('--graph must be positive')
    if not args.cost_only:
        table(params, args.seconds, args.load_cell_std)
    cpu_cost(params)
    node_cost(params)
    if args.graph:
        graph_cost(args.graph)
    if not args.cost_only:
        loops(args.figure)


if __name__ == '__main__':
    main()
