"""Cost of the UIO bank: per-sample step, batch over a 40 s record, and the node.

    python benchmarks/bench_uio.py [--seconds 40] [--bank paper|robust]

Prints, side by side: design time; ResidualBank.step and run_bank in us/sample and as a
multiple of real time (Ts = 1 ms; target: batch >= 1000x); the node callback (the CDR
bytes of a measurement and a command in, as its raw subscriptions take them -> pair ->
step -> the one /uio/residuals message published, no subscriber) and the node end to end
over DDS in this process (feeder -> node -> collector of /uio/residuals), in us/sample
(target well under 1 ms).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if 'ROS_DOMAIN_ID' not in os.environ:
    os.environ['ROS_DOMAIN_ID'] = str(np.random.default_rng().integers(101, 200))

from sil_common.model import load_model  # noqa: E402
from sil_common.parameters import default_parameter_file, load_parameters  # noqa: E402
from uio_bank.bank import design_bank  # noqa: E402
from uio_bank.runtime import ResidualBank, run_bank  # noqa: E402


def best_of(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def node_costs(params_file: Path, kind: str, y: np.ndarray, u: np.ndarray, samples: int):
    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
    from ros_harness import Collector, spin_until

    from sil_common import cdr, contract
    from sil_common.ros import SAMPLE_QOS, make_executor
    from uio_bank.nodes.bank import UioBankNode
    rclpy.init(args=['--ros-args', '--params-file', str(params_file), '-p', f'uio.bank:={kind}'])
    try:
        ts_ns = 1_000_000
        stories, dampers = contract.story_names(3), contract.damper_names(3)
        measurements = [contract.joint_state(k * ts_ns, stories, velocity=y[k])
                        for k in range(samples)]
        commands = [contract.joint_state(k * ts_ns, dampers, effort=u[k])
                    for k in range(samples)]
        # 1. callback cost: the CDR bytes handed to the node's raw-subscription callback
        node = UioBankNode()
        measurement_bytes = [serialize_message(m) for m in measurements]
        command_bytes = [serialize_message(c) for c in commands]
        if cdr.joint_state_arrays(measurement_bytes[0], ('velocity',))[2] is not None:
            raise RuntimeError('bench_uio: the measurement bytes do not decode')
        start = time.perf_counter()
        for m, c in zip(measurement_bytes, command_bytes, strict=True):
            node.on_bytes(m, 'velocity', True)
            node.on_bytes(c, 'effort', False)
        callback_us = (time.perf_counter() - start) / samples * 1e6
        node.destroy_node()
        # 2. end to end over DDS: feeder -> node -> collector of the one residuals topic
        executor = make_executor()
        node = UioBankNode()
        feeder = rclpy.create_node('bench_uio_feeder')
        pub_y = feeder.create_publisher(JointState, contract.MEASUREMENT, SAMPLE_QOS)
        pub_u = feeder.create_publisher(JointState, contract.COMMAND, SAMPLE_QOS)
        topics = [contract.RESIDUALS]
        collector = Collector({t: JointState for t in topics}, 'bench_uio_collector')
        for n in (node, feeder, collector):
            executor.add_node(n)
        spin_until(executor, lambda: pub_y.get_subscription_count() >= 1
                   and pub_u.get_subscription_count() >= 1
                   and all(collector.count_publishers(t) >= 1 for t in topics))
        start = time.perf_counter()
        chunk = 200   # stay inside the depth-1000 queues
        for first in range(0, samples, chunk):
            for k in range(first, min(first + chunk, samples)):
                pub_y.publish(measurements[k])
                pub_u.publish(commands[k])
            target = min(first + chunk, samples)
            spin_until(executor, lambda target=target: all(
                len(collector.messages[t]) >= target for t in topics), timeout_s=60)
        end_to_end_us = (time.perf_counter() - start) / samples * 1e6
        for n in (collector, feeder, node):
            n.destroy_node()
        executor.shutdown(timeout_sec=1.0)
    finally:
        rclpy.try_shutdown()
    return callback_us, end_to_end_us


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=40.0, help='record length (s)')
    parser.add_argument('--bank', choices=('paper', 'robust'), default=None)
    parser.add_argument('--node-samples', type=int, default=2000)
    args = parser.parse_args()
    params = load_parameters()
    kinds = (args.bank,) if args.bank else ('paper', 'robust')
    _, model = load_model(params)
    ts = model.sample_time
    n = int(round(args.seconds / ts))
    rng = np.random.default_rng(0)
    y = 1e-2 * rng.standard_normal((n, 3))
    u = 1e4 * rng.standard_normal((n, 3))
    rows = []
    for kind in kinds:
        kind_params = dict(params, **{'uio.bank': kind})
        design_s = best_of(lambda kind_params=kind_params: design_bank(model, kind_params), 1)
        bank = design_bank(model, kind_params)
        runner = ResidualBank(bank)
        steps = min(n, 20000)

        def step_all(runner=runner, steps=steps):
            runner.reset()
            for k in range(steps):
                runner.step(y[k], u[k])

        step_us = best_of(step_all, 3) / steps * 1e6
        batch_s = best_of(lambda bank=bank: run_bank(bank, y, u), 5)
        callback_us, e2e_us = node_costs(default_parameter_file(), kind, y, u,
                                         args.node_samples)
        rows.append((kind, runner.order, design_s, step_us, batch_s / n * 1e6,
                     args.seconds / batch_s, callback_us, e2e_us))
    print(f'UIO bank cost, {args.seconds:g} s record at Ts = {ts * 1e3:g} ms '
          f'({n} samples), {os.cpu_count()} cores')
    header = ('bank', 'states', 'design s', 'step us/sample', 'batch us/sample',
              'batch x real time', 'node callback us/sample', 'node end-to-end us/sample')
    print(' | '.join(header))
    for kind, order, design_s, step_us, batch_us, speed, cb_us, e2e_us in rows:
        print(f'{kind} | {order} | {design_s:.2f} | {step_us:.2f} | {batch_us:.3f} | '
              f'{speed:.0f}x | {cb_us:.0f} | {e2e_us:.0f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
