"""The supervisor: evaluation + thresholds + isolation -> a Diagnosis per sample (no rclpy).

:class:`Supervisor` is stepped once per sample (the node does that); :func:`supervise`
runs a whole record with the vectorised evaluation and gives the same decisions sample
by sample. The decision logic (validity, warm-up, isolation, messages) is one code path
shared by both; only J_i and Th_i have two implementations (ring buffer / scipy filters).

Data rules (a sample k is the residuals of all observers, y_k and u_k stamped t_k):

* out of order (t_k not after the last accepted stamp): ignored, STALE for that sample;
* not finite or of the wrong shape: evaluation reset, STALE, warm-up restarts;
* a gap of more than ``max_gap_samples`` missing samples: evaluation reset, warm-up;
* warm-up: the first ``warmup_s`` of accepted samples after a reset are STALE (window
  and excitation filters still filling, observers converging). A latched fault is kept
  across resets; new isolations are made only on warmed-up samples.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fdi_supervisor.evaluation import (
    CALIBRATION_SETTINGS,
    EvaluationConstants,
    ResidualEvaluator,
    evaluate_segment,
    whitening_matrix,
)
from fdi_supervisor.evaluation import threshold as evaluation_threshold
from fdi_supervisor.isolation import (
    DETECTED,
    EXCITATION,
    GROUND_MOTION,
    ISOLATED,
    IsolationState,
    Isolator,
)
from sil_common.parameters import ParameterError, get_float, get_float_list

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
    ``changed``: the decision differs from the previous sample's (publish at once).
    """

    time_ns: int
    statuses: tuple[ComponentStatus, ...]
    evaluation: np.ndarray
    threshold: np.ndarray
    changed: bool

    def status(self, name: str) -> ComponentStatus:
        for status in self.statuses:
            if status.name == name:
                return status
        raise KeyError(name)

    def summary_values(self) -> list[tuple[str, str]]:
        """KeyValues of the summary status: its own plus J_i and Th_i of every observer."""
        values = list(self.status(SUMMARY).values)
        for i, (j, th) in enumerate(zip(self.evaluation, self.threshold, strict=True), 1):
            values += [(f'J_{i}', f'{j:.6g}'), (f'Th_{i}', f'{th:.6g}')]
        return values


