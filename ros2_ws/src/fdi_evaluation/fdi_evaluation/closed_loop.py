"""Offline runs of the whole monitor: simulator + LQR + UIO bank + supervisor (no rclpy).

Used by the calibration command, the evaluation benchmark, the bag tools and the tests;
the graph nodes call the same cores one sample at a time, so a lockstep run over topics
and an offline run compute the same numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from building_sim.scenario import Scenario
from building_sim.simulation import SimulationRecord
from building_sim.simulation import simulate as simulate_plant
from fdi_supervisor.calibration import (
    CALIBRATION_SETTINGS,
    Calibration,
    DesignFingerprint,
    Record,
    calibrate,
    calibrate_sequential,
    check_calibration,
)
from fdi_supervisor.supervisor import DiagnosisRecord, SupervisorConfig, supervise
from lqr_controller.command_law import CommandLaw
from sil_common.model import load_model
from sil_common.mr_damper import ACTUATORS
from sil_common.parameters import get_float, get_str
from sil_common.stamps import max_bridged_samples
from uio_bank.bank import BANK_KINDS, bank_from_parameters
from uio_bank.damper_residual import run_damper_residual
from uio_bank.extended import ExtendedDesign, extended_from_parameters, stack_residuals
from uio_bank.runtime import fill_gaps, known_input, run_bank


def simulate(params: Mapping[str, Any], scenario: Scenario,
             command: Callable[[np.ndarray], np.ndarray] | None = None) -> SimulationRecord:
    """Run a scenario in closed loop offline: the controller of the parameters
    (``controller.kind``, lqr_controller.command_law: the controller node's law), or
    ``command`` (a function y -> u, e.g. zero for the uncontrolled building).

    ``lqr`` commands forces to ideal actuators (``building.actuator: ideal``); the others
    command MR dampers' voltages (``building.actuator: mr``): ``clipped_optimal`` (fed
    the load cells' forces), ``passive_off`` (0 V) and ``passive_on`` (V_max); their
    records keep the force for /control/command in ``desired_force``.
    """
    if command is not None:
        return simulate_plant(params, scenario, command)
    _, model = load_model(params)
    law = CommandLaw.from_parameters(params, model)
    if not law.voltages:
        return simulate_plant(params, scenario, law.lqr.step)

    def answer(measurement, measured_force):
        command = law.step(measurement, measured_force)
        return command.voltage_V, command.force_N
    return simulate_plant(params, scenario, answer, force_feedback=True, desired_force=True)


def bank_kind(params: Mapping[str, Any]) -> str:
    """The bank the parameter file selects (``uio.bank``); names the calibration too."""
    return get_str(params, 'uio.bank', BANK_KINDS)


def design(params: Mapping[str, Any]):
    """The BankDesign of the parameters (the same call as the uio_bank node makes); with
    MR dampers (``building.actuator: mr``) the ExtendedDesign: that bank and the
    damper-model residuals (uio_bank.extended)."""
    bank = bank_from_parameters(params)
    if get_str(params, 'building.actuator', ACTUATORS) == 'mr':
        return extended_from_parameters(params, bank)
    return bank


def residual_array(bank, measurement: np.ndarray, command: np.ndarray) -> np.ndarray:
    """Residuals of every observer over a record as one (N, n_obs, p) array."""
    return np.stack(run_bank(bank, measurement, command), axis=1)


def supervisor_input(simulation: SimulationRecord) -> np.ndarray:
    """The known input u of the bank and the supervisor's e_u (N): the commanded forces
    with ideal actuators, the load cells with MR dampers (uio_bank.runtime.known_input)."""
    mr = simulation.measured_force.shape[1] > 0
    return known_input('mr' if mr else 'ideal', simulation.command, simulation.measured_force)


def residuals_of(bank, simulation: SimulationRecord) -> np.ndarray:
    """(N, n_obs, p) residuals of a record: the bank's, and with an ExtendedDesign the
    damper-model residuals stacked after them (uio_bank.extended.stack_residuals)."""
    return monitor_residuals(bank, simulation.measurement, supervisor_input(simulation),
                             simulation.measured_force, simulation.command)


def monitor_residuals(bank, measurement: np.ndarray, known_input: np.ndarray,
                      measured_force: np.ndarray, voltage: np.ndarray,
                      time_ns: np.ndarray | None = None,
                      sample_time_ns: int | None = None) -> np.ndarray:
    """:func:`residuals_of` on arrays (a simulated record's or a bag's): y (N, p) m/s, the
    bank's known input u (N, m) N, and for an ExtendedDesign the load cells (N, m) N and
    the voltage commands (N, m) V of the damper models.

    With the stamps ``time_ns`` (N,) of a record with lost samples (a bag), the gaps are
    bridged as the bank node bridges them (uio_bank.runtime.fill_gaps): the residuals of
    the given samples only. A jump longer than the stamp guard's (sil_common.stamps, 1 s)
    starts a new timeline from the zero state, as the node's pairer does.
    """
    if time_ns is not None and len(time_ns) > 1 \
            and np.any(np.diff(time_ns) > 1.5 * sample_time_ns):
        longest = max_bridged_samples(sample_time_ns)
        timelines = np.flatnonzero(np.diff(time_ns) > (longest + 1) * sample_time_ns) + 1
        pieces = []
        for index in np.split(np.arange(len(time_ns)), timelines):
            rows, filled = fill_gaps(time_ns[index], sample_time_ns, measurement[index],
                                     known_input[index], measured_force[index],
                                     voltage[index])
            pieces.append(monitor_residuals(bank, *filled)[rows])
        return np.concatenate(pieces)
    if not isinstance(bank, ExtendedDesign):
        return residual_array(bank, measurement, known_input)
    damper = run_damper_residual(bank.damper, measurement, measured_force, voltage)
    return stack_residuals(residual_array(bank.bank, measurement, known_input), damper)


@dataclass
class Run:
    """A simulated record with its residuals."""

    simulation: SimulationRecord
    residuals: np.ndarray

    @property
    def time_ns(self) -> np.ndarray:
        return np.round(self.simulation.time_s * 1e9).astype(np.int64)

    def record(self) -> Record:
        return Record(self.residuals, self.simulation.measurement,
                      supervisor_input(self.simulation))


def run(params: Mapping[str, Any], bank, scenario) -> Run:
    simulation = simulate(params, scenario)
    return Run(simulation, residuals_of(bank, simulation))


def calibrate_bank(params: Mapping[str, Any], bank, quiet: list[Run],
                   excited: list[Run]) -> Calibration:
    """The calibration of ``bank`` with the ``supervisor.*`` settings of ``params``, with
    the fingerprint of ``bank`` and those settings attached (what a calibration file holds)."""
    ts = get_float(params, 'sample_time_s')
    settings = {key: get_float(params, 'supervisor.' + key) for key in CALIBRATION_SETTINGS}
    calibration = calibrate([r.record() for r in quiet], [r.record() for r in excited],
                            usable=bank.usable, sample_time_s=ts,
                            window_samples=max(1, round(settings['window_s'] / ts)),
                            excitation_time_constant_s=settings['excitation_time_constant_s'],
                            false_alarm_probability=settings['false_alarm_probability'],
                            safety_factor=settings['excitation_safety_factor'],
                            warmup_samples=round(get_float(params, 'supervisor.warmup_s') / ts),
                            sequential_reference=get_float(params,
                                                           'supervisor.sequential_reference'),
                            sequential_safety_factor=get_float(
                                params, 'supervisor.sequential_safety_factor'))
    return dataclasses.replace(calibration, design=DesignFingerprint.of(bank), settings=settings)


def calibrate_bank_sequential(params: Mapping[str, Any], bank, calibration: Calibration,
                              quiet: list[Run], excited: list[Run]) -> Calibration:
    """``calibration`` (of ``bank``, checked current) with the sequential test's constants
    of the ``supervisor.sequential_*`` settings of ``params`` added; its other constants
    are kept as they are."""
    ts = get_float(params, 'sample_time_s')
    settings = {key: get_float(params, 'supervisor.' + key) for key in CALIBRATION_SETTINGS}
    check_calibration(calibration, bank, settings)
    return calibrate_sequential(
        calibration, [r.record() for r in quiet], [r.record() for r in excited],
        usable=bank.usable, sample_time_s=ts,
        window_samples=max(1, round(settings['window_s'] / ts)),
        excitation_time_constant_s=settings['excitation_time_constant_s'],
        false_alarm_probability=settings['false_alarm_probability'],
        reference=get_float(params, 'supervisor.sequential_reference'),
        safety_factor=get_float(params, 'supervisor.sequential_safety_factor'),
        warmup_samples=round(get_float(params, 'supervisor.warmup_s') / ts))


def supervisor_config(params: Mapping[str, Any], bank,
                      parameter_dirs: Sequence[str | Path] = ()) -> SupervisorConfig:
    """The supervisor of ``params`` for ``bank``; ``parameter_dirs``: where the parameter
    files came from (relative calibration file names are looked up there first)."""
    return SupervisorConfig.from_parameters(params, bank, parameter_dirs)


def diagnose(params: Mapping[str, Any], bank, run_: Run,
             parameter_dirs: Sequence[str | Path] = ()) -> DiagnosisRecord:
    sim = run_.simulation
    return supervise(supervisor_config(params, bank, parameter_dirs), run_.time_ns,
                     run_.residuals, sim.measurement, supervisor_input(sim))
