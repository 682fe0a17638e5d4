"""The offline closed-loop chain, compiled: what campaigns call for thousands of runs.

:func:`run_closed_loop` (or :meth:`FastChain.run`, which keeps the per-parameter set-up
of many runs) gives what ``closed_loop.run`` + ``closed_loop.diagnose`` give, in the
same types: a ``SimulationRecord``, the residuals (N, n_obs, p) and a
``DiagnosisRecord``. The graph's nodes and ``closed_loop`` keep calling the per-sample
Python cores; this path runs the same recursions as numba loops
(:mod:`fdi_evaluation.fast_kernels`) and the supervisor's decisions only where they can
change (:mod:`fdi_evaluation.fast_supervisor`).

Equivalence with ``closed_loop`` (tests/test_fast_chain.py, every shipped scenario):
the set-up (ground motion, noise, model mismatch, controller and bank designs, fault
truth) is the cores' own and identical; the per-sample streams agree to rounding (sums
taken in another order: plant streams ~1e-14, residuals ~1e-11, J ~1e-12 of their
largest value; test bound 1e-9); the diagnosis - every sample where a decision
changes, its levels, messages, isolated component and onset - is identical. A J_i
within rounding of its Th_i could in principle alarm on one path and not the other;
that has not happened on any record tested.

Set-up: the first call in a fresh environment compiles the kernels (seconds; cached on
disk, ``cache=True``); a plant that diverges falls back to the Python path, which raises
its ``PlantDivergedError``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from building_sim.faults import Fault
from building_sim.scenario import Scenario
from building_sim.simulation import BuildingSimulator, SimulationRecord
from fdi_evaluation import closed_loop, fast_kernels
from fdi_evaluation.fast_supervisor import supervise_fast
from fdi_supervisor.supervisor import DiagnosisRecord, SupervisorConfig
from lqr_controller.lqr import LqrController
from sil_common.model import load_model

# fault kind -> kernel operation and its per-sample value from (fault, time_s), in the
# terms of building_sim.faults (the table of its module docstring)
_SENSOR_OPERATIONS = {
    'bias': (fast_kernels.ADD, lambda f, t: np.full(t.shape, f.magnitude)),
    'intermittent': (fast_kernels.ADD, lambda f, t: np.full(t.shape, f.magnitude)),
    'drift': (fast_kernels.ADD, lambda f, t: f.magnitude * (t - f.start_s)),
    'gain': (fast_kernels.SCALE, lambda f, t: np.full(t.shape, f.magnitude)),
    'stuck': (fast_kernels.STUCK, None),
}
_ACTUATOR_OPERATIONS = {
    'additive': (fast_kernels.ADD, lambda f, t: np.full(t.shape, f.magnitude)),
    'loss_of_effectiveness': (fast_kernels.SCALE, lambda f, t: np.full(t.shape,
                                                                       1.0 - f.magnitude)),
    'stuck': (fast_kernels.STUCK, None),
}


def fault_active(fault: Fault, time_s: np.ndarray) -> np.ndarray:
    """``Fault.active`` at every time (s) at once: whether it changes the signal."""
    active = time_s >= fault.start_s
    if fault.end_s is not None:
        active &= time_s < fault.end_s
    if fault.kind == 'intermittent':
        # np.remainder is Python's float %, sign of the divisor
        active &= np.remainder((time_s - fault.start_s) / fault.period_s, 1.0) < fault.duty
    return active


def fault_present(fault: Fault, time_s: np.ndarray) -> np.ndarray:
    """``Fault.present`` at every time (s): the component is faulty (whole episode)."""
    present = time_s >= fault.start_s
    return present & (time_s < fault.end_s) if fault.end_s is not None else present


@dataclass(frozen=True)
class FaultTable:
    """The faults of one target as kernel arrays: operation, component index, active
    (n_faults, N) and per-sample value (added, or the factor) (n_faults, N)."""

    kind: np.ndarray
    index: np.ndarray
    active: np.ndarray
    value: np.ndarray


def fault_table(faults: Sequence[Fault], target: str, time_s: np.ndarray) -> FaultTable:
    """The ``target`` ('sensor' or 'actuator') faults of a scenario, in their list order."""
    operations = _SENSOR_OPERATIONS if target == 'sensor' else _ACTUATOR_OPERATIONS
    chosen = [f for f in faults if f.target == target]
    kind = np.array([operations[f.kind][0] for f in chosen], dtype=np.int64)
    index = np.array([f.index for f in chosen], dtype=np.int64)
    active = np.zeros((len(chosen), time_s.size), dtype=np.bool_)
    value = np.zeros((len(chosen), time_s.size))
    for row, fault in enumerate(chosen):
        active[row] = fault_active(fault, time_s)
        make_value = operations[fault.kind][1]
        if make_value is not None:
            value[row] = make_value(fault, time_s)
    return FaultTable(kind, index, active, value)


@dataclass(frozen=True)
class StackedBank:
    """Every observer's generator in one block-diagonal state space, as ResidualBank
    stacks them: observer i's states are ``offsets[i]:offsets[i+1]``."""

    offsets: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    n_observers: int
    n_outputs: int

    @classmethod
    def from_bank(cls, bank) -> StackedBank:
        generators = [o.design.generator for o in bank.observers]
        p, n_w = bank.n_outputs, bank.n_outputs + bank.n_inputs
        orders = [g.order for g in generators]
        offsets = np.concatenate([[0], np.cumsum(orders)]).astype(np.int64)
        n = int(offsets[-1])
        A = np.zeros((n, n))
        B = np.zeros((n, n_w))
        C = np.zeros((len(generators) * p, n))
        for i, g in enumerate(generators):
            a, b = offsets[i], offsets[i + 1]
            A[a:b, a:b] = g.A.reshape(g.order, g.order)
            B[a:b] = g.B.reshape(g.order, n_w)
            C[i * p:(i + 1) * p, a:b] = g.C.reshape(p, g.order)
        D = np.ascontiguousarray(np.vstack([g.D for g in generators]), dtype=float)
        return cls(offsets, A, B, C, D, len(generators), p)


