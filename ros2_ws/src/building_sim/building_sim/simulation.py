"""The simulated building, one sample at a time, and an offline run of a whole record.

:class:`BuildingSimulator` is what the simulator node steps; :func:`simulate` runs the same
object with a given command law in a plain loop, so a run over topics and an offline run
compute exactly the same numbers.

Actuators (``building.actuator``): ``ideal`` (the paper) applies the commanded force (N)
exactly; ``mr`` puts an MR damper (sil_common.mr_damper, ``damper.*``) at each damper
location: the command is its voltage (V, clipped to [0, V_max]), the force comes from the
damper model driven by the plant's true drift and inter-story velocity at the damper, and
a load cell per damper measures it.

Timing with MR dampers. The plant is discretised with its inputs held over each sample
period (ZOH), so one force per damper acts over [t_k, t_k+1). It is the damper's force at
t_k, from the damper state and the plant's true state at t_k, and it is what the load
cell reads at t_k (:meth:`BuildingSimulator.sample`): a controller answering sample k
sees the force that is acting. The voltage v_k answering sample k then drives the damper
over [t_k, t_k+1) (:meth:`BuildingSimulator.advance`) while the plant moves to t_k+1; the
damper model is integrated with the drift and velocity interpolated linearly between
t_k and t_k+1. Holding f(t_k) over the period lags the force by half a sample on average
(0.5 ms), small against the current driver's own lag 1/eta = 5.3 ms and the building's
periods (0.2-0.85 s); an average over the period would need the plant's motion before
the force that causes it (an iteration per sample). The dampers' accumulator preload
k1 x0 is taken as balanced by the building's static deflection when the dampers were
installed (the states are deviations from that equilibrium and the load cells are tared
there), so the plant uses x0 = 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from building_sim.faults import MR_KINDS, FaultInjector
from building_sim.scenario import Scenario
from sil_common import mr_damper
from sil_common.contract import component_names, sample_time_ns
from sil_common.model import BuildingModel, discretise, load_model
from sil_common.mr_damper import (
    ACTUATORS,
    damper_kinematics,  # noqa: F401 (re-exported: the plant's G)
)
from sil_common.parameters import compiled_cores, get_str


@dataclass(frozen=True)
class Sample:
    """What the building shows at sample k (t_k = k Ts)."""

    index: int
    time_ns: int
    measurement: np.ndarray        # reported inter-story velocities (m/s): noise + faults
    state: np.ndarray              # true [drifts (m), inter-story velocities (m/s)]
    ground_acceleration: float     # m/s^2
    measured_force: np.ndarray     # (m,) load-cell readings at t_k (N, sign of the input u):
                                   # noise + faults; (0,) with ideal actuators (no load cells)


class BuildingSimulator:
    """The plant of a scenario: x_{k+1} = A x_k + B f(u_k) + B_d a_g,k, y_k = C x_k + noise.

    The plant uses the scenario's model mismatch (scaled K and C); the monitor and the
    controller keep the nominal model of the parameter file. With MR dampers the command
    u_k is the voltages and f is the damper model (module docstring: timing).
    """

    def __init__(self, params: Mapping[str, Any], scenario: Scenario):
        nominal, nominal_discrete = load_model(params)
        mismatch = scenario.model_mismatch
        self.model: BuildingModel = nominal.scaled(mismatch.stiffness_scale,
                                                   mismatch.damping_scale)
        self.plant = discretise(self.model, nominal_discrete.sample_time)
        self.scenario = scenario
        self.actuator = get_str(params, 'building.actuator', ACTUATORS)
        self.mr = self.actuator == 'mr'
        m = self.model.n_dampers
        if self.mr:
            self.damper = mr_damper.DamperSettings.from_parameters(params)
            # the damper model's functions: numpy's, or their compiled twins (compiled_cores)
            self._damper_advance, self._damper_force = mr_damper.model_functions(
                compiled_cores(params))
            # preload balanced at installation (module docstring)
            self.damper_parameters = self.damper.installed
            self.kinematics = damper_kinematics(self.model)
            v_max = self.damper_parameters.voltage_max_V
            for fault in scenario.faults:
                if fault.kind == 'stuck_voltage' and fault.magnitude > v_max:
                    raise ValueError(f'fault {fault.component} stuck_voltage: '
                                     f'{fault.magnitude:g} V is above the damper\'s V_max = '
                                     f'{v_max:g} V')
        else:
            for fault in scenario.faults:
                if fault.target == 'load_cell' or fault.kind in MR_KINDS:
                    raise ValueError(f'fault {fault.component} {fault.kind} needs MR dampers '
                                     '(building.actuator: mr); the ideal actuator has none')
        self.sample_time_s = nominal_discrete.sample_time
        self.sample_time_ns = sample_time_ns(self.sample_time_s)
        self.n_samples = int(round(scenario.duration_s / self.sample_time_s))
        if self.n_samples < 1:
            raise ValueError(f'duration_s = {scenario.duration_s:g} s is shorter than one '
                             f'sample (Ts = {self.sample_time_s:g} s)')
        try:        # the ground motion and the noise of the whole run are drawn up front
            time_s = np.arange(self.n_samples) * self.sample_time_s
            self.ground_acceleration = scenario.ground_motion.acceleration(time_s)
            self.ground_motion_active = scenario.ground_motion.active(time_s)
            rng = np.random.default_rng(scenario.sensor_noise.seed)
            self.noise = scenario.sensor_noise.std_m_s * rng.standard_normal(
                (self.n_samples, self.model.n_stories))
            # drawn after the velocity noise: the same seed gives the same velocity noise
            # with either actuator
            self.load_cell_noise = scenario.sensor_noise.load_cell_std_N * rng.standard_normal(
                (self.n_samples, m)) if self.mr else np.zeros((self.n_samples, 0))
        except MemoryError:
            raise ValueError(f'duration_s = {scenario.duration_s:g} s ({self.n_samples} '
                             'samples) does not fit in memory') from None
        self.components = component_names(self.model.n_stories, m, load_cells=self.mr)
        self.reset()

    def reset(self) -> None:
        self.index = 0
        self.state = np.zeros(self.plant.n_states)
        self.faults = FaultInjector(self.scenario.faults, self.model.n_stories,
                                    self.model.n_dampers)
        self.applied_force = np.zeros(self.plant.n_inputs)
        self.damper_state = mr_damper.rest_state(self.model.n_dampers if self.mr else 0)
        self._motion = self.damper_motion(self.state) if self.mr else None   # at t_k
        self._measured = False

    def damper_motion(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(displacement (m), velocity (m/s)) of every MR damper in the plant ``state``."""
        n = self.model.n_stories
        return self.kinematics @ state[:n], self.kinematics @ state[n:]

    @property
    def done(self) -> bool:
        return self.index >= self.n_samples

    def time_s(self, index: int | None = None) -> float:
        return (self.index if index is None else index) * self.sample_time_s

    def sample(self) -> Sample:
        """Measure sample k (call once per sample, before :meth:`advance`)."""
        k = self.index
        time_s = self.time_s(k)
        clean = self.plant.C @ self.state + self.noise[k]
        measurement = self.faults.measure(time_s, clean)
        measured_force = np.zeros(0)
        if self.mr:         # the force over [t_k, t_k+1) is known now: the damper's at t_k
            x, xdot = self._motion
            self._field_scale = self.faults.field_scale(time_s, self.model.n_dampers)
            force = -self._damper_force(self.damper_parameters, self.damper_state, x, xdot,
                                            self._field_scale)
            self.applied_force = self.faults.actuate(time_s, force)
            measured_force = self.faults.measure_force(
                time_s, self.applied_force + self.load_cell_noise[k])
        self._measured = True
        return Sample(k, k * self.sample_time_ns, measurement, self.state.copy(),
                      float(self.ground_acceleration[k]), measured_force)

    def advance(self, command: np.ndarray) -> np.ndarray:
        """Apply the command answering sample k over [t_k, t_k+1) (forces in N, or with MR
        dampers voltages in V); returns the real forces (N)."""
        if not self._measured:
            raise RuntimeError('advance() before sample(): every sample is measured first')
        k = self.index
        time_s = self.time_s(k)
        if not self.mr:
            self.applied_force = self.faults.actuate(time_s, np.asarray(command, float))
        self.state = (self.plant.A @ self.state + self.plant.B @ self.applied_force
                      + self.plant.B_d[:, 0] * self.ground_acceleration[k])
        if self.mr:
            p = self.damper_parameters
            voltage = self.faults.drive(time_s, np.clip(np.asarray(command, float), 0.0,
                                                        p.voltage_max_V))
            x_start, xdot_start = self._motion
            self._motion = x_end, xdot_end = self.damper_motion(self.state)
            self.damper_state = self._damper_advance(
                p, self.damper_state, x_start, x_end, xdot_start, xdot_end, voltage,
                self.sample_time_s, self.damper.substeps, self._field_scale)
        self.index += 1
        self._measured = False
        # a NaN or inf in the damper state makes the dot products non-finite
        if not (np.all(np.isfinite(self.state)) and (not self.mr or math.isfinite(
                self.damper_state.z_m @ self.damper_state.z_m
                + self.damper_state.y_m @ self.damper_state.y_m))):
            raise PlantDivergedError(
                f'the plant state is not finite after t = {self.time_s(k):.3f} s (applied '
                f'forces {self.applied_force} N): a fault magnitude or a command too large '
                'for float64, or a command that is not a number')
        return self.applied_force

    def fault_truth(self, index: int | None = None) -> dict[str, bool]:
        """Component (and 'ground_motion') -> active at sample ``index``."""
        k = self.index if index is None else index
        truth = dict.fromkeys(self.components, False)
        truth.update(self.faults.truth(self.time_s(k)))
        truth['ground_motion'] = bool(self.ground_motion_active[min(k, self.n_samples - 1)])
        return truth


