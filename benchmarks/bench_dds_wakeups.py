#!/usr/bin/env python3
"""Wake-ups of Fast DDS's threads per sample: one reliable 1 kHz writer, readers elsewhere.

    python benchmarks/bench_dds_wakeups.py [--seconds 4] [--readers 1] [--rounds 2] [--json]
    python benchmarks/bench_dds_wakeups.py --depths 1000 100 10 [--seconds 4] [--rounds 2]

A writer process publishes a /building/measurement-sized JointState (CDR bytes) at 1 kHz
(sleep to deadline) with the graph's SAMPLE_QOS (reliable, keep last 1 000, transient
local) to ``--readers`` reader processes (raw subscriptions on sil_common.ros.SampleLoop,
the nodes' loop). From the writer's sample 2 000 on (its history is full: from then on
every sample carries a heartbeat) it counts, for ``--seconds``, the wake-ups (voluntary
context switches) of every thread of every process but their main threads, and the CPU
of each process (all its threads) per sample.

Two profiles, alternated in each of ``--rounds``: the shipped one
(sil_common/config/fastdds_loopback.xml, as scripts/env.sh loads it) and the same without
its two per-sample settings (the writers' nackSupressionDuration, the readers'
heartbeatResponseDelay: Fast DDS's 0 and 5 ms). docs/performance.md "Fewer wake-ups of
Fast DDS's threads".

``--depths N ...``: instead, the shipped profile with the per-sample QoS at each history
depth N (the contract's is 1 000), alternated in each round: the issue's "QoS depth"
lever, measured (docs/performance.md "The history depth").
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOPIC = '/bench_dds_wakeups/measurement'
WARM_SAMPLES = 2000          # the writer's history (1 000) is full well before
TAIL_SAMPLES = 500           # published after the window, so every reader closes its own
PER_SAMPLE_SETTINGS = ('nackSupressionDuration', 'heartbeatResponseDelay')
DEPTH_VARIABLE = 'BENCH_DDS_WAKEUPS_DEPTH'     # the writer's and readers' history depth


def sample_qos():
    """SAMPLE_QOS, at the depth of $BENCH_DDS_WAKEUPS_DEPTH where --depths set it."""
    import copy

    from sil_common.ros import SAMPLE_QOS
    depth = os.environ.get(DEPTH_VARIABLE)
    if depth is None:
        return SAMPLE_QOS
    qos = copy.copy(SAMPLE_QOS)
    qos.depth = int(depth)
    return qos


def thread_wakeups() -> dict[str, int]:
    """Voluntary context switches of this process's threads but the main one, by thread
    name with its number cut (``dds.ev.0`` -> ``dds.ev``, ``dds.shm.123`` -> ``dds.shm``)."""
    counts: dict[str, int] = {}
    for task in Path('/proc/self/task').iterdir():
        if int(task.name) == os.getpid():
            continue
        try:
            name = (task / 'comm').read_text().strip()
            status = (task / 'status').read_text()
        except OSError:                 # the thread ended meanwhile
            continue
        switches = int(status.split('voluntary_ctxt_switches:')[1].split()[0])
        kind = re.sub(r'\.\d+$', '', name)
        counts[kind] = counts.get(kind, 0) + switches
    return counts


def difference(after: dict[str, int], before: dict[str, int]) -> dict[str, int]:
    return {k: v - before.get(k, 0) for k, v in after.items()}


def reader(samples: int) -> None:
    """Count the window's wake-ups from the 2 000th message to the 2 000 + samples-th."""
    import rclpy
    from sensor_msgs.msg import JointState

    from sil_common.ros import SampleLoop

    rclpy.init()
    node = rclpy.create_node(f'bench_dds_wakeups_reader_{os.getpid()}')
    state = {'received': 0, 'start': None, 'result': None}

    def on_message(_data: bytes) -> None:
        state['received'] += 1
        if state['received'] == WARM_SAMPLES:
            state['start'] = (thread_wakeups(), time.process_time())
        elif state['received'] == WARM_SAMPLES + samples:
            wakeups, cpu = state['start']
            state['result'] = {'wakeups': difference(thread_wakeups(), wakeups),
                               'cpu_s': time.process_time() - cpu}

    node.create_subscription(JointState, TOPIC, on_message, sample_qos(), raw=True)
    loop = SampleLoop()
    loop.add_node(node)
    deadline = time.monotonic() + 120.0
    while state['result'] is None and time.monotonic() < deadline:
        loop.spin_once(0.1)
    print(json.dumps(state['result'] or {'error': f'{state["received"]} messages'}), flush=True)
    loop.shutdown()
    node.destroy_node()
    rclpy.shutdown()


