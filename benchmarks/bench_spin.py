#!/usr/bin/env python3
"""CPU per delivered message of one raw subscriber fed at 1 kHz from another process.

    python benchmarks/bench_spin.py [--seconds 4] [--rounds 2] [--rate 1000] [--only MODE ...]

One publisher process sends a /building/measurement-sized JointState as CDR bytes at
``--rate`` Hz (sleep to deadline, stamped with CLOCK_MONOTONIC) for the whole run; one
subscriber process per loop below takes them (subscribe raw=True, the callback decodes the
message as the controller does) and measures, after a warm-up, the CPU of its whole
process (every thread: Python, rcl, Fast DDS) per message delivered, the messages per wait
and the latency from the publisher's stamp. The loops run one after the other, in
``--rounds`` alternated rounds, so the ratios are read side by side under the same load:

- ``events 0.1``: EventsExecutor ``spin_once(timeout_sec=0.1)`` (every node until now)
- ``events 0``: EventsExecutor ``spin_once(timeout_sec=0)`` in a loop (busy: CPU = wall)
- ``single 0.1``: SingleThreadedExecutor ``spin_once(timeout_sec=0.1)``
- ``waitset``: rclpy's own wait set (``_rclpy.WaitSet``) made once, waited on, then every
  message the subscription holds taken in one go (``handle.take_message(type, raw=True)``)
- ``waitset 2ms``: the same, but at most one wait per 2 ms (it sleeps the rest): messages
  arrive in batches of ~2, each wake-up shared
- ``sample loop``: ``sil_common.ros.SampleLoop``, the loop every node now spins (the wait
  set above with a wake guard condition; timers by deadline, services and QoS events
  polled apart); ``sample 2ms`` with its ``batch_period_s`` at 2 ms
Per thread of the subscriber process: CPU per message of the main (Python) thread and of
the others (Fast DDS reception, shared-memory watchdogs), from /proc/self/task.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOPIC = '/bench_spin/measurement'
MODES = ('events 0.1', 'events 0', 'single 0.1', 'waitset', 'waitset 2ms', 'sample loop',
         'sample 2ms')
WARM_UP_S = 1.0


def publish(rate_hz: float) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    from sil_common import cdr
    from sil_common.ros import SAMPLE_QOS
    rclpy.init()
    node = rclpy.create_node('bench_spin_publisher')
    publisher = node.create_publisher(JointState, TOPIC, SAMPLE_QOS)
    encoder = cdr.JointStateEncoder(['story_1', 'story_2', 'story_3'], n_velocity=3)
    period_ns = int(1e9 / rate_hz)
    deadline = time.monotonic_ns()
    try:
        while True:
            deadline += period_ns
            delay = deadline - time.monotonic_ns()
            if delay > 0:
                time.sleep(delay / 1e9)
            publisher.publish(encoder.encode(time.monotonic_ns(), velocity=[0.1, 0.2, 0.3]))
    except KeyboardInterrupt:
        pass


class Receiver:
    """The subscriber's callback: decode as the controller does, keep the latency."""

    def __init__(self):
        from sil_common import cdr
        self.decode = cdr.joint_state_values
        self.count = 0
        self.latency_ns: list[int] = []
        self.record = False

    def __call__(self, data: bytes) -> None:
        stamp, values, _ = self.decode(data, 'velocity')
        self.count += 1
        if self.record:
            self.latency_ns.append(time.monotonic_ns() - stamp)


