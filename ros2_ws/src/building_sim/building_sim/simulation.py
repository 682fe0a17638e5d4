"""The simulated building, one sample at a time, and an offline run of a whole record.

:class:`BuildingSimulator` is what the simulator node steps; :func:`simulate` runs the same
object with a given command law in a plain loop, so a run over topics and an offline run
compute exactly the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from building_sim.faults import FaultInjector
from building_sim.scenario import Scenario
from sil_common.contract import component_names, sample_time_ns
from sil_common.model import BuildingModel, discretise, load_model


@dataclass(frozen=True)
class Sample:
    """What the building shows at sample k (t_k = k Ts)."""

    index: int
    time_ns: int
    measurement: np.ndarray        # reported inter-story velocities (m/s): noise + faults
    state: np.ndarray              # true [drifts (m), inter-story velocities (m/s)]
    ground_acceleration: float     # m/s^2


class BuildingSimulator:
    """The plant of a scenario: x_{k+1} = A x_k + B f(u_k) + B_d a_g,k, y_k = C x_k + noise.

    The plant uses the scenario's model mismatch (scaled K and C); the monitor and the
    controller keep the nominal model of the parameter file.
    """

    def __init__(self, params: Mapping[str, Any], scenario: Scenario):
        nominal, nominal_discrete = load_model(params)
        mismatch = scenario.model_mismatch
        self.model: BuildingModel = nominal.scaled(mismatch.stiffness_scale,
                                                   mismatch.damping_scale)
        self.plant = discretise(self.model, nominal_discrete.sample_time)
        self.scenario = scenario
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
        except MemoryError:
            raise ValueError(f'duration_s = {scenario.duration_s:g} s ({self.n_samples} '
                             'samples) does not fit in memory') from None
        self.components = component_names(self.model.n_stories, self.model.n_dampers)
        self.reset()

    def reset(self) -> None:
        self.index = 0
        self.state = np.zeros(self.plant.n_states)
        self.faults = FaultInjector(self.scenario.faults, self.model.n_stories,
                                    self.model.n_dampers)
        self.applied_force = np.zeros(self.plant.n_inputs)
        self._measured = False

    @property
    def done(self) -> bool:
        return self.index >= self.n_samples

    def time_s(self, index: int | None = None) -> float:
        return (self.index if index is None else index) * self.sample_time_s

    def sample(self) -> Sample:
        """Measure sample k (call once per sample, before :meth:`advance`)."""
        k = self.index
        clean = self.plant.C @ self.state + self.noise[k]
        measurement = self.faults.measure(self.time_s(k), clean)
        self._measured = True
        return Sample(k, k * self.sample_time_ns, measurement, self.state.copy(),
                      float(self.ground_acceleration[k]))

    def advance(self, command: np.ndarray) -> np.ndarray:
        """Apply the command answering sample k over [t_k, t_k+1); returns the real forces."""
        if not self._measured:
            raise RuntimeError('advance() before sample(): every sample is measured first')
        k = self.index
        self.applied_force = self.faults.actuate(self.time_s(k), np.asarray(command, float))
        self.state = (self.plant.A @ self.state + self.plant.B @ self.applied_force
                      + self.plant.B_d[:, 0] * self.ground_acceleration[k])
        self.index += 1
        self._measured = False
        if not np.all(np.isfinite(self.state)):
            raise PlantDivergedError(
                f'the plant state is not finite after t = {self.time_s(k):.3f} s (applied '
                f'forces {self.applied_force} N): a fault magnitude or a command too large '
                'for float64')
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
    command: np.ndarray                # (N, m) commanded forces, N
    applied_force: np.ndarray          # (N, m) forces really applied, N
    state: np.ndarray                  # (N, 2n) true state at t_k
    ground_acceleration: np.ndarray    # (N,) m/s^2
    fault_active: dict[str, np.ndarray]  # component -> (N,) bool


def simulate(params: Mapping[str, Any], scenario: Scenario,
             command: Callable[[np.ndarray], np.ndarray]) -> SimulationRecord:
    """Run a scenario offline with ``command`` (a function y_k -> u_k, e.g. a controller's
    ``step``, or zero for the uncontrolled building) closing the loop.

    The plant package knows no controller: ``fdi_evaluation.closed_loop.simulate`` closes
    the loop with the LQR of the parameter file.
    """
    simulator = BuildingSimulator(params, scenario)
    n, m = simulator.model.n_stories, simulator.model.n_dampers
    count = simulator.n_samples
    measurement = np.empty((count, n))
    commands = np.empty((count, m))
    applied = np.empty((count, m))
    states = np.empty((count, 2 * n))
    truth = {name: np.zeros(count, bool) for name in simulator.fault_truth(0)}
    while not simulator.done:
        sample = simulator.sample()
        k = sample.index
        for name, active in simulator.fault_truth(k).items():
            truth[name][k] = active
        measurement[k] = sample.measurement
        states[k] = sample.state
        commands[k] = command(sample.measurement)
        applied[k] = simulator.advance(commands[k])
    return SimulationRecord(time_s=np.arange(count) * simulator.sample_time_s,
                            measurement=measurement, command=commands, applied_force=applied,
                            state=states, ground_acceleration=simulator.ground_acceleration,
                            fault_active=truth)