@dataclass(frozen=True)
class SupervisorConfig:
    """Everything the supervisor needs; see docs/supervisor.md for each constant."""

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

    @property
    def components(self) -> list[str]:
        return [name for name in self.fault_names if name != GROUND_MOTION]

    @property
    def status_names(self) -> list[str]:
        return self.components + [GROUND_MOTION, SUMMARY]

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], bank, bank_name: str,
                        n_outputs: int) -> SupervisorConfig:
        """From the flat parameters and a uio_bank BankDesign (structure, usable).

        ``bank_name`` selects ``supervisor.calibration.<bank_name>.*``.
        """
        n_obs = len(bank.usable)
        prefix = f'supervisor.calibration.{bank_name}.'
        if prefix + 'noise_threshold' not in params:
            raise ParameterError(f'parameter {prefix}noise_threshold is missing: run '
                                 f'`calibrate` for the {bank_name} bank')
        if prefix + 'bank_noise_gain' in params:
            recorded = np.array(get_float_list(params, prefix + 'bank_noise_gain'))
            current = np.asarray(bank.noise_gain, dtype=float)
            if recorded.shape != current.shape or not np.allclose(recorded, current,
                                                                  rtol=1e-6, atol=0.0):
                raise ParameterError(f'parameter {prefix}bank_noise_gain: the calibration was '
                                     f'made for another {bank_name} bank design: run '
                                     f'`calibrate` again')
        if prefix + 'settings' in params:
            recorded = np.array(get_float_list(params, prefix + 'settings'))
            current = [get_float(params, 'supervisor.' + key) for key in CALIBRATION_SETTINGS]
            changed = [f'supervisor.{key} = {now:g} (calibrated with {then:g})'
                       for key, now, then in zip(CALIBRATION_SETTINGS, current, recorded,
                                                 strict=False)
                       if not np.isclose(now, then, rtol=1e-9, atol=0.0)]
            if changed or recorded.size != len(CALIBRATION_SETTINGS):
                raise ParameterError(f'{", ".join(changed) or prefix + "settings: wrong size"}: '
                                     f'the {bank_name} calibration is stale: run `calibrate` '
                                     'again')
        sample_time_s = get_float(params, 'sample_time_s')
        covariance = np.array(get_float_list(params, prefix + 'residual_covariance_m2_s2'))
        if covariance.size != n_obs * n_outputs ** 2:
            raise ParameterError(f'parameter {prefix}residual_covariance_m2_s2: expected '
                                 f'{n_obs} x {n_outputs} x {n_outputs} values, got '
                                 f'{covariance.size}')
        covariance = covariance.reshape(n_obs, n_outputs, n_outputs)

        def per_observer(key: str) -> np.ndarray:
            values = np.array(get_float_list(params, prefix + key))
            if values.size != n_obs:
                raise ParameterError(f'parameter {prefix}{key}: expected {n_obs} values, '
                                     f'got {values.size}')
            return values

        def samples(key: str) -> int:
            value = get_float(params, 'supervisor.' + key)
            if value < 0:
                raise ParameterError(f'parameter supervisor.{key} must be >= 0')
            return round(value / sample_time_s)

        if samples('window_s') < 1:
            raise ParameterError(f'parameter supervisor.window_s must be at least one sample '
                                 f'({sample_time_s:g} s)')
        try:
            whitening = tuple(whitening_matrix(c) for c in covariance)
        except ValueError as error:
            raise ParameterError(f'parameter {prefix}residual_covariance_m2_s2: {error}') from None
        evaluation = EvaluationConstants(
            whitening=whitening,
            noise_threshold=per_observer('noise_threshold'),
            output_gain=per_observer('output_gain_s_per_m'),
            input_gain=per_observer('input_gain_per_N'),
            usable=np.asarray(bank.usable, dtype=bool),
            window_samples=samples('window_s'),
            excitation_time_constant_s=get_float(params, 'supervisor.excitation_time_constant_s'),
            sample_time_s=sample_time_s)
        ts_ns = round(sample_time_s * NS)
        structure = np.asarray(bank.structure, dtype=bool)
        ratio = get_float(params, 'supervisor.required_gain_ratio')
        return cls(evaluation=evaluation, structure=structure,
                   required=required_observers(structure, bank.peak_gain, ratio),
                   fault_names=tuple(bank.fault_names), sample_time_ns=ts_ns,
                   warmup_samples=samples('warmup_s'),
                   max_gap_samples=int(get_float(params, 'supervisor.max_gap_samples')),
                   confirm_time_ns=samples('confirm_time_s') * ts_ns,
                   episode_timeout_ns=samples('episode_timeout_s') * ts_ns,
                   release_time_ns=samples('release_time_s') * ts_ns,
                   ground_motion_level_m_s=get_float(params, 'supervisor.ground_motion_level_m_s'))


def required_observers(structure: np.ndarray, peak_gain: np.ndarray, ratio: float) -> np.ndarray:
    """R_f: sensitive observers whose gain to fault f is >= ratio x the column maximum.

    A residual that sees a fault at 1e-5 of the best one is marked sensitive by the design
    but will not alarm for any fault the others can survive; completeness asks only for
    the observers that must see it.
    """
    gain = np.where(structure, np.asarray(peak_gain, dtype=float), 0.0)
    top = gain.max(axis=0, keepdims=True)
    return structure & (gain >= ratio * np.where(top > 0, top, np.inf))


# Kinds of sample after the data checks.
_ACCEPT, _RESTART, _INVALID, _OUT_OF_ORDER = 'accept', 'restart', 'invalid', 'out_of_order'


@dataclass
class _Intake:
    """State of the data checks (shared by step and batch)."""

    last_time_ns: int | None = None
    accepted: int = 0               # accepted samples since the last reset
    problem: str = 'no data yet'
    counts: dict[str, int] = field(default_factory=lambda: {
        _INVALID: 0, _OUT_OF_ORDER: 0, 'gaps': 0})


