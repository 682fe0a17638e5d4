"""The extended structure of the MR building: bank observers + damper-model residuals.

With MR dampers the bank's known input u is the load cells' forces
(:func:`uio_bank.runtime.known_input`) and each damper has a damper-model residual
(:mod:`uio_bank.damper_residual`). Faults (columns, ``component_names(load_cells=True)``
order, then the ground motion): ``actuator_i`` a damper that produces another force than
its model (MR degradation, driver failure, stuck voltage, or an additive force), the load
cell reading the force it really produces; ``sensor_j`` a velocity sensor error (m/s);
``load_cell_i`` an error of the load cell's reading (N); ``ground_motion``.

Every entry is computed from the designs, not written down:

* bank row, ``load_cell_i``: the band peak gain of the generator's u-part, column i (the
  bank is told a wrong force): equal to the bank's ``actuator_i`` column of the ideal
  building, with the sign of a force fault opposite;
* bank row, ``actuator_i``: the band peak gain of plant B_i -> generator y-part *plus*
  the generator's u-part, column i (the damper's force changes and the load cell reads
  the change): the two cancel, leaving rounding (<= 1e-9 of the load-cell gain);
  sensitive when above ``structure_threshold`` x the bank's largest load-cell gain;
* bank row, ``sensor_j``, ``ground_motion``: the bank's own structure (uio_bank.bank);
* damper row i (:func:`uio_bank.damper_residual.damper_structure`): load cell i and damper
  i (gain 1 N/N), sensor j through W_ij (the damper's velocity from the measured ones,
  force per m/s = |W_ij| c_0V), not the ground motion (the model is driven by the measured
  motion).

Usable: the bank observers that are decoupled from the ground motion, and the damper rows.
A row that sees the ground motion (the robust bank's plain observer 8) carries its
threshold on the excitation (measured: b e_u = 253 against theta = 1.9 in the strong
motion); while an episode is open the supervisor holds the excitation at its pre-onset
value, so the ground motion's own growth crosses that threshold within tens of ms and
corrupts the nested signature of a damper fault (measured: a 50 % degradation at 4.5 s
read as "sensor_1 or load_cell_1"). Every component's signature stays distinct without
those rows (design report), so they do not take part in the isolation.

Sensitive = the gain above ``structure_threshold`` x the largest gain of that column
*within the same block* (bank rows in m/s, damper rows in N: not comparable). The
``peak_gain`` the supervisor gets is the fault-to-noise ratio (gain / residual noise RMS,
per unit fault), which compares across blocks.

:class:`ExtendedDesign` has what the supervisor reads of a ``BankDesign`` (``kind``,
``fault_names``, ``structure``, ``usable``, ``peak_gain``, ``noise_gain``, ``n_outputs``),
so ``SupervisorConfig.from_parameters`` takes it unchanged; its residuals are the bank's
(n_obs, p) followed by one row per damper, [r_i, 0, ..., 0] (N): the evaluation whitens
each row by its own calibrated covariance (rank 1 for a damper row), so J_i and Th_i are
computed, calibrated and isolated by the same machinery (:func:`stack_residuals`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sil_common.arrays import gap_inputs
from sil_common.contract import component_names
from sil_common.parameters import ParameterError, get_float, get_float_list
from uio_bank.analysis import band_peak_gain, series, structure_matrix
from uio_bank.bank import GROUND_MOTION, BankDesign, bank_from_parameters
from uio_bank.damper_residual import (
    DamperResidualDesign,
    DamperStructure,
    damper_residual_from_parameters,
    damper_structure,
)

KIND_SUFFIX = '_mr'


def extended_fault_names(n_dampers: int, n_sensors: int) -> tuple[str, ...]:
    return tuple(component_names(n_sensors, n_dampers, load_cells=True)) + (GROUND_MOTION,)


def _parallel(first, second):
    """The sum of two systems' outputs, driven by the same input."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [np.zeros((n2, n1)), A2]])
    return A, np.vstack([B1, B2]), np.hstack([C1, C2]), D1 + D2


