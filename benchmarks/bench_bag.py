#!/usr/bin/env python3
"""Benchmark of sil_bag: recorder throughput without loss, and offline analysis of a 40 s bag.

    python benchmarks/bench_bag.py [--rates 1000 2000 3000] [--seconds 5] [--skip-recorder]

1. Recorder: a publisher (this process) sends every topic the recorder records (the
   contract's, /clock aside; the count is printed) at a given sample rate on a
   sleep-to-deadline loop to a recorder subprocess; the recorder's own gap count by stamp
   says whether anything was lost. Printed: offered and achieved rates, messages/s,
   missing samples, recorder CPU.
2. Analysis: a 40 s closed-loop bag of El Centro with a sensor fault (offline cores) is
   written, then read and analysed; printed: write, read (file / decode) and
   recompute times side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 90 + 5))

TICKS = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def bench_recorder(rate: int, seconds: float, workdir: Path) -> dict:
    bag = workdir / f'recorder_{rate}'
    recorder = subprocess.Popen(
        [sys.executable, '-m', 'sil_bag.nodes.recorder', '-o', str(bag)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED='1'))
    try:
        return _offer(recorder, bag, rate, seconds)
    finally:
        if recorder.poll() is None:        # the benchmark failed: no recorder left behind
            recorder.kill()
            recorder.wait()


def _offer(recorder: subprocess.Popen, bag: Path, rate: int, seconds: float) -> dict:
    import rclpy
    from rclpy.duration import Duration

    from sil_bag.synthetic import contract_messages
    from sil_bag.topics import contract_topics, message_class
    from sil_common import contract
    from sil_common.ros import SAMPLE_QOS, make_executor

    types = contract_topics(contract.n_observers(3, 3))   # what the recorder records
    node = rclpy.create_node('bench_publisher')
    executor = make_executor()
    executor.add_node(node)
    publishers = {t: node.create_publisher(message_class(types[t]), t, SAMPLE_QOS)
                  for t in types}
    deadline = time.monotonic() + 30
    while not all(p.get_subscription_count() for p in publishers.values()):
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise RuntimeError('recorder did not subscribe')
    # content fixed, stamps change per sample; the recorded topics only (not /clock)
    template = {t: m for t, m in contract_messages(0, 1_000_000).items() if t in types}
    period_ns = 1_000_000_000 // rate
    n_samples = int(seconds * rate)
    cpu_before = cpu_seconds(recorder.pid)
    start = time.monotonic()
    for k in range(n_samples):
        due = start + k / rate
        pause = due - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        stamp = contract.ns_to_stamp(k * period_ns)
        for topic, message in template.items():
            message.header.stamp = stamp
            publishers[topic].publish(message)
    elapsed = time.monotonic() - start
    for publisher in publishers.values():
        publisher.wait_for_all_acked(Duration(seconds=10))
    cpu = cpu_seconds(recorder.pid) - cpu_before
    recorder.send_signal(signal.SIGINT)
    output, _ = recorder.communicate(timeout=60)
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    gaps = re.search(r'gaps: (none|(\d+) samples missing)', output)
    missing = 0 if gaps and gaps.group(1) == 'none' else int(gaps.group(2)) if gaps else -1
    return {'rate': rate, 'achieved': n_samples / elapsed, 'topics': len(template),
            'messages_per_s': n_samples * len(template) / elapsed, 'missing': missing,
            'cpu_share': cpu / elapsed, 'bag_mb': (bag / f'{bag.name}.mcap').stat().st_size / 1e6}


def bench_analysis(workdir: Path) -> dict:
    from building_sim.scenario import load_scenario
    from fdi_evaluation.bag_analysis import analyze, analyze_bag, load_record
    from fdi_evaluation.closed_loop import design
    from fdi_evaluation.simulated_bag import write_simulated_bag
    from sil_bag.reader import read_bag
    from sil_common.parameters import load_parameters

    params = load_parameters()
    shipped = load_scenario('elcentro_sensor_fault')
    scenario = dataclasses.replace(shipped, duration_s=40.0)
    bag = workdir / 'elcentro_40s'
    start = time.perf_counter()
    write_simulated_bag(bag, params, scenario)
    written = time.perf_counter() - start
    start = time.perf_counter()
    raw = read_bag(bag)
    file_read = time.perf_counter() - start
    start = time.perf_counter()
    record = load_record(bag)
    loaded = time.perf_counter() - start
    start = time.perf_counter()
    bank = design(params)
    designed = time.perf_counter() - start
    start = time.perf_counter()
    analyze(record, params, bank)
    analysed = time.perf_counter() - start
    start = time.perf_counter()
    analyze_bag(bag, params)
    whole = time.perf_counter() - start
    return {'samples': len(record.time_ns),
            'messages': sum(len(t) for t in raw.topics.values()),
            'write': written, 'read_all_topics': file_read, 'load_record': loaded,
            'design': designed, 'analyze': analysed, 'total': whole}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', type=int, nargs='+', default=[1000, 2000, 3000],
                        help='sample rates (samples/s, a message of every recorded topic each)')
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--skip-recorder', action='store_true')
    parser.add_argument('--skip-analysis', action='store_true')
    options = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix='bench_bag_') as directory:
        workdir = Path(directory)
        if not options.skip_recorder:
            import rclpy
            rclpy.init()
            try:
                rows = [bench_recorder(rate, options.seconds, workdir) for rate in options.rates]
            finally:
                rclpy.shutdown()
            print(f'\nrecorder, {options.seconds:g} s per rate, {rows[0]["topics"]} topics per '
                  f'sample (recorder as its own process; {os.cpu_count()} cores)')
            print(f'{"offered (samples/s)":>20} {"achieved":>9} {"messages/s":>11} '
                  f'{"missing":>8} {"recorder CPU":>13} {"MB/s":>6}')
            for r in rows:
                print(f'{r["rate"]:>20} {r["achieved"]:>9.0f} {r["messages_per_s"]:>11.0f} '
                      f'{r["missing"]:>8} {r["cpu_share"] * 100:>12.0f}% '
                      f'{r["bag_mb"] / options.seconds:>6.2f}')
            lossless = [r for r in rows if r['missing'] == 0]
            if lossless:
                best = max(lossless, key=lambda r: r['messages_per_s'])
                print(f'sustained without loss: {best["messages_per_s"]:.0f} messages/s '
                      f'({best["achieved"]:.0f} samples/s of {best["topics"]} topics; the graph '
                      'of the one-node bank sends ~5 000 at 1 kHz: 5 per-sample topics, the '
                      'diagnosis and the fault truth at 10 Hz)')
        if not options.skip_analysis:
            a = bench_analysis(workdir)
            print(f'\noffline analysis of a 40 s, 1 kHz closed-loop bag ({a["samples"]} samples, '
                  f'{a["messages"]} messages)')
            print(f'{"write bag":>10} {"read file":>10} {"load record":>12} {"design bank":>12} '
                  f'{"residuals+diagnoses":>20} {"analyze total":>14} {"target":>7}')
            print(f'{a["write"]:>9.2f}s {a["read_all_topics"]:>9.2f}s {a["load_record"]:>11.2f}s '
                  f'{a["design"]:>11.2f}s {a["analyze"]:>19.2f}s {a["total"]:>13.2f}s '
                  f'{"< 2 s":>7}')
            print(f'(load record: read the 12 monitor topics and decode; the machine load at '
                  f'the time: {os.getloadavg()[0]:.1f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
