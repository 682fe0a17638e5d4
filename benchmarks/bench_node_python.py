#!/usr/bin/env python3
"""The nodes' own Python per sample, without DDS: controller, bank, supervisor, recorder.

    python benchmarks/bench_node_python.py [--seconds 5] [--rounds 3] [--baseline DIR]

Each node is made in this process from the shipped parameter file, its publishers
replaced by a recorder of the bytes they are given, and its subscription callbacks are
called directly with the CDR bytes of an offline El Centro run (closed_loop.simulate):
the controller gets the measurements, the bank measurements and commands, the supervisor
the bank's published residuals (and the measurements and commands, if it subscribes to
them: a checkout before the residuals carried y_k, u_k), the recorder every one of these
streams; ', compiled' the node with its core's compiled twin (compiled_cores; the
bank's residuals feed both supervisors); 'supervisor, lossy' the Python one with every other
residual message lost (its skipped-messages warning path, as when overloaded). Printed:
main-thread CPU (time.thread_time) per sample of each node's callbacks, best of --rounds,
and a sha256 of every byte each node published (two checkouts that print the same digests
published the same bytes).

``--baseline DIR``: also run the same benchmark with the checkout DIR (its
scripts/env.sh, built with its scripts/setup.sh), alternated with this one (A B A B),
and print both side by side with the ratio: the cost of a change measured in one run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NODES = ('controller', 'controller, compiled', 'uio_bank', 'uio_bank, compiled', 'supervisor',
         'supervisor, compiled', 'recorder', 'supervisor, lossy')


class BytesSink:
    """Stands in for a publisher: keeps a digest and the bytes published."""

    def __init__(self):
        self.digest = hashlib.sha256()
        self.messages: list[bytes] = []

    def publish(self, data: bytes) -> None:
        self.digest.update(data)
        self.messages.append(data)


def _inputs(seconds: float):
    """CDR bytes of the measurement and command streams of an offline El Centro run."""
    import tempfile

    import numpy as np

    from building_sim.scenario import load_scenario
    from fdi_evaluation.closed_loop import simulate
    from sil_common import cdr, contract
    from sil_common.parameters import load_parameters
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'elcentro.yaml'
        path.write_text(f'duration_s: {seconds}\n'
                        'ground_motion: {kind: elcentro, peak_m_s2: 1.0}\n'
                        'sensor_noise: {std_m_s: 1.0e-4, seed: 1}\n')
        run = simulate(load_parameters(), load_scenario(path))
    p, m = run.measurement.shape[1], run.command.shape[1]
    measurement = cdr.JointStateEncoder(contract.story_names(p), n_velocity=p)
    command = cdr.JointStateEncoder(contract.damper_names(m), n_effort=m)
    ts_ns = contract.sample_time_ns(float(np.diff(run.time_s[:2])[0]))
    return ([measurement.encode(k * ts_ns, velocity=y.tolist())
             for k, y in enumerate(run.measurement)],
            [command.encode(k * ts_ns, effort=u.tolist()) for k, u in enumerate(run.command)])


def _supervisor_input_calls(on: dict, measurement: bytes, command: bytes) -> tuple:
    """The calls of a supervisor's measurement and command subscriptions, those it has
    (none where the residuals carry y_k and u_k)."""
    from sil_common import contract
    return tuple((on[topic], data) for topic, data in ((contract.MEASUREMENT, measurement),
                                                       (contract.COMMAND, command))
                 if topic in on)


def _subscription_callbacks(node) -> dict[str, object]:
    """topic -> the raw callback the node subscribed with."""
    return {s.topic_name: s.callback for s in node.subscriptions}


def _sink_publishers(node, attributes: tuple[str, ...]) -> BytesSink:
    """Replace the node's publisher attributes (a publisher, a list of them, or a bound
    publish function) with one sink."""
    sink = BytesSink()
    for name in attributes:
        value = getattr(node, name, None)
        if isinstance(value, list):
            setattr(node, name, [sink] * len(value))
        elif callable(value) and not hasattr(value, 'publish'):
            setattr(node, name, sink.publish)
        elif value is not None:
            setattr(node, name, sink)
    return sink


def _timed(calls) -> float:
    start = time.thread_time()
    for callback, data in calls:
        callback(data)
    return time.thread_time() - start


def measure(seconds: float, rounds: int) -> dict:
    """{node: (best us per sample, digest of what it published)} in this checkout."""
    import rclpy

    from sil_common import contract
    from sil_common.parameters import default_parameter_file
    measurements, commands = _inputs(seconds)
    samples = len(measurements)
    rclpy.init(args=['--ros-args', '--params-file', str(default_parameter_file())])
    results = {}
    try:
        from rclpy.parameter import Parameter

        from fdi_supervisor.nodes.supervisor import SupervisorNode
        from lqr_controller.nodes.controller import ControllerNode
        from sil_bag.nodes.recorder import Recorder
        from uio_bank.nodes.bank import UioBankNode
        residuals = []

        def compiled_cores(on: bool) -> dict:
            # a node's compiled twin (compiled_cores; a checkout without it ignores the
            # parameter: its Python node again)
            return {'parameter_overrides': [Parameter('compiled_cores', Parameter.Type.BOOL,
                                                      True)]} if on else {}

        def controller(compiled: bool = False):
            node = ControllerNode(**compiled_cores(compiled))
            sink = _sink_publishers(node, ('publisher', 'publish_command'))
            on = _subscription_callbacks(node)[contract.MEASUREMENT]
            return node, sink, [(on, d) for d in measurements]

        def bank(compiled: bool = False):
            node = UioBankNode(**compiled_cores(compiled))
            sink = _sink_publishers(node, ('publishers_', 'publish_residuals'))
            on = _subscription_callbacks(node)
            calls = [c for y, u in zip(measurements, commands, strict=True)
                     for c in ((on[contract.MEASUREMENT], y), (on[contract.COMMAND], u))]
            return node, sink, calls

        def supervisor(compiled: bool = False):
            node = SupervisorNode(**compiled_cores(compiled))
            sink = _sink_publishers(node, ('publisher', 'publish_diagnosis'))
            on = _subscription_callbacks(node)
            calls = [c for r, y, u in zip(residuals, measurements, commands, strict=True)
                     for c in ((on[contract.RESIDUALS], r), *_supervisor_input_calls(on, y, u))]
            return node, sink, calls

        def recorder():
            import tempfile
            node = Recorder(Path(tempfile.mkdtemp(prefix='bench_node_python_')) / 'bag',
                            None, overwrite=False)
            on = _subscription_callbacks(node)
            calls = [c for r, y, u in zip(residuals, measurements, commands, strict=True)
                     for c in ((on[contract.MEASUREMENT], y), (on[contract.COMMAND], u),
                               (on[contract.RESIDUALS], r))]
            sink = BytesSink()
            calls.append((lambda _: None, b''))
            return node, sink, calls

        def lossy_supervisor():
            # every other residual message lost (an overloaded bank): each complete sample
            # drops the incomplete one before it, the skipped-messages warning path
            node = SupervisorNode()
            sink = _sink_publishers(node, ('publisher', 'publish_diagnosis'))
            on = _subscription_callbacks(node)
            calls = [c for k, (r, y, u) in enumerate(zip(residuals, measurements, commands,
                                                         strict=True))
                     for c in ((on[contract.RESIDUALS], r),) * (k % 2 == 0)
                     + _supervisor_input_calls(on, y, u)]
            return node, sink, calls

        for name, make in (('controller', controller),
                           ('controller, compiled', lambda: controller(compiled=True)),
                           ('uio_bank', bank), ('uio_bank, compiled', lambda: bank(compiled=True)),
                           ('supervisor', supervisor),
                           ('supervisor, compiled', lambda: supervisor(compiled=True)),
                           ('recorder', recorder),
                           ('supervisor, lossy', lossy_supervisor)):
            best = float('inf')
            for _ in range(rounds):
                node, sink, calls = make()
                best = min(best, _timed(calls))
                if name == 'recorder':
                    node.batch.clear()       # timing only: nothing written
                    node.writer.close()
                node.destroy_node()
            if name == 'uio_bank':
                residuals = sink.messages
            results[name] = (best / samples * 1e6, sink.digest.hexdigest()[:16],
                             len(sink.messages))
    finally:
        rclpy.try_shutdown()
    return results


def _run_checkout(checkout: Path, seconds: float, rounds: int) -> dict:
    command = (f'source {checkout}/scripts/env.sh >/dev/null && '
               f'python {ROOT}/benchmarks/bench_node_python.py --child '
               f'--seconds {seconds} --rounds {rounds}')
    env = dict(os.environ)
    env.pop('PYTHONPATH', None)
    result = subprocess.run(['bash', '-c', command], capture_output=True, text=True, env=env,
                            cwd=checkout, timeout=600)
    if result.returncode != 0:
        raise SystemExit(f'error: benchmark in {checkout} failed:\n{result.stderr[-3000:]}')
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='El Centro record (s)')
    parser.add_argument('--rounds', type=int, default=3, help='timings per node (best kept)')
    parser.add_argument('--baseline', type=Path, default=None,
                        help='another checkout to measure alternately, side by side')
    parser.add_argument('--child', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if args.child:
        print(json.dumps(measure(args.seconds, args.rounds)))
        return 0
    checkouts = {'this': ROOT} | ({'baseline': args.baseline.resolve()} if args.baseline
                                 else {})
    best: dict[str, dict] = {}
    for _ in range(2 if args.baseline else 1):          # A B A B: the load drifts
        for label, checkout in checkouts.items():
            load = os.getloadavg()[0]
            figures = _run_checkout(checkout, args.seconds, args.rounds)
            print(f'[bench] {label} ({checkout}), load {load:.1f}: ' + ', '.join(
                f'{n} {figures[n][0]:.1f} us' for n in NODES), flush=True)
            for node, value in figures.items():
                kept = best.setdefault(label, {}).get(node)
                if kept is None or value[0] < kept[0]:
                    best[label][node] = value
    print(f'\nnode Python per sample (main-thread CPU, us, best of runs), El Centro '
          f'{args.seconds:g} s, no DDS; digest of the bytes published')
    header = f'{"node":<24}' + ''.join(f'{label:>12}' for label in checkouts)
    print(header + ('      ratio  same bytes' if args.baseline else '   digest'))
    for node in NODES:
        line = f'{node:<24}' + ''.join(f'{best[label][node][0]:12.1f}' for label in checkouts)
        if args.baseline:
            this, base = best['this'][node], best['baseline'][node]
            same = 'yes' if this[1:] == base[1:] else f'NO ({this[1]} vs {base[1]})'
            line += f'  {base[0] / this[0]:8.2f}x  {same}'
        else:
            line += f'   {best["this"][node][1]} ({best["this"][node][2]} messages)'
        print(line)
    for twins in ('', ', compiled'):
        healthy = [f'{node}{twins}' for node in ('controller', 'uio_bank', 'supervisor')]
        total = {label: sum(best[label][n][0] for n in healthy + ['recorder'])
                 for label in checkouts}
        print(f'{"sum (healthy" + twins + ")":<24}'
              + ''.join(f'{total[label]:12.1f}' for label in checkouts)
              + (f'  {total["baseline"] / total["this"]:8.2f}x' if args.baseline else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
