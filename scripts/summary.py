"""The end-of-run table: faults injected (scenario) against faults diagnosed (/fdi/diagnosis)."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from building_sim import messages

# DiagnosticStatus levels are one byte (b'\x02') in rclpy; compare them as ints
OK, WARN, ERROR, STALE = (ord(level) for level in (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                                   DiagnosticStatus.ERROR, DiagnosticStatus.STALE))
LEVELS = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


def level_of(status: DiagnosticStatus) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


class DiagnosisWatcher(Node):
    """Keeps, per component, the first sim time it was diagnosed ERROR and its onset."""

    def __init__(self):
        super().__init__('run_summary')
        self.isolated: dict[str, tuple[float, float | None]] = {}   # name -> (time, onset)
        self.last: dict[str, tuple[int, str]] = {}
        self.count = 0
        self.create_subscription(DiagnosticArray, messages.DIAGNOSIS, self.on_diagnosis,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def on_diagnosis(self, msg: DiagnosticArray) -> None:
        self.count += 1
        time_s = messages.stamp_to_ns(msg.header.stamp) / 1e9
        for status in msg.status:
            level = level_of(status)
            self.last[status.name] = (level, status.message)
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
            verdict = 'MISSED'
            cells = (f'{start:12.3f}', f'{"-":>12}', f'{"-":>9}')
        else:
            verdict = 'FALSE ALARM'
            cells = (f'{"-":>12}', f'{found[0]:12.3f}', f'{"-":>9}')
        onset = f'{found[1]:11.3f}' if found and found[1] is not None else f'{"-":>11}'
        print(f'{name:<12} {cells[0]} {cells[1]} {cells[2]} {onset}  {verdict}')
    if not injected and not watcher.isolated:
        print('(no fault injected, none diagnosed)')
    final = watcher.last.get('fdi')
    if final:
        print(f'final summary status: {LEVELS.get(final[0], final[0])} - {final[1]}')
    if bag is not None:
        print(f'bag: {bag}')
