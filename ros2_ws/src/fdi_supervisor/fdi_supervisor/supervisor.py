"""The supervisor: evaluation + thresholds + isolation -> a Diagnosis per sample (no rclpy).

:meth:`Supervisor.step` is the supervisor's one per-sample decision. The node calls it for
every sample it pairs, and :func:`supervise` calls it in a plain loop over a record, so
the batch path gives the node's decisions by construction. It drives three small public
parts: :class:`SampleIntake` (the data rules below), ``ResidualEvaluator`` (J_i, e_y, e_u)
and ``Isolator`` (alarm pattern -> fault).

Data rules (a sample k is the residuals of all observers, y_k and u_k stamped t_k):

* out of order (t_k not after the last accepted stamp): ignored, STALE for that sample;
* not finite or of the wrong shape: evaluation reset, STALE, warm-up restarts;
* a gap of more than ``max_gap_samples`` missing samples: evaluation reset, warm-up of
  ``gap_warmup_s``: the bank bridged the gap (uio_bank.runtime.ResidualBank.bridge), but
  over a long gap its observers drift from the building's state and need several of
  their time constants to come back (docs/supervisor.md "Lost samples");
* warm-up: the first ``warmup_s`` of accepted samples after the start or invalid data are
  STALE (window and excitation filters still filling, observers converging). A latched
  fault is kept across resets; new isolations are made only on warmed-up samples.

Episodes: an isolated fault is ERROR while its episode lasts; a fault whose signature
persists (``ending_faults``) ends its episode after ``episode_hold_ns`` without alarm and
is then a latched WARN "occurred at t, for d" until :meth:`Supervisor.reset`; the next
alarm opens a new episode (ERROR again, the episode count up).

Configuration: :func:`make_supervisor_config` takes arrays and scalars (no parameter
keys); :meth:`SupervisorConfig.from_parameters` is the one adapter from the flat parameter
mapping and the calibration file it names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fdi_supervisor.calibration import (
    CALIBRATION_SETTINGS,
    SEQUENTIAL_SETTINGS,
    check_calibration,
    find_calibration_file,
    read_calibration_file,
)
from fdi_supervisor.evaluation import (
    EvaluationConstants,
    ResidualEvaluator,
    SequentialConstants,
    leakage_threshold,
    whitening_matrix,
)
from fdi_supervisor.evaluation import threshold as evaluation_threshold
from fdi_supervisor.isolation import (
    DETECTED,
    EXCITATION,
    GROUND_MOTION,
    ISOLATED,
    MISMATCH,
    EndedEpisode,
    IsolationState,
    Isolator,
)
from fdi_supervisor.uncertainty import (
    UncertaintyEvaluator,
    UncertaintyThreshold,
    with_uncertainty_threshold,
)
from sil_common.contract import MODEL_MISMATCH
from sil_common.parameters import (
    ParameterError,
    compiled_cores,
    get_float,
    get_str,
    import_compiled,
)
from sil_common.stamps import max_bridged_samples

# diagnostic_msgs/DiagnosticStatus levels (bytes in the message), without importing ROS.
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}
SUMMARY = 'fdi'
NS = 1_000_000_000


@dataclass(frozen=True)
class ComponentStatus:
    """One DiagnosticStatus: ``values`` are (key, value) strings, e.g. onset_time."""

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Diagnosis:
    """Decision at one sample; ``statuses``: components, ground_motion, then ``fdi``.

    ``evaluation`` J_i and ``threshold`` Th_i per observer (NaN when not evaluated);
    ``changed``: the decision differs from the previous sample's (publish at once);
    ``sequential``: the CUSUM S_i (None when the sequential test is off or the sample
    was not evaluated).
    """

    time_ns: int
    statuses: tuple[ComponentStatus, ...]
    evaluation: np.ndarray
    threshold: np.ndarray
    changed: bool
    sequential: np.ndarray | None = None

    def status(self, name: str) -> ComponentStatus:
        for status in self.statuses:
            if status.name == name:
                return status
        raise KeyError(name)


# ---- configuration ----------------------------------------------------------------------

@dataclass(frozen=True)
class SupervisorConfig:
    """Everything the supervisor needs, in samples and nanoseconds; build it with
    :func:`make_supervisor_config` (see docs/supervisor.md for each constant)."""

    evaluation: EvaluationConstants
    structure: np.ndarray           # n_obs x n_faults, True = sensitive
    required: np.ndarray            # n_obs x n_faults, observers a fault must reach
    fault_names: tuple[str, ...]     # columns of structure (ground_motion included)
    sample_time_ns: int
    warmup_samples: int
    max_gap_samples: int
    confirm_time_ns: int
    episode_timeout_ns: int
    release_time_ns: int
    ground_motion_level_m_s: float   # e_y above this: the building is shaking
    mismatch_signature: np.ndarray | None = None   # n_obs bool, M; None: no hypothesis
    mismatch_level_m_s: float = math.inf   # e_y above this: the building moves (mismatch on)
    mismatch_bound: float = math.inf   # J_i above this x Th_i: more than a mismatch explains
    leakage_ratio: float = 0.0      # an alarm counts if J_i/Th_i >= this x the largest (0: all)
    isolation_window_ns: int = 0    # an episode names a component only this long (0: always)
    episode_hold_ns: int = 0         # no alarm this long ends an isolated episode; 0: never
    gap_warmup_samples: int | None = None   # warm-up after a gap; None: warmup_samples
    ending_faults: tuple[str, ...] | None = None   # faults whose episodes end; None: all
    uncertainty: UncertaintyThreshold | None = None   # Th_i part matched to the model error
    # evaluate with the numba twins of fdi_supervisor.compiled (``compiled_cores``)
    compiled_evaluation: bool = False

    @property
    def components(self) -> list[str]:
        return [name for name in self.fault_names if name != GROUND_MOTION]

    @property
    def status_names(self) -> list[str]:
        return self.components + [GROUND_MOTION, MODEL_MISMATCH, SUMMARY]

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], bank,
                        parameter_dirs: Sequence[str | Path] = ()) -> SupervisorConfig:
        """The supervisor of a flat parameter mapping and a uio_bank ``BankDesign``.

        Reads the ``supervisor.*`` settings and the calibration file that
        ``supervisor.calibration_files.<bank>`` names (relative names: in the first of
        ``parameter_dirs``, the directories of the parameter files read, that has it,
        else in the shipped config directory), refuses it if made for another design
        or other settings, and builds the config with :func:`make_supervisor_config`.
        """
        inline = sorted(key for key in params if key.startswith('supervisor.calibration.'))
        if inline:
            raise ParameterError(f'parameter {inline[0]}: calibration constants are no longer '
                                 f'parameters; they live in the file that supervisor.'
                                 f'calibration_files.{bank.kind} names: run `calibrate`')
        name = get_str(params, f'supervisor.calibration_files.{bank.kind}')
        path = find_calibration_file(name, parameter_dirs)
        calibration = read_calibration_file(path)
        settings = {key: get_float(params, 'supervisor.' + key)
                    for key in dict.fromkeys(CALIBRATION_SETTINGS + SETTINGS)}
        sequential = {}
        if params.get('supervisor.sequential_test', False):
            sequential = {key: get_float(params, 'supervisor.' + key)
                          for key in (*SEQUENTIAL_SETTINGS, 'sequential_cap')}
        check_calibration(calibration, bank, settings, source=str(path),
                          sequential_settings=sequential or None)
        if sequential:
            sequential = {'sequential_reference': sequential['sequential_reference'],
                          'sequential_drift_gain': calibration.sequential.drift_gain,
                          'sequential_limit': calibration.sequential.limit,
                          'sequential_cap': sequential['sequential_cap']}
        if not params.get('supervisor.mismatch_hypothesis', False):
            settings['mismatch_level_m_s'] = None     # the hypothesis off: decided as before
        try:
            config = make_supervisor_config(
                residual_covariance_m2_s2=calibration.covariance,
                noise_threshold=calibration.noise_threshold,
                output_gain_s_per_m=calibration.output_gain,
                input_gain_per_N=calibration.input_gain,
                structure=bank.structure, fault_names=bank.fault_names, usable=bank.usable,
                peak_gain=bank.peak_gain,
                # a design without DC gains (the MR extended one): every episode may end
                dc_gain=getattr(bank, 'dc_gain', None),
                # uio.bank: both (uio_bank.bank.CombinedBank): the rows for a quiet building
                quiet_only=getattr(bank, 'quiet_only', None),
                sample_time_s=get_float(params, 'sample_time_s'),
                **{key: settings[key] for key in SETTINGS}, **sequential)
        except SupervisorConfigError as error:
            where = (f'{path}: {error.argument}' if error.argument in CALIBRATED
                     else f'parameter supervisor.{error.argument}')
            raise ParameterError(f'{where}: {error.problem}') from None
        return replace(with_uncertainty_threshold(config, params, bank),
                       compiled_evaluation=compiled_cores(params))


# supervisor.* settings that make_supervisor_config takes (the adapter reads each once)
SETTINGS = ('window_s', 'excitation_time_constant_s', 'warmup_s', 'max_gap_samples',
            'gap_warmup_s',
            'confirm_time_s', 'episode_timeout_s', 'release_time_s', 'required_gain_ratio',
            'ground_motion_level_m_s', 'mismatch_level_m_s', 'mismatch_bound',
            'sensitivity_ratio', 'leakage_ratio', 'isolation_window_s', 'episode_hold_s',
            'quiet_rows_level_m_s')
# arguments of make_supervisor_config that come from the calibration file
CALIBRATED = ('residual_covariance_m2_s2', 'noise_threshold', 'output_gain_s_per_m',
              'input_gain_per_N', 'sequential_drift_gain', 'sequential_limit')


class SupervisorConfigError(ValueError):
    """A bad argument of :func:`make_supervisor_config`; ``argument`` names it."""

    def __init__(self, argument: str, problem: str):
        super().__init__(f'{argument}: {problem}')
        self.argument, self.problem = argument, problem


def make_supervisor_config(*, residual_covariance_m2_s2, noise_threshold, output_gain_s_per_m,
                           input_gain_per_N, structure, fault_names: Sequence[str],
                           sample_time_s: float, window_s: float,
                           excitation_time_constant_s: float, warmup_s: float,
                           max_gap_samples: int, confirm_time_s: float,
                           episode_timeout_s: float, release_time_s: float,
                           ground_motion_level_m_s: float, usable=None, peak_gain=None,
                           required_gain_ratio: float = 0.0,
                           mismatch_level_m_s: float | None = None,
                           mismatch_bound: float = math.inf,
                           sensitivity_ratio: float = 0.0,
                           leakage_ratio: float = 0.0, isolation_window_s: float = 0.0,
                           episode_hold_s: float = 0.0,
                           gap_warmup_s: float | None = None,
                           dc_gain=None, quiet_only=None,
                           quiet_rows_level_m_s: float | None = None,
                           sequential_reference: float | None = None,
                           sequential_drift_gain=None, sequential_limit=None,
                           sequential_cap: float = 2.0) -> SupervisorConfig:
    """A supervisor configuration from arrays and scalars (no parameter keys).

    Calibrated constants per observer i (n_obs of them, p outputs):
    ``residual_covariance_m2_s2`` Sigma_i (n_obs, p, p), ``noise_threshold`` theta_i,
    ``output_gain_s_per_m`` a_i, ``input_gain_per_N`` b_i. Bank: ``structure``
    (n_obs, n_faults) bool with columns ``fault_names`` (``ground_motion`` among them),
    ``usable`` observers (default: those sensitive to something), ``peak_gain`` (n_obs,
    n_faults) for ``required_gain_ratio`` (R_f: observers with gain >= ratio x the best;
    0: every sensitive one). ``mismatch_level_m_s``: e_y above which an alarm pattern
    within the damper directions is read as model mismatch (None: never).
    ``sensitivity_ratio``: the structure the isolation uses keeps the sensitive observers
    whose gain to a fault is >= this x the column maximum (``peak_gain``; 0: the design's
    structure as it is): an observer that sees a fault at 1e-4 of the best one cannot
    tell it from a fault it is decoupled from. ``required_gain_ratio`` applies after it.
    ``leakage_ratio`` lambda in [0, 1): an observer's alarm counts only if J_i/Th_i is at
    least lambda x the largest J_j/Th_j of the sample (``evaluation.leakage_threshold``).
    ``isolation_window_s``: an episode names a component only within this long of its
    onset (0: at any time); later it stays "detected, not isolated".
    ``episode_hold_s``: no alarm this long ends an isolated episode (0: it never ends); only
    a fault with a persistent signature ends so: ``dc_gain`` (n_obs, n_faults, with
    ``peak_gain``) >= ``PERSISTENT_GAIN_RATIO`` x peak gain on some usable sensitive
    observer (None: every fault).
    ``quiet_only`` (n_obs bool, None: none): observers used while the building is quiet
    only: no threshold (+inf) while the excitation e_y the threshold is computed on (held
    in an episode) is above ``quiet_rows_level_m_s`` (None: ``ground_motion_level_m_s``)
    (the combined bank's paper rows that see the ground motion, docs/supervisor.md "Both
    banks").
    Sequential test (CUSUM, fdi_supervisor.evaluation; None: off): ``sequential_reference``
    kappa_q, calibrated ``sequential_drift_gain`` kappa_e,i and ``sequential_limit`` h_i
    (n_obs each), ``sequential_cap`` (S_i <= cap h_i).
    Times in seconds, rounded to samples of ``sample_time_s``.
    Raises :class:`SupervisorConfigError` (a ValueError) naming the argument.
    """
    structure = np.asarray(structure, dtype=bool)
    names = tuple(fault_names)
    if structure.ndim != 2 or structure.shape[1] != len(names):
        raise SupervisorConfigError('structure', f'expected n_observers x {len(names)} '
                                    f'(fault_names), got shape {structure.shape}')
    n_obs = structure.shape[0]
    usable = structure.any(axis=1) if usable is None else np.asarray(usable, dtype=bool)
    covariance = np.asarray(residual_covariance_m2_s2, dtype=float)
    if covariance.ndim != 3 or covariance.shape[0] != n_obs or \
            covariance.shape[1] != covariance.shape[2]:
        raise SupervisorConfigError('residual_covariance_m2_s2', f'expected {n_obs} x p x p '
                                    f'values, got shape {covariance.shape}')
    per_observer = {}
    for name, values in (('noise_threshold', noise_threshold),
                         ('output_gain_s_per_m', output_gain_s_per_m),
                         ('input_gain_per_N', input_gain_per_N), ('usable', usable),
                         ('quiet_only', np.zeros(n_obs) if quiet_only is None else quiet_only)):
        if np.shape(values) != (n_obs,):
            raise SupervisorConfigError(name, f'expected {n_obs} values (one per observer), '
                                        f'got shape {np.shape(values)}')
        per_observer[name] = np.asarray(values, dtype=bool if name in ('usable', 'quiet_only')
                                        else float)
    if not sample_time_s > 0:
        raise SupervisorConfigError('sample_time_s', f'must be > 0, got {sample_time_s}')

    def samples(name: str, value: float) -> int:
        if not value >= 0:
            raise SupervisorConfigError(name, f'must be >= 0, got {value}')
        return round(value / sample_time_s)

    window = samples('window_s', window_s)
    if window < 1:
        raise SupervisorConfigError('window_s', f'must be at least one sample '
                                    f'({sample_time_s:g} s)')
    if not excitation_time_constant_s > 0:
        raise SupervisorConfigError('excitation_time_constant_s', 'must be > 0')
    if not (max_gap_samples >= 0 and float(max_gap_samples).is_integer()):
        raise SupervisorConfigError('max_gap_samples', f'must be a whole number >= 0, got '
                                    f'{max_gap_samples}')
    try:
        whitening = tuple(whitening_matrix(c) for c in covariance)
    except ValueError as error:
        raise SupervisorConfigError('residual_covariance_m2_s2', str(error)) from None
    if mismatch_level_m_s is not None and not mismatch_level_m_s >= 0:
        raise SupervisorConfigError('mismatch_level_m_s', f'must be >= 0, got '
                                    f'{mismatch_level_m_s}')
    if not mismatch_bound >= 1:
        raise SupervisorConfigError('mismatch_bound', f'must be >= 1, got {mismatch_bound}')
    if quiet_rows_level_m_s is not None and not quiet_rows_level_m_s >= 0:
        raise SupervisorConfigError('quiet_rows_level_m_s', f'must be >= 0, got '
                                    f'{quiet_rows_level_m_s}')
    if not 0 <= leakage_ratio < 1:
        raise SupervisorConfigError('leakage_ratio', f'must be in [0, 1), got {leakage_ratio}')
    if (required_gain_ratio or sensitivity_ratio) and peak_gain is None:
        raise SupervisorConfigError('peak_gain', 'needed for a required_gain_ratio or '
                                    'sensitivity_ratio > 0')
    if not 0 <= sensitivity_ratio < 1:
        raise SupervisorConfigError('sensitivity_ratio', f'must be in [0, 1), got '
                                    f'{sensitivity_ratio}')
    if sensitivity_ratio:
        structure = required_observers(structure, peak_gain, sensitivity_ratio)
    if dc_gain is not None and (peak_gain is None or np.shape(dc_gain) != structure.shape):
        raise SupervisorConfigError('dc_gain', f'expected {structure.shape} values with a '
                                    f'peak_gain, got shape {np.shape(dc_gain)}')
    required = (structure if peak_gain is None
                else required_observers(structure, peak_gain, required_gain_ratio))
    sequential = None
    if sequential_reference is not None:
        for name, values in (('sequential_drift_gain', sequential_drift_gain),
                             ('sequential_limit', sequential_limit)):
            if np.shape(values) != (n_obs,) or not np.all(np.isfinite(values)):
                raise SupervisorConfigError(name, f'expected {n_obs} finite values (one per '
                                            f'observer), got shape {np.shape(values)}')
        try:
            sequential = SequentialConstants(
                reference=float(sequential_reference),
                drift_gain=np.asarray(sequential_drift_gain, dtype=float),
                limit=np.asarray(sequential_limit, dtype=float), cap=float(sequential_cap))
        except ValueError as error:
            argument = str(error).split(' ')[0]
            raise SupervisorConfigError(f'sequential_{argument}', str(error)) from None
    if sequential is not None and quiet_only is not None and np.any(
            per_observer['quiet_only'] & per_observer['usable'] & ~(sequential.drift_gain > 0)):
        # their Th_i is +inf while the building shakes: the drift kappa_e (s^2 - 1) must be
        # +inf too (S_i = 0), and 0 x inf is not
        raise SupervisorConfigError('sequential_drift_gain', 'must be > 0 on the rows used '
                                    'while the building is quiet only (quiet_only)')
    evaluation = EvaluationConstants(
        whitening=whitening, noise_threshold=per_observer['noise_threshold'],
        output_gain=per_observer['output_gain_s_per_m'],
        input_gain=per_observer['input_gain_per_N'], usable=per_observer['usable'],
        window_samples=window, excitation_time_constant_s=float(excitation_time_constant_s),
        sample_time_s=float(sample_time_s), sequential=sequential,
        quiet_only=None if quiet_only is None else per_observer['quiet_only'],
        shaking_level_m_s=float(ground_motion_level_m_s if quiet_rows_level_m_s is None
                                else quiet_rows_level_m_s))
    ts_ns = round(sample_time_s * NS)
    return SupervisorConfig(
        evaluation=evaluation, structure=structure, required=required, fault_names=names,
        sample_time_ns=ts_ns, warmup_samples=samples('warmup_s', warmup_s),
        max_gap_samples=int(max_gap_samples),
        gap_warmup_samples=(None if gap_warmup_s is None
                            else samples('gap_warmup_s', gap_warmup_s)),
        confirm_time_ns=samples('confirm_time_s', confirm_time_s) * ts_ns,
        episode_timeout_ns=samples('episode_timeout_s', episode_timeout_s) * ts_ns,
        release_time_ns=samples('release_time_s', release_time_s) * ts_ns,
        ground_motion_level_m_s=float(ground_motion_level_m_s),
        mismatch_signature=(None if mismatch_level_m_s is None
                            else mismatch_signature(structure, names)),
        mismatch_level_m_s=math.inf if mismatch_level_m_s is None else float(mismatch_level_m_s),
        mismatch_bound=float(mismatch_bound), leakage_ratio=float(leakage_ratio),
        isolation_window_ns=samples('isolation_window_s', isolation_window_s) * ts_ns,
        episode_hold_ns=samples('episode_hold_s', episode_hold_s) * ts_ns,
        ending_faults=(None if dc_gain is None else persistent_faults(
            structure & per_observer['usable'][:, None], names, dc_gain, peak_gain)))


# a signature persists when the DC gain is at least this part of the band's peak gain
# (measured: damper faults 1e-15, sensor faults 0.4-0.8 on their best observer)
PERSISTENT_GAIN_RATIO = 1e-3


def persistent_faults(sensitive: np.ndarray, fault_names: Sequence[str], dc_gain,
                      peak_gain) -> tuple[str, ...]:
    """The faults whose residual stays while they do: DC gain >= PERSISTENT_GAIN_RATIO x
    peak gain on some ``sensitive`` (usable) observer. The others (a constant damper force:
    zero DC gain to a velocity residual) leave silent residuals while still present."""
    dc, peak = np.asarray(dc_gain, dtype=float), np.asarray(peak_gain, dtype=float)
    persists = sensitive & (dc >= PERSISTENT_GAIN_RATIO * peak) & (peak > 0)
    return tuple(name for j, name in enumerate(fault_names)
                 if name != GROUND_MOTION and persists[:, j].any())


def mismatch_signature(structure: np.ndarray, fault_names: Sequence[str]) -> np.ndarray:
    """M: the observers sensitive to a damper direction (union of the damper faults'
    columns). A stiffness or damping error acts as forces through those directions."""
    dampers = [j for j, name in enumerate(fault_names) if name.startswith('actuator_')]
    return np.asarray(structure, dtype=bool)[:, dampers].any(axis=1)


def required_observers(structure: np.ndarray, peak_gain: np.ndarray, ratio: float) -> np.ndarray:
    """R_f: sensitive observers whose gain to fault f is >= ratio x the column maximum.

    A residual that sees a fault at 1e-5 of the best one is marked sensitive by the design
    but will not alarm for any fault the others can survive; completeness asks only for
    the observers that must see it.
    """
    gain = np.where(structure, np.asarray(peak_gain, dtype=float), 0.0)
    top = gain.max(axis=0, keepdims=True)
    return structure & (gain >= ratio * np.where(top > 0, top, np.inf))


# ---- the per-sample decision --------------------------------------------------------------

# Kinds of sample after the data checks.
ACCEPT, RESTART, INVALID, OUT_OF_ORDER = 'accept', 'restart', 'invalid', 'out_of_order'


@dataclass
class SampleIntake:
    """The data rules of the module docstring, one sample at a time.

    :meth:`check` classifies a sample as ``ACCEPT``, ``RESTART`` (accepted, but the
    evaluation starts afresh: first sample or after a gap or invalid data), ``INVALID`` or
    ``OUT_OF_ORDER``; ``accepted`` counts the accepted samples since the last restart,
    ``warmup_samples`` is the warm-up that restart needs (``gap_warmup_samples`` after a
    gap, ``start_warmup_samples`` otherwise).
    """

    n_observers: int
    n_outputs: int
    sample_time_ns: int
    max_gap_samples: int
    start_warmup_samples: int = 0
    gap_warmup_samples: int = 0
    warmup_samples: int = 0
    missing: int = 0        # samples lost just before the last checked one (its gap)
    last_time_ns: int | None = None
    accepted: int = 0
    problem: str = 'no data yet'     # why the supervisor is (or was last) not evaluating
    counts: dict[str, int] = field(default_factory=lambda: {
        INVALID: 0, OUT_OF_ORDER: 0, 'gaps': 0})

    def __post_init__(self):
        self.warmup_samples = self.start_warmup_samples

    def check(self, time_ns: int, residuals, measurement, command):
        """(kind, reason, (r (n_obs, p) array, y list, u list) or None) of one sample."""
        if self.last_time_ns is not None and time_ns <= self.last_time_ns:
            self.counts[OUT_OF_ORDER] += 1
            return OUT_OF_ORDER, f'out-of-order sample at {time_ns / NS:.3f} s ignored', None
        self.missing = (0 if self.last_time_ns is None else
                        max(0, round((time_ns - self.last_time_ns) / self.sample_time_ns) - 1))
        gap = self.missing > self.max_gap_samples
        self.last_time_ns = time_ns
        problem, sample = self._validate(residuals, measurement, command)
        if problem is not None:
            self.counts[INVALID] += 1
            self.accepted = 0
            self.warmup_samples = self.start_warmup_samples
            self.problem = f'{problem} at {time_ns / NS:.3f} s'
            return INVALID, self.problem, None
        kind = ACCEPT
        if gap or self.accepted == 0:
            if gap:
                self.counts['gaps'] += 1
                self.problem = f'data gap before {time_ns / NS:.3f} s'
                self.warmup_samples = self.gap_warmup_samples
            kind = RESTART
            self.accepted = 0
        self.accepted += 1
        return kind, None, sample

    def _validate(self, residuals, measurement, command):
        """(problem or None, (r, y, u) or None) of one sample's data."""
        try:
            r = np.asarray(residuals, dtype=float)
            y = np.asarray(measurement, dtype=float)
            u = np.asarray(command, dtype=float)
        except (TypeError, ValueError):
            return 'malformed sample', None
        if r.shape != (self.n_observers, self.n_outputs) or y.shape != (self.n_outputs,) \
                or u.ndim != 1:
            return (f'wrong sizes (residuals {r.shape}, measurement {y.shape}, '
                    f'command {u.shape})'), None
        # a finite sum is the quick proof that every residual is finite
        if not math.isfinite(r.sum()) and not np.isfinite(r).all():
            bad = sorted({i + 1 for i in np.nonzero(~np.isfinite(r))[0]})
            return f'non-finite residual of observer {", ".join(map(str, bad))}', None
        y, u = y.tolist(), u.tolist()     # float lists: the evaluator's sums are faster so
        if not all(map(math.isfinite, y)):
            return 'non-finite measurement', None
        if not all(map(math.isfinite, u)):
            return 'non-finite command', None
        return None, (r, y, u)


def compiled_evaluators():
    """(evaluator class, uncertainty evaluator class) of ``compiled_evaluation``: the numba
    twins of fdi_supervisor.compiled."""
    twins = import_compiled('fdi_supervisor.compiled')
    return twins.CompiledResidualEvaluator, twins.CompiledUncertaintyEvaluator


class Supervisor:
    """Per-sample supervisor: :meth:`step` -> :class:`Diagnosis`."""

    def __init__(self, config: SupervisorConfig):
        self.config = c = config
        evaluator, uncertainty = (compiled_evaluators() if c.compiled_evaluation
                                  else (ResidualEvaluator, UncertaintyEvaluator))
        self.evaluator = evaluator(c.evaluation)
        self.isolator = Isolator(c.structure, c.fault_names, c.evaluation.usable,
                                 sample_time_ns=c.sample_time_ns,
                                 confirm_time_ns=c.confirm_time_ns,
                                 episode_timeout_ns=c.episode_timeout_ns,
                                 release_time_ns=c.release_time_ns,
                                 required=c.required,
                                 mismatch_signature=c.mismatch_signature,
                                 hold_time_ns=c.episode_hold_ns,
                                 ending_faults=c.ending_faults,
                                 isolation_window_ns=c.isolation_window_ns)
        n_outputs = c.evaluation.whitening[0].shape[1] if c.evaluation.whitening else 0
        self.intake = SampleIntake(
            c.evaluation.n_observers, n_outputs, c.sample_time_ns, c.max_gap_samples,
            start_warmup_samples=c.warmup_samples,
            gap_warmup_samples=(c.warmup_samples if c.gap_warmup_samples is None
                                else c.gap_warmup_samples))
        self._previous_excitation = (0.0, 0.0)
        self._held = (0.0, 0.0)
        self._last_measurement = None     # y of the last accepted sample (for a gap)
        self._max_bridged = max_bridged_samples(c.sample_time_ns)
        self._previous: tuple[ComponentStatus, ...] | None = None
        self._not_evaluated = np.full(c.evaluation.n_observers, np.nan)
        self._not_evaluated.flags.writeable = False
        self._cache: dict[Any, tuple[ComponentStatus, ...]] = {}
        self._statistic: np.ndarray | None = None     # CUSUM S_i of the last sample
        self.uncertainty = None if c.uncertainty is None else uncertainty(c.uncertainty)
        self._uncertainty_part = None
        self._moving = False        # above the tracking level (last sample decided)

    def step(self, time_ns: int, residuals, measurement, command) -> Diagnosis:
        """One sample: residuals (n_obs, p) m/s, measurement y (p,) m/s, command u (m,) N.

        The supervisor's whole per-sample decision: data rules, J_i and excitation,
        threshold, isolation, statuses. Any input gives a Diagnosis (STALE with the reason
        for bad data), never an exception.
        """
        time_ns = int(time_ns)
        kind, reason, sample = self.intake.check(time_ns, residuals, measurement, command)
        if sample is None:
            if kind == INVALID:
                self.evaluator.reset()
                if self.uncertainty is not None:
                    self.uncertainty.reset()
                self._last_measurement = None
            return self._emit(time_ns, self._stale(reason), self._not_evaluated,
                              self._not_evaluated)
        # lost samples just before this one: the uncertainty filter is bridged over them,
        # as the bank bridged its observers (after a longer gap or invalid data: from rest)
        missing = self.intake.missing
        bridged = self._last_measurement is not None and 0 < missing <= self._max_bridged
        if kind == RESTART:
            self.evaluator.reset()
            if self.uncertainty is not None:
                if bridged:
                    self.uncertainty.restart_window()
                else:
                    self.uncertainty.reset()
        if self.uncertainty is not None and bridged:
            self.uncertainty.bridge(self._last_measurement, sample[1], missing)
        self._last_measurement = sample[1]
        if self.uncertainty is not None:    # tracking: minus delta_hat x r_delta
            sample = (self.uncertainty.correct(sample[0]),) + sample[1:]
        evaluation, e_y, e_u = self.evaluator.step(*sample)
        if self.uncertainty is not None:    # from y up to k-1, like the excitation part
            self._uncertainty_part = self.uncertainty.step(sample[1])
        statuses, threshold = self._decide(time_ns, evaluation, e_y, e_u)
        if self.uncertainty is not None and self.learns():
            self.uncertainty.learn()
        return self._emit(time_ns, statuses, evaluation, threshold, self._statistic)

    def learns(self) -> bool:
        """The tracking learns from the sample just decided: warmed up (an unevaluated
        sample may hold a fault no alarm has seen yet), the building moving (e_y up to
        the sample before above the uncertainty's ``tracking_level_m_s``: at rest the
        regressor is the sensor noise the residual is made of, and what it would learn
        is that noise) and :meth:`learning_allowed`."""
        return (self.intake.accepted > self.intake.warmup_samples and self._moving
                and self.learning_allowed())

    def learning_allowed(self) -> bool:
        """No alarm episode open and no fault latched: a fault must not be learnt as a
        softer building."""
        return not (self.isolator.episode_open or self.isolator.latched_fault)

    def reset(self) -> None:
        """The operator's reset: forget the isolated fault, the open episode and the ended
        episodes (their latched WARN). Evaluation, thresholds and data rules go on (no
        warm-up); a fault still present is isolated afresh at its next alarm."""
        self.isolator.reset()

    def decide_at(self, time_ns: int, evaluation, output_excitation: float,
                  input_excitation: float, *, previous_excitation: tuple[float, float],
                  accepted: int, held: tuple[float, float] | None = None,
                  uncertainty_part: np.ndarray | None = None):
        """(statuses, Th) of :meth:`step`'s decision for an accepted sample, with the state
        a caller that skips samples knows: e_y, e_u up to the sample before
        (``previous_excitation``), ``accepted`` samples since the last restart (this one
        included), in an open episode the ``held`` excitation, and with the uncertainty
        threshold on its part of Th at this sample (the isolator's state is the
        supervisor's own). The compiled chain's decision points."""
        self._previous_excitation = previous_excitation
        if held is not None:
            self._held = held
        if uncertainty_part is not None:
            self._uncertainty_part = uncertainty_part
        self.intake.accepted = accepted
        return self._decide(time_ns, evaluation, output_excitation, input_excitation)

    def stale(self, time_ns: int, reason: str) -> Diagnosis:
        """A STALE diagnosis for the node's wall-clock watchdog (data stopped)."""
        return self._emit(time_ns, self._stale(reason), self._not_evaluated,
                          self._not_evaluated)

    # ---- decisions -----------------------------------------------------------------------
    def _decide(self, time_ns: int, evaluation, output_excitation: float,
                input_excitation: float):
        """(statuses, Th used) of an accepted sample.

        The threshold uses the excitation up to the previous sample: the controller
        answers y_k with u_k at once, so a sensor fault at k would otherwise raise its own
        threshold at its first sample. While an episode is open the excitation is held at
        its pre-onset value (it may fall, not rise), for the same reason.
        """
        c = self.config
        previous_y, previous_u = self._previous_excitation
        self._previous_excitation = (output_excitation, input_excitation)
        if not self.isolator.episode_open:
            self._held = (previous_y, previous_u)
        e_y = min(previous_y, self._held[0])
        e_u = min(previous_u, self._held[1])
        self._held = (e_y, e_u)
        base_threshold = evaluation_threshold(c.evaluation, e_y, e_u)
        if self.uncertainty is not None:
            base_threshold = base_threshold + self._uncertainty_part
        threshold = leakage_threshold(base_threshold, evaluation, c.evaluation.usable,
                                      c.leakage_ratio)
        sequential = c.evaluation.sequential
        if sequential is not None:    # every accepted sample, warm-up included
            self._statistic = self.evaluator.sequential(threshold)
        if self.intake.accepted <= self.intake.warmup_samples:
            detail = self.intake.problem
            return self._stale(f'warming up ({detail})' if detail else 'warming up'), threshold
        self.intake.problem = ''
        # Shaking is judged on e_y up to the previous sample as well: a sensor fault that
        # jumps y must not make its own first alarm look like ground motion.
        shaking = previous_y > c.ground_motion_level_m_s
        self._moving = c.uncertainty is not None and previous_y > c.uncertainty.tracking_level_m_s
        # Mismatch can explain the alarms: at an episode's first alarm the building
        # moved before it (e_y up to k-1 above the mismatch level), and no J_i exceeds
        # mismatch_bound x Th_i (more than a +-30 % model error produces) at that alarm
        # or at any later sample of the episode (the first such sample refutes it).
        alarms = evaluation > threshold
        if sequential is not None:    # an observer alarms if either test does
            alarms = alarms | (self._statistic > sequential.limit)
        open_ = self.isolator.episode_open
        mismatch = False
        if (self.isolator.mismatch_explains if open_ else
                e_y > c.mismatch_level_m_s and alarms.any()):
            mismatch = not (evaluation > c.mismatch_bound * base_threshold).any()
            if open_ and not mismatch:
                self.isolator.refute_mismatch()   # larger than a mismatch: a fault
        # (the isolator ignores observers that are not usable)
        state = self.isolator.step(time_ns, alarms, shaking, mismatch)
        return self._cached((state, shaking), self._statuses, state, shaking), threshold

    def _cached(self, key, make, *args) -> tuple[ComponentStatus, ...]:
        # decisions repeat sample after sample: build each once (bounded, keys may not)
        statuses = self._cache.get(key)
        if statuses is None:
            if len(self._cache) > 256:
                self._cache.clear()
            statuses = self._cache[key] = make(*args)
        return statuses

    def _stale(self, reason: str) -> tuple[ComponentStatus, ...]:
        return self._cached((reason, self.isolator.latched_fault,
                             self.isolator.ended_episodes), self._stale_statuses, reason)

    def _stale_statuses(self, reason: str) -> tuple[ComponentStatus, ...]:
        latched = self.isolator.latched_fault
        note = f' (latched fault: {latched})' if latched else ''
        ended = sorted({episode.fault for episode in self.isolator.ended_episodes})
        if ended:
            note += f' (ended fault episodes: {", ".join(ended)})'
        return tuple(ComponentStatus(name, STALE, reason + note)
                     for name in self.config.status_names)

    def _statuses(self, state: IsolationState, shaking: bool) -> tuple[ComponentStatus, ...]:
        c = self.config
        onset = [] if state.onset_ns is None else [('onset_time', f'{state.onset_ns / NS:.3f}')]
        onset_text = '' if state.onset_ns is None else f'onset {state.onset_ns / NS:.3f} s'
        observers = ','.join(map(str, state.pattern))
        # once an episode has ended (until reset): episode counts, ended episodes latched
        ended = {episode.fault: episode for episode in state.ended}     # the last of each
        counts = {name: 0 for name in ended}
        for episode in state.ended:
            counts[episode.fault] += 1
        current = 1 if state.state == ISOLATED else 0
        total = [('episodes', str(len(state.ended) + current))] if state.ended else []
        out = []
        if state.state == ISOLATED:
            number = f'; episode {len(state.ended) + 1}' if state.ended else ''
            summary = ComponentStatus(SUMMARY, ERROR,
                                      f'fault isolated: {state.fault} ({onset_text}{number})',
                                      tuple(onset + [('fault', state.fault),
                                                     ('alarm_observers', observers)] + total))
        elif state.state == DETECTED:
            candidates = ', '.join(state.candidates) or 'none matches the structure'
            summary = ComponentStatus(SUMMARY, WARN,
                                      f'fault detected, not isolated (candidates: {candidates};'
                                      f' {onset_text})',
                                      tuple(onset + [('alarm_observers', observers)] + total))
        elif state.state == MISMATCH:
            candidates = ', '.join(state.candidates) or 'none'
            summary = ComponentStatus(SUMMARY, WARN,
                                      f'model mismatch explains the alarms, no component named '
                                      f'(candidates: {candidates}; {onset_text})',
                                      tuple(onset + [('alarm_observers', observers)] + total))
        elif state.ended:
            last = state.ended[-1]
            summary = ComponentStatus(SUMMARY, WARN,
                                      f'fault episode ended: {last.fault} '
                                      f'{_occurred(last)} ({len(state.ended)} episode'
                                      f'{"s" if len(state.ended) > 1 else ""} since reset)',
                                      (('fault', last.fault),) + _episode_values(last)
                                      + tuple(total))
        elif state.state == EXCITATION or shaking:
            summary = ComponentStatus(SUMMARY, OK, 'no fault (ground motion is excitation)')
        else:
            summary = ComponentStatus(SUMMARY, OK, 'no fault')
        for name in c.components:
            if state.state == ISOLATED and name == state.fault:
                number = (f'; episode {counts.get(name, 0) + 1}' if state.ended else '')
                out.append(ComponentStatus(name, ERROR,
                                           f'fault isolated: {name} ({onset_text}{number})',
                                           tuple(onset) + ((('episodes', str(
                                               counts.get(name, 0) + 1)),)
                                               if state.ended else ())))
            elif state.state == DETECTED and (name in state.candidates or not state.candidates):
                out.append(ComponentStatus(name, WARN,
                                           f'fault detected, not isolated ({onset_text})',
                                           tuple(onset)))
            elif name in ended:
                n = counts[name]
                out.append(ComponentStatus(name, WARN,
                                           f'fault ended: {_occurred(ended[name])} ({n} '
                                           f'episode{"s" if n > 1 else ""}; latched until '
                                           f'reset)',
                                           _episode_values(ended[name])
                                           + (('episodes', str(n)),)))
            else:
                out.append(ComponentStatus(name, OK, 'no fault'))
        if state.state == EXCITATION or shaking:
            out.append(ComponentStatus(GROUND_MOTION, WARN,
                                       'ground motion present (excitation, not a fault)'))
        else:
            out.append(ComponentStatus(GROUND_MOTION, OK, 'no ground motion'))
        if state.state == MISMATCH:
            out.append(ComponentStatus(MODEL_MISMATCH, WARN,
                                       f'residuals explained by a stiffness/damping error of '
                                       f'the model: alarms of observers {observers} within the '
                                       f'damper directions during ground motion ({onset_text})',
                                       tuple(onset + [('alarm_observers', observers)])))
        else:
            out.append(ComponentStatus(MODEL_MISMATCH, OK, 'residuals explained by the model'))
        out.append(summary)
        return tuple(out)

    def _emit(self, time_ns, statuses, evaluation, threshold, sequential=None) -> Diagnosis:
        changed = statuses != self._previous
        self._previous = statuses
        return Diagnosis(time_ns, statuses, evaluation, threshold, changed, sequential)


def _occurred(episode: EndedEpisode) -> str:
    return (f'occurred at {episode.onset_ns / NS:.3f} s, for '
            f'{(episode.end_ns - episode.onset_ns) / NS:.3f} s')


def _episode_values(episode: EndedEpisode) -> tuple[tuple[str, str], ...]:
    """onset_time, end_time (the last alarm) and duration of an ended episode, s."""
    return (('onset_time', f'{episode.onset_ns / NS:.3f}'),
            ('end_time', f'{episode.end_ns / NS:.3f}'),
            ('duration', f'{(episode.end_ns - episode.onset_ns) / NS:.3f}'))


# ---- a whole record -------------------------------------------------------------------------

@dataclass
class DiagnosisRecord:
    """Decisions over a record: ``levels`` (N, n_status) in ``status_names`` order,
    ``evaluation``/``threshold`` (N, n_obs) (NaN where not evaluated), ``alarms``, and
    ``changes``: (sample index, statuses) at every change of decision; ``sequential``
    the CUSUM S_i (N, n_obs) (NaN where not evaluated; None: the test is off).
    """

    time_ns: np.ndarray
    status_names: list[str]
    levels: np.ndarray
    evaluation: np.ndarray
    threshold: np.ndarray
    alarms: np.ndarray
    changes: list[tuple[int, tuple[ComponentStatus, ...]]]
    sequential: np.ndarray | None = None

    def first_time_s(self, name: str, level: int, after_s: float = -np.inf) -> float | None:
        """Sim time (s) of the first sample at or after ``after_s`` with ``name`` at ``level``."""
        column = self.levels[:, self.status_names.index(name)]
        hits = np.nonzero((column == level) & (self.time_ns / NS >= after_s - 1e-12))[0]
        return None if hits.size == 0 else float(self.time_ns[hits[0]] / NS)

    def statuses_at(self, index: int) -> tuple[ComponentStatus, ...]:
        current = None
        for k, statuses in self.changes:
            if k > index:
                break
            current = statuses
        return current


def supervise(config: SupervisorConfig, time_ns: Sequence[int], residuals: np.ndarray,
              measurement: np.ndarray, command: np.ndarray,
              reset_at_ns: Sequence[int] = ()) -> DiagnosisRecord:
    """:meth:`Supervisor.step` over a record, on a fresh supervisor.

    residuals (N, n_obs, p) (or a list of n_obs (N, p) arrays as run_bank returns),
    measurement (N, p), command (N, m); ``alarms`` = usable & (J > Th or S > h) per
    sample (S > h only with the sequential test on).
    ``reset_at_ns``: :meth:`Supervisor.reset` before the first sample stamped at or after
    each of these times (the operator's reset, as the node's ``/fdi/reset``).
    """
    supervisor = Supervisor(config)
    times = [int(t) for t in time_ns]
    if isinstance(residuals, (list, tuple)):
        residuals = np.stack([np.asarray(r, dtype=float) for r in residuals], axis=1)
    residuals = np.asarray(residuals, dtype=float)
    measurement = np.asarray(measurement, dtype=float)
    command = np.asarray(command, dtype=float)
    n_obs, names = config.evaluation.n_observers, config.status_names
    levels, evaluation, threshold, changes = [], [], [], []
    sequential = config.evaluation.sequential
    statistic = [] if sequential is not None else None
    row = None
    resets = sorted(int(t) for t in reset_at_ns)
    for k, t in enumerate(times):
        if resets and t >= resets[0]:
            supervisor.reset()
            resets = [r for r in resets if r > t]
        diagnosis = supervisor.step(t, residuals[k], measurement[k], command[k])
        evaluation.append(diagnosis.evaluation)
        threshold.append(diagnosis.threshold)
        if statistic is not None:
            statistic.append(supervisor._not_evaluated if diagnosis.sequential is None
                             else diagnosis.sequential)
        if diagnosis.changed:
            changes.append((k, diagnosis.statuses))
            row = [status.level for status in diagnosis.statuses]
        levels.append(row)
    evaluation = np.array(evaluation, dtype=float).reshape(-1, n_obs)
    threshold = np.array(threshold, dtype=float).reshape(-1, n_obs)
    alarms = config.evaluation.usable & (np.nan_to_num(evaluation, nan=-np.inf) > threshold)
    if statistic is not None:
        statistic = np.array(statistic, dtype=float).reshape(-1, n_obs)
        alarms |= config.evaluation.usable & (np.nan_to_num(statistic, nan=-np.inf)
                                              > sequential.limit)
    return DiagnosisRecord(np.asarray(times, dtype=np.int64), names,
                           np.array(levels, dtype=np.int8).reshape(-1, len(names)),
                           evaluation, threshold, alarms, changes, statistic)