def subscribe(mode: str, seconds: float) -> dict:
    import rclpy
    from sensor_msgs.msg import JointState

    from sil_common.ros import SAMPLE_QOS
    rclpy.init()
    node = rclpy.create_node('bench_spin_subscriber')
    receiver = Receiver()
    subscription = node.create_subscription(JointState, TOPIC, receiver, SAMPLE_QOS, raw=True)
    waits = [0]
    if mode in ('events 0.1', 'events 0', 'single 0.1', 'sample loop', 'sample 2ms'):
        if mode.startswith('events'):
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        elif mode == 'single 0.1':
            from rclpy.executors import SingleThreadedExecutor
            executor = SingleThreadedExecutor()
        else:
            from sil_common.ros import SampleLoop
            executor = SampleLoop(batch_period_s=0.002 if mode == 'sample 2ms' else 0.0)
        executor.add_node(node)
        timeout = 0.0 if mode == 'events 0' else 0.1

        def spin():
            waits[0] += 1
            executor.spin_once(timeout_sec=timeout)
    else:
        spin = waitset_loop(node, subscription, receiver, waits,
                            0.002 if mode == 'waitset 2ms' else 0.0)
    deadline = time.monotonic() + 30.0
    while receiver.count == 0 and time.monotonic() < deadline:
        spin()
    end_warm_up = time.monotonic() + WARM_UP_S
    while time.monotonic() < end_warm_up:
        spin()
    threads0 = thread_cpu_s()
    count0, waits0, cpu0, wall0 = receiver.count, waits[0], time.process_time(), time.monotonic()
    receiver.record = True
    end = wall0 + seconds
    while time.monotonic() < end:
        spin()
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    threads = thread_cpu_s()
    main_thread = str(threading.get_native_id())
    main_cpu = threads.get(main_thread, 0.0) - threads0.get(main_thread, 0.0)
    messages, n_waits = receiver.count - count0, waits[0] - waits0
    latency = sorted(receiver.latency_ns)
    return {'mode': mode, 'messages': messages, 'cpu_s': cpu, 'wall_s': wall,
            'main_thread_cpu_s': main_cpu,
            'waits': n_waits, 'latency_p50_ms': latency[len(latency) // 2] / 1e6 if latency
            else None, 'latency_p99_ms': latency[int(len(latency) * 0.99)] / 1e6 if latency
            else None}


def thread_cpu_s() -> dict[str, float]:
    """CPU seconds (user + system) of every thread of this process, by thread id."""
    ticks = os.sysconf('SC_CLK_TCK')
    result = {}
    for task in Path('/proc/self/task').iterdir():
        try:
            fields = (task / 'stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        result[task.name] = (int(fields[11]) + int(fields[12])) / ticks
    return result


def waitset_loop(node, subscription, receiver, waits, batch_period_s: float):
    """The bare loop: one wait set made once, every available message taken per wait;
    with ``batch_period_s`` at most one wait per that period."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    context = rclpy.get_default_context()
    handle, msg_type = subscription.handle, subscription.msg_type
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
    handle.__enter__()      # held for the loop's life, as the executor holds it per wait
    timeout_ns = int(0.1 * 1e9)

    last_wake = [0.0]

    def spin():
        waits[0] += 1
        if batch_period_s:
            idle = last_wake[0] + batch_period_s - time.monotonic()
            if idle > 0:
                time.sleep(idle)
            last_wake[0] = time.monotonic()
        wait_set.clear_entities()
        wait_set.add_subscription(handle)
        wait_set.wait(timeout_ns)
        while True:
            taken = handle.take_message(msg_type, True)
            if taken is None:
                return
            receiver(taken[0])
    return spin


def run_subscriber(mode: str, seconds: float) -> dict:
    command = [sys.executable, __file__, '--role', 'subscribe', '--mode', mode,
               '--seconds', str(seconds)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=seconds + 60)
    lines = [line for line in result.stdout.splitlines() if line.startswith('{')]
    if result.returncode != 0 or not lines:
        print(result.stdout[-2000:], result.stderr[-2000:])
        return {'mode': mode, 'failed': True}
    return json.loads(lines[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=4.0, help='measured per loop and round')
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--rate', type=float, default=1000.0, help='publisher rate (Hz)')
    parser.add_argument('--only', nargs='+', default=None, choices=MODES, metavar='MODE')
    parser.add_argument('--role', choices=('main', 'publish', 'subscribe'), default='main',
                        help=argparse.SUPPRESS)
    parser.add_argument('--mode', default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == 'publish':
        publish(args.rate)
        return
    if args.role == 'subscribe':
        print(json.dumps(subscribe(args.mode, args.seconds)), flush=True)
        return
    modes = args.only or list(MODES)
    publisher = subprocess.Popen([sys.executable, __file__, '--role', 'publish',
                                  '--rate', str(args.rate)])
    rows = []
    try:
        for _ in range(args.rounds):
            for mode in modes:
                load = os.getloadavg()[0]
                row = run_subscriber(mode, args.seconds) | {'load': load}
                rows.append(row)
                print(f'[bench] {mode}: ' + ('FAILED' if row.get('failed') else
                      f'{row["cpu_s"] / max(row["messages"], 1) * 1e6:.0f} us/message'),
                      flush=True)
    finally:
        publisher.send_signal(2)
        publisher.wait(timeout=10)
    print(f'\none raw subscriber at {args.rate:g} Hz from another process, {os.cpu_count()} '
          f'cores, {args.seconds:g} s per loop and round, {args.rounds} rounds')
    print(f'{"loop":<12} {"load":>5} {"msg/s":>7} {"CPU us/msg":>10} {"vs events 0.1":>13} '
          f'{"msg/wait":>8} {"p50 ms":>7} {"p99 ms":>7} {"main thr us/msg":>15}')
    reference = {}
    for i, row in enumerate(rows):
        if not row.get('failed') and row['mode'] == 'events 0.1':
            reference[i // len(modes)] = row['cpu_s'] / max(row['messages'], 1)
    for i, row in enumerate(rows):
        if row.get('failed'):
            print(f'{row["mode"]:<12} FAILED')
            continue
        per_message = row['cpu_s'] / max(row['messages'], 1)
        ratio = reference.get(i // len(modes))
        print(f'{row["mode"]:<12} {row["load"]:5.1f} {row["messages"] / row["wall_s"]:7.0f} '
              f'{per_message * 1e6:10.1f} '
              f'{(f"{ratio / per_message:.2f}x" if ratio else "-"):>13} '
              f'{row["messages"] / max(row["waits"], 1):8.2f} '
              f'{row["latency_p50_ms"] or float("nan"):7.2f} '
              f'{row["latency_p99_ms"] or float("nan"):7.2f} '
              f'{row["main_thread_cpu_s"] / max(row["messages"], 1) * 1e6:15.1f}')


if __name__ == '__main__':
    sys.path.insert(0, str(ROOT / 'ros2_ws' / 'src' / 'sil_common'))
    main()
