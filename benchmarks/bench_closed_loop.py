#!/usr/bin/env python3
"""Closed loop: the graph in lockstep and realtime, and the offline chain old vs new.

    python benchmarks/bench_closed_loop.py [--seconds 10] [--offline-only | --graph-only]

Graph part: the same El Centro scenario (shortened to --seconds) four ways, side by side:
lockstep as two processes, lockstep in one process (one EventsExecutor), realtime as two
processes, and the offline loop without ROS. Target (issue 2): lockstep at least 2x real
time in separate processes on 2 cores.

Offline part (issue 13): one run of the whole offline chain (plant, dampers, Kalman +
LQR, UIO bank, supervisor) on the shipped 40 s El Centro scenario, the Python path
(closed_loop.run + diagnose, the nodes' cores) beside the compiled one
(fdi_evaluation.fast_chain), in runs per second and as a multiple of real time, CPU time
of one process with one BLAS thread (what one campaign worker does per core); then the
numba compile time (fresh cache) and cache load time, each in a fresh process, apart
from the run time; every shipped scenario on the new path; and the alternative of
stepping many runs at once as (runs x states) numpy arrays. Target: >= 1000x real time
per core (<= 40 ms for the 40 s run).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# one BLAS thread (set before numpy loads): the figures are per core, as a campaign worker
# runs (Dask workers set the same); two BLAS threads on tiny matrices only contend here
from sil_common.blas import use_one_blas_thread  # noqa: E402

use_one_blas_thread()

ROOT = Path(__file__).resolve().parent.parent
INSTALL = ROOT / 'ros2_ws' / 'install'
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

DONE = re.compile(r'done: (\d+) samples, ([\d.]+) s simulated in ([\d.]+) s wall .*'
                  r'late commands (\d+), overruns (\d+)')


def scenario_file(seconds: float) -> Path:
    path = Path(tempfile.mkdtemp()) / 'bench.yaml'
    path.write_text(f'duration_s: {seconds}\nground_motion: {{kind: elcentro, peak_m_s2: 1.0}}\n'
                    'sensor_noise: {std_m_s: 1.0e-4, seed: 1}\n')
    return path


def two_processes(scenario: Path, mode: str) -> dict:
    from sil_common.parameters import default_parameter_file
    ros_args = ['--ros-args', '--params-file', str(default_parameter_file())]
    controller = subprocess.Popen([str(INSTALL / 'lqr_controller/lib/lqr_controller/controller')]
                                  + ros_args, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
    try:
        result = subprocess.run(
            [str(INSTALL / 'building_sim/lib/building_sim/simulator')] + ros_args
            + ['-p', f'simulator.scenario:={scenario}', '-p', f'simulator.mode:={mode}',
               '-p', "simulator.required_subscribers:=['/building/measurement=1',"
                     "'/control/command=1']"],
            capture_output=True, text=True, timeout=600)
    finally:
        controller.terminate()
        controller.wait(10)
    match = DONE.search(result.stderr + result.stdout)
    if not match:
        sys.exit(f'simulator failed:\n{result.stderr[-2000:]}')
    samples, simulated, wall, late, overruns = match.groups()
    return {'steps_per_s': int(samples) / float(wall), 'rtf': float(simulated) / float(wall),
            'late': int(late), 'overruns': int(overruns)}


def one_process(scenario: Path) -> dict:
    import rclpy

    from building_sim.nodes.simulator import SimulatorNode
    from lqr_controller.nodes.controller import ControllerNode
    from sil_common.parameters import default_parameter_file
    from sil_common.ros import make_executor
    rclpy.init(args=['--ros-args', '--params-file', str(default_parameter_file()),
                     '-p', f'simulator.scenario:={scenario}',
                     '-p', "simulator.required_subscribers:=['/building/measurement=1']"])
    executor = make_executor()
    simulator, controller = SimulatorNode(), ControllerNode()
    executor.add_node(simulator)
    executor.add_node(controller)
    while not simulator.started:
        executor.spin_once(timeout_sec=0.01)
    start = time.perf_counter()
    while not simulator.finished:
        executor.spin_once(timeout_sec=0.1)
    wall = time.perf_counter() - start
    samples = simulator.sim.n_samples
    simulated = samples * simulator.sim.sample_time_s
    for node in (simulator, controller):
        node.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown()
    return {'steps_per_s': samples / wall, 'rtf': simulated / wall, 'late': 0, 'overruns': 0}


def offline(scenario: Path) -> dict:
    from building_sim.scenario import load_scenario
    from fdi_evaluation.closed_loop import simulate
    from sil_common.parameters import load_parameters
    loaded = load_scenario(scenario)
    start = time.perf_counter()
    record = simulate(load_parameters(), loaded)
    wall = time.perf_counter() - start
    return {'steps_per_s': record.time_s.size / wall, 'rtf': loaded.duration_s / wall,
            'late': 0, 'overruns': 0}


# ---- offline chain, old vs new -------------------------------------------------------------

def cpu_best(function, repeats: int) -> tuple[float, float, object]:
    """(best CPU seconds, best wall seconds, last result) of ``repeats`` calls."""
    cpu, wall, result = [], [], None
    for _ in range(repeats):
        start_cpu, start_wall = time.process_time(), time.perf_counter()
        result = function()
        cpu.append(time.process_time() - start_cpu)
        wall.append(time.perf_counter() - start_wall)
    return min(cpu), min(wall), result


FIRST_CALL = """
import time
start = time.perf_counter()
from building_sim.scenario import load_scenario
from fdi_evaluation import closed_loop, fast_chain
from sil_common.parameters import load_parameters
params = load_parameters()
bank = closed_loop.design(params)
chain = fast_chain.FastChain(params, bank)
scenario = load_scenario('elcentro')
ready = time.perf_counter()
chain.run(scenario)
first = time.perf_counter()
chain.run(scenario)
print(first - ready, time.perf_counter() - first)
"""


def first_call_seconds(cache_dir: str | None) -> tuple[float, float]:
    """(first run, second run) wall seconds of a fresh process; ``cache_dir``: an empty
    numba cache (compile) or None (the installed cache: load)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env['NUMBA_CACHE_DIR'] = cache_dir
    result = subprocess.run([sys.executable, '-c', FIRST_CALL], env=env, capture_output=True,
                            text=True, timeout=600)
    if result.returncode:
        sys.exit(f'first-call probe failed:\n{result.stderr[-2000:]}')
    first, second = map(float, result.stdout.split()[-2:])
    return first, second


