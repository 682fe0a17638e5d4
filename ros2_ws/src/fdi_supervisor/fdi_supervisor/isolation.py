"""Fault isolation by matching alarm patterns against the structure matrix (no rclpy).

Inputs per sample: the alarm of every observer and whether the building is shaking.
The logic knows no observer or component by name; everything follows from
``structure`` (True = residual i is sensitive to fault j, from the UIO design), the
``usable`` observers and the column named ``ground_motion``:

* The signature S_f of fault f is the set of usable observers sensitive to it; R_f, the
  observers f must reach (``required``: by default S_f; the supervisor keeps those
  whose gain is a sizeable part of the column's largest), a subset of S_f. G is the
  signature of the ground motion.
* Episode: starts at the first alarm (onset time = that sample), its pattern P is the
  union of all alarms since then (alarms of a transient signature need not overlap in
  time). It ends, when nothing is isolated, after ``episode_timeout`` with no alarm.
* Single-fault assumption: at most one fault at a time; the ground motion is not a
  fault and the adaptive thresholds keep it (and a model mismatch within the calibrated
  band) below the thresholds, so an alarm pattern is read as the fault's alone, unless a
  larger mismatch explains it (below).
  If the building is shaking and P lies within G the alarms are explained by the
  ground motion: excitation, not a fault. Otherwise f is *consistent* if P is a subset
  of S_f (no observer decoupled from f has alarmed: the exact part of the design) and
  *complete* if R_f is a subset of P. f is isolated when it is the only consistent
  fault (every other fault is excluded by an alarm of an observer decoupled from it),
  or when it is the only complete consistent fault and P has not changed for
  ``confirm_time`` (a fault of nested signature that reached all it must reach).
  Otherwise: "fault detected, not isolated" with the consistent faults as candidates
  (none: no single fault explains the pattern).
* Latching: an isolated fault stays isolated (later alarms do not change it) while its
  episode lasts. Episode end (``hold_time`` > 0, faults in ``ending_faults`` only): after
  ``hold_time`` with no alarm at all the isolated episode ends and is kept as an
  :class:`EndedEpisode` (fault, onset, last alarm) until :meth:`reset`; the next alarm
  opens a new episode, isolated afresh. Only a fault whose signature persists while the
  fault does (a DC gain to its residuals: a sensor bias) can end so: a fault with a
  transient signature (a constant damper force has zero DC gain to a velocity residual)
  leaves silent residuals while still present, so its isolation stays until reset.
  Release rule: with ``release_time`` > 0 an isolation is forgotten after that long with
  no alarm at all (nothing kept); with 0 (default) only the episode end or a reset ends it.
* Model mismatch (a stiffness or damping error of the nominal model): in drift
  coordinates it acts as forces proportional to the drifts and their rates, i.e. through
  the damper directions, and grows with the motion. Its signature M is the union of the
  damper faults' signatures (``mismatch_signature``). Whether mismatch can explain an
  episode is judged at its first alarm (``mismatch_possible``: the supervisor's test of
  the motion before the onset and of the alarms' size), and the supervisor refutes it
  (``refute_mismatch``) at the first sample whose alarms are too large for a mismatch;
  while it can and the pattern P
  lies within M, the episode is reported as ``model_mismatch`` (the consistent faults as
  candidates) and no component is named: the alarms of a mismatch spread over M as the
  motion goes on, and a pattern caught before it has spread must not name a fault.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GROUND_MOTION = 'ground_motion'

QUIET, EXCITATION, DETECTED, ISOLATED = 'quiet', 'excitation', 'detected', 'isolated'
MISMATCH = 'model_mismatch'


def _mask(bits) -> int:
    """The set bits of a bool sequence as an int (bit i = element i)."""
    return sum(1 << int(i) for i in np.flatnonzero(bits))


@dataclass(frozen=True)
class EndedEpisode:
    """An isolated episode that ended: ``fault``, first alarm ``onset_ns`` and last alarm
    ``end_ns`` (stamps, ns)."""

    fault: str
    onset_ns: int
    end_ns: int


@dataclass(frozen=True)
class IsolationState:
    """Decision at one sample: ``state`` one of quiet/excitation/detected/isolated/
    model_mismatch; ``ended``: the episodes that ended since the last reset, oldest first."""

    state: str
    fault: str | None = None
    candidates: tuple[str, ...] = ()
    onset_ns: int | None = None
    pattern: tuple[int, ...] = ()   # observers (numbered from 1) in the episode pattern
    ended: tuple[EndedEpisode, ...] = ()


# the states without an episode and nothing ended (one object each: the supervisor looks
# decisions up by state)
_NO_EPISODE = {False: IsolationState(QUIET), True: IsolationState(EXCITATION)}


class Isolator:
    """Step-wise isolation; one :meth:`step` per accepted, warmed-up sample."""

    def __init__(self, structure: np.ndarray, fault_names, usable, *, sample_time_ns: int,
                 confirm_time_ns: int, episode_timeout_ns: int, release_time_ns: int = 0,
                 required: np.ndarray | None = None, mismatch_signature=None,
                 hold_time_ns: int = 0, ending_faults=None, isolation_window_ns: int = 0):
        structure = np.asarray(structure, dtype=bool)
        names = list(fault_names)
        usable = np.asarray(usable, dtype=bool)
        if structure.shape != (usable.size, len(names)):
            raise ValueError(f'structure must be n_observers x n_faults = '
                             f'{usable.size} x {len(names)}, got {structure.shape}')
        required = structure if required is None else np.asarray(required, bool) & structure
        self.n_observers = usable.size
        self.usable_mask = _mask(usable)
        sensitive = structure & usable[:, None]
        self.ground_signature = (_mask(sensitive[:, names.index(GROUND_MOTION)])
                                 if GROUND_MOTION in names else 0)
        # (name, S_f, R_f) per fault; an observer that is not usable never counts.
        self.faults = [(name, _mask(sensitive[:, j]), _mask(required[:, j] & usable))
                       for j, name in enumerate(names) if name != GROUND_MOTION]
        # M: observers a model mismatch reaches (none: the hypothesis is off)
        self.mismatch_signature = (0 if mismatch_signature is None else
                                   _mask(np.asarray(mismatch_signature, bool) & usable))
        self._mismatch = False
        self.confirm_time_ns = confirm_time_ns
        self.episode_timeout_ns = episode_timeout_ns
        self.release_time_ns = release_time_ns
        self.sample_time_ns = sample_time_ns
        # an episode names a component only this long after its onset (0: any time)
        self.isolation_window_ns = isolation_window_ns
        # faults whose isolated episode ends after hold_time without alarm (0: none ends)
        self.hold_time_ns = hold_time_ns
        self.ending_faults = frozenset(self.fault_names if ending_faults is None
                                       else ending_faults) if hold_time_ns > 0 else frozenset()
        self.reset()

    @property
    def fault_names(self) -> list[str]:
        return [name for name, _, _ in self.faults]

    def reset(self) -> None:
        """Forget everything: the isolated fault, the open episode and the ended ones."""
        self._ended: tuple[EndedEpisode, ...] = ()
        self._no_episode = _NO_EPISODE
        self._forget_isolation()

    def _forget_isolation(self) -> None:
        self._end_episode()
        self._isolated: str | None = None
        self._state = self._no_episode[False]

    @property
    def ended_episodes(self) -> tuple[EndedEpisode, ...]:
        """The isolated episodes that ended since the last reset, oldest first."""
        return self._ended

    @property
    def isolation_can_end(self) -> bool:
        """A fault is isolated whose episode ends after ``hold_time`` without alarm."""
        return self._isolated in self.ending_faults

    @property
    def episode_open(self) -> bool:
        """An episode has started and nothing is isolated yet."""
        return self._onset_ns is not None and self._isolated is None

    @property
    def mismatch_explains(self) -> bool:
        """The open episode is (so far) explained by model mismatch."""
        return self._mismatch and self.episode_open

    def refute_mismatch(self) -> None:
        """The open episode's alarms are larger than a mismatch produces: a fault."""
        self._mismatch = False

    @property
    def latched_fault(self) -> str | None:
        return self._isolated

    @property
    def last_alarm_ns(self) -> int | None:
        """Stamp of the last alarm of the current episode (None: no episode)."""
        return self._last_alarm_ns

    def step(self, time_ns: int, alarms, ground_motion_present: bool,
             mismatch_possible: bool = False) -> IsolationState:
        """The decision after this sample's ``alarms`` (bool per observer);
        ``mismatch_possible`` counts at an episode's first alarm."""
        alarms = np.asarray(alarms, dtype=bool)
        alarm = _mask(alarms) & self.usable_mask if alarms.any() else 0
        if alarm:
            if self._onset_ns is None:
                self._onset_ns = time_ns
                self._mismatch = bool(mismatch_possible)
            self._last_alarm_ns = time_ns
            if alarm | self._pattern != self._pattern:
                self._pattern |= alarm
                self._pattern_since_ns = time_ns
        quiet_for = (None if self._last_alarm_ns is None
                     else time_ns - self._last_alarm_ns)
        if self._isolated is not None:
            if quiet_for is not None and self._isolated in self.ending_faults \
                    and quiet_for >= self.hold_time_ns:
                self._ended += (EndedEpisode(self._isolated, self._onset_ns,
                                             self._last_alarm_ns),)
                self._no_episode = {shaking: IsolationState(state, ended=self._ended)
                                    for shaking, state in ((False, QUIET),
                                                           (True, EXCITATION))}
                self._forget_isolation()
            elif (self.release_time_ns > 0 and quiet_for is not None
                    and quiet_for >= self.release_time_ns):
                self._forget_isolation()
            else:
                return self._state
        elif quiet_for is not None and quiet_for >= self.episode_timeout_ns:
            self._end_episode()
        self._state = self._decide(time_ns, ground_motion_present)
        return self._state

    def _end_episode(self) -> None:
        self._pattern = 0
        self._onset_ns = self._last_alarm_ns = self._pattern_since_ns = None
        self._mismatch = False

    def _decide(self, time_ns: int, ground_motion_present: bool) -> IsolationState:
        pattern = self._pattern
        if not pattern:
            return self._no_episode[bool(ground_motion_present)]
        observers = tuple(i + 1 for i in range(self.n_observers) if pattern >> i & 1)
        ended = self._ended
        if ground_motion_present and pattern & ~self.ground_signature == 0:
            return IsolationState(EXCITATION, pattern=observers, ended=ended)
        consistent = [(name, required) for name, sig, required in self.faults
                      if pattern & ~sig == 0]
        if self._mismatch and pattern & ~self.mismatch_signature == 0:
            return IsolationState(MISMATCH, None, tuple(name for name, _ in consistent),
                                  self._onset_ns, observers, ended)
        complete = [name for name, required in consistent
                    if required and required & ~pattern == 0]
        stable = time_ns - self._pattern_since_ns >= self.confirm_time_ns
        # late in an open episode the pattern holds the model mismatch's alarms of the
        # strong motion as well as the fault's: a name decided then may be the wrong one
        in_window = (self.isolation_window_ns <= 0
                     or time_ns - self._onset_ns <= self.isolation_window_ns)
        if in_window and (len(consistent) == 1 or (len(complete) == 1 and stable)):
            fault = consistent[0][0] if len(consistent) == 1 else complete[0]
            self._isolated = fault
            return IsolationState(ISOLATED, fault, (fault,), self._onset_ns, observers, ended)
        return IsolationState(DETECTED, None, tuple(name for name, _ in consistent),
                              self._onset_ns, observers, ended)
