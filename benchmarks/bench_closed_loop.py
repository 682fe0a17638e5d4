#!/usr/bin/env python3
"""Simulator + controller: lockstep steps/s and real-time factor, two processes vs one.

    python benchmarks/bench_closed_loop.py [--seconds 10]

Runs the same El Centro scenario (shortened to --seconds) four ways in one run and prints
the figures side by side: lockstep as two processes, lockstep in one process (one
EventsExecutor), realtime as two processes, and the offline loop without ROS.
Target (issue 2): lockstep at least 2x real time in separate processes on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='simulated seconds')
    args = parser.parse_args()
    scenario = scenario_file(args.seconds)
    rows = [('lockstep, 2 processes', two_processes(scenario, 'lockstep')),
            ('lockstep, 1 process', one_process(scenario)),
            ('realtime, 2 processes', two_processes(scenario, 'realtime')),
            ('offline loop, no ROS', offline(scenario))]
    print(f'\nsimulator + controller, El Centro, {args.seconds:g} s simulated, '
          f'{os.cpu_count()} cores')
    print(f'{"configuration":<24} {"steps/s":>9} {"real-time factor":>17} {"late cmds":>10} '
          f'{"overruns":>9}')
    for name, row in rows:
        print(f'{name:<24} {row["steps_per_s"]:9.0f} {row["rtf"]:17.2f} {row["late"]:10d} '
              f'{row["overruns"]:9d}')
    ratio = rows[1][1]['steps_per_s'] / rows[0][1]['steps_per_s']
    print(f'one process / two processes: {ratio:.1f}x; target lockstep >= 2x real time in '
          f'2 processes: {"met" if rows[0][1]["rtf"] >= 2 else "NOT met"}')


if __name__ == '__main__':
    main()
