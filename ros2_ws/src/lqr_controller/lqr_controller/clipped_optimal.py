"""Clipped-optimal control of semi-active (MR) dampers (pure numpy).

The law of Dyke, Spencer, Sain and Carlson (Smart Mater. Struct. 5, 565-575, 1996)::

    v_i = V_max H((f_c,i - f_i) f_i)

f_c the forces an optimal controller asks for (here the LQR of lqr_controller.lqr with
its Kalman filter, weighted by ``controller.clipped_optimal.*`` so that f_c is of the
dampers' size), f_i the *measured* damper forces (load cells): full voltage while the
damper's force has the sign of f_c and a smaller magnitude (the force should grow),
zero otherwise (a semi-active damper cannot push, only resist harder or less). H(0) = 0:
a damper whose force is exactly zero is not switched on (it will not stay at zero once
the building moves). Forces are in the sign of the plant input u (building_sim).

The estimator predicts the next sample with the measured forces, the forces really
acting, not with f_c (which the dampers cannot follow).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from lqr_controller.lqr import LqrController, LqrDesign, lqr_controller
from sil_common.model import DiscreteModel
from sil_common.parameters import ParameterError, get_float

WEIGHTS = ('state_weight', 'input_weight')


def clipped_optimal_voltage(desired_force_N: np.ndarray, measured_force_N: np.ndarray,
                            voltage_max_V: float) -> np.ndarray:
    """v_i = V_max H((f_c,i - f_i) f_i), H(0) = 0 (V)."""
    grow = (desired_force_N - measured_force_N) * measured_force_N > 0.0
    return np.where(grow, voltage_max_V, 0.0)


def clipped_optimal_design(params: Mapping[str, Any], model: DiscreteModel) -> LqrDesign:
    """The LQR (and Kalman filter) behind the law: the ``controller`` design with the
    weights of ``controller.clipped_optimal``."""
    weights = {f'controller.{key}': get_float(params, f'controller.clipped_optimal.{key}')
               for key in WEIGHTS}
    if min(weights.values()) <= 0:
        raise ParameterError('controller.clipped_optimal.state_weight and input_weight must '
                             'be positive')
    return LqrDesign.from_parameters({**params, **weights}, model)


class ClippedOptimalController:
    """Voltages v_k answering the measured velocities y_k and damper forces f_k."""

    def __init__(self, lqr: LqrController, voltage_max_V: float):
        if not voltage_max_V > 0:
            raise ValueError(f'voltage_max_V must be positive, got {voltage_max_V}')
        self.lqr = lqr
        self.voltage_max_V = float(voltage_max_V)
        self.desired_force = np.zeros(lqr.model.n_inputs)

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], model: DiscreteModel,
                        voltage_max_V: float) -> ClippedOptimalController:
        return cls(lqr_controller(clipped_optimal_design(params, model), model, params),
                   voltage_max_V)

    def reset(self) -> None:
        self.lqr.reset()
        self.desired_force = np.zeros(self.lqr.model.n_inputs)

    def step(self, measurement: np.ndarray, measured_force: np.ndarray) -> np.ndarray:
        """The voltages (V) answering sample k; ``desired_force`` keeps f_c,k (N)."""
        measured_force = np.asarray(measured_force, dtype=float)
        self.desired_force = self.lqr.step(measurement, applied_force=measured_force)
        return clipped_optimal_voltage(self.desired_force, measured_force, self.voltage_max_V)