def writer(samples: int, readers: int) -> None:
    """Publish at 1 kHz to ``readers`` reader processes; print the window's figures."""
    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('bench_dds_wakeups_writer')
    publisher = node.create_publisher(JointState, TOPIC, sample_qos())
    children = [subprocess.Popen([sys.executable, __file__, '--reader', str(samples)],
                                 stdout=subprocess.PIPE, text=True) for _ in range(readers)]
    wait_until = time.monotonic() + 30.0
    while publisher.get_subscription_count() < readers and time.monotonic() < wait_until:
        time.sleep(0.02)
    if publisher.get_subscription_count() < readers:
        sys.exit(f'bench_dds_wakeups: {publisher.get_subscription_count()} of {readers} '
                 'readers matched in 30 s')
    time.sleep(0.5)         # the readers' side of the match
    data = serialize_message(JointState(name=['story_1', 'story_2', 'story_3'],
                                        velocity=[0.01, 0.02, 0.03]))
    result = {}
    due = time.monotonic()
    for k in range(1, WARM_SAMPLES + samples + TAIL_SAMPLES + 1):
        due += 1e-3
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        publisher.publish(data)
        if k == WARM_SAMPLES:
            start = (thread_wakeups(), time.process_time(), time.monotonic())
        elif k == WARM_SAMPLES + samples:
            wakeups, cpu, wall = start
            result = {'wakeups': difference(thread_wakeups(), wakeups),
                      'cpu_s': time.process_time() - cpu,
                      'rate_hz': samples / (time.monotonic() - wall)}
    outputs = [json.loads(child.communicate(timeout=60)[0].strip().splitlines()[-1])
               for child in children]
    print(json.dumps({'writer': result, 'readers': outputs}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def profile_without_settings(shipped: Path, directory: Path) -> Path:
    """The shipped profile minus its per-sample settings, under the profile's own name
    (the name env.sh and sil_common.ros recognise the profile by)."""
    from sil_common.ros import LOOPBACK_PROFILE
    text = shipped.read_text()
    for setting in PER_SAMPLE_SETTINGS:
        text, found = re.subn(rf'\s*<{setting}>.*?</{setting}>', '', text, flags=re.S)
        if found != 1:
            sys.exit(f'bench_dds_wakeups: {shipped} sets <{setting}> {found} times, not once')
    path = directory / LOOPBACK_PROFILE
    path.write_text(text)
    return path


def run(profile: Path, samples: int, readers: int, depth: int | None = None) -> dict:
    from sil_common.ros import PROFILE_VARIABLES
    env = dict(os.environ, **{name: str(profile) for name in PROFILE_VARIABLES})
    if depth is not None:
        env[DEPTH_VARIABLE] = str(depth)
    result = subprocess.run([sys.executable, __file__, '--writer', str(samples),
                             '--readers', str(readers)], capture_output=True, text=True,
                            env=env, timeout=300)
    if result.returncode != 0:
        sys.exit(f'bench_dds_wakeups: the writer failed ({result.returncode}): '
                 + (result.stderr.strip().splitlines() or ['no output'])[-1])
    return json.loads(result.stdout.strip().splitlines()[-1])


def mean(rows: list[dict], key: str) -> float:
    return sum(row.get(key, 0.0) for row in rows) / len(rows)


def per_sample(figures: dict, samples: int) -> dict:
    """Wake-ups per sample by thread kind, CPU us per sample."""
    out = {f'{k} wake-ups': v / samples for k, v in sorted(figures['wakeups'].items())}
    out['cpu_us'] = figures['cpu_s'] / samples * 1e6
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=4.0, help='measured per run')
    parser.add_argument('--readers', type=int, default=1)
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--json', action='store_true', help='print the figures as JSON')
    parser.add_argument('--depths', type=int, nargs='+', default=None, metavar='N',
                        help='compare these history depths (shipped profile) instead')
    parser.add_argument('--writer', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--reader', type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.reader is not None:
        return reader(args.reader)
    if args.writer is not None:
        return writer(args.writer, args.readers)
    if args.seconds <= 0 or args.readers < 1 or args.rounds < 1:
        parser.error('--seconds must be positive, --readers and --rounds at least 1')
    if args.depths is not None and min(args.depths) < 1:
        parser.error('--depths must be at least 1')
    from sil_common.ros import LOOPBACK_PROFILE, PROFILE_VARIABLES
    shipped = Path(os.environ.get(PROFILE_VARIABLES[0], ''))
    if shipped.name != LOOPBACK_PROFILE or not shipped.is_file():
        sys.exit('bench_dds_wakeups: the shipped profile is not loaded: source scripts/env.sh')
    samples = int(round(args.seconds * 1000))
    rows = []
    with tempfile.TemporaryDirectory() as directory:
        defaults = profile_without_settings(shipped, Path(directory))
        runs = ([('shipped profile', shipped, None),
                 ('Fast DDS per-sample defaults', defaults, None)] if args.depths is None
                else [(f'depth {depth}', shipped, depth) for depth in args.depths])
        for round_ in range(1, args.rounds + 1):
            for label, profile, depth in runs:
                load = os.getloadavg()[0]
                print(f'[bench] round {round_}: {label} (load {load:.1f})', file=sys.stderr,
                      flush=True)
                figures = run(profile, samples, args.readers, depth)
                rows.append({'label': label, 'round': round_, 'load': load,
                             'rate_hz': figures['writer']['rate_hz'],
                             'writer': per_sample(figures['writer'], samples),
                             'readers': [per_sample(r, samples) for r in figures['readers']]})
    if args.json:
        print(json.dumps(rows))
        return
    print(f'\none reliable writer at 1 kHz, {args.readers} reader process(es), '
          f'{args.seconds:g} s per run, {os.cpu_count()} cores; wake-ups of the threads '
          'but the main ones, and CPU of the whole process, per sample')
    print(f'{"profile":<30} {"load":>4} {"Hz":>6} | {"writer: event":>13} {"reception":>9} '
          f'{"CPU us":>7} | {"reader: event":>13} {"reception":>9} {"CPU us":>7}')
    for row in rows:
        w, r = row['writer'], row['readers']
        print(f'{row["label"] + " #" + str(row["round"]):<30} {row["load"]:4.1f} '
              f'{row["rate_hz"]:6.0f} | {w.get("dds.ev wake-ups", 0.0):13.3f} '
              f'{w.get("dds.shm wake-ups", 0.0):9.3f} {w["cpu_us"]:7.1f} | '
              f'{mean(r, "dds.ev wake-ups"):13.3f} {mean(r, "dds.shm wake-ups"):9.3f} '
              f'{mean(r, "cpu_us"):7.1f}')
    print('(event: Fast DDS\'s timed-event thread; reception: its shared-memory reception '
          'thread; readers: the mean over the reader processes)')


if __name__ == '__main__':
    main()
