"""Calibration of the evaluation constants from fault-free records (no rclpy).

* Quiet fault-free records (sensor noise only) give, per observer, the residual
  covariance Sigma_i (-> whitening W_i) and the noise threshold theta_i: the fault-free
  J_i^2 is fitted by g chi2_nu + h (first three moments matched, exact for a white
  residual) and theta_i is the square root of its (1 - alpha) quantile.
* Excited fault-free records (earthquake, stiffness mismatch) give the gains a_i, b_i of
  the adaptive part: the least (a, b) >= 0, by a linear programme, with
  J_i(k) <= theta_i + a e_y(k) + b e_u(k) on every calibration sample, minimising the
  mean threshold a mean(e_y) + b mean(e_u); then multiplied by a safety factor for the
  records the calibration has not seen.

:func:`write_calibration` puts the result into a parameter file between the markers of
the ``supervisor:`` section, leaving the rest of the file (and its comments) untouched.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from fdi_supervisor.evaluation import (
    EvaluationConstants,
    chi2_noise_threshold,
    evaluate_segment,
    moment_matched_chi2,
    whitening_matrix,
)

BEGIN_MARK = '# >>> calibration'
END_MARK = '# <<< calibration'


@dataclass(frozen=True)
class Record:
    """One fault-free run: residuals (N, n_obs, p) m/s, measurement (N, p), command (N, m)."""

    residuals: np.ndarray
    measurement: np.ndarray
    command: np.ndarray


@dataclass(frozen=True)
class Calibration:
    """The calibrated constants and what they came from (for the report)."""

    covariance: np.ndarray       # (n_obs, p, p) m^2/s^2
    noise_threshold: np.ndarray  # theta_i
    output_gain: np.ndarray      # a_i, s/m
    input_gain: np.ndarray       # b_i, 1/N
    degrees_of_freedom: np.ndarray   # nu_i of the moment-matched chi-square
    scale: np.ndarray                # g_i: J_i^2 ~ g_i chi2_nu_i + h_i under noise
    quiet_samples: int
    excited_samples: int
    # H2 noise gains of the bank's observers: identifies the design the constants belong to
    bank_noise_gain: np.ndarray | None = None
    # the supervisor.* values the constants were computed with (CALIBRATION_SETTINGS order)
    settings: np.ndarray | None = None

    def constants(self, usable, window_samples: int, excitation_time_constant_s: float,
                  sample_time_s: float) -> EvaluationConstants:
        return EvaluationConstants(
            whitening=tuple(whitening_matrix(c) for c in self.covariance),
            noise_threshold=self.noise_threshold, output_gain=self.output_gain,
            input_gain=self.input_gain, usable=np.asarray(usable, bool),
            window_samples=window_samples,
            excitation_time_constant_s=excitation_time_constant_s,
            sample_time_s=sample_time_s)


def residual_covariance(records: Sequence[Record], skip: int) -> np.ndarray:
    """Sigma_i = mean of r_i r_i^T over the records, after ``skip`` warm-up samples."""
    stacked = np.concatenate([r.residuals[skip:] for r in records], axis=0)
    return np.einsum('kip,kiq->ipq', stacked, stacked) / stacked.shape[0]


def excitation_gains(evaluation: np.ndarray, noise_threshold: float, output_excitation,
                     input_excitation) -> tuple[float, float]:
    """Least (a, b) >= 0 with J <= theta + a e_y + b e_u on all samples (see module doc).

    Only samples with J > theta constrain; with x = e_y / excess and z = e_u / excess each
    reads a x + b z >= 1, and only the Pareto-minimal (x, z) points can bind, so the
    programme gets those alone (exact, and a few hundred rows instead of 10^5).
    """
    excess = np.asarray(evaluation, dtype=float) - noise_threshold
    e_y, e_u = np.asarray(output_excitation, float), np.asarray(input_excitation, float)
    positive = excess > 0
    if not positive.any():
        return 0.0, 0.0
    y_ref = max(float(np.mean(e_y)), 1e-300)   # scaled to mean 1: well conditioned
    u_ref = max(float(np.mean(e_u)), 1e-300)
    x = e_y[positive] / y_ref / excess[positive]
    z = e_u[positive] / u_ref / excess[positive]
    order = np.lexsort((z, x))
    x, z = x[order], z[order]
    running_min = np.minimum.accumulate(z)
    keep = np.concatenate([[True], z[1:] < running_min[:-1]])
    result = linprog(c=[1.0, 1.0], A_ub=-np.column_stack([x[keep], z[keep]]),
                     b_ub=-np.ones(int(keep.sum())), bounds=[(0, None), (0, None)],
                     method='highs')
    if not result.success:
        raise ValueError(f'excitation gains: linear programme failed ({result.message}); '
                         f'the residual grows where the excitation is zero')
    return float(result.x[0] / y_ref), float(result.x[1] / u_ref)


def calibrate(quiet: Sequence[Record], excited: Sequence[Record], *, usable,
              sample_time_s: float, window_samples: int, excitation_time_constant_s: float,
              false_alarm_probability: float, safety_factor: float,
              warmup_samples: int, bank_noise_gain=None) -> Calibration:
    """Constants of J_i and Th_i from fault-free quiet and excited records."""
    if not quiet:
        raise ValueError('calibration needs at least one quiet fault-free record')
    usable = np.asarray(usable, bool)
    n_obs = usable.size
    covariance = residual_covariance(quiet, warmup_samples)
    zeros = np.zeros(n_obs)
    base = Calibration(covariance, np.ones(n_obs), zeros, zeros, zeros, zeros, 0, 0)
    constants = base.constants(usable, window_samples, excitation_time_constant_s,
                               sample_time_s)
    squared = np.concatenate([
        evaluate_segment(constants, r.residuals, r.measurement, r.command)[0][warmup_samples:]
        for r in quiet]) ** 2
    theta, dof, scale = np.ones(n_obs), np.zeros(n_obs), np.zeros(n_obs)
    for i in range(n_obs):
        if not usable[i] or constants.whitening[i].shape[0] == 0:
            continue   # a blind observer never alarms; its theta is irrelevant
        dof[i], scale[i], shift = moment_matched_chi2(squared[:, i])
        theta[i] = chi2_noise_threshold(dof[i], false_alarm_probability, scale[i], shift)
    output_gain, input_gain = np.zeros(n_obs), np.zeros(n_obs)
    excited_samples = 0
    if excited:
        runs = [evaluate_segment(constants, r.residuals, r.measurement, r.command)
                for r in excited]
        evaluation = np.concatenate([j[warmup_samples:] for j, _, _, _ in runs])
        e_y = np.concatenate([ey[warmup_samples:] for _, _, ey, _ in runs])
        e_u = np.concatenate([eu[warmup_samples:] for _, _, _, eu in runs])
        excited_samples = e_y.size
        for i in range(n_obs):
            if usable[i] and constants.whitening[i].shape[0]:
                a, b = excitation_gains(evaluation[:, i], theta[i], e_y, e_u)
                output_gain[i], input_gain[i] = safety_factor * a, safety_factor * b
    return Calibration(covariance, theta, output_gain, input_gain, dof, scale,
                       squared.shape[0], excited_samples,
                       None if bank_noise_gain is None else np.asarray(bank_noise_gain, float))


def _flow_list(values) -> str:
    return '[' + ', '.join(f'{float(v):.9e}' for v in np.ravel(values)) + ']'


def calibration_yaml(calibrations: dict[str, Calibration], indent: str) -> str:
    """The block between the markers: ``calibration: {<bank>: {...}}`` at ``indent``."""
    lines = [f'{indent}calibration:']
    for bank, cal in sorted(calibrations.items()):
        lines += [f'{indent}  {bank}:',
                  f'{indent}    residual_covariance_m2_s2: {_flow_list(cal.covariance)}',
                  f'{indent}    noise_threshold: {_flow_list(cal.noise_threshold)}',
                  f'{indent}    output_gain_s_per_m: {_flow_list(cal.output_gain)}',
                  f'{indent}    input_gain_per_N: {_flow_list(cal.input_gain)}']
        if cal.bank_noise_gain is not None:
            lines.append(f'{indent}    bank_noise_gain: {_flow_list(cal.bank_noise_gain)}')
        if cal.settings is not None:
            # the supervisor.* values of CALIBRATION_SETTINGS, in that order
            lines.append(f'{indent}    settings: {_flow_list(cal.settings)}')
    return '\n'.join(lines) + '\n'


def write_calibration(path: str | Path, calibrations: dict[str, Calibration],
                      keep: dict[str, dict[str, list[float]]] | None = None) -> None:
    """Replace the marked calibration block of the parameter file ``path``.

    ``calibrations``: bank name -> Calibration; banks of the file not recalibrated are
    kept as they are (``keep``: their current flat values, from the file).
    """
    path = Path(path)
    text = path.read_text()
    pattern = re.compile(rf'^([ \t]*){re.escape(BEGIN_MARK)}[^\n]*\n(.*?)^[ \t]*'
                         rf'{re.escape(END_MARK)}[^\n]*\n?', re.S | re.M)
    match = pattern.search(text)
    if match is None:
        raise ValueError(f'{path}: no "{BEGIN_MARK}" ... "{END_MARK}" block in the '
                         f'supervisor section')
    indent = match.group(1)
    body = calibration_yaml(calibrations, indent)
    if keep:
        extra = []
        for bank, values in sorted(keep.items()):
            if bank in calibrations:
                continue
            extra.append(f'{indent}  {bank}:')
            extra += [f'{indent}    {key}: {_flow_list(v)}' for key, v in values.items()]
        if extra:
            body += '\n'.join(extra) + '\n'
    begin_line = text[match.start():text.index('\n', match.start()) + 1]
    end_line = f'{indent}{END_MARK}\n'
    path.write_text(text[:match.start()] + begin_line + body + end_line + text[match.end():])