def bank_force_gains(bank: BankDesign) -> tuple[np.ndarray, np.ndarray]:
    """(load-cell gains, damper-fault gains), each (n_obs, m) band peak gains (m/s per N)
    of the bank fed the measured forces: a load-cell error enters through the generator's
    u-part alone; a damper's own force error through the plant and the y-part and, read by
    its load cell, through the u-part: the sum."""
    model, band, ts = bank.model, bank.settings.band_hz, bank.model.sample_time
    p, m = model.n_outputs, model.n_inputs
    load_cell, damper = np.zeros((bank.n_observers, m)), np.zeros((bank.n_observers, m))
    for o, observer in enumerate(bank.observers):
        y_part, u_part = observer.design.generator.split(p)
        for i in range(m):
            u_i = (u_part[0], u_part[1][:, [i]], u_part[2], u_part[3][:, [i]])
            plant = (model.A, model.B[:, [i]], model.C, np.zeros((p, 1)))
            load_cell[o, i] = band_peak_gain(u_i, band, ts)[0]
            damper[o, i] = band_peak_gain(_parallel(series(plant, y_part), u_i), band, ts)[0]
    return load_cell, damper


@dataclass(frozen=True)
class ExtendedDesign:
    """Bank + damper-model residuals of the MR building; see the module docstring.

    ``gain`` (n_obs + m, n_faults) in physical units (bank rows m/s per unit fault, damper
    rows N per unit fault); ``peak_gain`` the fault-to-noise ratio; ``noise_rms`` each
    residual's noise RMS (m/s, N); ``noise_gain`` noise RMS per unit sensor noise (the
    calibration fingerprint).
    """

    kind: str
    bank: BankDesign
    damper: DamperResidualDesign
    damper_figures: DamperStructure
    fault_names: tuple[str, ...]
    gain: np.ndarray
    structure: np.ndarray
    noise_rms: np.ndarray
    noise_std_m_s: float

    @property
    def n_bank(self) -> int:
        return self.bank.n_observers

    @property
    def n_dampers(self) -> int:
        return self.damper.n_dampers

    @property
    def n_observers(self) -> int:
        return self.n_bank + self.n_dampers

    @property
    def n_outputs(self) -> int:
        return self.bank.n_outputs

    @property
    def usable(self) -> np.ndarray:
        """Residuals the supervisor may alarm on: the bank's usable observers that are
        decoupled from the ground motion, and every damper row (see the module doc)."""
        ground = self.bank.structure[:, self.bank.fault_names.index(GROUND_MOTION)]
        return np.concatenate([self.bank.usable & ~ground, np.ones(self.n_dampers, bool)])

    @property
    def peak_gain(self) -> np.ndarray:
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = self.gain / self.noise_rms[:, None]
        return np.where(np.isfinite(ratio), ratio, 0.0)

    @property
    def noise_gain(self) -> np.ndarray:
        return self.noise_rms / self.noise_std_m_s

    @property
    def residual_names(self) -> list[str]:
        return ([f'observer {o.number}' for o in self.bank.observers]
                + [f'damper model {i}' for i in range(1, self.n_dampers + 1)])


def extended_design(bank: BankDesign, damper: DamperResidualDesign,
                    load_cell_noise_std_N: float) -> ExtendedDesign:
    """The extended structure of ``bank`` (designed for the nominal model) and the damper
    residuals ``damper``; ``load_cell_noise_std_N`` only sets the noise figures."""
    if bank.kind not in ('paper', 'robust'):
        raise ParameterError(f'uio.bank: {bank.kind} runs with ideal actuators only; with MR '
                             f'dampers (building.actuator: mr) choose paper or robust')
    m, p = bank.n_inputs, bank.n_outputs
    names = extended_fault_names(m, p)
    threshold = bank.settings.structure_threshold
    noise_std = bank.settings.measurement_noise_std_m_s
    load_cell, damper_fault = bank_force_gains(bank)
    figures = damper_structure(damper, noise_std, load_cell_noise_std_N)
    column = {name: j for j, name in enumerate(bank.fault_names)}
    n_bank = bank.n_observers
    gain = np.zeros((n_bank + m, len(names)))
    structure = np.zeros_like(gain, dtype=bool)
    bank_load_cell = structure_matrix(load_cell, threshold)
    top = load_cell.max(axis=0)
    for j, name in enumerate(names):
        kind, _, index = name.rpartition('_')
        if name == GROUND_MOTION or kind == 'sensor':
            gain[:n_bank, j] = bank.peak_gain[:, column[name]]
            structure[:n_bank, j] = bank.structure[:, column[name]]
        elif kind == 'load_cell':
            gain[:n_bank, j] = load_cell[:, int(index) - 1]
            structure[:n_bank, j] = bank_load_cell[:, int(index) - 1]
        else:        # actuator: the cancellation, against the same force as a load-cell error
            i = int(index) - 1
            gain[:n_bank, j] = damper_fault[:, i]
            structure[:n_bank, j] = damper_fault[:, i] > threshold * top[i]
    blocks = {'actuator': figures.actuator, 'load_cell': figures.load_cell}
    sensor_structure = structure_matrix(figures.sensor, threshold)
    for j, name in enumerate(names):
        kind, _, index = name.rpartition('_')
        if kind in blocks:
            gain[n_bank:, j] = blocks[kind][:, int(index) - 1]
            structure[n_bank:, j] = blocks[kind][:, int(index) - 1] > 0
        elif kind == 'sensor':
            gain[n_bank:, j] = figures.sensor[:, int(index) - 1]
            structure[n_bank:, j] = sensor_structure[:, int(index) - 1]
    structure &= np.concatenate([bank.usable, np.ones(m, bool)])[:, None]
    noise_rms = np.concatenate([bank.residual_rms(), figures.noise_rms_N])
    return ExtendedDesign(kind=bank.kind + KIND_SUFFIX, bank=bank, damper=damper,
                          damper_figures=figures, fault_names=names, gain=gain,
                          structure=structure, noise_rms=noise_rms, noise_std_m_s=noise_std)


