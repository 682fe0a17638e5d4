"""Magnetorheological (MR) dampers: the modified Bouc-Wen model of Spencer, Dyke, Sain and
Carlson (J. Eng. Mech. 123(3), 1997), vectorised over the dampers (pure numpy).

For each damper, with x its displacement (the drift of its story, m), v its command
voltage (V) and the state (z, y, u)::

    f     = c1 y' + k1 (x - x0)                                    damper force (N)
    z'    = -gamma |x' - y'| z |z|^(n-1) - beta (x' - y') |z|^n + A (x' - y')
    y'    = (alpha z + c0 x' + k0 (x - y)) / (c0 + c1)
    alpha = alpha_a + alpha_b u,  c0 = c0a + c0b u,  c1 = c1a + c1b u
    u'    = -eta (u - v)                                           current driver lag

``f`` is the force that resists the motion (f ~ +c x'); the plant applies it with the sign
of its input convention (building_sim.simulation). A degradation of the MR fluid scales
the field-dependent parts: ``field_scale`` e in [0, 1] replaces u by e u in alpha, c0 and
c1 (e = 1 healthy, 0 all field-dependent force lost).

Integration (:func:`advance`): z' is stiff (its Jacobian reaches ~2e4 1/s at 0.2 m/s, the
z-y coupling ~1.6e3 1/s at 2.25 V), so each sample period is split into a fixed number of
backward (implicit) Euler sub-steps, L-stable at any step; u is integrated exactly (v is
held over the period); y enters linearly and is eliminated, leaving one scalar equation
in z per damper, solved by NEWTON_ITERATIONS Newton steps from the previous z (one: the
linearly implicit Euler). For gamma >= beta the root lies in |z| <= z_max =
(A / (beta + gamma))^(1/n), where the equation is monotone; each step is clipped there.
The displacement and velocity are interpolated linearly over the period. Accuracy and
cost against solve_ivp (Radau): tests/test_mr_damper.py, docs/mr_damper.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sil_common.parameters import (
    ParameterError,
    get_float,
    get_str,
    import_compiled,
    load_yaml,
    yaml_error,
)

# parameters that carry a force: multiplied by the force scale (z, y and x0 are lengths)
ACTUATORS = ('ideal', 'mr')   # building.actuator: ideal force sources, or MR dampers
FORCE_PARAMETERS = ('c0a', 'c0b', 'k0', 'c1a', 'c1b', 'k1', 'alpha_a', 'alpha_b')
NEWTON_ITERATIONS = 1      # per sub-step: the linearly implicit Euler (docs/mr_damper.md)

# the data file's keys and their SI factor from the published units (N, cm, s, V);
# gamma and beta are in cm^-n, converted with n
_PUBLISHED = {'c0a': 100.0, 'c0b': 100.0, 'k0': 100.0, 'c1a': 100.0, 'c1b': 100.0,
              'k1': 100.0, 'x0': 0.01, 'alpha_a': 100.0, 'alpha_b': 100.0, 'gamma': None,
              'beta': None, 'A': 1.0, 'n': 1.0, 'eta': 1.0, 'voltage_max_V': 1.0}


class DamperModelError(ValueError):
    """A damper data file or setting that cannot be used; the message names it."""


@dataclass(frozen=True)
class MrDamperParameters:
    """One damper's modified Bouc-Wen parameters in SI units (N, m, s, V)."""

    c0a: float          # N s/m
    c0b: float          # N s/(m V)
    k0: float           # N/m
    c1a: float          # N s/m
    c1b: float          # N s/(m V)
    k1: float           # N/m, accumulator
    x0: float           # m, initial displacement of the accumulator spring
    alpha_a: float      # N/m
    alpha_b: float      # N/(m V)
    gamma: float        # m^-n
    beta: float         # m^-n
    A: float            # -
    n: float            # -
    eta: float          # 1/s
    voltage_max_V: float

    def scaled(self, force_scale: float) -> MrDamperParameters:
        """The same device with every force multiplied by ``force_scale``: z, y and so the
        loops' shapes are unchanged (y' is homogeneous of degree 0 in alpha, c0, c1, k0)."""
        return dataclasses.replace(self, **{name: force_scale * getattr(self, name)
                                            for name in FORCE_PARAMETERS})

    @property
    def z_max_m(self) -> float:
        """The bound of |z| (its value under steady sliding), (A / (beta + gamma))^(1/n)."""
        return (self.A / (self.beta + self.gamma)) ** (1.0 / self.n)