def batched_numpy(chain, scenario, runs: int) -> float:
    """CPU seconds per run of plant + Kalman/LQR + bank stepped for ``runs`` noise seeds
    at once as (runs x states) numpy arrays, one Python step per sample (fault-free, no
    mismatch: the prototype of the alternative, not a full chain)."""
    import numpy as np

    from building_sim.simulation import BuildingSimulator
    start = time.process_time()
    plants = [BuildingSimulator(chain.params, scenario.replace(sensor_noise=dataclasses.replace(
        scenario.sensor_noise, seed=seed))) for seed in range(runs)]
    p, c, b = plants[0].plant, chain.controller, chain.stacked
    noise = np.stack([plant.noise for plant in plants], axis=1)          # (N, R, n)
    ground = plants[0].ground_acceleration
    A_T, B_T, Bd, C_T = p.A.T.copy(), p.B.T.copy(), p.B_d[:, 0].copy(), p.C.T.copy()
    mA_T, mB_T, mC_T = c.model.A.T.copy(), c.model.B.T.copy(), c.model.C.T.copy()
    L_T, K_T = c.design.L.T.copy(), c.design.K.T.copy()
    bA_T, bB_T, bC_T, bD_T = b.A.T.copy(), b.B.T.copy(), b.C.T.copy(), b.D.T.copy()
    n_samples = noise.shape[0]
    x = np.zeros((runs, p.A.shape[0]))
    predicted = np.zeros_like(x)
    xi = np.zeros((runs, b.A.shape[0]))
    residuals = np.empty((n_samples, runs, b.C.shape[0]))
    for k in range(n_samples):
        y = x @ C_T + noise[k]
        estimate = predicted + (y - predicted @ mC_T) @ L_T
        u = -(estimate @ K_T)
        predicted = estimate @ mA_T + u @ mB_T
        x = x @ A_T + u @ B_T + Bd * ground[k]
        w = np.concatenate([y, u], axis=1)
        residuals[k] = xi @ bC_T + w @ bD_T
        xi = xi @ bA_T + w @ bB_T
    return (time.process_time() - start) / runs


