"""Discrete LQR damper control fed by a steady-state Kalman filter (pure numpy/scipy).

The paper gives the LQR weights (Q = 1e3 I, R = 1e-3 I on the discretised model) but not
the estimator behind it, and only velocities are measured. We use the steady-state
Kalman filter of the same discrete model in *current-estimate* form (the estimate at k
already uses y_k, so the command answering y_k has no extra sample of delay), with the
ground acceleration as the process noise (it is the unknown input that drives the
building, entering through B_d), a small white noise on the drift states (integration
and model error; without it the drift estimate, seen only through the restoring force,
converges with a time constant of ~140 s) and white sensor noise. Drifts are observable
from velocities because K is invertible, so the filter reconstructs the full state the
LQR needs; with the defaults its slowest error mode is |z| = 0.99927 (~1.4 s).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are

from sil_common.model import DiscreteModel
from sil_common.parameters import ParameterError, compiled_cores, get_float, import_compiled


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete LQR, as python-control's ``dlqr``: gain K (u = -K x), Riccati S, poles E."""
    S = solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
    return K, S, np.linalg.eigvals(A - B @ K)


def kalman_gain(A: np.ndarray, C: np.ndarray, G: np.ndarray, W: np.ndarray, V: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman filter of x+ = A x + G w, y = C x + v (cov W, V).

    Returns the current-estimate gain L (x_hat = x_pred + L (y - C x_pred)) and the
    predicted-error covariance P.
    """
    P = solve_discrete_are(A.T, C.T, G @ W @ G.T, V)
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
    return L, P


@dataclass(frozen=True)
class LqrDesign:
    K: np.ndarray                  # state feedback u = -K x_hat (N per state unit)
    L: np.ndarray                  # Kalman current-estimate gain
    force_limit_N: float           # 0: no limit

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], model: DiscreteModel) -> LqrDesign:
        q = get_float(params, 'controller.state_weight')
        r = get_float(params, 'controller.input_weight')
        if q <= 0 or r <= 0:
            raise ParameterError('controller.state_weight and input_weight must be positive')
        limit = get_float(params, 'controller.force_limit_N')
        if limit < 0:
            raise ParameterError('controller.force_limit_N must be >= 0 (0: no limit)')
        accel_std = get_float(params, 'controller.estimator_ground_acceleration_std_m_s2')
        drift_std = get_float(params, 'controller.estimator_drift_std_m')
        noise_std = get_float(params, 'controller.estimator_measurement_std_m_s')
        if accel_std <= 0 or noise_std <= 0 or drift_std <= 0:
            raise ParameterError('controller estimator standard deviations must be positive')
        K, _, _ = dlqr(model.A, model.B, q * np.eye(model.n_states), r * np.eye(model.n_inputs))
        n = model.n_outputs
        drift_directions = np.vstack([np.eye(n), np.zeros((model.n_states - n, n))])
        G = np.hstack([model.B_d, drift_directions])
        W = np.diag([accel_std**2] + [drift_std**2] * n)
        L, _ = kalman_gain(model.A, model.C, G, W, noise_std**2 * np.eye(n))
        return cls(K=K, L=L, force_limit_N=limit)


class LqrController:
    """u_k = -K x_hat_k, x_hat_k from y_k; one :meth:`step` per sample."""

    def __init__(self, design: LqrDesign, model: DiscreteModel):
        self.design = design
        self.model = model
        self.reset()

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], model: DiscreteModel) -> LqrController:
        """The controller of the parameters (:func:`lqr_controller`)."""
        return lqr_controller(LqrDesign.from_parameters(params, model), model, params)

    def reset(self) -> None:
        self.state_estimate = np.zeros(self.model.n_states)
        self._predicted = np.zeros(self.model.n_states)

    def step(self, measurement: np.ndarray, applied_force: np.ndarray | None = None
             ) -> np.ndarray:
        """The damper command (N) answering the measured inter-story velocities (m/s).

        The estimator predicts sample k+1 with the command, or with ``applied_force`` (N)
        when the force acting over [t_k, t_k+1) is measured and differs from the command
        (semi-active dampers: lqr_controller.clipped_optimal).
        """
        model, design = self.model, self.design
        innovation = measurement - model.C @ self._predicted
        self.state_estimate = self._predicted + design.L @ innovation
        command = -design.K @ self.state_estimate
        if design.force_limit_N > 0:
            command = np.clip(command, -design.force_limit_N, design.force_limit_N)
        force = command if applied_force is None else applied_force
        self._predicted = model.A @ self.state_estimate + model.B @ force
        return command


def lqr_controller(design: LqrDesign, model: DiscreteModel,
                   params: Mapping[str, Any]) -> LqrController:
    """An :class:`LqrController` of ``design``; with the parameters' ``compiled_cores`` its
    compiled twin (lqr_controller.compiled)."""
    if compiled_cores(params):
        return import_compiled('lqr_controller.compiled').CompiledLqrController(design, model)
    return LqrController(design, model)
