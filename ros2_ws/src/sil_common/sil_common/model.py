"""Shear-frame building model of the paper (eq. 1-9) and its exact discretisation.

State in drift coordinates (eq. 4): ``x = [d_1..d_n, v_1..v_n]`` with inter-story drifts
``d_i = q_i - q_{i-1}`` (m) and inter-story velocities ``v_i`` (m/s); ``q_0`` is the
ground. Inputs: damper forces ``u`` (N, m of them) and the ground acceleration
``a_g`` (m/s^2). Outputs: the inter-story velocities ``y = C x`` (eq. 8-9).

Every other package takes its matrices from here (one source of truth).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sil_common.parameters import ParameterError, get_float, get_float_list


@dataclass(frozen=True)
class BuildingModel:
    """Continuous-time model of an n-story shear frame with m dampers.

    Attributes (paper symbols): ``mass`` M (kg), ``stiffness`` K (N/m), ``damping``
    C (N s/m), ``damper_location`` L_u (n x m), ``drift_transform`` T (eq. 5), and in
    drift coordinates ``A_c``, ``B_c``, ``M_c`` (eq. 7) and ``C`` (eq. 9).
    """

    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    damper_location: np.ndarray

    @property
    def n_stories(self) -> int:
        return self.mass.shape[0]

    @property
    def n_dampers(self) -> int:
        return self.damper_location.shape[1]

    @property
    def n_states(self) -> int:
        return 2 * self.n_stories

    @property
    def drift_transform(self) -> np.ndarray:
        """T of eq. 5: floor displacements/velocities to inter-story drifts/velocities."""
        n = self.n_stories
        difference = np.eye(n) - np.eye(n, k=-1)
        return np.kron(np.eye(2), difference)

    @property
    def A_I(self) -> np.ndarray:
        n = self.n_stories
        m_inv = np.linalg.inv(self.mass)
        return np.block([[np.zeros((n, n)), np.eye(n)],
                         [-m_inv @ self.stiffness, -m_inv @ self.damping]])

    @property
    def B_I(self) -> np.ndarray:
        n = self.n_stories
        return np.vstack([np.zeros((n, self.n_dampers)),
                          -np.linalg.inv(self.mass) @ self.damper_location])

    @property
    def M_I(self) -> np.ndarray:
        n = self.n_stories
        return np.vstack([np.zeros((n, 1)), -np.ones((n, 1))])

    @property
    def A_c(self) -> np.ndarray:
        T = self.drift_transform
        return T @ self.A_I @ np.linalg.inv(T)

    @property
    def B_c(self) -> np.ndarray:
        return self.drift_transform @ self.B_I

    @property
    def M_c(self) -> np.ndarray:
        return self.drift_transform @ self.M_I

    @property
    def C(self) -> np.ndarray:
        n = self.n_stories
        return np.hstack([np.zeros((n, n)), np.eye(n)])

    def scaled(self, stiffness_scale: float = 1.0, damping_scale: float = 1.0) -> BuildingModel:
        """The same building with K and C scaled (model mismatch of the plant)."""
        return BuildingModel(self.mass, stiffness_scale * self.stiffness,
                             damping_scale * self.damping, self.damper_location)

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> BuildingModel:
        """Build from the flat parameter mapping (see ``sil_params.yaml``)."""
        masses = np.array(get_float_list(params, 'building.story_mass_kg'))
        n = masses.size
        if n < 1 or np.any(masses <= 0):
            raise ParameterError('parameter building.story_mass_kg: need n >= 1 positive masses')
        stiffness = _square(params, 'building.stiffness_N_per_m', n)
        damping = _square(params, 'building.damping_N_s_per_m', n)
        location = np.array(get_float_list(params, 'building.damper_location'))
        if location.size == 0 or location.size % n:
            raise ParameterError(f'parameter building.damper_location: {location.size} values '
                                 f'is not n x m with n = {n}')
        for name, matrix in (('stiffness_N_per_m', stiffness), ('damping_N_s_per_m', damping)):
            if not np.allclose(matrix, matrix.T):
                raise ParameterError(f'parameter building.{name}: matrix is not symmetric')
        # a shear frame holds itself up: K positive definite (else a rigid-body mode no
        # controller or observer design can handle), C positive semi-definite
        stiffness_eigenvalues = np.linalg.eigvalsh(stiffness)
        if stiffness_eigenvalues.min() <= 0:
            raise ParameterError('parameter building.stiffness_N_per_m: not positive definite '
                                 f'(smallest eigenvalue {stiffness_eigenvalues.min():.3g} N/m)')
        damping_eigenvalues = np.linalg.eigvalsh(damping)
        if damping_eigenvalues.min() < -1e-9 * max(1.0, np.abs(damping_eigenvalues).max()):
            raise ParameterError('parameter building.damping_N_s_per_m: has a negative '
                                 f'eigenvalue ({damping_eigenvalues.min():.3g} N s/m)')
        return cls(np.diag(masses), stiffness, damping, location.reshape(n, -1))


def _square(params: Mapping[str, Any], key: str, n: int) -> np.ndarray:
    values = np.array(get_float_list(params, key))
    if values.size != n * n:
        raise ParameterError(f'parameter {key}: expected {n}x{n} = {n * n} values, '
                             f'got {values.size}')
    return values.reshape(n, n)


@dataclass(frozen=True)
class DiscreteModel:
    """Zero-order-hold discretisation ``x(k+1) = A x + B u + B_d a_g``, ``y = C x``.

    ``A``, ``B``, ``B_d`` are exact for inputs held constant over each sample period
    ``sample_time`` (s). ``B_d`` is the paper's disturbance direction of the ground motion.
    """

    A: np.ndarray
    B: np.ndarray
    B_d: np.ndarray
    C: np.ndarray
    sample_time: float

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]


def discretise(model: BuildingModel, sample_time: float) -> DiscreteModel:
    """Exact ZOH discretisation of (A_c, [B_c, M_c]) by one matrix exponential."""
    # here, not at the top: scipy.linalg costs a process ~0.3 s to import, and a node
    # that needs only the building's sizes (the recorder) never discretises
    from scipy.linalg import expm
    if not sample_time > 0:
        raise ValueError(f'sample_time must be positive, got {sample_time}')
    n_x, n_u = model.n_states, model.n_dampers
    inputs = np.hstack([model.B_c, model.M_c])
    augmented = np.zeros((n_x + inputs.shape[1],) * 2)
    augmented[:n_x, :n_x] = model.A_c
    augmented[:n_x, n_x:] = inputs
    phi = expm(augmented * sample_time)
    return DiscreteModel(A=phi[:n_x, :n_x], B=phi[:n_x, n_x:n_x + n_u],
                         B_d=phi[:n_x, n_x + n_u:], C=model.C, sample_time=sample_time)


def load_model(params: Mapping[str, Any]) -> tuple[BuildingModel, DiscreteModel]:
    """The building and its discretisation at ``sample_time_s`` from the parameters."""
    model = BuildingModel.from_parameters(params)
    sample_time = get_float(params, 'sample_time_s')
    if sample_time <= 0:
        raise ParameterError('parameter sample_time_s must be positive')
    return model, discretise(model, sample_time)
