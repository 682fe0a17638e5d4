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
* Sequential test (optional, the CUSUM of fdi_supervisor.evaluation): kappa_q is a
  setting (``sequential_reference``, in units of the noise energy, whose mean the
  whitening makes 1); the limit h_i = ln(1/alpha) / t_i, t_i > 0 the root of
  Lambda_i(t) = -(nu_i/2) ln(1 - 2 t N_w g_i) + t N_w (h_i' - kappa_q) = 0, the log
  moment generating function of the CUSUM's increment over one window of N_w samples,
  N_w (J_i^2 - kappa_q), with J_i^2 = g_i chi2_nu_i + h_i' the quiet fit above. By
  Lundberg's inequality a CUSUM excursion from 0 reaches h_i with probability at most
  exp(-t_i h_i) = alpha, and each excursion lasts a sample at least, so the false-alarm
  probability is at most alpha per sample (the windows' increments taken as
  independent: checked on quiet records at a larger alpha, test). kappa_e,i: the least
  value >= 0 with S_i(k) <= h_i on every excited calibration sample (bisection: the
  CUSUM falls as kappa_e rises), times ``sequential_safety_factor``.
  :func:`calibrate_sequential` adds these to an existing calibration without changing
  its other constants (``calibrate --sequential-only``).

The result goes into a calibration file of its own (:func:`write_calibration_file`,
YAML written by ``yaml.safe_dump``), with the supervisor settings it was made with and
the fingerprint of the bank design it was made for; the parameter file names that file
(``supervisor.calibration_files.<bank>``). :func:`check_calibration` refuses a
calibration that belongs to another design or to other settings.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fdi_supervisor.evaluation import (
    EvaluationConstants,
    SequentialConstants,
    chi2_noise_threshold,
    cusum_peak,
    evaluate_segment,
    moment_matched_chi2,
    sequential_increments,
    threshold,
    whitened_energy,
    whitening_matrix,
)
from sil_common.parameters import (
    ParameterError,
    default_parameter_file,
    load_yaml,
    yaml_error,
)

# supervisor.* parameters the calibrated constants depend on: changing one of them makes the
# constants stale, so they are recorded with the calibration and checked by the supervisor
CALIBRATION_SETTINGS = ('window_s', 'excitation_time_constant_s', 'false_alarm_probability',
                        'excitation_safety_factor')
# supervisor.* parameters the sequential test's constants depend on (recorded in its
# section of the calibration file, checked when the test is on)
SEQUENTIAL_SETTINGS = ('sequential_reference', 'sequential_safety_factor')
FILE_FORMAT = 1
# H2 noise gains of a recomputed design differ in the last bits only (BLAS, platform)
NOISE_GAIN_RTOL = 1e-6
RUN_CALIBRATE = 'run `calibrate` again'


@dataclass(frozen=True)
class Record:
    """One fault-free run: residuals (N, n_obs, p) m/s, measurement (N, p), command (N, m)."""

    residuals: np.ndarray
    measurement: np.ndarray
    command: np.ndarray


@dataclass(frozen=True)
class DesignFingerprint:
    """What identifies the bank design a calibration was made for.

    ``noise_gain``: H2 gain from unit sensor noise to each residual (uio_bank
    ``BankDesign.noise_gain``): it changes with the model, the sample time and every
    observer gain. Only usable observers are compared (a blind one's gain is rounding
    noise, and it never alarms).
    """

    bank: str
    n_observers: int
    n_outputs: int
    usable: tuple[bool, ...]
    noise_gain: tuple[float, ...]

    @classmethod
    def of(cls, bank) -> DesignFingerprint:
        """The fingerprint of a uio_bank ``BankDesign``."""
        return cls(bank=bank.kind, n_observers=len(bank.usable), n_outputs=bank.n_outputs,
                   usable=tuple(bool(u) for u in bank.usable),
                   noise_gain=tuple(float(g) for g in bank.noise_gain))

    def difference(self, current: DesignFingerprint) -> str | None:
        """How ``current`` differs from this fingerprint (None: the same design)."""
        if self.bank != current.bank:
            return f'made for the {self.bank} bank, not the {current.bank} bank'
        if (self.n_observers, self.n_outputs) != (current.n_observers, current.n_outputs):
            return (f'made for {self.n_observers} observers of {self.n_outputs} outputs, '
                    f'the bank has {current.n_observers} of {current.n_outputs}')
        if self.usable != current.usable:
            return 'made for a bank with other usable observers'
        usable = np.array(self.usable)
        then, now = np.array(self.noise_gain), np.array(current.noise_gain)
        differ = usable & ~np.isclose(now, then, rtol=NOISE_GAIN_RTOL, atol=0.0)
        if differ.any():
            observers = ', '.join(str(i + 1) for i in np.flatnonzero(differ))
            return (f'made for another {self.bank} bank design (noise gain of observer '
                    f'{observers} differs)')
        return None


@dataclass(frozen=True)
class SequentialCalibration:
    """The CUSUM's calibrated constants: ``settings`` (``SEQUENTIAL_SETTINGS`` values),
    ``drift_gain`` kappa_e,i, ``limit`` h_i; report: ``quiet_peak`` and ``excited_peak``,
    the largest S_i / h_i on the calibration's quiet and excited records (None: not
    recorded)."""

    settings: Mapping[str, float]
    drift_gain: np.ndarray
    limit: np.ndarray
    quiet_peak: np.ndarray | None = None
    excited_peak: np.ndarray | None = None

    def constants(self, cap: float) -> SequentialConstants:
        return SequentialConstants(reference=float(self.settings['sequential_reference']),
                                   drift_gain=np.asarray(self.drift_gain, float),
                                   limit=np.asarray(self.limit, float), cap=float(cap))


@dataclass(frozen=True)
class Calibration:
    """The calibrated constants, what they belong to, and what they came from.

    ``design`` and ``settings`` (the ``CALIBRATION_SETTINGS`` values) say what the
    constants are valid for; the report fields are None when not recorded.
    """

    covariance: np.ndarray       # (n_obs, p, p) m^2/s^2
    noise_threshold: np.ndarray  # theta_i
    output_gain: np.ndarray      # a_i, s/m
    input_gain: np.ndarray       # b_i, 1/N
    degrees_of_freedom: np.ndarray | None = None   # nu_i of the moment-matched chi-square
    scale: np.ndarray | None = None                # g_i: J_i^2 ~ g_i chi2_nu_i + h_i
    quiet_samples: int | None = None
    excited_samples: int | None = None
    design: DesignFingerprint | None = None
    settings: Mapping[str, float] | None = None
    sequential: SequentialCalibration | None = None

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
    # here, not at the top: the calibration's only, and scipy.optimize costs a process
    # ~0.4 s to import
    from scipy.optimize import linprog
    result = linprog(c=[1.0, 1.0], A_ub=-np.column_stack([x[keep], z[keep]]),
                     b_ub=-np.ones(int(keep.sum())), bounds=[(0, None), (0, None)],
                     method='highs')
    if not result.success:
        raise ValueError(f'excitation gains: linear programme failed ({result.message}); '
                         f'the residual grows where the excitation is zero')
    return float(result.x[0] / y_ref), float(result.x[1] / u_ref)


def sequential_limit(degrees_of_freedom: float, scale: float, shift: float,
                     window_samples: int, reference: float,
                     false_alarm_probability: float) -> float:
    """h = ln(1/alpha) / t, t > 0 the root of the window increment's log moment
    generating function (module docstring), J^2 = scale chi2_dof + shift under noise."""
    nu, g, n = float(degrees_of_freedom), float(scale), int(window_samples)
    if not reference > g * nu + shift:
        raise ValueError(f'sequential_reference {reference:g} must exceed the mean noise '
                         f'energy {g * nu + shift:.3g}')

    def log_mgf(t):
        return -0.5 * nu * np.log1p(-2.0 * t * n * g) + t * n * (shift - reference)

    upper = 1.0 / (2.0 * n * g)
    low = upper * 1e-12
    high = upper * (1.0 - 1e-15)
    from scipy.optimize import brentq  # as linprog above: not at a node's start
    root = brentq(log_mgf, low, high, xtol=1e-14 * upper, rtol=1e-12)
    return float(np.log(1.0 / false_alarm_probability) / root)


def least_drift_gain(increments_at, limit: float, skip: int) -> float:
    """Least kappa_e >= 0 with ``cusum_peak(increments_at(kappa_e), skip) <= limit``
    (the peak falls as kappa_e rises): doubling, then bisection to 1e-4 relative."""
    if cusum_peak(increments_at(0.0), skip) <= limit:
        return 0.0
    high = 1.0
    while cusum_peak(increments_at(high), skip) > limit:
        high *= 2.0
        if high > 1e12:
            raise ValueError('sequential drift: no drift keeps the excited CUSUM below its '
                             'limit')
    low = 0.0
    while high - low > 1e-4 * high:
        middle = 0.5 * (low + high)
        if cusum_peak(increments_at(middle), skip) > limit:
            low = middle
        else:
            high = middle
    return high


def applied_threshold(constants: EvaluationConstants, record: Record) -> tuple[np.ndarray,
                                                                               np.ndarray]:
    """(eps (N, n_obs), Th (N, n_obs)) of a fault-free record: the energies and the
    threshold the supervisor applies, on the excitation up to the previous sample (no
    episode: unheld)."""
    _, _, e_y, e_u = evaluate_segment(constants, record.residuals, record.measurement,
                                      record.command)
    previous_y = np.concatenate([[0.0], e_y[:-1]])
    previous_u = np.concatenate([[0.0], e_u[:-1]])
    return (whitened_energy(constants, record.residuals),
            threshold(constants, previous_y, previous_u))


def calibrate_sequential(calibration: Calibration, quiet: Sequence[Record],
                         excited: Sequence[Record], *, usable, sample_time_s: float,
                         window_samples: int, excitation_time_constant_s: float,
                         false_alarm_probability: float, reference: float,
                         safety_factor: float, warmup_samples: int) -> Calibration:
    """``calibration`` with the sequential test's constants added (module docstring);
    its other constants are kept as they are."""
    if not quiet:
        raise ValueError('the sequential calibration needs at least one quiet record')
    usable = np.asarray(usable, bool)
    n_obs = usable.size
    constants = calibration.constants(usable, window_samples, excitation_time_constant_s,
                                      sample_time_s)
    squared = np.concatenate([
        evaluate_segment(constants, r.residuals, r.measurement, r.command)[0][warmup_samples:]
        for r in quiet]) ** 2
    limit, drift_gain = np.ones(n_obs), np.zeros(n_obs)
    active = [i for i in range(n_obs) if usable[i] and constants.whitening[i].shape[0]]
    for i in active:
        nu, g, shift = moment_matched_chi2(squared[:, i])
        limit[i] = sequential_limit(nu, g, shift, window_samples, reference,
                                    false_alarm_probability)
    base = SequentialConstants(reference=reference, drift_gain=np.zeros(n_obs), limit=limit,
                               cap=1.0)
    constants = dataclasses.replace(constants, sequential=base)
    quiet_data = [applied_threshold(constants, r) for r in quiet]
    excited_data = [applied_threshold(constants, r) for r in excited]
    for i in active:
        def increments_at(gain, i=i):
            gains = np.zeros(n_obs)
            gains[i] = gain
            return np.concatenate([sequential_increments(constants, e, t, gains)[:, i:i + 1]
                                   for e, t in excited_data])
        if excited_data:
            drift_gain[i] = safety_factor * least_drift_gain(increments_at, limit[i],
                                                              warmup_samples)
    final = dataclasses.replace(base, drift_gain=drift_gain)
    constants = dataclasses.replace(constants, sequential=final)

    def peak(data):
        if not data:
            return None
        values = [cusum_peak(sequential_increments(constants, e, t), warmup_samples)
                  for e, t in data]
        return np.where(usable, np.max(values, axis=0) / limit, 0.0)

    sequential = SequentialCalibration(
        settings={'sequential_reference': float(reference),
                  'sequential_safety_factor': float(safety_factor)},
        drift_gain=drift_gain, limit=limit, quiet_peak=peak(quiet_data),
        excited_peak=peak(excited_data))
    return dataclasses.replace(calibration, sequential=sequential)


def calibrate(quiet: Sequence[Record], excited: Sequence[Record], *, usable,
              sample_time_s: float, window_samples: int, excitation_time_constant_s: float,
              false_alarm_probability: float, safety_factor: float,
              warmup_samples: int, sequential_reference: float | None = None,
              sequential_safety_factor: float = 1.0) -> Calibration:
    """Constants of J_i and Th_i from fault-free quiet and excited records (and of the
    sequential test, if ``sequential_reference`` is given)."""
    if not quiet:
        raise ValueError('calibration needs at least one quiet fault-free record')
    usable = np.asarray(usable, bool)
    n_obs = usable.size
    covariance = residual_covariance(quiet, warmup_samples)
    zeros = np.zeros(n_obs)
    base = Calibration(covariance, np.ones(n_obs), zeros, zeros)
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
    calibration = Calibration(covariance, theta, output_gain, input_gain, dof, scale,
                              squared.shape[0], excited_samples)
    if sequential_reference is None:
        return calibration
    return calibrate_sequential(
        calibration, quiet, excited, usable=usable, sample_time_s=sample_time_s,
        window_samples=window_samples, excitation_time_constant_s=excitation_time_constant_s,
        false_alarm_probability=false_alarm_probability, reference=sequential_reference,
        safety_factor=sequential_safety_factor, warmup_samples=warmup_samples)


# ---- the calibration file ----------------------------------------------------------

def write_calibration_file(path: str | Path, calibration: Calibration) -> Path:
    """Write ``calibration`` (with its design and settings) to ``path``, atomically.

    The file is written beside its target and renamed over it, so a reader never sees
    half a file; a symbolic link (a ``--symlink-install`` build) is followed, so the
    source file is the one replaced. Returns the path written.
    """
    if calibration.design is None or calibration.settings is None:
        raise ValueError('a calibration file needs the design and settings it was made for')
    design = calibration.design
    document: dict[str, Any] = {
        'format': FILE_FORMAT,
        'design_fingerprint': {'bank': design.bank, 'n_observers': design.n_observers,
                               'n_outputs': int(design.n_outputs),
                               'usable': [bool(u) for u in design.usable],
                               'noise_gain': [float(g) for g in design.noise_gain]},
        'settings': {key: float(calibration.settings[key]) for key in CALIBRATION_SETTINGS},
        'residual_covariance_m2_s2': np.asarray(calibration.covariance, float).tolist(),
        'noise_threshold': np.asarray(calibration.noise_threshold, float).tolist(),
        'output_gain_s_per_m': np.asarray(calibration.output_gain, float).tolist(),
        'input_gain_per_N': np.asarray(calibration.input_gain, float).tolist(),
    }
    report = {'degrees_of_freedom': calibration.degrees_of_freedom,
              'scale': calibration.scale, 'quiet_samples': calibration.quiet_samples,
              'excited_samples': calibration.excited_samples}
    report = {key: np.asarray(value).tolist() for key, value in report.items()
              if value is not None}
    if report:
        document['report'] = report
    if calibration.sequential is not None:
        q = calibration.sequential
        section: dict[str, Any] = {
            'settings': {key: float(q.settings[key]) for key in SEQUENTIAL_SETTINGS},
            'drift_gain': np.asarray(q.drift_gain, float).tolist(),
            'limit': np.asarray(q.limit, float).tolist()}
        for key in ('quiet_peak', 'excited_peak'):
            if getattr(q, key) is not None:
                section[key] = np.asarray(getattr(q, key), float).tolist()
        document['sequential'] = section
    header = (f'# Supervisor calibration of the {design.bank} UIO bank, written by `calibrate`'
              f' (do not edit by hand).\n# The supervisor refuses it for another bank design '
              f'or other supervisor settings.\n')
    target = Path(path).resolve()
    # a temporary file is private (0600): give the result the mode of the file it replaces
    mode = target.stat().st_mode & 0o777 if target.exists() else 0o644
    handle = tempfile.NamedTemporaryFile('w', dir=target.parent, prefix=f'.{target.name}.',
                                         suffix='.tmp', delete=False)
    try:
        os.chmod(handle.name, mode)
        with handle:
            handle.write(header + yaml.safe_dump(document, sort_keys=False,
                                                 default_flow_style=None, width=100))
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(handle.name, target)
    except BaseException:
        Path(handle.name).unlink(missing_ok=True)
        raise
    return target


def read_calibration_file(path: str | Path) -> Calibration:
    """The calibration in ``path``; a :class:`ParameterError` naming the file if unusable."""
    path = Path(path)
    try:
        document = load_yaml(path.read_text())
    except OSError as error:
        raise ParameterError(f'{path}: cannot read calibration file ({error.strerror}): '
                             f'run `calibrate`') from None
    except yaml.YAMLError as error:
        raise ParameterError(f'{yaml_error(path, error)}: {RUN_CALIBRATE}') from None
    if not isinstance(document, Mapping) or document.get('format') != FILE_FORMAT:
        raise ParameterError(f'{path}: not a calibration file of format {FILE_FORMAT}: '
                             f'{RUN_CALIBRATE}')
    try:
        design = document['design_fingerprint']
        fingerprint = DesignFingerprint(
            bank=str(design['bank']), n_observers=int(design['n_observers']),
            n_outputs=int(design['n_outputs']),
            usable=tuple(bool(u) for u in design['usable']),
            noise_gain=tuple(float(g) for g in design['noise_gain']))
        settings = {key: float(document['settings'][key]) for key in CALIBRATION_SETTINGS}
        n, p = fingerprint.n_observers, fingerprint.n_outputs
        arrays = {key: np.array(document[key], dtype=float) for key in (
            'residual_covariance_m2_s2', 'noise_threshold', 'output_gain_s_per_m',
            'input_gain_per_N')}
    except (KeyError, TypeError, ValueError) as error:
        raise ParameterError(f'{path}: malformed calibration file ({type(error).__name__}: '
                             f'{error}): {RUN_CALIBRATE}') from None
    shapes = {'residual_covariance_m2_s2': (n, p, p), 'noise_threshold': (n,),
              'output_gain_s_per_m': (n,), 'input_gain_per_N': (n,)}
    for key, shape in shapes.items():
        if arrays[key].shape != shape or not np.all(np.isfinite(arrays[key])):
            raise ParameterError(f'{path}: {key} must be {" x ".join(map(str, shape))} finite '
                                 f'values, got shape {arrays[key].shape}: {RUN_CALIBRATE}')
    if len(fingerprint.usable) != n or len(fingerprint.noise_gain) != n:
        raise ParameterError(f'{path}: design_fingerprint must list {n} observers: '
                             f'{RUN_CALIBRATE}')
    report = document.get('report') or {}
    try:
        figures = {key: np.array(report[key], dtype=float) if key in report else None
                   for key in ('degrees_of_freedom', 'scale')}
        counts = {key: int(report[key]) if key in report else None
                  for key in ('quiet_samples', 'excited_samples')}
    except (TypeError, ValueError) as error:
        raise ParameterError(f'{path}: malformed report ({error}): {RUN_CALIBRATE}') from None
    return Calibration(covariance=arrays['residual_covariance_m2_s2'],
                       noise_threshold=arrays['noise_threshold'],
                       output_gain=arrays['output_gain_s_per_m'],
                       input_gain=arrays['input_gain_per_N'], **figures, **counts,
                       design=fingerprint, settings=settings,
                       sequential=_read_sequential(path, document.get('sequential'), n))


def _read_sequential(path: Path, section, n: int) -> SequentialCalibration | None:
    """The optional ``sequential`` section of a calibration file (None if absent)."""
    if section is None:
        return None
    try:
        settings = {key: float(section['settings'][key]) for key in SEQUENTIAL_SETTINGS}
        arrays = {key: np.array(section[key], dtype=float) for key in ('drift_gain', 'limit')}
        peaks = {key: np.array(section[key], dtype=float) if key in section else None
                 for key in ('quiet_peak', 'excited_peak')}
    except (KeyError, TypeError, ValueError) as error:
        raise ParameterError(f'{path}: malformed sequential section ({type(error).__name__}: '
                             f'{error}): {RUN_CALIBRATE}') from None
    for key, values in arrays.items():
        if values.shape != (n,) or not np.all(np.isfinite(values)):
            raise ParameterError(f'{path}: sequential.{key} must be {n} finite values, got '
                                 f'shape {values.shape}: {RUN_CALIBRATE}')
    if not (np.all(arrays['drift_gain'] >= 0) and np.all(arrays['limit'] > 0)):
        raise ParameterError(f'{path}: sequential.drift_gain must be >= 0 and limit > 0: '
                             f'{RUN_CALIBRATE}')
    return SequentialCalibration(settings=settings, **arrays, **peaks)


def check_calibration(calibration: Calibration, bank, settings: Mapping[str, float],
                      source: str = 'calibration',
                      sequential_settings: Mapping[str, float] | None = None) -> None:
    """Refuse constants made for another bank design or with other settings.

    ``bank``: the uio_bank ``BankDesign`` in use; ``settings``: the current values of
    ``CALIBRATION_SETTINGS``; ``source`` names the calibration in the message;
    ``sequential_settings`` (the ``SEQUENTIAL_SETTINGS`` values, given when the sequential
    test is on): the calibration must hold a sequential section made with them. Raises a
    one-line :class:`ParameterError` ending in "run `calibrate` again".
    """
    if calibration.design is None or calibration.settings is None:
        raise ParameterError(f'{source}: does not say which design and settings it was made '
                             f'for: {RUN_CALIBRATE}')
    difference = calibration.design.difference(DesignFingerprint.of(bank))
    if difference:
        raise ParameterError(f'{source}: {difference}: {RUN_CALIBRATE}')
    changed = [f'supervisor.{key} = {settings[key]:g} (calibrated with '
               f'{calibration.settings[key]:g})' for key in CALIBRATION_SETTINGS
               if not np.isclose(settings[key], calibration.settings[key], rtol=1e-9, atol=0.0)]
    if changed:
        raise ParameterError(f'{source}: {", ".join(changed)}: {RUN_CALIBRATE}')
    if sequential_settings is None:
        return
    if calibration.sequential is None:
        raise ParameterError(f'{source}: has no constants of the sequential test '
                             f'(supervisor.sequential_test is on): {RUN_CALIBRATE}')
    made = calibration.sequential.settings
    changed = [f'supervisor.{key} = {sequential_settings[key]:g} (calibrated with '
               f'{made[key]:g})' for key in SEQUENTIAL_SETTINGS
               if not np.isclose(sequential_settings[key], made[key], rtol=1e-9, atol=0.0)]
    if changed:
        raise ParameterError(f'{source}: {", ".join(changed)}: {RUN_CALIBRATE}')


def shipped_config_dir() -> Path:
    """Directory of the shipped parameter file and calibration files."""
    return default_parameter_file().parent


def find_calibration_file(name: str, parameter_dirs: Sequence[str | Path] = ()) -> Path:
    """The calibration file a parameter file names: an absolute path as it is; a relative
    one in the first of ``parameter_dirs`` (directories of the parameter files read)
    that has it, else in the shipped config directory."""
    path = Path(name).expanduser()
    if path.is_absolute():
        return path
    directories = [*map(Path, parameter_dirs), shipped_config_dir()]
    for directory in directories:
        if (directory / path).is_file():
            return directory / path
    raise ParameterError(f'calibration file {name} not found in '
                         f'{", ".join(map(str, directories))}: run `calibrate`')


def params_file_dirs(arguments: Sequence[str]) -> list[Path]:
    """Directories of the ``--params-file`` files of a ROS command line, last one first
    (rcl reads the files; rclpy does not say which)."""
    pairs = zip(arguments[:-1], arguments[1:], strict=True)
    return [Path(value).expanduser().resolve().parent
            for flag, value in reversed(list(pairs)) if flag == '--params-file']