class Supervisor:
    """Per-sample supervisor: :meth:`step` -> :class:`Diagnosis`."""

    def __init__(self, config: SupervisorConfig):
        self.config = config
        c = config
        self.evaluator = ResidualEvaluator(c.evaluation)
        self.isolator = Isolator(c.structure, c.fault_names, c.evaluation.usable,
                                 sample_time_ns=c.sample_time_ns,
                                 confirm_time_ns=c.confirm_time_ns,
                                 episode_timeout_ns=c.episode_timeout_ns,
                                 release_time_ns=c.release_time_ns,
                                 required=c.required)
        self._previous_excitation = (0.0, 0.0)
        self._held = (0.0, 0.0)
        self.intake = _Intake()
        self._n_outputs = c.evaluation.whitening[0].shape[1] if c.evaluation.whitening else 0
        self._previous: tuple[ComponentStatus, ...] | None = None
        self._cache: dict[Any, tuple[ComponentStatus, ...]] = {}

    # ---- data checks -------------------------------------------------------------------
    def _validate(self, residuals, measurement, command):
        """(problem or None, (r, y, u) as float arrays or None) of one sample's data."""
        try:
            r = np.asarray(residuals, dtype=float)
            y = np.asarray(measurement, dtype=float)
            u = np.asarray(command, dtype=float)
        except (TypeError, ValueError):
            return 'malformed sample', None
        n_obs = self.config.evaluation.n_observers
        if r.shape != (n_obs, self._n_outputs) or y.shape != (self._n_outputs,) or u.ndim != 1:
            return (f'wrong sizes (residuals {r.shape}, measurement {y.shape}, '
                    f'command {u.shape})'), None
        if not np.all(np.isfinite(r)):
            bad = sorted({i + 1 for i in np.nonzero(~np.isfinite(r))[0]})
            return f'non-finite residual of observer {", ".join(map(str, bad))}', None
        if not np.all(np.isfinite(y)):
            return 'non-finite measurement', None
        if not np.all(np.isfinite(u)):
            return 'non-finite command', None
        return None, (r, y, u)

    def _check(self, time_ns: int, residuals, measurement, command):
        """Classify one sample: (kind, reason, arrays or None); updates the intake."""
        if self.intake.last_time_ns is not None and time_ns <= self.intake.last_time_ns:
            kind, reason = self._classify(time_ns, None)
            return kind, reason, None
        problem, arrays = self._validate(residuals, measurement, command)
        kind, reason = self._classify(time_ns, problem)
        return kind, reason, arrays

    def _classify(self, time_ns: int, problem: str | None):
        """The intake's state machine given a sample's validity (shared by step and batch)."""
        intake = self.intake
        if intake.last_time_ns is not None and time_ns <= intake.last_time_ns:
            intake.counts[_OUT_OF_ORDER] += 1
            return _OUT_OF_ORDER, f'out-of-order sample at {time_ns / NS:.3f} s ignored'
        gap = (intake.last_time_ns is not None and time_ns - intake.last_time_ns
               > (self.config.max_gap_samples + 1) * self.config.sample_time_ns)
        intake.last_time_ns = time_ns
        if problem is not None:
            intake.counts[_INVALID] += 1
            intake.accepted = 0
            intake.problem = f'{problem} at {time_ns / NS:.3f} s'
            return _INVALID, intake.problem
        kind = _ACCEPT
        if gap or intake.accepted == 0:
            if gap:
                intake.counts['gaps'] += 1
                intake.problem = f'data gap before {time_ns / NS:.3f} s'
            kind = _RESTART
            intake.accepted = 0
        intake.accepted += 1
        return kind, None

    # ---- decisions ---------------------------------------------------------------------
    def _stale(self, reason: str) -> tuple[ComponentStatus, ...]:
        latched = self.isolator.latched_fault
        note = f' (latched fault: {latched})' if latched else ''
        names = self.config.status_names
        return tuple(ComponentStatus(name, STALE, reason + note) for name in names)

    def _decide(self, time_ns: int, evaluation, output_excitation, input_excitation):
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
        threshold = evaluation_threshold(c.evaluation, e_y, e_u)
        if self.intake.accepted <= c.warmup_samples:
            detail = self.intake.problem
            return self._stale(f'warming up ({detail})' if detail else 'warming up'), threshold
        self.intake.problem = ''
        alarms = c.evaluation.usable & (evaluation > threshold)
        # Shaking is judged on e_y up to the previous sample as well: a sensor fault that
        # jumps y must not make its own first alarm look like ground motion.
        shaking = bool(previous_y > c.ground_motion_level_m_s)
        state = self.isolator.step(time_ns, alarms, shaking)
        key = (state, shaking)
        statuses = self._cache.get(key)
        if statuses is None:
            statuses = self._statuses(state, shaking)
            if len(self._cache) > 256:   # bounded: keys repeat, but never grow without end
                self._cache.clear()
            self._cache[key] = statuses
        return statuses, threshold

    def _statuses(self, state: IsolationState, shaking: bool) -> tuple[ComponentStatus, ...]:
        c = self.config
        onset = [] if state.onset_ns is None else [('onset_time', f'{state.onset_ns / NS:.3f}')]
        onset_text = '' if state.onset_ns is None else f'onset {state.onset_ns / NS:.3f} s'
        observers = ','.join(map(str, state.pattern))
        out = []
        if state.state == ISOLATED:
            summary = ComponentStatus(SUMMARY, ERROR,
                                      f'fault isolated: {state.fault} ({onset_text})',
                                      tuple(onset + [('fault', state.fault),
                                                     ('alarm_observers', observers)]))
        elif state.state == DETECTED:
            candidates = ', '.join(state.candidates) or 'none matches the structure'
            summary = ComponentStatus(SUMMARY, WARN,
                                      f'fault detected, not isolated (candidates: {candidates};'
                                      f' {onset_text})',
                                      tuple(onset + [('alarm_observers', observers)]))
        elif state.state == EXCITATION or shaking:
            summary = ComponentStatus(SUMMARY, OK, 'no fault (ground motion is excitation)')
        else:
            summary = ComponentStatus(SUMMARY, OK, 'no fault')
        for name in c.components:
            if state.state == ISOLATED and name == state.fault:
                out.append(ComponentStatus(name, ERROR,
                                           f'fault isolated: {name} ({onset_text})',
                                           tuple(onset)))
            elif state.state == DETECTED and (name in state.candidates or not state.candidates):
                out.append(ComponentStatus(name, WARN,
                                           f'fault detected, not isolated ({onset_text})',
                                           tuple(onset)))
            else:
                out.append(ComponentStatus(name, OK, 'no fault'))
        if state.state == EXCITATION or shaking:
            out.append(ComponentStatus(GROUND_MOTION, WARN,
                                       'ground motion present (excitation, not a fault)'))
        else:
            out.append(ComponentStatus(GROUND_MOTION, OK, 'no ground motion'))
        out.append(summary)
        return tuple(out)

    def _emit(self, time_ns, statuses, evaluation, threshold) -> Diagnosis:
        changed = statuses != self._previous
        self._previous = statuses
        return Diagnosis(time_ns, statuses, evaluation, threshold, changed)

    # ---- public --------------------------------------------------------------------
    def step(self, time_ns: int, residuals, measurement, command) -> Diagnosis:
        """One sample: residuals (n_obs, p) m/s, measurement y (p,) m/s, command u (m,) N."""
        n_obs = self.config.evaluation.n_observers
        kind, reason, arrays = self._check(int(time_ns), residuals, measurement, command)
        if arrays is None:
            if kind == _INVALID:
                self.evaluator.reset()
            nan = np.full(n_obs, np.nan)
            return self._emit(time_ns, self._stale(reason), nan, nan)
        if kind == _RESTART:
            self.evaluator.reset()
        evaluation, _, e_y, e_u = self.evaluator.step(*arrays)
        statuses, threshold = self._decide(int(time_ns), evaluation, e_y, e_u)
        return self._emit(time_ns, statuses, evaluation, threshold)

    def stale(self, time_ns: int, reason: str) -> Diagnosis:
        """A STALE diagnosis for the node's wall-clock watchdog (data stopped)."""
        nan = np.full(self.config.evaluation.n_observers, np.nan)
        return self._emit(time_ns, self._stale(reason), nan, nan)


