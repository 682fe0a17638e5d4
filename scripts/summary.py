"""The end-of-run table: faults injected (scenario) against faults diagnosed (/fdi/diagnosis)."""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState

from sil_common import cdr, contract
from sil_common.ros import create_sample_subscription

# DiagnosticStatus levels are one byte (b'\x02') in rclpy; compare them as ints
OK, WARN, ERROR, STALE = (ord(level) for level in (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                                   DiagnosticStatus.ERROR, DiagnosticStatus.STALE))
LEVELS = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


def level_of(status: DiagnosticStatus) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


class DiagnosisWatcher(Node):
    """Keeps, per component, the first sim time it was diagnosed ERROR and its onset.

    With ``measure_latency`` it also listens to the measurements and keeps, for every
    diagnosis, the wall time from receiving the measurement of the same stamp to
    receiving the diagnosis (both in this process).
    """

    def __init__(self, measure_latency: bool = False):
        super().__init__('run_summary')
        self.isolated: dict[str, tuple[float, float | None]] = {}   # name -> (time, onset)
        self.last: dict[str, tuple[int, str]] = {}
        # the supervisor's last decision on data (not its watchdog's STALE after the end)
        self.last_decision: tuple[float, int, str] | None = None
        self.last_time_s: float | None = None   # latest sample time diagnosed (the run's reach)
        self.reached_at: float | None = None    # wall (monotonic) when last_time_s last grew
        self.count = 0
        self.measured_at: dict[int, float] = {}
        self.first_measurement_at: float | None = None   # wall (monotonic) of the run's start
        self.latency_s: list[float] = []
        # through the local bus in the one-process graph (sil_common.ros)
        create_sample_subscription(self, DiagnosticArray, contract.DIAGNOSIS, self.on_diagnosis)
        if measure_latency:   # raw: the probe should cost the graph as little as it can
            create_sample_subscription(self, JointState, contract.MEASUREMENT,
                                       self.on_measurement, raw=True)

    def on_measurement(self, data: bytes) -> None:
        try:
            self.measured_at[cdr.decode_stamp(data)] = now = time.monotonic()
            if self.first_measurement_at is None:
                self.first_measurement_at = now
        except ValueError:
            pass

    def quiet_for(self, seconds: float) -> bool:
        """No diagnosis of a later sample for ``seconds`` (False before the first)."""
        return self.reached_at is not None and time.monotonic() - self.reached_at > seconds

    def latency_percentiles_ms(self) -> tuple[float, float] | None:
        if not self.latency_s:
            return None
        p50, p99 = np.percentile(np.array(self.latency_s) * 1e3, [50, 99])
        return float(p50), float(p99)

    def on_diagnosis(self, msg: DiagnosticArray) -> None:
        self.count += 1
        stamp = contract.stamp_to_ns(msg.header.stamp)
        measured = self.measured_at.pop(stamp, None)
        if measured is not None:
            self.latency_s.append(time.monotonic() - measured)
        while self.measured_at:            # stamps up to this one will not be diagnosed again
            oldest = next(iter(self.measured_at))
            if oldest > stamp:
                break
            del self.measured_at[oldest]
        time_s = stamp / 1e9
        if self.last_time_s is None or time_s > self.last_time_s:
            self.last_time_s, self.reached_at = time_s, time.monotonic()
        for status in msg.status:
            level = level_of(status)
            self.last[status.name] = (level, status.message)
            if status.name == 'fdi' and not status.message.startswith(contract.WATCHDOG_MESSAGES):
                self.last_decision = (time_s, level, status.message)
            if level == ERROR and status.name not in self.isolated \
                    and status.name != 'fdi':
                values = {kv.key: kv.value for kv in status.values}
                try:
                    onset = float(values['onset_time'])
                except (KeyError, ValueError):
                    onset = None
                self.isolated[status.name] = (time_s, onset)


def print_summary(scenario, watcher: DiagnosisWatcher, bag) -> None:
    print()
    print(f'Faults injected vs diagnosed ({watcher.count} diagnosis messages)')
    header = f'{"component":<12} {"injected at":>12} {"isolated at":>12} {"delay":>9} ' \
             f'{"onset est.":>11}  verdict'
    print(header)
    print('-' * len(header))
    injected = {fault.component: fault.start_s for fault in scenario.faults}
    for name in sorted(set(injected) | set(watcher.isolated)):
        start = injected.get(name)
        found = watcher.isolated.get(name)
        if start is not None and found is not None:
            verdict = 'isolated'
            cells = (f'{start:12.3f}', f'{found[0]:12.3f}', f'{found[0] - start:8.3f}s')
        elif start is not None:
            # a run stopped early never reached a later fault: not a miss of the monitor
            reached = watcher.last_time_s is not None and watcher.last_time_s >= start
            verdict = 'MISSED' if reached else (
                'not reached (no diagnosis)' if watcher.last_time_s is None
                else f'not reached (run ended at {watcher.last_time_s:.3f} s)')
            cells = (f'{start:12.3f}', f'{"-":>12}', f'{"-":>9}')
        else:
            verdict = 'FALSE ALARM'
            cells = (f'{"-":>12}', f'{found[0]:12.3f}', f'{"-":>9}')
        onset = f'{found[1]:11.3f}' if found and found[1] is not None else f'{"-":>11}'
        print(f'{name:<12} {cells[0]} {cells[1]} {cells[2]} {onset}  {verdict}')
    if not injected and not watcher.isolated:
        print('(no fault injected, none diagnosed)')
    if watcher.last_decision:
        time_s, level, message = watcher.last_decision
        print(f'last decision (t = {time_s:.3f} s): {LEVELS.get(level, level)} - {message}')
    latency = watcher.latency_percentiles_ms()
    if latency is not None:
        print(f'latency measurement -> diagnosis: p50 {latency[0]:.2f} ms, '
              f'p99 {latency[1]:.2f} ms ({len(watcher.latency_s)} diagnoses)')
    if bag is not None:
        print(f'bag: {bag}')