def extended_from_parameters(params: Mapping[str, Any], bank: BankDesign | None = None
                             ) -> ExtendedDesign:
    """The extended design of a flat parameter mapping (``building.actuator: mr``):
    the bank of ``uio.*``, the damper residual of ``damper.*`` and
    ``uio.damper_residual.*``; the load-cell noise for the noise figures is
    ``uio.damper_residual.load_cell_noise_std_N``."""
    get_float_list(params, 'uio.band_hz')        # the bank's own checks run first
    return extended_design(bank if bank is not None else bank_from_parameters(params),
                           damper_residual_from_parameters(params),
                           get_float(params, 'uio.damper_residual.load_cell_noise_std_N'))


def stack_residuals(bank_residuals, damper_residuals) -> np.ndarray:
    """The extended residuals: the bank's (..., n_obs, p) followed by each damper's
    residual (..., m) as a row [r_i, 0, ..., 0] -> (..., n_obs + m, p)."""
    bank_residuals = np.asarray(bank_residuals, float)
    damper_residuals = np.asarray(damper_residuals, float)
    p = bank_residuals.shape[-1]
    rows = np.zeros(damper_residuals.shape + (p,))
    rows[..., 0] = damper_residuals
    return np.concatenate([bank_residuals, rows], axis=-2)


class ExtendedResiduals:
    """Per-sample residuals of the MR building, what a node calls for every sample:
    :meth:`step` (y_k m/s, measured damper forces f_k N, voltage commands v_k V) ->
    (n_obs + m, p) (bank rows m/s, damper rows N in column 0). The bank runs on u = f_k
    (uio_bank.runtime.known_input); the supervisor then takes (residuals, y_k, f_k)."""

    def __init__(self, design: ExtendedDesign, *, compiled: bool = False):
        """``compiled`` (``compiled_cores``): the compiled twins of the bank's step
        (uio_bank.compiled) and of the damper model (sil_common.compiled)."""
        from uio_bank.damper_residual import DamperResidual
        from uio_bank.runtime import residual_bank
        self.design = design
        self.bank = residual_bank(design.bank, compiled=compiled)
        self.damper = DamperResidual(design.damper, compiled=compiled)

    def reset(self) -> None:
        self.bank.reset()
        self.damper.reset()

    def bridge(self, before, after, missing: int) -> None:
        """The bank and the damper models over ``missing`` lost samples between the
        samples whose :meth:`step` arguments were ``before`` (y, f, v) and are ``after``
        (uio_bank.runtime.ResidualBank.bridge; the damper models step on the same line)."""
        lines = [gap_inputs(b, a, missing) for b, a in zip(before, after, strict=True)]
        for y, measured_force, voltage in zip(*lines, strict=True):
            self.step(y, measured_force, voltage)

    def step(self, y, measured_force, voltage) -> np.ndarray:
        """Raises ValueError (no state changed) on wrong lengths or non-finite input."""
        damper = self.damper
        saved = (damper.state, damper.drift_m, damper.velocity_m_s, damper.voltage_V,
                 damper._started)
        damper_residual = damper.step(y, measured_force, voltage)
        try:
            bank_residual = self.bank.step(y, measured_force)
        except ValueError:
            (damper.state, damper.drift_m, damper.velocity_m_s, damper.voltage_V,
             damper._started) = saved
            raise
        return stack_residuals(bank_residual, damper_residual)
