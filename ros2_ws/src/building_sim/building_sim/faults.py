"""Sensor, damper and load-cell fault injection, sample by sample.

A sensor fault changes what sensor j reports, y_j; an actuator fault changes the force
damper i really applies given its command u_i (or, with MR dampers, the damper itself);
a load-cell fault changes the damper force load cell i reports. Kinds and the meaning of
``magnitude``:

========== ======================= ========================================================
target     kind                    effect from ``start_s`` until ``end_s`` (if given)
========== ======================= ========================================================
sensor     bias                    y_j + magnitude (m/s); the paper's step fault
sensor     drift                   y_j + magnitude * (t - start_s) (magnitude in m/s per s)
sensor     gain                    magnitude * y_j (e.g. 0.5 halves the reading)
sensor     stuck                   y_j frozen at its last value before the fault
sensor     intermittent            bias of ``magnitude`` during the first ``duty`` fraction
                                   of every ``period_s``
actuator   additive                u_i + magnitude (N); the paper's step fault
actuator   loss_of_effectiveness   (1 - magnitude) * u_i, magnitude in [0, 1]
actuator   stuck                   force frozen at the last applied value before the fault
actuator   mr_degradation          MR only: the field-dependent parts of alpha, c0, c1 scaled
                                   by (1 - magnitude), magnitude in [0, 1] (the fraction of
                                   the field-dependent force lost)
actuator   driver_failure          MR only: the current driver outputs 0 V (passive-off)
actuator   stuck_voltage           MR only: the driver outputs ``magnitude`` V whatever the
                                   command (e.g. V_max: passive-on)
load_cell  bias, drift, gain,      MR only: as for a sensor, on the reported damper force
           stuck, intermittent     (magnitude in N, N/s for drift)
========== ======================= ========================================================

The damper of story i keeps the name ``actuator_i`` (the contract's status names); its
load cell is ``load_cell_i``. The force kinds (additive, loss_of_effectiveness, stuck) act
on the force applied to the building with either actuator, and a load cell reads the
force really applied (it is in series with the damper).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

SENSOR_KINDS = ('bias', 'drift', 'gain', 'stuck', 'intermittent')
FORCE_KINDS = ('additive', 'loss_of_effectiveness', 'stuck')
MR_KINDS = ('mr_degradation', 'driver_failure', 'stuck_voltage')
ACTUATOR_KINDS = FORCE_KINDS + MR_KINDS
LOAD_CELL_KINDS = SENSOR_KINDS
KINDS = {'sensor': SENSOR_KINDS, 'actuator': ACTUATOR_KINDS, 'load_cell': LOAD_CELL_KINDS}
NO_MAGNITUDE_KINDS = ('stuck', 'driver_failure')   # every other kind needs a magnitude


@dataclass(frozen=True)
class Fault:
    component: str                 # 'sensor_j', 'actuator_i' or 'load_cell_i', from 1
    kind: str
    start_s: float
    magnitude: float = 0.0
    end_s: float | None = None
    period_s: float = 1.0          # intermittent only
    duty: float = 0.5              # intermittent only

    @property
    def target(self) -> str:
        """'sensor', 'actuator' or 'load_cell'."""
        return self.component.rsplit('_', 1)[0]

    @property
    def index(self) -> int:
        """Zero-based index of the sensor, damper or load cell."""
        return int(self.component.rsplit('_', 1)[1]) - 1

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
    """Applies a list of faults to measurements, commands and dampers, one sample at a time.

    Stateful only for the ``stuck`` kinds, which remember the last healthy value.
    """

    def __init__(self, faults: Sequence[Fault], n_stories: int, n_dampers: int):
        self.faults = tuple(faults)
        for fault in self.faults:
            limit = n_stories if fault.target == 'sensor' else n_dampers
            if not 0 <= fault.index < limit:
                raise ValueError(f'fault component {fault.component}: the building has '
                                 f'{limit} {fault.target}s')
        self._last = {'sensor': np.zeros(n_stories), 'load_cell': np.zeros(n_dampers)}
        self._stuck: dict[str, dict[int, float]] = {'sensor': {}, 'load_cell': {}}
        self._last_force = np.zeros(n_dampers)
        self._stuck_force: dict[int, float] = {}

    def measure(self, time_s: float, measurement: np.ndarray) -> np.ndarray:
        """What the sensors report at ``time_s`` given the healthy (noisy) ``measurement``."""
        return self._report('sensor', time_s, measurement)

    def measure_force(self, time_s: float, force: np.ndarray) -> np.ndarray:
        """What the load cells report at ``time_s`` given the healthy (noisy) ``force``."""
        return self._report('load_cell', time_s, force)

    def _report(self, target: str, time_s: float, healthy: np.ndarray) -> np.ndarray:
        reported = np.array(healthy, dtype=float)
        stuck = self._stuck[target]
        for fault in self.faults:
            if fault.target != target:
                continue
            j = fault.index
            if not fault.active(time_s):
                if fault.kind == 'stuck':
                    stuck.pop(j, None)
                continue
            if fault.kind in ('bias', 'intermittent'):
                reported[j] += fault.magnitude
            elif fault.kind == 'drift':
                reported[j] += fault.magnitude * (time_s - fault.start_s)
            elif fault.kind == 'gain':
                reported[j] *= fault.magnitude
            elif fault.kind == 'stuck':
                reported[j] = stuck.setdefault(j, self._last[target][j])
        self._last[target] = reported
        return reported

    def actuate(self, time_s: float, command: np.ndarray) -> np.ndarray:
        """The forces the dampers really apply at ``time_s`` given the ``command`` (N)."""
        applied = np.array(command, dtype=float)
        for fault in self.faults:
            if fault.target != 'actuator' or fault.kind not in FORCE_KINDS:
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

    def drive(self, time_s: float, voltage: np.ndarray) -> np.ndarray:
        """The voltages the current drivers really output at ``time_s`` given the commanded
        ``voltage`` (V): 0 for a failed driver, the stuck value for a stuck one."""
        output = np.array(voltage, dtype=float)
        for fault in self.faults:
            if fault.target == 'actuator' and fault.active(time_s):
                if fault.kind == 'driver_failure':
                    output[fault.index] = 0.0
                elif fault.kind == 'stuck_voltage':
                    output[fault.index] = fault.magnitude
        return output

    def field_scale(self, time_s: float, n_dampers: int) -> np.ndarray:
        """Per damper, the factor of the field-dependent parts of alpha, c0 and c1 at
        ``time_s``: 1 healthy, the product of (1 - magnitude) of its active degradations."""
        scale = np.ones(n_dampers)
        for fault in self.faults:
            if fault.kind == 'mr_degradation' and fault.active(time_s):
                scale[fault.index] *= 1.0 - fault.magnitude
        return scale

    def truth(self, time_s: float) -> dict[str, bool]:
        """Component name -> faulty at ``time_s`` (for /building/fault_truth)."""
        faulty: dict[str, bool] = {}
        for fault in self.faults:
            faulty[fault.component] = faulty.get(fault.component, False) or fault.present(time_s)
        return faulty
