"""The supervisor over a whole record, deciding only where a decision can change.

``fdi_supervisor.supervisor.supervise`` runs the supervisor's decision (thresholds held
during an episode, warm-up, isolation, messages) in Python at every sample: most of the
cost of an offline run. Here J_i, e_y, e_u, the threshold Th_i(k) outside episodes and
its alarms come from one compiled loop (:func:`evaluate`), and the supervisor's own
decision (``Supervisor._decide``, the node's code path) runs only at the samples where
its answer, or a state it carries forward, can change (``Supervisor.decide_at``, the
node's ``_decide`` with the state of the sample before given):

* the first sample and the first warmed-up one;
* every change of "the building is shaking" (e_y(k-1) above its level) and of "the
  building moves" (above the mismatch level: the model-mismatch hypothesis; it counts
  only at an episode's first alarm, always decided, so this errs on the safe side);
* with no episode open: every alarm while no fault is latched; while a fault whose
  episode can end is isolated, the last sample of every stretch of alarms (the
  isolator's last alarm) and the instant the hold time after it expires (the episode
  ends: latched WARN); nothing while a fault that cannot end is isolated (release time
  0), every sample while a latch may be released (release time > 0);
* in an open episode, whose threshold is held (a running minimum of the excitation
  from its first alarm, computed as an array): the first sample of each new alarm
  pattern and the last of the one before (the isolator's pattern and last alarm), the
  first sample of every stretch of alarms above the mismatch bound (refuting a model
  mismatch), and the instants its confirm time and its timeout expire.

Between those samples the decision is the previous one. Deciding a sample more than
needed never changes a result (the supervisor's state is set as after the sample
before), so the rule errs on that side. Exact for records of accepted samples only
(finite, in order, no gap: what a simulated run is) of at most 63 observers; any other
record goes through ``supervise`` (and so does a record with the sequential test on and a
release time > 0, or with both the sequential test and the uncertainty threshold on).

The uncertainty threshold (when on) adds sum_j delta_max,j J_delta,j,i(k) to Th_i: a
linear filter of the measurement alone, computed once for the record (a compiled sparse
state-space loop, :func:`fast_kernels.sparse_state_space_output`, then
``uncertainty.uncertainty_part``). With tracking, the evaluated residuals are corrected by
delta_hat(k-1), which learns only while no episode is open and no fault is latched
and the building moves (``Supervisor.learns``): the record is evaluated as if no
episode ever stopped it, and at a decision that stops (or resumes)
the learning the estimates (``uncertainty.tracked_estimates``), the corrected residuals
and J_i are recomputed for the rest of the record (the samples before are unchanged:
they used the estimates up to the sample before).

The sequential test (CUSUM S_i, when on) depends on the threshold applied at every past
sample, held in episodes: S_i is first computed on the unheld threshold (a compiled loop,
:func:`fast_kernels.sequential_statistic`, the step's operations), its alarms S_i > h_i
join the window's; an episode recomputes it from its first sample on its held threshold,
and when an episode ends the rest of the record is recomputed from the state reached, on
the unheld threshold again. The supervisor's own step is given S_i(k-1) and eps_i(k)
before each decision.

Written against the public decision point ``Supervisor.decide_at`` and the isolator's
``episode_open``, ``latched_fault``, ``isolation_can_end``, ``last_alarm_ns``; checked
against ``supervise`` by tests/test_fast_chain.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_array

from fdi_evaluation import fast_kernels
from fdi_supervisor.evaluation import leakage_threshold, quiet_rows_off, whitened_energy
from fdi_supervisor.evaluation import threshold as evaluation_threshold
from fdi_supervisor.supervisor import DiagnosisRecord, Supervisor, SupervisorConfig, supervise
from fdi_supervisor.uncertainty import (
    UncertaintyThreshold,
    stacked_output,
    tracked_estimates,
    uncertainty_part,
)

MAX_OBSERVERS = 63      # one bit of an int64 alarm mask each


@dataclass(frozen=True)
class UnheldEvaluation:
    """J_i, e_y, e_u over a record from a reset, the threshold Th_i(k) on the excitation
    up to k-1 as it is outside an episode, and its alarms (bit i: observer i + 1)."""

    evaluation: np.ndarray          # (N, n_obs)
    output_excitation: np.ndarray   # (N,) m/s
    input_excitation: np.ndarray    # (N,) N
    threshold: np.ndarray           # (N, n_obs)
    alarm_mask: np.ndarray          # (N,) int64


def evaluate(config: SupervisorConfig, residuals: np.ndarray, measurement: np.ndarray,
             command: np.ndarray) -> UnheldEvaluation:
    """The compiled evaluation: ``evaluate_segment`` and ``threshold`` to rounding."""
    c = config.evaluation
    n_obs, p = c.n_observers, residuals.shape[2]
    if n_obs > MAX_OBSERVERS:
        raise ValueError(f'{n_obs} observers: the alarm masks hold {MAX_OBSERVERS}')
    rank = np.array([w.shape[0] if c.usable[i] else 0 for i, w in enumerate(c.whitening)],
                    dtype=np.int64)
    whitening = np.zeros((n_obs, max(int(rank.max(initial=0)), 1), p))
    for i, w in enumerate(c.whitening):
        whitening[i, :rank[i]] = w[:rank[i]]
    n = residuals.shape[0]
    out = UnheldEvaluation(np.empty((n, n_obs)), np.empty(n), np.empty(n),
                           np.empty((n, n_obs)), np.empty(n, dtype=np.int64))
    kernel = fast_kernels.evaluation_kernel(tuple(int(r) for r in rank), p, c.window_samples)
    kernel(whitening, np.asarray(c.usable, dtype=np.bool_), c.excitation_pole,
           *(np.ascontiguousarray(a, dtype=float) for a in (
               c.noise_threshold, c.output_gain, c.input_gain, residuals, measurement,
               command)),
           out.evaluation, out.output_excitation, out.input_excitation, out.threshold,
           out.alarm_mask)
    if c.quiet_only is not None:    # uio.bank: both: no threshold on them while shaking
        previous_y = np.concatenate([[0.0], out.output_excitation[:-1]])
        out.threshold[:] = quiet_rows_off(c, out.threshold, previous_y)
        out.alarm_mask[:] = _alarm_masks(c, out.evaluation, out.threshold)
    return out


def _all_accepted(config: SupervisorConfig, times: np.ndarray, residuals, measurement,
                  command) -> bool:
    """Every sample passes the supervisor's data checks and none is missing."""
    n_obs = config.evaluation.n_observers
    p = config.evaluation.whitening[0].shape[1] if n_obs else 0
    return (times.size > 0 and residuals.ndim == 3 and residuals.shape[1:] == (n_obs, p)
            and measurement.shape == (times.size, p) and command.ndim == 2
            and command.shape[0] == times.size
            and bool(np.all(np.diff(times) > 0))
            # no lost sample: across one the Python supervisor bridges its filters
            and bool(np.all(np.diff(times) < 1.5 * config.sample_time_ns))
            and bool(np.isfinite(residuals).all() and np.isfinite(measurement).all()
                     and np.isfinite(command).all()))


