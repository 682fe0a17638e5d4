#!/usr/bin/env python3
"""Semi-active control with MR dampers: the comparison table, the damper's CPU cost per
sample, and the model paper's hysteresis loops.

    python benchmarks/bench_semi_active.py [--seconds 20] [--force-scale S]
        [--state-weight Q] [--load-cell-std 10] [--figure docs/figures/mr_damper_loops.png]

Table (issue 11): El Centro at 1 m/s^2 and the paper's 2 Hz sinusoid; uncontrolled,
passive-off (0 V), passive-on (V_max), clipped-optimal and the ideal active LQR (the
clipped-optimal's LQR driving ideal actuators); peak and RMS drift, inter-story velocity
and absolute floor acceleration per story, peak damper force. Target: clipped-optimal at
least 30 % below uncontrolled in peak drift on every story, and at least as good as
passive-on on peak drift with less force. Cost: the damper step (model only, and the whole
plant step with and without MR dampers) in CPU us per sample, measured side by side.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from building_sim.scenario import SensorNoise, load_scenario
from building_sim.simulation import BuildingSimulator, SimulationRecord
from fdi_evaluation.closed_loop import simulate
from sil_common import mr_damper
from sil_common.model import BuildingModel, load_model
from sil_common.parameters import load_parameters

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
    table(params, args.seconds, args.load_cell_std)
    cpu_cost(params)
    loops(args.figure)


if __name__ == '__main__':
    main()
