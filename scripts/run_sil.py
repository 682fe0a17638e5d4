#!/usr/bin/env python3
"""Run the SIL graph end to end: its nodes in processes of their own, the run recorded.

    python scripts/run_sil.py [--scenario NAME|FILE] [--mode lockstep|realtime]
                              [--bank one|eight] [--[no-]monitor-process]
                              [--[no-]loop-process]
                              [--single-process [--no-local-bus]] [--no-record]
                              [--foxglove [PORT]]

Starts the control loop process (the simulator and the controller, two nodes in one
process: ``lqr_controller control_loop``; with ``--no-loop-process`` a process each), the
monitor process in lockstep (the one-node UIO bank and the supervisor, two nodes in one
process: ``fdi_supervisor monitor``; in realtime or with ``--no-monitor-process`` a
process each, with ``--bank eight`` eight ``uio_observer`` processes and the supervisor)
and the recorder, with ``ros2 run`` where the ``ros2`` command exists, else the installed
executables of the same names; all read one parameter file. The simulator starts last
and waits until every subscriber is matched. Progress lines come from the simulator; at
the end (or on Ctrl-C) everything is stopped, and a table of faults injected against
faults diagnosed is printed with the bag's path. A node that dies stops the run with its
name (its process's) and exit status (exit code 1).
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from sil_common.blas import configure_node_blas  # noqa: E402 - before numpy

# one BLAS thread and the same BLAS kernels on every machine (sil_common.blas):
# --single-process runs the nodes in this process, and the node processes inherit the
# environment
configure_node_blas()

ROOT = Path(__file__).resolve().parent.parent
INSTALL = ROOT / 'ros2_ws' / 'install'
STOP_TIMEOUT_S = 10.0


def executable(package: str, name: str) -> list[str]:
    """``ros2 run package name`` if the ros2 command exists, else the installed script."""
    if shutil.which('ros2'):
        return ['ros2', 'run', package, name]
    path = INSTALL / package / 'lib' / package / name
    if not path.exists():
        sys.exit(f'error: {path} is missing: run scripts/setup.sh first')
    return [str(path)]


# the nodes the plant waits for in realtime: never niced (--monitor-nice)
COMMAND_PATH = ('simulator', 'controller', 'control_loop')
# the process the run follows (its exit ends the run): the simulator, alone or with the
# controller (--loop-process)
PLANT_EXECUTABLES = {'simulator': ('building_sim', 'simulator'),
                     'control_loop': ('lqr_controller', 'control_loop')}


def lower_priority(pid: int, nice: int) -> None:
    """Give a node's session the niceness ``nice`` as a scheduling group too.

    Each node runs in a session of its own (start_new_session), and where the kernel
    groups tasks by session (autogroup: /proc/PID/autogroup exists) the sessions share the
    CPU as equals whatever the niceness of their processes; the group's own nice value is
    what weighs them. Raising it needs no privilege; where it cannot be written the
    process's own niceness (the ``nice`` prefix) is all there is."""
    try:
        Path(f'/proc/{pid}/autogroup').write_text(f'{nice}\n')
    except OSError:
        pass