class _Episode:
    """An open episode from sample ``start``: the held threshold (the excitation may
    fall, not rise: running minimum of e(k-1) from the opening sample) and its alarms
    as bit masks, computed for a growing stretch of samples."""

    def __init__(self, config, start, evaluation, previous_y, previous_u, sequential=None,
                 uncertainty_part=None):
        self.config, self.start = config, start
        self._evaluation, self._previous = evaluation, (previous_y, previous_u)
        self._sequential = sequential     # _Sequential and its state S(start - 1), or None
        self._uncertainty_part = uncertainty_part     # (N, n_obs) or None
        self.end = start
        self._extend(start + 4 * max(config.episode_timeout_ns // config.sample_time_ns, 256))

    def _extend(self, end):
        c = self.config.evaluation
        s, end = self.start, min(end, self._evaluation.shape[0])
        self.held_y = np.minimum.accumulate(self._previous[0][s:end])
        self.held_u = np.minimum.accumulate(self._previous[1][s:end])
        base = evaluation_threshold(c, self.held_y, self.held_u)
        if self._uncertainty_part is not None:      # not held: the window's own response
            base = base + self._uncertainty_part[s:end]
        self.threshold = leakage_threshold(base, self._evaluation[s:end], c.usable,
                                           self.config.leakage_ratio)
        self.mask = _alarm_masks(c, self._evaluation[s:end], self.threshold)
        if self._sequential is not None:      # the CUSUM on the held threshold
            sequential, state = self._sequential
            self.statistic = sequential.path(s, end, self.threshold, state)
            self.mask |= sequential.masks(self.statistic)
        changed = s + 1 + np.flatnonzero(self.mask[1:] != self.mask[:-1])
        # alarms too large for a model mismatch (the first refutes the hypothesis)
        large = (self._evaluation[s:end] > self.config.mismatch_bound * base).any(axis=1)
        rising = s + np.flatnonzero(large & ~np.concatenate([[False], large[:-1]]))
        # the first sample of a new alarm pattern and the last of the one before (its
        # last alarm starts the episode timeout), and the first of each large stretch
        self.changes = np.union1d(np.union1d(changed - 1, changed), rising)
        self.end = end

    def cover(self, index):
        """Make the arrays reach sample ``index`` (doubling the stretch)."""
        while index >= self.end and self.end < self._evaluation.shape[0]:
            self._extend(self.start + 2 * (self.end - self.start))


class _Sequential:
    """The CUSUM of a record: energies eps_i(k) and the compiled recursion."""

    def __init__(self, constants, residuals):
        q = constants.sequential
        self.constants = constants
        self.energy = whitened_energy(constants, residuals)
        theta = np.asarray(constants.noise_threshold, dtype=float)
        self._arguments = (np.where(theta > 0, theta, 1.0), float(q.reference),
                           np.ascontiguousarray(q.drift_gain, dtype=float),
                           q.cap * np.asarray(q.limit, dtype=float))
        self._limit = np.asarray(q.limit, dtype=float)
        self._bits = np.left_shift(1, np.arange(constants.n_observers, dtype=np.int64))

    def path(self, start: int, end: int, threshold: np.ndarray, state: np.ndarray):
        """S over samples start..end-1 from S(start - 1) = ``state``, on the applied
        ``threshold`` (end - start, n_obs)."""
        out = np.empty((end - start, self.energy.shape[1]))
        fast_kernels.sequential_statistic(
            np.ascontiguousarray(self.energy[start:end]), np.ascontiguousarray(threshold),
            *self._arguments, np.ascontiguousarray(state, dtype=float), out)
        return out

    def masks(self, statistic: np.ndarray) -> np.ndarray:
        """Alarms S_i > h_i of usable observers, one bit per observer, per sample."""
        return ((self.constants.usable & (statistic > self._limit)) * self._bits).sum(axis=1)


class _Uncertainty:
    """The uncertainty part of Th over a record and, with tracking, the residuals the
    supervisor evaluates for a given learning pattern (``Supervisor.step``'s
    ``UncertaintyEvaluator.correct``/``step``/``learn``, on whole arrays)."""

    def __init__(self, constants: UncertaintyThreshold, residuals: np.ndarray,
                 measurement: np.ndarray):
        system = constants.system
        output_matrix = stacked_output(constants)
        transition, readout = csr_array(system.A), csr_array(output_matrix)
        self.output = np.empty((measurement.shape[0], output_matrix.shape[0]))
        fast_kernels.sparse_state_space_output(
            transition.indptr, transition.indices, transition.data,
            np.ascontiguousarray(system.B), readout.indptr, readout.indices, readout.data,
            np.ascontiguousarray(measurement, dtype=float), self.output)
        self.constants, self._residuals = constants, residuals
        self.part = uncertainty_part(constants, self.output)
        self.tracking = constants.tracking_pole > 0
        n_par = len(system.parameters)
        self._response = self.output[:, constants.whitened_output.shape[0]:].reshape(
            measurement.shape[0], n_par, -1)

    def residuals(self, learning: np.ndarray) -> np.ndarray:
        """The evaluated residuals (N, n_obs, p): minus delta_hat(k-1) r_delta(k) where
        the part applies, delta_hat learning where ``learning`` (N bool) is true."""
        if not self.tracking:
            return self._residuals
        estimates = tracked_estimates(self.constants, self.output, self._residuals, learning)
        previous = np.concatenate([np.zeros((1, estimates.shape[1])), estimates[:-1]])
        offset = np.einsum('kj,kjq->kq', previous, self._response)
        return self._residuals - offset.reshape(self._residuals.shape)


def _alarm_masks(constants, evaluation, threshold) -> np.ndarray:
    """Alarms J_i > Th_i of usable observers, one bit per observer, per sample."""
    bits = np.left_shift(1, np.arange(constants.n_observers, dtype=np.int64))
    return ((constants.usable & (evaluation > threshold)) * bits).sum(axis=1)


def _counted(config: SupervisorConfig, unheld: UnheldEvaluation, uncertainty):
    """The threshold the alarms must cross outside episodes (Supervisor._decide: plus the
    uncertainty part, then the leakage rule) and its alarm masks."""
    c = config.evaluation
    if uncertainty is None and not config.leakage_ratio > 0:
        return unheld.threshold, unheld.alarm_mask
    threshold = unheld.threshold
    if uncertainty is not None:
        threshold = threshold + uncertainty.part
    threshold = leakage_threshold(threshold, unheld.evaluation, c.usable, config.leakage_ratio)
    return threshold, _alarm_masks(c, unheld.evaluation, threshold)


def _alarm_samples(alarm_mask: np.ndarray, warm: int) -> tuple[np.ndarray, np.ndarray]:
    """The samples with an alarm from the first warmed-up one on, and the last sample of
    each stretch of consecutive alarms among them."""
    alarms = np.flatnonzero(alarm_mask)
    alarms = alarms[alarms >= warm]
    return alarms, alarms[np.diff(alarms, append=alarm_mask.size + 1) != 1]


def _next(indices: np.ndarray, after: int, none: int) -> int:
    """The first of the sorted ``indices`` above ``after`` (``none`` if there is none)."""
    at = np.searchsorted(indices, after, side='right')
    return int(indices[at]) if at < indices.size else none


def supervise_fast(config: SupervisorConfig, time_ns: Sequence[int], residuals: np.ndarray,
                   measurement: np.ndarray, command: np.ndarray) -> DiagnosisRecord:
    """``supervise`` (same arguments, same record), computed event by event."""
    times = np.asarray(time_ns, dtype=np.int64)
    if isinstance(residuals, (list, tuple)):        # n_obs (N, p) arrays, as run_bank gives
        residuals = np.stack([np.asarray(r, dtype=float) for r in residuals], axis=1)
    residuals = np.asarray(residuals, dtype=float)
    measurement = np.asarray(measurement, dtype=float)
    command = np.asarray(command, dtype=float)
    if (config.evaluation.sequential is not None and (
            config.release_time_ns > 0 or config.uncertainty is not None)) or \
            config.evaluation.n_observers > MAX_OBSERVERS or not _all_accepted(
            config, times, residuals, measurement, command):
        return supervise(config, time_ns, residuals, measurement, command)
    c = config.evaluation
    n = times.size
    unheld = evaluate(config, residuals, measurement, command)
    uncertainty = None
    if config.uncertainty is not None:
        uncertainty = _Uncertainty(config.uncertainty, residuals, measurement)
        if uncertainty.tracking:
            # Supervisor.learns: warmed up and moving, known now (e_y does not depend on
            # the residuals); learning_allowed (no episode, no latch) as if nothing ever
            # stopped it, corrected at the decisions
            learnable = (np.arange(n) >= config.warmup_samples) & (np.concatenate(
                [[0.0], unheld.output_excitation[:-1]]) > config.uncertainty.tracking_level_m_s)
            allowed = np.ones(n, dtype=bool)
            unheld = evaluate(config, uncertainty.residuals(learnable), measurement, command)
    evaluation, e_y, e_u = unheld.evaluation, unheld.output_excitation, unheld.input_excitation
    threshold, alarm_mask = _counted(config, unheld, uncertainty)
    unheld_threshold = threshold.copy()       # Th outside episodes (the alarms that count)
    # what the supervisor sees at k: the excitation up to k-1 (0 before the first sample)
    previous_y = np.concatenate([[0.0], e_y[:-1]])
    previous_u = np.concatenate([[0.0], e_u[:-1]])
    shaking = previous_y > config.ground_motion_level_m_s
    moving = previous_y > config.mismatch_level_m_s
    warm = min(config.warmup_samples, n - 1)    # first warmed-up sample
    # samples where the decision may change whatever the supervisor's state: the first,
    # the first warmed-up one, a change of shaking or of moving (the mismatch hypothesis)
    # after the warm-up (STALE before it)
    candidates = np.union1d([0, warm], warm + 1 + np.flatnonzero(
        (shaking[warm + 1:] != shaking[warm:-1]) | (moving[warm + 1:] != moving[warm:-1])))
    sequential = statistic = None
    if c.sequential is not None:
        sequential = _Sequential(c, residuals)
        statistic = sequential.path(0, n, threshold, np.zeros(c.n_observers))
        alarm_mask = alarm_mask | sequential.masks(statistic)
    unheld_alarms, alarm_run_ends = _alarm_samples(alarm_mask, warm)

    supervisor = Supervisor(config)
    isolator = supervisor.isolator
    changes = []

    def decide(k: int, held=None) -> None:
        """The supervisor's own decision at sample k, its state set as after k-1."""
        nonlocal unheld_alarms, alarm_run_ends
        if sequential is not None:
            supervisor.evaluator._energy = sequential.energy[k]
            supervisor.evaluator._statistic = (statistic[k - 1] if k > 0
                                               else np.zeros(c.n_observers))
        statuses, threshold[k] = supervisor.decide_at(
            int(times[k]), evaluation[k], float(e_y[k]), float(e_u[k]),
            previous_excitation=(float(previous_y[k]), float(previous_u[k])),
            accepted=k + 1, held=held,
            uncertainty_part=None if uncertainty is None else uncertainty.part[k])
        if sequential is not None:
            statistic[k] = supervisor._statistic
        if not changes or statuses != changes[-1][1]:
            changes.append((k, statuses))
        if uncertainty is not None and uncertainty.tracking:
            now = supervisor.learning_allowed()
            if now != allowed[k] and k + 1 < n:
                # the learning stops (or may resume) here: the rest of the record again
                allowed[k:] = now
                again = evaluate(config, uncertainty.residuals(learnable & allowed),
                                 measurement, command)
                counted, mask = _counted(config, again, uncertainty)
                evaluation[k + 1:] = again.evaluation[k + 1:]
                threshold[k + 1:] = unheld_threshold[k + 1:] = counted[k + 1:]
                alarm_mask[k + 1:] = mask[k + 1:]
                unheld_alarms, alarm_run_ends = _alarm_samples(alarm_mask, warm)

    k = -1                      # last sample decided
    episode = None
    while k + 1 < n:
        if isolator.latched_fault is not None and config.release_time_ns > 0:
            k += 1              # a latch that may be released: every sample
            decide(k)
            continue
        if episode is None:
            # no episode: a change of shaking, an alarm while nothing is latched, the end
            # of a stretch of alarms or of the hold time after it while an isolated
            # episode can end
            if isolator.latched_fault is None:
                following = _next(unheld_alarms, k, n)
            elif isolator.isolation_can_end:
                following = min(_next(alarm_run_ends, k, n), int(np.searchsorted(
                    times, isolator.last_alarm_ns + config.episode_hold_ns)))
            else:
                following = n
            k = min(_next(candidates, k, n), following)
            if k >= n:
                break
            decide(k)
            if isolator.episode_open:
                episode = _Episode(config, k, evaluation, previous_y, previous_u,
                                   None if sequential is None else (
                                       sequential, statistic[k - 1].copy() if k > 0
                                       else np.zeros(c.n_observers)),
                                   None if uncertainty is None else uncertainty.part)
                pattern = since = last_alarm = None
        else:
            # open episode: its threshold is held; between the samples below its alarm
            # pattern, its clocks and the shaking flag stay as they are
            episode.cover(k + 1)
            if sequential is not None:      # S on the held threshold, up to what it covers
                statistic[episode.start:episode.end] = episode.statistic
            mask = int(episode.mask[k - episode.start])
            if mask:
                last_alarm = k
                if pattern is None or mask | pattern != pattern:
                    pattern, since = (pattern or 0) | mask, k
            following = [_next(episode.changes, k, n), _next(candidates, k, n),
                         int(np.searchsorted(times, times[since] + config.confirm_time_ns)),
                         int(np.searchsorted(times, times[last_alarm]
                                             + config.episode_timeout_ns))]
            if episode.end < n:
                following.append(episode.end - 1)
            after = min([value for value in following if value > k] + [n])
            stop = min(after, n)
            threshold[k + 1:stop] = episode.threshold[k + 1 - episode.start:
                                                      stop - episode.start]
            if sequential is not None:
                statistic[episode.start:episode.end] = episode.statistic
            if after >= n:
                break
            k = after
            held = k - 1 - episode.start
            decide(k, held=(float(episode.held_y[held]), float(episode.held_u[held])))
        if episode is not None and not isolator.episode_open:
            episode = None
            if sequential is not None and k + 1 < n:
                # the rest of the record on the unheld threshold, from the state reached
                threshold[k + 1:] = unheld_threshold[k + 1:]
                statistic[k + 1:] = sequential.path(k + 1, n, threshold[k + 1:], statistic[k])
                alarm_mask = np.concatenate([alarm_mask[:k + 1], unheld.alarm_mask[k + 1:]
                                             | sequential.masks(statistic[k + 1:])])
                unheld_alarms, alarm_run_ends = _alarm_samples(alarm_mask, warm)
    names = config.status_names
    levels = np.zeros((n, len(names)), dtype=np.int8)
    bounds = [index for index, _ in changes] + [n]
    for (start, statuses), end in zip(changes, bounds[1:], strict=True):
        levels[start:end] = [s.level for s in statuses]
    alarms = c.usable & (evaluation > threshold)
    if sequential is not None:
        alarms |= c.usable & (statistic > c.sequential.limit)
    return DiagnosisRecord(times, names, levels, evaluation, threshold, alarms, changes,
                           statistic)