class PlantDivergedError(ValueError):
    """The simulated state overflowed (inf/NaN): the run cannot go on."""


@dataclass(frozen=True)
class SimulationRecord:
    """A whole closed-loop run, one row per sample."""

    time_s: np.ndarray                 # (N,)
    measurement: np.ndarray            # (N, n) reported velocities, m/s
    command: np.ndarray                # (N, m) commanded forces, N (MR dampers: voltages, V)
    applied_force: np.ndarray          # (N, m) forces really applied, N
    state: np.ndarray                  # (N, 2n) true state at t_k
    ground_acceleration: np.ndarray    # (N,) m/s^2
    fault_active: dict[str, np.ndarray]  # component -> (N,) bool
    measured_force: np.ndarray         # (N, m) load-cell readings, N; (N, 0) ideal actuators
    desired_force: np.ndarray | None = None   # (N, m) MR dampers: the controller's force for
                                              # the record (N; clipped-optimal: f_c); None: ideal

    @property
    def command_force(self) -> np.ndarray:
        """(N, m) the force of ``/control/command`` ``effort`` (N): the commanded force
        with ideal actuators, the desired force with MR dampers."""
        return self.command if self.desired_force is None else self.desired_force


def simulate(params: Mapping[str, Any], scenario: Scenario,
             command: Callable[..., Any], force_feedback: bool = False,
             desired_force: bool = False) -> SimulationRecord:
    """Run a scenario offline with ``command`` (a function y_k -> u_k, e.g. a controller's
    ``step``, or zero for the uncontrolled building) closing the loop; with
    ``force_feedback`` it is called as command(y_k, measured damper forces at k); with
    ``desired_force`` it returns (u_k, the force for the record in N), kept in
    ``SimulationRecord.desired_force``.

    The plant package knows no controller: ``fdi_evaluation.closed_loop.simulate`` closes
    the loop with the controller of the parameter file.
    """
    simulator = BuildingSimulator(params, scenario)
    n, m = simulator.model.n_stories, simulator.model.n_dampers
    count = simulator.n_samples
    measurement = np.empty((count, n))
    commands = np.empty((count, m))
    applied = np.empty((count, m))
    states = np.empty((count, 2 * n))
    measured_force = np.empty((count, m if simulator.mr else 0))
    desired = np.empty((count, m)) if desired_force else None
    truth = {name: np.zeros(count, bool) for name in simulator.fault_truth(0)}
    while not simulator.done:
        sample = simulator.sample()
        k = sample.index
        for name, active in simulator.fault_truth(k).items():
            truth[name][k] = active
        measurement[k] = sample.measurement
        states[k] = sample.state
        measured_force[k] = sample.measured_force
        answer = (command(sample.measurement, sample.measured_force) if force_feedback
                  else command(sample.measurement))
        if desired_force:
            commands[k], desired[k] = answer
        else:
            commands[k] = answer
        applied[k] = simulator.advance(commands[k])
    return SimulationRecord(time_s=np.arange(count) * simulator.sample_time_s,
                            measurement=measurement, command=commands, applied_force=applied,
                            state=states, ground_acceleration=simulator.ground_acceleration,
                            fault_active=truth, measured_force=measured_force,
                            desired_force=desired)