def offline_rows(repeats: int) -> None:
    from building_sim.scenario import load_scenario, shipped_scenarios
    from fdi_evaluation import closed_loop, fast_chain
    from sil_common.parameters import load_parameters
    params = load_parameters()
    bank = closed_loop.design(params)
    chain = fast_chain.FastChain(params, bank)
    scenario = load_scenario('elcentro')
    duration = scenario.duration_s
    chain.run(scenario)                                     # compiled or loaded once
    old_repeats = max(1, repeats // 5)
    old_run = cpu_best(lambda: closed_loop.run(params, bank, scenario), old_repeats)
    reference = old_run[2]
    old_diagnose = cpu_best(lambda: closed_loop.diagnose(params, bank, reference), old_repeats)
    new_simulate = cpu_best(lambda: chain.simulate(scenario), repeats)
    simulation = new_simulate[2]
    new_bank = cpu_best(lambda: chain.residuals(simulation.measurement, simulation.command),
                        repeats)
    new_diagnose = cpu_best(lambda: chain.diagnose(simulation, new_bank[2]), repeats)
    new_run = cpu_best(lambda: chain.run(scenario), repeats)
    per_call = cpu_best(lambda: fast_chain.run_closed_loop(params, scenario, bank), repeats)
    same = ([k for k, _ in new_run[2].diagnosis.changes]
            == [k for k, _ in closed_loop.diagnose(params, bank, reference).changes])

    print(f'\noffline chain, shipped El Centro ({duration:g} s, Ts = 1 ms), best of {repeats} '
          f'(old path: of {old_repeats}); CPU time of one process, one BLAS thread')
    print(f'{"path":<46} {"ms/run":>8} {"wall ms":>8} {"runs/s":>8} {"x real time":>12}')

    def row(name, timing):
        cpu, wall = timing[0], timing[1]
        print(f'{name:<46} {cpu * 1e3:8.1f} {wall * 1e3:8.1f} {1 / cpu:8.1f} '
              f'{duration / cpu:12.0f}')

    old_total = (old_run[0] + old_diagnose[0], old_run[1] + old_diagnose[1])
    row('old: closed_loop.run (plant, LQR, run_bank)', old_run)
    row('old: closed_loop.diagnose (supervise)', old_diagnose)
    row('old: run + diagnose', old_total)
    row('new: FastChain.simulate (plant, LQR)', new_simulate)
    row('new: FastChain.residuals (bank)', new_bank)
    row('new: FastChain.diagnose (supervisor)', new_diagnose)
    row('new: FastChain.run (the three)', new_run)
    row('new: run_closed_loop (FastChain made per call)', per_call)
    print(f'new / old: {old_total[0] / new_run[0]:.0f}x faster; same decision instants: '
          f'{same}; target >= 1000x real time per core: '
          f'{"met" if duration / new_run[0] >= 1000 else "NOT met"} '
          f'({duration / new_run[0]:.0f}x)')

    with tempfile.TemporaryDirectory() as cache:
        cold = first_call_seconds(cache)
    warm = first_call_seconds(None)
    print(f'numba, fresh process: first run with an empty cache {cold[0]:.2f} s (compile; '
          f'then {cold[1] * 1e3:.0f} ms), with the cache {warm[0]:.2f} s (load; then '
          f'{warm[1] * 1e3:.0f} ms)')

    print(f'\nevery shipped scenario, new path (best of {repeats})')
    print(f'{"scenario":<26} {"s":>5} {"ms/run":>8} {"x real time":>12}')
    for name in shipped_scenarios():
        shipped = load_scenario(name)
        if shipped.needs_mr_dampers:       # the fast chain runs the ideal-actuator building
            continue
        timing = cpu_best(lambda shipped=shipped: chain.run(shipped), repeats)
        print(f'{name:<26} {shipped.duration_s:5.0f} {timing[0] * 1e3:8.1f} '
              f'{shipped.duration_s / timing[0]:12.0f}')

    short = scenario.replace(duration_s=10.0)

    def plant_and_bank():
        simulation = chain.simulate(short)
        return chain.residuals(simulation.measurement, simulation.command)

    numba_parts = cpu_best(plant_and_bank, repeats)[0]
    print('\nplant + LQR + bank, El Centro 10 s: one numba run per call vs many runs at once '
          'as (runs x states) numpy arrays')
    print(f'{"path":<34} {"ms/run":>8} {"x real time":>12}')
    print(f'{"numba, per-sample loop":<34} {numba_parts * 1e3:8.1f} {10 / numba_parts:12.0f}')
    for runs in (1, 8, 32):
        per_run = batched_numpy(chain, short, runs)
        print(f'{f"numpy, {runs} runs at once":<34} {per_run * 1e3:8.1f} {10 / per_run:12.0f}')


def graph_rows(seconds: float) -> None:
    scenario = scenario_file(seconds)
    rows = [('lockstep, 2 processes', two_processes(scenario, 'lockstep')),
            ('lockstep, 1 process', one_process(scenario)),
            ('realtime, 2 processes', two_processes(scenario, 'realtime')),
            ('offline loop, no ROS', offline(scenario))]
    print(f'\nsimulator + controller, El Centro, {seconds:g} s simulated, '
          f'{os.cpu_count()} cores')
    print(f'{"configuration":<24} {"steps/s":>9} {"real-time factor":>17} {"late cmds":>10} '
          f'{"overruns":>9}')
    for name, row in rows:
        print(f'{name:<24} {row["steps_per_s"]:9.0f} {row["rtf"]:17.2f} {row["late"]:10d} '
              f'{row["overruns"]:9d}')
    ratio = rows[1][1]['steps_per_s'] / rows[0][1]['steps_per_s']
    print(f'one process / two processes: {ratio:.1f}x; target lockstep >= 2x real time in '
          f'2 processes: {"met" if rows[0][1]["rtf"] >= 2 else "NOT met"}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='simulated seconds of the graph part')
    parser.add_argument('--repeats', type=int, default=10,
                        help='runs timed per row of the offline part (best taken)')
    part = parser.add_mutually_exclusive_group()
    part.add_argument('--offline-only', action='store_true', help='skip the graph part')
    part.add_argument('--graph-only', action='store_true', help='skip the offline part')
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error('--repeats must be at least 1')
    if not args.offline_only:
        graph_rows(args.seconds)
    if not args.graph_only:
        offline_rows(args.repeats)


if __name__ == '__main__':
    main()