def residuals(stacked: StackedBank, measurement: np.ndarray, command: np.ndarray
              ) -> np.ndarray:
    """(N, n_obs, p) residuals of every observer (m/s): ``run_bank`` to rounding."""
    measurement = np.ascontiguousarray(measurement, dtype=float)
    command = np.ascontiguousarray(command, dtype=float)
    out = np.empty((measurement.shape[0], stacked.n_observers, stacked.n_outputs))
    d_columns = tuple(int(j) for j in np.flatnonzero(np.any(stacked.D != 0, axis=0)))
    kernel = fast_kernels.bank_kernel(tuple(int(o) for o in stacked.offsets),
                                      stacked.n_outputs, command.shape[1], d_columns or (0,))
    kernel(stacked.A, stacked.B, stacked.C, stacked.D, measurement, command, out)
    return out


def _contiguous(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """C-contiguous float64 copies where needed: numba compiles one fast loop for them
    (a strided slice would make it take the generic, several times slower, layout)."""
    return tuple(np.ascontiguousarray(a, dtype=float) for a in arrays)


class ChainRun(NamedTuple):
    """One run of the chain; unpacks as (simulation, residuals, diagnosis)."""

    simulation: SimulationRecord
    residuals: np.ndarray              # (N, n_obs, p) m/s
    diagnosis: DiagnosisRecord

    def run(self) -> closed_loop.Run:
        """The simulation and residuals as ``closed_loop.Run`` (for calibrate_bank etc.)."""
        return closed_loop.Run(self.simulation, self.residuals)


def simulate(params: Mapping[str, Any], scenario: Scenario,
             controller: LqrController | None = None) -> SimulationRecord:
    """``closed_loop.simulate(params, scenario)``: plant, faults and the Kalman + LQR
    controller of the parameters (``controller``: that LqrController, made once)."""
    if controller is None:
        _, model = load_model(params)
        controller = LqrController.from_parameters(params, model)
    plant = BuildingSimulator(params, scenario)   # ground motion, noise, the checks
    count = plant.n_samples
    time_s = np.arange(count) * plant.sample_time_s
    sensors = fault_table(scenario.faults, 'sensor', time_s)
    actuators = fault_table(scenario.faults, 'actuator', time_s)
    n, m = plant.model.n_stories, plant.model.n_dampers
    measurement = np.empty((count, n))
    command = np.empty((count, m))
    applied = np.empty((count, m))
    state = np.empty((count, 2 * n))
    p, model, design = plant.plant, controller.model, controller.design
    kernel = fast_kernels.closed_loop_kernel(2 * n, n, m)
    diverged = kernel(
        *_contiguous(p.A, p.B, p.B_d[:, 0], p.C, model.A, model.B, model.C, design.L,
                     design.K),
        float(design.force_limit_N), *_contiguous(plant.noise, plant.ground_acceleration),
        sensors.kind, sensors.index, sensors.active, sensors.value,
        actuators.kind, actuators.index, actuators.active, actuators.value,
        measurement, state, command, applied)
    if diverged >= 0:
        # the Python path raises the plant's own PlantDivergedError
        return closed_loop.simulate(params, scenario)
    truth = {name: np.zeros(count, bool) for name in plant.components}
    for fault in scenario.faults:
        truth[fault.component] |= fault_present(fault, time_s)
    truth['ground_motion'] = np.asarray(plant.ground_motion_active, dtype=bool)
    return SimulationRecord(time_s=time_s, measurement=measurement, command=command,
                            applied_force=applied, state=state,
                            ground_acceleration=plant.ground_acceleration,
                            fault_active=truth, measured_force=np.zeros((count, 0)))


class FastChain:
    """The compiled chain of one parameter set and bank; :meth:`run` per scenario.

    Holds what every run of a campaign shares: the controller (nominal model and its
    design), the stacked bank and the supervisor configuration (a few ms per run).
    """

    def __init__(self, params: Mapping[str, Any], bank=None,
                 supervisor: SupervisorConfig | None = None):
        """``bank``: the BankDesign (designed from ``params`` if None); ``supervisor``:
        its SupervisorConfig (``closed_loop.supervisor_config(params, bank)`` if None;
        pass one made otherwise, e.g. with the calibration of another directory)."""
        if params.get('building.actuator', 'ideal') != 'ideal':
            raise ValueError('the compiled chain models ideal actuators; run building.actuator: '
                             f'{params["building.actuator"]} through fdi_evaluation.closed_loop')
        self.params = params
        self.bank = closed_loop.design(params) if bank is None else bank
        _, model = load_model(params)
        self.controller = LqrController.from_parameters(params, model)
        self.stacked = StackedBank.from_bank(self.bank)
        self.supervisor = (closed_loop.supervisor_config(params, self.bank)
                           if supervisor is None else supervisor)

    def simulate(self, scenario: Scenario) -> SimulationRecord:
        """``closed_loop.simulate(params, scenario)`` (plant, faults, Kalman + LQR)."""
        return simulate(self.params, scenario, self.controller)

    def residuals(self, measurement: np.ndarray, command: np.ndarray) -> np.ndarray:
        """(N, n_obs, p) residuals of the bank (``closed_loop.residual_array``)."""
        return residuals(self.stacked, measurement, command)

    def diagnose(self, simulation: SimulationRecord, residuals_: np.ndarray) -> DiagnosisRecord:
        """``closed_loop.diagnose`` of a record and its residuals."""
        time_ns = closed_loop.Run(simulation, residuals_).time_ns
        return supervise_fast(self.supervisor, time_ns, residuals_, simulation.measurement,
                              simulation.command)

    def run(self, scenario: Scenario) -> ChainRun:
        simulation = self.simulate(scenario)
        residuals_ = self.residuals(simulation.measurement, simulation.command)
        return ChainRun(simulation, residuals_, self.diagnose(simulation, residuals_))


def run_closed_loop(params: Mapping[str, Any], scenario: Scenario, bank=None,
                    supervisor: SupervisorConfig | None = None) -> ChainRun:
    """One scenario through plant, controller, bank and supervisor: (simulation,
    residuals, diagnosis) as ``closed_loop.run`` + ``closed_loop.diagnose`` give them.

    ``bank``: the BankDesign (``closed_loop.design(params)`` when None, which costs a
    design per call: pass it, or use :class:`FastChain`, for many runs); ``supervisor``:
    as for :class:`FastChain`.
    """
    return FastChain(params, bank, supervisor).run(scenario)
