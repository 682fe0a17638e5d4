"""Sensor and actuator fault injection, sample by sample.

A sensor fault changes what sensor j reports, y_j; an actuator fault changes the force
damper i really applies given its command u_i. Kinds and the meaning of ``magnitude``:

======== ======================= ==========================================================
target   kind                    effect from ``start_s`` until ``end_s`` (if given)
======== ======================= ==========================================================
sensor   bias                    y_j + magnitude (m/s); the paper's step fault
sensor   drift                   y_j + magnitude * (t - start_s) (magnitude in m/s per s)
sensor   gain                    magnitude * y_j (e.g. 0.5 halves the reading)
sensor   stuck                   y_j frozen at its last value before the fault
sensor   intermittent            bias of ``magnitude`` during the first ``duty`` fraction
                                 of every ``period_s``
actuator additive                u_i + magnitude (N); the paper's step fault
actuator loss_of_effectiveness   (1 - magnitude) * u_i, magnitude in [0, 1]
actuator stuck                   force frozen at the last applied value before the fault
======== ======================= ==========================================================
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

SENSOR_KINDS = ('bias', 'drift', 'gain', 'stuck', 'intermittent')
ACTUATOR_KINDS = ('additive', 'loss_of_effectiveness', 'stuck')


@dataclass(frozen=True)
class Fault:
    component: str                 # 'sensor_j' or 'actuator_i', numbered from 1
    kind: str
    start_s: float
    magnitude: float = 0.0
    end_s: float | None = None
    period_s: float = 1.0          # intermittent only
    duty: float = 0.5              # intermittent only

    @property
    def target(self) -> str:
        return self.component.split('_')[0]

    @property
    def index(self) -> int:
        """Zero-based index of the sensor or damper."""
        return int(self.component.split('_')[1]) - 1

    def active(self, time_s: float) -> bool:
        """Whether the fault changes the signal at ``time_s``."""
        if time_s < self.start_s or (self.end_s is not None and time_s >= self.end_s):
            return False
        if self.kind == 'intermittent':
            phase = ((time_s - self.start_s) / self.period_s) % 1.0
            return phase < self.duty
        return True

    def present(self, time_s: float) -> bool:
        """Whether the component is faulty at ``time_s`` (intermittent: the whole episode)."""
        return time_s >= self.start_s and (self.end_s is None or time_s < self.end_s)


class FaultInjector:
    """Applies a list of faults to measurements and commands, one sample at a time.

    Stateful only for the ``stuck`` kinds, which remember the last healthy value.
    """

    def __init__(self, faults: Sequence[Fault], n_stories: int, n_dampers: int):
        self.faults = tuple(faults)
        for fault in self.faults:
            limit = n_stories if fault.target == 'sensor' else n_dampers
            if not 0 <= fault.index < limit:
                raise ValueError(f'fault component {fault.component}: the building has '
                                 f'{limit} {fault.target}s')
        self._last_measurement = np.zeros(n_stories)
        self._last_force = np.zeros(n_dampers)
        self._stuck_measurement: dict[int, float] = {}
        self._stuck_force: dict[int, float] = {}

    def measure(self, time_s: float, measurement: np.ndarray) -> np.ndarray:
        """What the sensors report at ``time_s`` given the healthy (noisy) ``measurement``."""
        reported = np.array(measurement, dtype=float)
        for fault in self.faults:
            if fault.target != 'sensor':
                continue
            j = fault.index
            if not fault.active(time_s):
                if fault.kind == 'stuck':
                    self._stuck_measurement.pop(j, None)
                continue
            if fault.kind in ('bias', 'intermittent'):
                reported[j] += fault.magnitude
            elif fault.kind == 'drift':
                reported[j] += fault.magnitude * (time_s - fault.start_s)
            elif fault.kind == 'gain':
                reported[j] *= fault.magnitude
            elif fault.kind == 'stuck':
                reported[j] = self._stuck_measurement.setdefault(j, self._last_measurement[j])
        self._last_measurement = reported
        return reported

    def actuate(self, time_s: float, command: np.ndarray) -> np.ndarray:
        """The forces the dampers really apply at ``time_s`` given the ``command`` (N)."""
        applied = np.array(command, dtype=float)
        for fault in self.faults:
            if fault.target != 'actuator':
                continue
            i = fault.index
            if not fault.active(time_s):
                if fault.kind == 'stuck':
                    self._stuck_force.pop(i, None)
                continue
            if fault.kind == 'additive':
                applied[i] += fault.magnitude
            elif fault.kind == 'loss_of_effectiveness':
                applied[i] *= 1.0 - fault.magnitude
            elif fault.kind == 'stuck':
                applied[i] = self._stuck_force.setdefault(i, self._last_force[i])
        self._last_force = applied
        return applied

    def truth(self, time_s: float) -> dict[str, bool]:
        """Component name -> faulty at ``time_s`` (for /building/fault_truth)."""
        faulty: dict[str, bool] = {}
        for fault in self.faults:
            faulty[fault.component] = faulty.get(fault.component, False) or fault.present(time_s)
        return faulty