@dataclass(frozen=True)
class MrDamperState:
    """The state of m dampers, one entry per damper."""

    z_m: np.ndarray     # evolutionary (hysteretic) variable, m
    y_m: np.ndarray     # internal displacement, m
    u_V: np.ndarray     # filtered voltage, V


def rest_state(n_dampers: int) -> MrDamperState:
    """Dampers at rest with no field: z = y = u = 0."""
    return MrDamperState(np.zeros(n_dampers), np.zeros(n_dampers), np.zeros(n_dampers))


def published_parameters(model: str | Path = 'spencer1997') -> MrDamperParameters:
    """Parameters (SI) of ``sil_common/data/mr_damper_<model>.yaml``, or of a file of
    that format (values in N, cm, s, V as published)."""
    path = Path(model)
    if path.suffix not in ('.yaml', '.yml'):
        path = Path(str(resources.files('sil_common') / 'data' / f'mr_damper_{model}.yaml'))
    try:
        document = load_yaml(path.read_text())
    except OSError as error:
        raise DamperModelError(f'{path}: cannot read damper model ({error.strerror})') from None
    except yaml.YAMLError as error:
        raise DamperModelError(yaml_error(path, error)) from None
    if not isinstance(document, Mapping):
        raise DamperModelError(f'{path}: expected a mapping of parameter names to values')
    missing = [key for key in _PUBLISHED if key not in document]
    if missing:
        raise DamperModelError(f'{path}: missing {", ".join(missing)}')
    values = {}
    for key in _PUBLISHED:
        value = document[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or value < 0:
            raise DamperModelError(f'{path}: {key} must be a non-negative number, got {value!r}')
        values[key] = float(value)
    n = values['n']
    if n < 1:
        raise DamperModelError(f'{path}: n must be >= 1, got {n:g}')
    if values['gamma'] < values['beta']:
        # the implicit step's equation in z is monotone (one root) only for gamma >= beta
        raise DamperModelError(f'{path}: gamma < beta is not supported by the integrator')
    if values['A'] <= 0 or values['gamma'] + values['beta'] <= 0 or values['eta'] <= 0 \
            or values['voltage_max_V'] <= 0:
        raise DamperModelError(f'{path}: A, gamma + beta, eta and voltage_max_V must be positive')
    for key, factor in _PUBLISHED.items():
        values[key] *= factor if factor is not None else 100.0 ** n
    return MrDamperParameters(**values)


def field_coefficients(p: MrDamperParameters, u_V: np.ndarray, field_scale: Any = 1.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """alpha (N/m), c0 and c1 (N s/m) at the filtered voltage u, field-dependent parts
    scaled by ``field_scale`` (1 healthy)."""
    effective = field_scale * u_V
    return (p.alpha_a + p.alpha_b * effective, p.c0a + p.c0b * effective,
            p.c1a + p.c1b * effective)


def damper_force(p: MrDamperParameters, state: MrDamperState, x_m: np.ndarray,
                 xdot_m_s: np.ndarray, field_scale: Any = 1.0) -> np.ndarray:
    """f (N) of each damper at displacement x (m) and velocity x' (m/s)."""
    alpha, c0, c1 = field_coefficients(p, state.u_V, field_scale)
    ydot = (alpha * state.z_m + c0 * xdot_m_s + p.k0 * (x_m - state.y_m)) / (c0 + c1)
    return c1 * ydot + p.k1 * (x_m - p.x0)


def advance(p: MrDamperParameters, state: MrDamperState, x_start_m: np.ndarray,
            x_end_m: np.ndarray, xdot_start_m_s: np.ndarray, xdot_end_m_s: np.ndarray,
            voltage_V: np.ndarray, duration_s: float, substeps: int,
            field_scale: Any = 1.0) -> MrDamperState:
    """The state after ``duration_s`` with x and x' linear from their start to their end
    values and the command voltage held; ``substeps`` backward Euler sub-steps."""
    h = duration_s / substeps
    ends, fractions = _substep_ends(substeps)                   # (N, 1)
    x = x_start_m + fractions * (x_end_m - x_start_m)            # (N, m)
    xdot = xdot_start_m_s + fractions * (xdot_end_m_s - xdot_start_m_s)
    u = voltage_V + (state.u_V - voltage_V) * np.exp(-p.eta * h * ends)   # exact, v held
    alpha, c0, c1 = field_coefficients(p, u, field_scale)
    # implicit y: y1' = (alpha z1 + c0 x1' + k0 (x1 - y0)) / (c0 + c1 + h k0), so the
    # relative velocity x1' - y1' = r0 - q z1 is affine in the unknown z1
    denominator = c0 + c1 + h * p.k0
    q = alpha / denominator
    c0_xdot = c0 * xdot / denominator
    k0_share = p.k0 / denominator
    slope_base = 1.0 + (h * p.A) * q
    hA, h_gamma, h_beta, n, z_max = h * p.A, h * p.gamma, h * p.beta, p.n, p.z_max_m
    z, y = state.z_m, state.y_m
    for j in range(substeps):
        known = c0_xdot[j] + k0_share[j] * (x[j] - y)
        r0 = xdot[j] - known
        qj = q[j]
        z_start = z
        for _ in range(NEWTON_ITERATIONS):
            r = r0 - qj * z
            abs_z = np.abs(z)
            # w = |z|^(n-1) and sign(z) |z|^(n-1)
            w, signed_w = (abs_z, z) if n == 2.0 else (abs_z ** (n - 1.0),
                                                       np.sign(z) * abs_z ** (n - 1.0))
            g = h_gamma * np.abs(r)
            b = h_beta * r
            residual = z - z_start - hA * r + w * (g * z + b * abs_z)
            slope = (slope_base[j] + n * w * g + n * b * signed_w
                     - qj * w * (h_gamma * np.sign(r) * z + h_beta * abs_z))
            # the root lies in [-z_max, z_max] (gamma >= beta); the clip keeps a Newton
            # step from a far start (a reversal within one sub-step) inside it
            z = np.minimum(np.maximum(z - residual / slope, -z_max), z_max)
        y = y + h * (qj * z + known)
    return MrDamperState(z, y, u[-1])


def model_functions(compiled: bool = False):
    """(advance, damper_force): this module's, or with ``compiled`` (``compiled_cores``)
    their compiled twins (sil_common.compiled), loaded now rather than at the first sample.
    """
    if not compiled:
        return advance, damper_force
    twins = import_compiled('sil_common.compiled')
    twins.warm_up()
    return twins.advance, twins.damper_force


@functools.cache
def _substep_ends(substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-step ends 1..N and their fractions of the period, as (N, 1) columns."""
    ends = np.arange(1, substeps + 1, dtype=float)[:, None]
    return ends, ends / substeps


def damper_kinematics(model) -> np.ndarray:
    """G (m x n) of a sil_common.model.BuildingModel: each damper's displacement from the
    drifts, x_damper = G d.

    The input u_i pushes the floors with -L_u[:, i] u_i, so it works on the displacement
    -L_u[:, i]^T q (q the floor displacements, q = T^-1 d): a damper that dissipates
    applies u_i = -f_i (f_i its resisting force, f ~ +c x'). The paper's L_u gives G = I.
    """
    n = model.n_stories
    return -model.damper_location.T @ np.linalg.inv(model.drift_transform[:n, :n])


@dataclass(frozen=True)
class DamperSettings:
    """The ``damper.*`` section of the parameter file, resolved."""

    parameters: MrDamperParameters     # scaled, SI
    published: MrDamperParameters      # as identified (prototype scale), SI
    force_scale: float
    substeps: int
    model: str

    @property
    def installed(self) -> MrDamperParameters:
        """The scaled parameters with x0 = 0: the accumulator preload k1 x0 taken as balanced
        by the building's static deflection when the dampers were installed (the states are
        deviations from that equilibrium, the load cells tared there): what the plant and
        the damper-model residual use."""
        return dataclasses.replace(self.parameters, x0=0.0)

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> DamperSettings:
        model = get_str(params, 'damper.model')
        scale = get_float(params, 'damper.force_scale')
        if scale <= 0:
            raise ParameterError(f'parameter damper.force_scale must be positive, got {scale:g}')
        substeps = get_float(params, 'damper.substeps')
        if substeps != int(substeps) or substeps < 1:
            raise ParameterError('parameter damper.substeps must be a positive integer, got '
                                 f'{substeps:g}')
        published = published_parameters(model)
        return cls(parameters=published.scaled(scale), published=published,
                   force_scale=scale, substeps=int(substeps), model=model)