@dataclass
class DiagnosisRecord:
    """Decisions over a record: ``levels`` (N, n_status) in ``status_names`` order,
    ``evaluation``/``threshold`` (N, n_obs) (NaN where not evaluated), ``alarms``, and
    ``changes``: (sample index, statuses) at every change of decision.
    """

    time_ns: np.ndarray
    status_names: list[str]
    levels: np.ndarray
    evaluation: np.ndarray
    threshold: np.ndarray
    alarms: np.ndarray
    changes: list[tuple[int, tuple[ComponentStatus, ...]]]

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
              measurement: np.ndarray, command: np.ndarray) -> DiagnosisRecord:
    """Batch over a record: residuals (N, n_obs, p) (or a list of n_obs (N, p) arrays as
    run_bank returns), measurement (N, p), command (N, m); a fresh supervisor."""
    supervisor = Supervisor(config)
    times = [int(t) for t in time_ns]
    if isinstance(residuals, (list, tuple)):
        residuals = np.stack([np.asarray(r, dtype=float) for r in residuals], axis=1)
    residuals = np.asarray(residuals, dtype=float)
    measurement = np.asarray(measurement, dtype=float)
    command = np.asarray(command, dtype=float)
    n, n_obs = len(times), config.evaluation.n_observers
    # Pass 1: the same data checks as step(): validity vectorised (rows with a non-finite
    # value get the message step() would give), then the shared state machine.
    finite = (np.isfinite(residuals).all(axis=(1, 2)) & np.isfinite(measurement).all(axis=1)
              & np.isfinite(command).all(axis=1))
    shape_problem, _ = supervisor._validate(residuals[0], measurement[0], command[0]) \
        if n else (None, None)
    if shape_problem is not None and shape_problem.startswith('wrong sizes'):
        problems = [shape_problem] * n
    else:
        problems = [None if finite[k] else
                    supervisor._validate(residuals[k], measurement[k], command[k])[0]
                    for k in range(n)]
    kinds = [supervisor._classify(t, problems[k])[0] for k, t in enumerate(times)]
    supervisor.intake = _Intake()   # pass 3 replays the intake from the start
    # Pass 2: vectorised evaluation on each run of accepted samples between resets.
    evaluation = np.full((n, n_obs), np.nan)
    threshold = np.full((n, n_obs), np.nan)
    e_y = np.full(n, np.nan)
    e_u = np.full(n, np.nan)
    accepted = [k for k, kind in enumerate(kinds) if kind in (_ACCEPT, _RESTART)]
    starts = [i for i, k in enumerate(accepted) if kinds[k] == _RESTART] + [len(accepted)]
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        idx = np.array(accepted[a:b])
        j, _, ey, eu = evaluate_segment(config.evaluation, residuals[idx], measurement[idx],
                                        command[idx])
        evaluation[idx], e_y[idx], e_u[idx] = j, ey, eu
    # Pass 3: the shared decision logic.
    names = config.status_names
    levels = np.zeros((n, len(names)), dtype=np.int8)
    changes = []
    previous = None
    for k, t in enumerate(times):
        kind, reason = supervisor._classify(t, problems[k])
        if kind in (_INVALID, _OUT_OF_ORDER):
            statuses = supervisor._stale(reason)
        else:
            statuses, threshold[k] = supervisor._decide(t, evaluation[k], e_y[k], e_u[k])
        if statuses != previous:
            changes.append((k, statuses))
            levels_now = np.array([s.level for s in statuses], dtype=np.int8)
            previous = statuses
        levels[k] = levels_now
    alarms = config.evaluation.usable & (np.nan_to_num(evaluation, nan=-np.inf) > threshold)
    return DiagnosisRecord(np.asarray(times, dtype=np.int64), names, levels, evaluation,
                           threshold, alarms, changes)