class Graph:
    """The node processes of one run; stops them all on the way out."""

    def __init__(self, log_dir: Path, monitor_nice: int = 0):
        self.log_dir = log_dir
        # niceness of every node off the command path (see lower_priority)
        self.monitor_nice = monitor_nice
        self.processes: dict[str, subprocess.Popen] = {}
        self.reported: set[str] = set()       # deaths already reported during the run
        self.lock = threading.Lock()

    def start(self, name: str, command: list[str], echo: bool = False) -> None:
        log = open(self.log_dir / f'{name}.log', 'w')  # noqa: SIM115 - closed at exit
        nice = self.monitor_nice if name not in COMMAND_PATH else 0
        if nice and shutil.which('nice'):
            command = ['nice', '-n', str(nice), *command]
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, start_new_session=True)
        if nice:
            lower_priority(process.pid, nice)
        self.processes[name] = process
        threading.Thread(target=self._pump, args=(name, process, log, echo), daemon=True).start()

    def _pump(self, name, process, log, echo):
        for line in process.stdout:
            log.write(line)
            log.flush()
            if echo or 'ERROR' in line or 'error:' in line:
                with self.lock:
                    print(f'[{name}] {line.rstrip()}', flush=True)
        log.close()

    def cpu_seconds(self, main_thread: bool = False) -> dict[str, float]:
        """User + system CPU time of each live node process so far (Linux /proc); with
        ``main_thread`` of its main thread only (Python; the rest is Fast DDS's threads)."""
        ticks = os.sysconf('SC_CLK_TCK')
        used = {}
        for name, process in self.processes.items():
            stat = (f'/proc/{process.pid}/task/{process.pid}/stat' if main_thread
                    else f'/proc/{process.pid}/stat')
            try:
                fields = Path(stat).read_text().rsplit(')', 1)[1].split()
            except OSError:
                continue
            used[name] = (int(fields[11]) + int(fields[12])) / ticks   # utime + stime
        return used

    def report_death(self, name: str, code: int) -> None:
        self.reported.add(name)
        print(f'[run] error: node {name} died with exit status {code}; stopping the run '
              f'(log: {self.log_dir / (name + ".log")})', file=sys.stderr)

    def report_exit_statuses(self) -> list[str]:
        """After stop(): name every node that did not exit with status 0 (the recorder's
        full disk, a node that ignored SIGINT and SIGTERM...); the names."""
        failed = []
        for name, process in self.processes.items():
            code = process.poll()
            if code == 0 or name in self.reported:
                continue
            failed.append(name)
            how = (f'was killed by signal {-code}' if code is not None and code < 0
                   else f'exited with status {code}')
            print(f'[run] error: node {name} {how} (log: {self.log_dir / (name + ".log")})',
                  file=sys.stderr, flush=True)
        return failed

    def dead(self) -> list[tuple[str, int]]:
        return [(name, p.returncode) for name, p in self.processes.items()
                if p.poll() is not None]

    def stop(self, names=None) -> None:
        """SIGINT (clean close: the recorder finishes its bag), then SIGTERM, then SIGKILL;
        every node (``names`` None) in the data's order: the plant first (the source of
        every new sample; it flushes what it published to its readers, all up), then the
        recorder, then the rest. The recorder's drain ends 0.3 s after the last message of
        a new sample, the monitors' last ones included; stopped while the plant still ran,
        it drained to its 5 s bound (a Ctrl-C took 5.3-6 s)."""
        if names is None:
            first = [n for n in PLANT_EXECUTABLES if n in self.processes]
            if 'recorder' in self.processes:
                first.append('recorder')
            for name in first:
                self.stop([name])
            names = [n for n in self.processes if n not in first]
        targets = [self.processes[n] for n in (names or self.processes)]
        for sig, wait_s in ((signal.SIGINT, STOP_TIMEOUT_S), (signal.SIGTERM, 3.0),
                            (signal.SIGKILL, 3.0)):
            alive = [p for p in targets if p.poll() is None]
            for process in alive:
                try:
                    os.killpg(process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait_s
            for process in alive:
                try:
                    process.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--scenario', default=None,
                        help='shipped scenario name or YAML file (default: the parameter '
                             "file's simulator.scenario, El Centro with a sensor fault)")
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default=None,
                        help="default: the parameter file's simulator.mode (lockstep)")
    parser.add_argument('--bank', choices=('one', 'eight'), default='one',
                        help='one uio_bank node, or eight uio_observer processes')
    parser.add_argument('--rt-priority', type=int, default=0, metavar='P',
                        help='run simulator and controller, the command path, at SCHED_FIFO '
                             f'priority P (chrt; e.g. {RT_PRIORITY}; default 0: off). Realtime: '
                             'late commands 27-70 %% -> 0.5-2.3 %%, but the monitors lag '
                             '(p99 31-244 ms) and lose samples when the CPU is short '
                             '(docs/performance.md). Where the system does not allow it (no '
                             'root, CAP_SYS_NICE or rtprio limit) a note says so and the '
                             'monitors are niced instead')
    parser.add_argument('--monitor-nice', type=int, default=None, metavar='N',
                        help='niceness of every node off the command path (bank, supervisor, '
                             'recorder, bridge), so that the plant and the controller get '
                             f'the CPU first (default: {MONITOR_NICE} in lockstep with separate '
                             'processes and where --rt-priority is refused, else 0)')
    parser.add_argument('--monitor-process', action=argparse.BooleanOptionalAction,
                        default=None,
                        help='the one-node bank and the supervisor in one process '
                             '(fdi_supervisor monitor; the default in lockstep with separate '
                             'processes): they share its DDS readers of the measurement and '
                             'the command, and the residuals go between them in-process: CPU '
                             'per sample -0.1..-0.45 ms, lockstep +6-30 %%. Not the realtime '
                             'default: a 10-minute realtime soak lost 8 153 residual samples '
                             'with it, none without (docs/performance.md "The monitor '
                             'process"). --no-monitor-process: a process each')
    parser.add_argument('--loop-process', action=argparse.BooleanOptionalAction, default=None,
                        help='the simulator and the controller, the control loop, in one '
                             'process (lqr_controller control_loop; the default with separate '
                             'processes): the measurement and the command go between them '
                             'in-process, and in realtime the controller answers on the '
                             "deadlines' own thread: no command late (27-70 %% of them "
                             'apart), CPU per sample -0.1..-0.3 ms (docs/performance.md "The '
                             'control loop in one process"). --no-loop-process: a process '
                             'each')
    parser.add_argument('--params', type=Path, default=None, help='parameter file')
    parser.add_argument('--bag', type=Path, default=None,
                        help='bag directory to write (default bags/<scenario>_<time>)')
    parser.add_argument('--no-record', action='store_true', help='do not run the recorder')
    parser.add_argument('--single-process', action='store_true',
                        help='simulator, controller, bank and supervisor in this process on '
                             'one executor (fastest); the recorder stays a process of its own')
    parser.add_argument('--recorder-in-process', action='store_true',
                        help='--single-process: the recorder too (slower: it shares the GIL; '
                             'for the benchmark)')
    parser.add_argument('--local-bus', action=argparse.BooleanOptionalAction, default=None,
                        help='--single-process: the in-process nodes hand each other the bytes '
                             'directly (sil_common.local_bus), DDS still carries every topic '
                             'to other processes. On by default (15-29 %% faster, measured '
                             'with and without the recorder, quiet and loaded: '
                             'docs/performance.md); --no-local-bus: every delivery by DDS')
    parser.add_argument('--compiled', action='store_true',
                        help='the per-sample cores run their compiled (numba) twins '
                             '(compiled_cores: true; the LQR estimator, the bank, the '
                             'supervisor\'s evaluation, the MR damper model): the same '
                             'diagnoses, numbers equal to rounding, ~100 us less CPU per '
                             'sample (MR plant: ~130 us more), numba\'s import at start '
                             '(docs/performance.md "Compiled cores")')
    parser.add_argument('--foxglove', nargs='?', type=int, const=8765, default=None,
                        metavar='PORT', help='also serve the live view on ws://127.0.0.1:PORT '
                        '(default 8765; Foxglove WebSocket: open docs/foxglove_layout.json)')
    parser.add_argument('--stats', type=Path, default=None,
                        help='write run figures (real-time factor, late commands, latency) '
                             'as JSON to this file; measures latency')
    args = parser.parse_args()

    # LOCALHOST unless env.sh loaded the loopback DDS profile (sil_common.ros leaves
    # discovery to it then: SYSTEM_DEFAULT)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from sil_common.ros import confine_dds_to_loopback_profile
    confine_dds_to_loopback_profile()
    from building_sim.scenario import ScenarioError, load_scenario
    from sil_common.parameters import (
        default_parameter_file,
        load_parameters,
        unknown_parameters,
    )

    params_file = args.params or default_parameter_file()
    try:
        params = load_parameters(params_file)
        unknown = unknown_parameters(params)
        if unknown:
            print(f'warning: {params_file}: unknown parameters, not used (misspelt?): '
                  f'{", ".join(unknown)}', file=sys.stderr)
        if args.scenario is not None and not args.scenario.strip():
            raise ValueError('--scenario: empty name')
        if args.local_bus is not None and not args.single_process:
            raise ValueError(f'--{"" if args.local_bus else "no-"}local-bus: only with '
                             '--single-process (separate processes have no local bus)')
        if args.loop_process and args.single_process:
            raise ValueError('--loop-process: with separate processes only (--single-process '
                             'holds the simulator and the controller already)')
        args.loop_process = not args.single_process and args.loop_process is not False
        if args.monitor_process and (args.single_process or args.bank == 'eight'):
            raise ValueError('--monitor-process: the one-node bank with separate processes '
                             'only (not with --single-process or --bank eight)')
        scenario_name = args.scenario or params['simulator.scenario']
        scenario = load_scenario(scenario_name)
        # the simulator's own checks (a run shorter than one sample, a fault on a damper
        # the building lacks...) here, before any node starts
        from building_sim.simulation import BuildingSimulator
        from sil_common.contract import check_load_cells
        simulator = BuildingSimulator(params, scenario)
        if simulator.mr:     # the measurement carries one load cell per story name
            check_load_cells(simulator.model.n_stories, simulator.model.n_dampers)
            if args.bank == 'eight' and not args.single_process:
                raise ValueError('--bank eight: the eight-node form runs ideal actuators only; '
                                 'with MR dampers the one-node bank runs the damper-aware '
                                 'monitor (--bank one)')
        args.mode = args.mode or params['simulator.mode']
        if args.mode not in ('lockstep', 'realtime'):
            raise ValueError(f'{params_file}: simulator.mode {args.mode!r} is not lockstep or '
                             'realtime')
        if args.monitor_process is None:
            # lockstep: the plant waits for its slowest reader, so the graph's CPU per sample
            # sets the pace, and the monitor process has less (lockstep 0.95-1.06x ->
            # 1.12-1.24x). Realtime: the monitors must keep up by themselves, and one
            # thread doing the bank's and the supervisor's work fell more than its 1 000-
            # sample history behind in a 10-minute soak (8 153 residual samples lost; a
            # process each: none lost, the two nodes on the two cores at once)
            args.monitor_process = (args.bank == 'one' and not args.single_process
                                    and args.mode == 'lockstep')
    except (ScenarioError, ValueError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2

    if not 0 <= args.rt_priority <= 99:
        print(f'error: --rt-priority {args.rt_priority}: need 0..99', file=sys.stderr)
        return 2
    if args.monitor_nice is not None and not 0 <= args.monitor_nice <= 19:
        print(f'error: --monitor-nice {args.monitor_nice}: need 0..19', file=sys.stderr)
        return 2
    # the command path first (docs/performance.md, "Scheduling"): SCHED_FIFO for it where
    # allowed, else the monitors niced
    priority = realtime_prefix(args.rt_priority) if not args.single_process else []
    refused = args.rt_priority > 0 and not priority and not args.single_process
    monitor_nice = (args.monitor_nice if args.monitor_nice is not None
                    else MONITOR_NICE if refused or (args.mode == 'lockstep'
                                                     and not args.single_process) else 0)
    stamp = datetime.datetime.now().strftime('%Y%m%d_%H%M%S')
    bag = args.bag or ROOT / 'bags' / f'{scenario.name}_{stamp}'
    record = not args.no_record
    # everything that can refuse the run does so before any node starts
    problem = None
    if record and bag.exists():
        problem = f'{bag}: exists already (give another --bag)'
    elif args.stats is not None and not args.stats.parent.is_dir():
        problem = f'--stats {args.stats}: no such directory {args.stats.parent}'
    log_dir = bag.parent / f'{bag.name}_logs'
    try:
        if problem is None:
            log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        problem = f'cannot create the log directory {log_dir}: {error.strerror}'
    if problem:
        print(f'error: {problem}', file=sys.stderr)
        return 2
    n_observers = bank_size(params_file)
    bank_nodes = 1 if args.bank == 'one' or args.single_process else n_observers
    sim_overrides = simulator_overrides(scenario_name, args.mode, n_observers, bank_nodes,
                                        record, measurement_probe=bool(args.stats),
                                        monitor_process=args.monitor_process)
    recorded = recorded_topics(n_observers, bank_nodes)

    from summary import DiagnosisWatcher, print_summary
    # --stats: the watcher listens to the measurement too (simulator_overrides counts it)
    watcher_factory = functools.partial(DiagnosisWatcher, measure_latency=bool(args.stats))
    ros_args = ['--ros-args', '--params-file', str(params_file)]
    if args.compiled:       # every node gets it, each core reads it
        ros_args += ['-p', 'compiled_cores:=true']
    if args.single_process:
        graph = Graph(log_dir, monitor_nice)
        if args.foxglove is not None:
            start_foxglove(graph, ros_args, args.foxglove)
        return run_single_process(params_file, sim_overrides, record, recorded, bag, scenario,
                                  watcher_factory, print_summary, args.stats,
                                  recorder_in_process=args.recorder_in_process,
                                  graph=graph, ros_args=ros_args,
                                  local_topics=None if args.local_bus is False else
                                  in_process_topics(n_observers, bank_nodes,
                                                    record and args.recorder_in_process),
                                  bus_requested=bool(args.local_bus))

    graph = Graph(log_dir, monitor_nice)
    plant = 'control_loop' if args.loop_process else 'simulator'
    print(f'[run] scenario {scenario.name}: {scenario.description}')
    print(f'[run] mode {args.mode}, bank {args.bank}'
          + (' (with the supervisor: monitor process)' if args.monitor_process else '')
          + (', simulator and controller: control loop process' if args.loop_process else '')
          + f', ROS_DOMAIN_ID '
          f'{os.environ.get("ROS_DOMAIN_ID", "0")}, logs in {log_dir}')

    import rclpy
    rclpy.init()
    watcher = watcher_factory()
    from sil_common.ros import make_executor
    executor = make_executor()
    executor.add_node(watcher)
    interrupted = []
    signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    signal.signal(signal.SIGTERM, lambda *_: interrupted.append(True))
    exit_code = 0
    cpu: dict[str, float] = {}
    main_thread_cpu: dict[str, float] = {}
    running_cpu: dict[str, float] = {}       # from the first sample on (--stats)
    running_main_cpu: dict[str, float] = {}
    # what children reaped before the graph used (run.sh's set-up runs in this process
    # before it execs this script): not the simulator's
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    children_before = before.ru_utime + before.ru_stime
    try:
        if not args.loop_process:
            graph.start('controller', priority + executable('lqr_controller', 'controller')
                        + ros_args)
        # the bank's first residuals wait for their readers: the supervisor and the
        # recorder - uio_bank.nodes.bank.HOLD_PARAMETER
        readers = 1 + (1 if record else 0)
        hold = ['-p', f'hold_until_subscribers:={readers}']
        if args.monitor_process:     # bank + supervisor, their readers shared
            graph.start('monitor', executable('fdi_supervisor', 'monitor') + ros_args + hold)
        elif bank_nodes == 1:
            graph.start('uio_bank', executable('uio_bank', 'uio_bank') + ros_args + hold)
        else:
            for i in range(1, bank_nodes + 1):
                graph.start(f'uio_observer_{i}', executable('uio_bank', 'uio_observer')
                            + ros_args + hold + ['-p', f'observer:={i}', '-r',
                                                 f'__node:=uio_observer_{i}'])
        split = [] if bank_nodes == 1 else ['-p', 'supervisor.residual_input:=split']
        if not args.monitor_process:
            graph.start('supervisor', executable('fdi_supervisor', 'supervisor') + ros_args
                        + split)
        if record:
            start_recorder(graph, bag, ros_args, recorded)
        if args.foxglove is not None:
            start_foxglove(graph, ros_args, args.foxglove)
        graph.start(plant, priority + executable(*PLANT_EXECUTABLES[plant]) + ros_args
                    + [arg for item in sim_overrides for arg in ('-p', item)], echo=True)
        simulator = graph.processes[plant]
        # the nodes' CPU when the first sample arrives: start-up (imports, the bank's
        # design, discovery) is not CPU per sample (--stats: the watcher sees samples)
        cpu_at_start = main_thread_cpu_at_start = None
        while simulator.poll() is None and not interrupted:
            executor.spin_once(timeout_sec=0.1)
            if cpu_at_start is None and watcher.first_measurement_at is not None:
                cpu_at_start = graph.cpu_seconds()
                main_thread_cpu_at_start = graph.cpu_seconds(main_thread=True)
            dead = [(n, c) for n, c in graph.dead() if n != plant]
            if dead:
                graph.report_death(*dead[0])
                exit_code = 1
                break
        if interrupted:
            print('[run] interrupted: stopping every node')
            exit_code = 130
        elif simulator.returncode not in (None, 0):
            graph.report_death(plant, simulator.returncode)
            exit_code = 1
        else:
            # let the last diagnoses arrive before the supervisor is stopped: until none
            # of a later sample has come for FINAL_DIAGNOSIS_IDLE_S (at most 1 s)
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and not watcher.quiet_for(FINAL_DIAGNOSIS_IDLE_S):
                executor.spin_once(timeout_sec=0.05)
        cpu = graph.cpu_seconds()
        main_thread_cpu = graph.cpu_seconds(main_thread=True)
        if simulator.returncode is not None:
            # the simulator has exited and been reaped (the only child so far): its CPU
            # is what the reaped children used
            usage = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu[plant] = usage.ru_utime + usage.ru_stime - children_before
        if cpu_at_start is not None:
            running_cpu = {n: c - cpu_at_start[n] for n, c in cpu.items() if n in cpu_at_start}
            running_main_cpu = {n: c - main_thread_cpu_at_start[n]
                                for n, c in main_thread_cpu.items()
                                if n in main_thread_cpu_at_start}
    finally:
        graph.stop()
        executor.shutdown(timeout_sec=1.0)
        watcher.destroy_node()
        rclpy.try_shutdown()
    if graph.report_exit_statuses() and exit_code == 0:
        exit_code = 1
    print_summary(scenario, watcher, bag if record else None)
    if args.stats:
        plant_log = (log_dir / f'{plant}.log').read_text()
        match = DONE.search(plant_log)
        figures = {name: float(value) for name, value in
                   zip(('samples', 'simulated_s', 'wall_s', 'late_commands', 'overruns'),
                       match.groups(), strict=True)} if match else {}
        lateness = LATENESS.search(plant_log)
        if lateness:
            figures['deadline_lateness_p50_ms'], figures['deadline_lateness_p99_ms'] = map(
                float, lateness.groups())
        figures['cpu_s'] = cpu
        figures['main_thread_cpu_s'] = main_thread_cpu
        figures['running_cpu_s'] = running_cpu
        figures['running_main_thread_cpu_s'] = running_main_cpu
        write_stats(args.stats, figures, watcher, exit_code)
    if cpu:
        print('CPU seconds per node: ' + ', '.join(f'{n} {c:.1f}' for n, c in cpu.items()))
    return exit_code


# --rt-priority's suggested value: above every ordinary process (the value matters only
# against other real-time tasks). Off by default: measured on El Centro
# (docs/performance.md, "The command path first"), the FIFO loop cut late commands from
# 27-70 % to 0.5-2.3 %, but the monitors then lagged (p99 31-244 ms against 9-14 ms) and a
# 10-minute soak lost 7 052 residual samples, where without it nothing was lost: a
# monitor that falls behind the building loses more than a command held for a period.
RT_PRIORITY = 10
# lockstep with separate processes (and where FIFO is refused): the monitors at nice 10,
# so the plant-controller round trip runs first; lockstep 0.96-1.29x -> 1.24-1.61x, and
# the lag gate keeps niced monitors within 500 samples, so nothing is lost
MONITOR_NICE = 10

DONE = re.compile(r'done: (\d+) samples, ([\d.]+) s simulated in ([\d.]+) s wall .*'
                  r'late commands (\d+), overruns (\d+)')
LATENESS = re.compile(r'deadlines reached late by p50 ([\d.]+) ms, p99 ([\d.]+) ms')


def write_stats(path: Path, figures: dict, watcher, exit_code: int) -> None:
    latency = watcher.latency_percentiles_ms()
    figures.update(exit_code=exit_code, diagnoses=watcher.count,
                   latency_p50_ms=latency[0] if latency else None,
                   latency_p99_ms=latency[1] if latency else None,
                   isolated={name: found[0] for name, found in watcher.isolated.items()})
    if figures.get('wall_s'):
        figures['real_time_factor'] = figures['simulated_s'] / figures['wall_s']
    path.write_text(json.dumps(figures, indent=2))


def realtime_prefix(priority: int) -> list[str]:
    """``chrt -f P`` where SCHED_FIFO is allowed (root, CAP_SYS_NICE or an rtprio limit),
    else [] (P 0: off).

    Realtime mode needs the answer to y_k within one period: the scheduler otherwise lets
    the plant and the controller wait behind the monitor and the recorder (measured: 27-61 %
    of the commands late). Only the plant-controller loop gets the priority; the bank,
    supervisor and recorder stay ordinary processes, not niced (against other work on the
    machine niced monitors lost samples), and take the CPU the loop leaves (about a third
    of the two cores). The nodes run one BLAS thread (sil_common.blas): OpenBLAS's
    spin-waiting workers livelocked two FIFO processes."""
    if priority <= 0 or shutil.which('chrt') is None:
        return []
    allowed = subprocess.run(['chrt', '-f', str(priority), 'true'], capture_output=True)
    if allowed.returncode != 0:
        print(f'[run] note: SCHED_FIFO not allowed here ({allowed.stderr.decode().strip()}); '
              'simulator and controller at normal priority, the monitors niced')
        return []
    return ['chrt', '-f', str(priority)]


def bank_size(params_file: Path) -> int:
    """Observers of the bank of the parameter file's building (m + p + 2)."""
    from sil_common import contract
    from sil_common.parameters import load_parameters
    return contract.bank_size(load_parameters(params_file))


def residual_streams(n_observers: int, bank_nodes: int) -> list[str]:
    """The residual topics of this run: /uio/residuals of the one-node bank, or the
    eight-node form's /uio/residual_1..N."""
    from sil_common import contract
    return [contract.RESIDUALS] if bank_nodes == 1 else contract.residual_topics(n_observers)


def recorded_topics(n_observers: int, bank_nodes: int) -> list[str]:
    """What the recorder records: the contract without /clock, residuals in this run's form."""
    from sil_bag.topics import contract_topics
    return list(contract_topics(n_observers, residuals='merged' if bank_nodes == 1 else 'split'))


LOCKSTEP_MAX_LAG_SAMPLES = 500     # half the per-sample topics' QoS depth (1000)


def in_process_topics(n_observers: int, bank_nodes: int, recorder_in_process: bool) -> list[str]:
    """The per-sample topics every publisher of which is a node of the one-process graph:
    the topics of its local bus (sil_common.ros.attach_local_bus)."""
    from sil_common import contract
    topics = [contract.CLOCK, contract.MEASUREMENT, contract.GROUND_ACCELERATION,
              contract.STATE, contract.FAULT_TRUTH, contract.COMMAND,
              *residual_streams(n_observers, bank_nodes), contract.DIAGNOSIS]
    return topics + ([contract.RECORDER_PROGRESS] if recorder_in_process else [])


# the supervisor's last diagnoses of a run come within this of each other (it takes its
# residuals every 5 ms; lockstep ends with it within 100 samples of the plant)
FINAL_DIAGNOSIS_IDLE_S = 0.3


def simulator_overrides(scenario: str, mode: str, n_observers: int, bank_nodes: int,
                        record: bool, measurement_probe: bool = False,
                        monitor_process: bool = False) -> list[str]:
    """``-p`` values that make the simulator wait for the whole graph, then pace it.

    ``measurement_probe``: the run script's watcher listens to the measurement too (its
    latency probe, ``--stats``). The counts are subscribers wherever they are: over DDS,
    or in the one-process graph's local bus (the simulator adds both). ``monitor_process``:
    the bank and the supervisor are one process with one reader of the measurement."""
    from sil_common import contract
    residuals = residual_streams(n_observers, bank_nodes)
    # who listens to the measurement: controller, bank node(s), the split supervisor
    # (the merged one takes y_k from the residuals), recorder, and the watcher's probe:
    # all of them, else the start might not wait for the recorder
    monitors = 1 if monitor_process or bank_nodes == 1 else bank_nodes + 1
    listeners = 1 + monitors + (1 if record else 0) + (1 if measurement_probe else 0)
    # topics the simulator does not publish count publishers: the node behind them is up
    required = [f'{contract.MEASUREMENT}={listeners}', f'{contract.COMMAND}=1',
                f'{contract.DIAGNOSIS}=1'] + [f'{topic}=1' for topic in residuals]
    if record:
        # the recorder announces its progress once each of its readers has matched a
        # publisher: the readers' side of the match, which the counts above do not see
        required += [f'{contract.STATE}=1', f'{contract.GROUND_ACCELERATION}=1',
                     f'{contract.FAULT_TRUTH}=1', f'{contract.RECORDER_PROGRESS}=1']
    # lockstep waits for the command of each sample (the plant needs it), and keeps the
    # supervisor within 500 samples, half the queue depth, and with it the bank, whose
    # residuals of a sample come before the supervisor's decision on it: no observer falls
    # behind the plant by more, and neither holds up the loop (they are off the command
    # path; the bank takes its messages in batches, uio_bank.nodes.bank.BATCH_PERIOD_S).
    # The plant does not read the residuals themselves: a delivery per sample (eight with
    # the eight-node bank) on the command path's process, for a bound the diagnosis (10 Hz)
    # gives already (docs/performance.md "The lag gate without the residuals")
    lockstep = [contract.COMMAND]
    lag = [f'{contract.DIAGNOSIS}={LOCKSTEP_MAX_LAG_SAMPLES}']
    final = [f'{contract.DIAGNOSIS}={contract.DIAGNOSIS_PERIOD_SAMPLES - 1}']
    if record:
        # and the recorder within 500 samples of the plant, half the writers' history
        # (1000): a recorder starved for longer lost samples (docs/performance.md); its
        # progress counts the residuals too, so the run ends with the last sample's
        # residuals in the bag
        lag.append(f'{contract.RECORDER_PROGRESS}={LOCKSTEP_MAX_LAG_SAMPLES}')
        final.append(contract.RECORDER_PROGRESS)
    return [f'simulator.scenario:={scenario}', f'simulator.mode:={mode}',
            f"simulator.lockstep_topics:=[{','.join(repr(t) for t in lockstep)}]",
            f"simulator.lockstep_max_lag:=[{','.join(repr(t) for t in lag)}]",
            # the recorder at the last sample (its measurement and residuals in the bag),
            # the supervisor within its publishing period of it, before the run ends
            # (nothing lost)
            f"simulator.lockstep_final_topics:=[{','.join(repr(t) for t in final)}]",
            f"simulator.required_subscribers:=[{','.join(repr(r) for r in required)}]"]


def start_recorder(graph: Graph, bag: Path, ros_args: list[str], topics: list[str]) -> None:
    graph.start('recorder', executable('sil_bag', 'recorder') + [
        '-o', str(bag), '--await-publishers', '--topics', *topics] + ros_args)


def start_foxglove(graph: Graph, ros_args: list[str], port: int) -> None:
    """The live view as a process of its own (never on the 1 kHz path's interpreter)."""
    graph.start('foxglove', executable('sil_bag', 'foxglove') + ['--port', str(port)] + ros_args,
                echo=True)


def run_single_process(params_file, sim_overrides, record, recorded, bag, scenario,
                       watcher_factory, print_summary, stats_path, *,
                       recorder_in_process: bool, graph: Graph, ros_args: list[str],
                       local_topics: list[str] | None, bus_requested: bool = False) -> int:
    """Simulator, controller, bank and supervisor in this process on one SampleLoop:
    same topics, same results. In realtime the deadlines run on this thread too
    (``SimulatorNode.spin_here``), so no command is late: a realtime run records the
    lockstep run's bytes. The recorder runs as its own process unless
    ``recorder_in_process``: its bag writing (MCAP, zstd, in Python) would share this
    interpreter's GIL - measured 0.70-0.84x real time with it inside, 1.7x without.

    ``local_topics`` (the default; None: off, ``--no-local-bus``): the local bus's topics.
    The nodes' messages on them reach the other nodes of this process by the bus, without
    DDS, and every other process by DDS as before (sil_common.local_bus, sil_common.ros).
    Not with SIL_EXECUTOR=events, which does not drain it: off then, with a note if the bus
    was asked for (``bus_requested``, an explicit ``--local-bus``)."""
    import rclpy

    from building_sim.nodes.simulator import SimulatorNode
    from fdi_supervisor.nodes.supervisor import SupervisorNode
    from lqr_controller.nodes.controller import ControllerNode
    from sil_common.ros import (
        SampleLoop,
        attach_local_bus,
        flush_publishers,
        freeze_start_up_objects,
        make_executor,
    )
    from uio_bank.nodes.bank import UioBankNode
    # this process's nodes: the graph's arguments (parameter file, --compiled) and the
    # simulator's overrides
    process_args = ros_args + [arg for item in sim_overrides for arg in ('-p', item)]
    # Ctrl-C is taken here, between two spins of the main thread: rclpy's own handler shut
    # the context down from its signal thread while a node published, a traceback
    # ("publisher's context is invalid") instead of a closed bag and exit status 130
    rclpy.init(args=process_args,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    interrupted: list[bool] = []
    stop: list[bool] = []     # ends the simulator's spin: a signal, or the recorder's end

    def on_signal(*_):
        interrupted.append(True)
        stop.append(True)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    executor = make_executor()
    bus = None
    if local_topics is not None and not isinstance(executor, SampleLoop):
        if bus_requested:
            print('[run] note: the local bus needs SampleLoop (SIL_EXECUTOR); every delivery '
                  'goes through DDS')
    elif local_topics is not None:
        bus = attach_local_bus(local_topics)      # before the nodes: they look it up
    watcher = watcher_factory()
    nodes = [watcher, ControllerNode(), UioBankNode(), SupervisorNode()]
    recorder = None
    if record and recorder_in_process:
        from sil_bag.nodes.recorder import Recorder
        recorder = Recorder(bag, recorded, overwrite=False, await_publishers=True)
        nodes.append(recorder)
    elif record:
        start_recorder(graph, bag, ros_args, recorded)
    simulator = SimulatorNode()
    nodes.append(simulator)
    for node in nodes:
        executor.add_node(node)
    freeze_start_up_objects()
    where = 'one process' + (' + recorder process' if record and not recorder_in_process else '')
    print(f'[run] scenario {scenario.name} in {where}, ROS_DOMAIN_ID '
          f'{os.environ.get("ROS_DOMAIN_ID", "0")}, in-process deliveries by '
          + ('the local bus' if bus is not None else 'DDS'))
    wall_s = 0.0
    exit_code = None
    died: set[str] = set()      # the processes of the graph that died

    def recorder_died() -> bool:
        nonlocal exit_code
        failure = recorder.writer.failure if recorder is not None else None
        if failure is not None:          # the in-process recorder's write error
            print(f'[run] error: recorder: {failure}; stopping the run', file=sys.stderr)
            exit_code = 1
            return True
        for name, code in graph.dead():
            graph.report_death(name, code)
            died.add(name)
            exit_code = 1
            return True
        return False

    def cpu_now() -> tuple[dict[str, float], dict[str, float]]:
        """CPU seconds so far of this process and of the recorder process (if any): all
        threads, and the main (Python) thread alone (the rest is Fast DDS's threads)."""
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return ({'one process': usage.ru_utime + usage.ru_stime, **graph.cpu_seconds()},
                {'one process': time.thread_time(), **graph.cpu_seconds(main_thread=True)})
    cpu: dict[str, float] = {}
    main_thread_cpu: dict[str, float] = {}
    running_cpu: dict[str, float] = {}
    running_main_cpu: dict[str, float] = {}
    # realtime: the deadlines run on this thread, between the executor's spins (as in the
    # control loop process), not on a thread of their own that waits for the GIL: the
    # controller answers by the local bus here, before the next deadline
    simulator.run_deadlines_here(executor, stop)
    try:
        while not simulator.started and not recorder_died() and not interrupted:
            executor.spin_once(timeout_sec=0.1)
        start = time.monotonic()
        cpu_at_start, main_cpu_at_start = cpu_now()
        # the recorder process, alive? A timer: the spin is the simulator's from here
        alive_check = watcher.create_timer(
            0.5, lambda: stop.append(True) if recorder_died() else None)
        if exit_code is None and not interrupted:
            simulator.spin_here(executor, stop)
        watcher.destroy_timer(alive_check)
        wall_s = time.monotonic() - start
        # --stats: CPU per sample of the run itself (bench_graph's "running"; start-up out)
        cpu, main_thread_cpu = cpu_now()
        running_cpu = {n: c - cpu_at_start[n] for n, c in cpu.items() if n in cpu_at_start}
        running_main_cpu = {n: c - main_cpu_at_start[n] for n, c in main_thread_cpu.items()
                            if n in main_cpu_at_start}
        deadline = time.monotonic() + 1.0       # the last diagnoses, as above
        while (time.monotonic() < deadline and exit_code is None and not interrupted
               and not watcher.quiet_for(FINAL_DIAGNOSIS_IDLE_S)):
            executor.spin_once(timeout_sec=0.05)
        if interrupted:
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        print('[run] interrupted')
        exit_code = 130
    finally:
        try:
            for node in reversed(nodes):
                close = getattr(node, 'close', None)
                if close is not None and close() and not exit_code:   # the recorder's status
                    exit_code = 1
                # the recorder process acknowledges what it got (a dead one never does:
                # waiting for it took 5 s per node, 20 s to stop a run)
                if not recorder_in_process and 'recorder' not in died:
                    flush_publishers(node)
                node.destroy_node()
            executor.shutdown(timeout_sec=1.0)
            rclpy.try_shutdown()
        finally:
            graph.stop()     # the recorder process, whatever happened here (it outlived a
            #                  traceback of the Ctrl-C race before)
    if graph.report_exit_statuses() and not exit_code:
        exit_code = 1
    if bus is not None and bus.dropped:     # realtime only: lockstep bounds every lag
        print(f'[run] warning: the local bus dropped {bus.dropped} deliveries (a node more '
              f'than {bus.depth} messages per subscription behind)', file=sys.stderr)
    print_summary(scenario, watcher, bag if record else None)
    if stats_path:
        write_stats(stats_path, {'samples': simulator.sim.index,
                                 'simulated_s': simulator.sim.time_s(), 'wall_s': wall_s,
                                 'late_commands': simulator.late_commands,
                                 'overruns': simulator.overruns,
                                 'deadline_lateness_p50_ms': simulator.deadline_lateness_ms(50),
                                 'deadline_lateness_p99_ms': simulator.deadline_lateness_ms(99),
                                 'cpu_s': cpu, 'main_thread_cpu_s': main_thread_cpu,
                                 'running_cpu_s': running_cpu,
                                 'running_main_thread_cpu_s': running_main_cpu},
                    watcher, exit_code if exit_code is not None else simulator.exit_code)
    return exit_code if exit_code is not None else simulator.exit_code


if __name__ == '__main__':
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
