"""The controller of the parameter file (``controller.kind``), one answer per sample.

One object for the controller node and the offline closed loop
(fdi_evaluation.closed_loop.simulate), so the graph and the offline chain run the same law:

- ``lqr``: forces (N) to ideal actuators (``building.actuator: ideal``, the paper);
- ``clipped_optimal``: voltages (V) to MR dampers, fed the measured (load-cell) forces
  (lqr_controller.clipped_optimal);
- ``passive_off`` (0 V) and ``passive_on`` (V_max): constant voltages to MR dampers.

Every answer carries a force (N) for ``/control/command`` ``effort``: the commanded force
(ideal actuators), the desired force f_c of the optimal controller (clipped-optimal), zero
(passive: no force is asked for); MR laws add the voltages for ``position``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from lqr_controller.clipped_optimal import ClippedOptimalController
from lqr_controller.lqr import LqrController
from sil_common.model import DiscreteModel
from sil_common.mr_damper import ACTUATORS, DamperSettings
from sil_common.parameters import ParameterError, get_str

CONTROLLER_KINDS = ('lqr', 'clipped_optimal', 'passive_off', 'passive_on')


class Command(NamedTuple):
    """The answer to one sample."""

    force_N: np.ndarray              # (m,) commanded force (ideal) / desired force f_c (MR)
    voltage_V: np.ndarray | None     # (m,) damper voltages (MR); None with ideal actuators


def controller_kind(params: Mapping[str, Any]) -> str:
    """``controller.kind``, refused (one line) if it does not fit ``building.actuator``."""
    kind = get_str(params, 'controller.kind', CONTROLLER_KINDS)
    actuator = get_str(params, 'building.actuator', ACTUATORS)
    if (actuator == 'mr') != (kind != 'lqr'):
        raise ParameterError(f'controller.kind {kind} needs building.actuator: '
                             f'{"ideal" if kind == "lqr" else "mr"} (it is {actuator}): the LQR '
                             'commands forces, the others MR dampers\' voltages')
    return kind


class CommandLaw:
    """``step(y_k, f_k) -> Command``: y_k measured velocities (m/s), f_k measured damper
    forces (N; ignored by the LQR and the passive kinds)."""

    def __init__(self, kind: str, model: DiscreteModel, lqr: LqrController | None = None,
                 clipped: ClippedOptimalController | None = None,
                 voltage_max_V: float | None = None):
        self.kind = kind
        self.model = model
        self.lqr = lqr
        self.clipped = clipped
        self.voltage_max_V = voltage_max_V
        m = model.n_inputs
        self._no_force = np.zeros(m)
        self._passive = np.full(m, voltage_max_V if kind == 'passive_on' else 0.0)
        self._no_force.flags.writeable = self._passive.flags.writeable = False

    @property
    def voltages(self) -> bool:
        """Whether the law commands voltages (MR dampers) rather than forces."""
        return self.kind != 'lqr'

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], model: DiscreteModel) -> CommandLaw:
        kind = controller_kind(params)
        if kind == 'lqr':
            return cls(kind, model, lqr=LqrController.from_parameters(params, model))
        v_max = DamperSettings.from_parameters(params).parameters.voltage_max_V
        clipped = (ClippedOptimalController.from_parameters(params, model, v_max)
                   if kind == 'clipped_optimal' else None)
        return cls(kind, model, clipped=clipped, voltage_max_V=v_max)

    def reset(self) -> None:
        for controller in (self.lqr, self.clipped):
            if controller is not None:
                controller.reset()

    def step(self, measurement: np.ndarray, measured_force: np.ndarray = ()) -> Command:
        if self.lqr is not None:
            return Command(self.lqr.step(measurement), None)
        if self.clipped is not None:
            voltage = self.clipped.step(measurement, measured_force)
            return Command(self.clipped.desired_force, voltage)
        return Command(self._no_force, self._passive)
