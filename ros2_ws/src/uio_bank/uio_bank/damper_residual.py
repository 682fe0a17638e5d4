"""Damper-model residuals of the MR building: the Bouc-Wen prediction of each damper's force
against its load cell (pure numpy, no rclpy).

With MR dampers the bank's known input u is the measured damper forces (load cells,
:func:`uio_bank.runtime.known_input`), so a damper that produces the wrong force (MR fluid
degraded, a failed or stuck current driver) leaves the bank consistent: the load cell sees
the force that really acts. What the bank cannot have is the damper model. Residual i::

    r_i(k) = f_meas,i(k) - f_hat_i(k)                                            (N)

    f_hat_i(k) = -f_BW(s_i(k), x_hat_i(k), W_i y(k))     (sign of u, as the load cell)

with f_BW the modified Bouc-Wen force of sil_common.mr_damper, its state s_i advanced from
k-1 to k by the voltage command v_i(k-1) (clipped to [0, V_max], as the plant's driver
does) with the damper's motion interpolated between the two samples, exactly as the plant
integrates the real damper. The damper's velocity is measured: x'_hat = W y, W = G C_v^+
(G the damper kinematics, C_v the velocity part of C: G = I, C_v = I on the paper's
building). Its displacement (the story drift) is not; it comes from a leaky integrator of
the measured velocity::

    x_hat(k) = lambda x_hat(k-1) + Ts (x'_hat(k-1) + x'_hat(k)) / 2,   lambda = exp(-Ts / tau)

(trapezoid, ``drift_time_constant_s`` tau). The drift enters the force only through the
springs k0 (x - y) and k1 x: an offset of 1 mm moves f_hat by about 49 N at the x 10 scale
(0.4 % of the 12.6 kN capacity), so a drift estimate to a fraction of a millimetre is all
that is needed; the leak forgets a sensor bias instead of integrating it without bound.
The choice of tau (against the true drift, a pure integrator and no drift at all) is
measured in docs/mr_damper.md ("Monitoring").

Per sample (what a node calls): :meth:`DamperResidual.step` (y_k, f_k, v_k) -> r_k, where
r_k uses the voltage v_(k-1) of the previous sample (the command answering sample k is
known only after it) and v_k is kept for the next one, the timing of the bank. A whole
record: :func:`run_damper_residual`. Structure (which fault moves which residual) and the
sensitivity figures: :func:`damper_structure`; the extended structure over bank + damper
residuals: :mod:`uio_bank.extended`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sil_common import mr_damper
from sil_common.model import BuildingModel, load_model
from sil_common.mr_damper import damper_kinematics
from sil_common.parameters import ParameterError, get_float


def velocity_map(model: BuildingModel, C: np.ndarray) -> np.ndarray:
    """W (m x p): the dampers' velocities from the measured outputs, x'_damper = W y.

    y = C x with x = [drifts; inter-story velocities]; the drifts' block of C must be zero
    (velocity sensors) and the velocity block of full column rank, else a one-line error.
    """
    n = model.n_stories
    C = np.asarray(C, float)
    if np.any(C[:, :n]) or np.linalg.matrix_rank(C[:, n:]) < n:
        raise ParameterError('the damper-model residual needs velocity sensors that measure '
                             'every story\'s velocity (C = [0, C_v], C_v of full column rank)')
    return damper_kinematics(model) @ np.linalg.pinv(C[:, n:])


@dataclass(frozen=True)
class DamperResidualDesign:
    """What the damper-model residuals need (SI units).

    ``parameters``: the dampers' Bouc-Wen parameters as installed (force-scaled, x0 = 0:
    the preload balanced, the load cells tared at installation, as in the plant);
    ``substeps`` backward Euler sub-steps per sample; ``velocity_map`` W (m x p);
    ``drift_time_constant_s`` tau of the leaky drift integrator (inf: a pure integrator,
    0: no drift, x_hat = 0); ``sample_time_s`` Ts.
    """

    parameters: mr_damper.MrDamperParameters
    substeps: int
    velocity_map: np.ndarray
    drift_time_constant_s: float
    sample_time_s: float

    def __post_init__(self):
        if not self.drift_time_constant_s >= 0:
            raise ParameterError('parameter uio.damper_residual.drift_time_constant_s must be '
                                 f'>= 0, got {self.drift_time_constant_s}')
        if not self.sample_time_s > 0 or self.substeps < 1:
            raise ValueError('sample_time_s must be > 0 and substeps >= 1')

    @property
    def n_dampers(self) -> int:
        return self.velocity_map.shape[0]

    @property
    def n_outputs(self) -> int:
        return self.velocity_map.shape[1]

    @property
    def drift_pole(self) -> float:
        """lambda = exp(-Ts / tau) of the leaky integrator (1: pure, 0: no drift)."""
        tau = self.drift_time_constant_s
        return 0.0 if tau == 0 else float(np.exp(-self.sample_time_s / tau))

    def replace(self, **changes) -> DamperResidualDesign:
        return dataclasses.replace(self, **changes)


def damper_residual_from_parameters(params: Mapping[str, Any]) -> DamperResidualDesign:
    """The design of a flat parameter mapping: ``damper.*`` (the plant's damper model),
    the nominal model's kinematics and ``uio.damper_residual.drift_time_constant_s``."""
    model, discrete = load_model(params)
    settings = mr_damper.DamperSettings.from_parameters(params)
    return DamperResidualDesign(
        parameters=settings.installed, substeps=settings.substeps,
        velocity_map=velocity_map(model, discrete.C),
        drift_time_constant_s=get_float(params, 'uio.damper_residual.drift_time_constant_s'),
        sample_time_s=discrete.sample_time)


class DamperResidual:
    """Per-sample damper-model residuals: :meth:`step` (y_k, f_k, v_k) -> r_k (m,) N."""

    def __init__(self, design: DamperResidualDesign, *, compiled: bool = False):
        """``compiled`` (``compiled_cores``): the damper model's compiled twins."""
        self.design = d = design
        self._advance, self._force = mr_damper.model_functions(compiled)
        self._W = np.asarray(d.velocity_map, float)
        self._pole = d.drift_pole
        self._half_ts = 0.5 * d.sample_time_s if d.drift_time_constant_s > 0 else 0.0
        self._v_max = d.parameters.voltage_max_V
        self.reset()

    def reset(self) -> None:
        """Dampers at rest, no field, drift estimate 0, no previous sample."""
        m = self.design.n_dampers
        self.state = mr_damper.rest_state(m)
        self.drift_m = np.zeros(m)
        self.velocity_m_s = np.zeros(m)
        self.voltage_V = np.zeros(m)
        self._started = False

    def step(self, y, measured_force, voltage) -> np.ndarray:
        """r_k = f_meas,k - f_hat_k (N, sign of u) from the measured velocities y_k (m/s),
        the load cells f_k (N) and the voltage command v_k (V, used from sample k+1 on).

        Raises ValueError (state kept) on wrong lengths or non-finite input.
        """
        d = self.design
        y = np.asarray(y, float)
        f = np.asarray(measured_force, float)
        v = np.asarray(voltage, float)
        if y.shape != (d.n_outputs,) or f.shape != (d.n_dampers,) or v.shape != (d.n_dampers,):
            raise ValueError(f'step needs y of length {d.n_outputs}, forces and voltages of '
                             f'length {d.n_dampers}, got {y.shape}, {f.shape}, {v.shape}')
        if not (math.isfinite(y.sum()) and math.isfinite(f.sum()) and math.isfinite(v.sum())):
            raise ValueError('step got a non-finite measurement, force or voltage')
        velocity = self._W @ y
        drift = (self._pole * self.drift_m + self._half_ts * (self.velocity_m_s + velocity)
                 if self._started else self._half_ts * velocity)
        if self._started:
            self.state = self._advance(d.parameters, self.state, self.drift_m, drift,
                                       self.velocity_m_s, velocity, self.voltage_V,
                                       d.sample_time_s, d.substeps)
        predicted = -self._force(d.parameters, self.state, drift, velocity)
        self.drift_m, self.velocity_m_s = drift, velocity
        self.voltage_V = np.clip(v, 0.0, self._v_max)
        self._started = True
        return f - predicted


def run_damper_residual(design: DamperResidualDesign, measurement, measured_force,
                        voltage) -> np.ndarray:
    """:meth:`DamperResidual.step` over a record from rest: (N, p), (N, m), (N, m) -> (N, m)."""
    residual = DamperResidual(design)
    measurement = np.asarray(measurement, float)
    measured_force = np.asarray(measured_force, float)
    voltage = np.asarray(voltage, float)
    if measured_force.shape != voltage.shape or measurement.shape[0] != voltage.shape[0]:
        raise ValueError(f'records of different lengths or sizes: measurement '
                         f'{measurement.shape}, forces {measured_force.shape}, voltages '
                         f'{voltage.shape}')
    return np.array([residual.step(y, f, v) for y, f, v in
                     zip(measurement, measured_force, voltage, strict=True)]).reshape(
                         voltage.shape)


def capacity_N(design: DamperResidualDesign, voltage_V: float, velocity_m_s: float = 0.1,
               frequency_hz: float = 1.18, cycles: int = 3) -> float:
    """Peak force (N) of one damper over a sine of ``velocity_m_s`` amplitude at constant
    ``voltage_V`` (the capacity of docs/mr_damper.md: 0.1 m/s, the first mode)."""
    p, ts = design.parameters, design.sample_time_s
    t = np.arange(int(round(cycles / frequency_hz / ts)) + 1) * ts
    w = 2 * np.pi * frequency_hz
    x, xdot = velocity_m_s / w * (1 - np.cos(w * t)), velocity_m_s * np.sin(w * t)
    state = mr_damper.MrDamperState(np.zeros(1), np.zeros(1), np.array([voltage_V]))
    peak, v = 0.0, np.array([voltage_V])
    for k in range(t.size - 1):
        peak = max(peak, abs(float(mr_damper.damper_force(p, state, x[k:k + 1],
                                                          xdot[k:k + 1])[0])))
        state = mr_damper.advance(p, state, x[k:k + 1], x[k + 1:k + 2], xdot[k:k + 1],
                                  xdot[k + 1:k + 2], v, ts, design.substeps)
    return peak


@dataclass(frozen=True)
class DamperStructure:
    """Which fault moves which damper-model residual, from the residual's equation.

    ``load_cell`` and ``actuator`` (m x m): residual i reads load cell i and models damper
    i alone, so both are the identity (gain 1 N per N of load-cell error or of damper force
    the model does not predict). ``sensor`` (m x p): |W_ij| c_0V, the force per m/s of a
    velocity error of sensor j through the damper's viscous part at 0 V (c_0V the 0 V
    capacity per 0.1 m/s: the smallest, the worst case). ``ground_motion`` (m,): zeros (the
    model is driven by the measured motion). ``noise_rms_N``: the residual's RMS under
    white velocity noise of ``noise_std_m_s`` and load-cell noise of
    ``load_cell_noise_std_N``, in a still building at 0 V (simulated, seeded: a design
    figure that changes with every parameter of the residual).
    """

    actuator: np.ndarray
    sensor: np.ndarray
    load_cell: np.ndarray
    ground_motion: np.ndarray
    noise_rms_N: np.ndarray
    damping_0V_N_s_per_m: float


def damper_structure(design: DamperResidualDesign, noise_std_m_s: float,
                     load_cell_noise_std_N: float = 0.0, seconds: float = 2.0,
                     seed: int = 12345) -> DamperStructure:
    m = design.n_dampers
    c_0v = capacity_N(design, 0.0) / 0.1
    rng = np.random.default_rng(seed)
    count = int(round(seconds / design.sample_time_s))
    y = noise_std_m_s * rng.standard_normal((count, design.n_outputs))
    f = load_cell_noise_std_N * rng.standard_normal((count, m))
    r = run_damper_residual(design, y, f, np.zeros((count, m)))
    rms = np.sqrt(np.mean(r[count // 4:] ** 2, axis=0))
    return DamperStructure(actuator=np.eye(m), sensor=np.abs(design.velocity_map) * c_0v,
                           load_cell=np.eye(m), ground_motion=np.zeros(m), noise_rms_N=rms,
                           damping_0V_N_s_per_m=c_0v)
