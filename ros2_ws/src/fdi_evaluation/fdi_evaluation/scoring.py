"""A diagnosis record scored against the one fault injected into its run (or none).

The one scoring of offline runs: the evaluation benchmark and the campaign command call
:func:`score_diagnosis`. An *alarm* is the supervisor's summary status (``fdi``) at WARN
or ERROR (not STALE: no data is not an alarm); a component is *isolated* when its own
status is ERROR.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fdi_supervisor.supervisor import ERROR, NS, OK, STALE, SUMMARY, DiagnosisRecord

# a sample is "before the onset" when its time is below onset - this (s): stamps are k Ts
ONSET_TOLERANCE_S = 1e-9


@dataclass(frozen=True)
class RunScore:
    """Outcome of one run; times are sim times (s), None where it did not happen.

    ``false_alarm``: an alarm before the onset (fault-free run: any alarm).
    ``wrong_components``: components other than the injected one diagnosed ERROR at any
    time (fault-free run: every component diagnosed ERROR).
    ``isolated_component``: the first component diagnosed ERROR at or after the onset
    (fault-free run: at all); the injected one if the monitor is right.
    """

    component: str | None
    onset_s: float | None
    false_alarm: bool
    wrong_components: tuple[str, ...]
    first_alarm_s: float | None
    detection_time_s: float | None
    isolation_time_s: float | None
    isolated_component: str | None
    isolated_component_time_s: float | None

    @property
    def wrong_isolation(self) -> bool:
        return bool(self.wrong_components)

    @property
    def detected(self) -> bool:
        return self.detection_time_s is not None

    @property
    def isolated(self) -> bool:
        return self.isolation_time_s is not None

    @property
    def detection_delay_s(self) -> float | None:
        return None if self.detection_time_s is None else self.detection_time_s - self.onset_s

    @property
    def isolation_delay_s(self) -> float | None:
        return None if self.isolation_time_s is None else self.isolation_time_s - self.onset_s


def _first(time_s: np.ndarray, mask: np.ndarray) -> float | None:
    hits = np.flatnonzero(mask)
    return None if hits.size == 0 else float(time_s[hits[0]])


def score_diagnosis(diagnosis: DiagnosisRecord, component: str | None = None,
                    onset_s: float | None = None) -> RunScore:
    """Score ``diagnosis`` against a fault of ``component`` from ``onset_s`` (s), or
    against no fault (both None)."""
    if (component is None) != (onset_s is None):
        raise ValueError('give both the faulty component and its onset, or neither')
    names = diagnosis.status_names
    time_s = diagnosis.time_ns / NS
    summary = diagnosis.levels[:, names.index(SUMMARY)]
    alarm = (summary != OK) & (summary != STALE)
    onset = np.inf if onset_s is None else onset_s
    before = time_s < onset - ONSET_TOLERANCE_S
    after = ~before if onset_s is not None else np.ones_like(before)
    components = [name for name in names if name not in (SUMMARY, 'ground_motion')]
    if component is not None and component not in components:
        raise ValueError(f'{component}: not a component the supervisor diagnoses '
                         f'({", ".join(components)})')
    error = {name: diagnosis.levels[:, names.index(name)] == ERROR for name in components}
    wrong = tuple(name for name in components if name != component and error[name].any())
    first_error = {name: _first(time_s, error[name] & after) for name in components}
    found = [(t, name) for name, t in first_error.items() if t is not None]
    isolated_time, isolated = min(found) if found else (None, None)
    return RunScore(
        component=component, onset_s=onset_s, false_alarm=bool(np.any(alarm & before)),
        wrong_components=wrong, first_alarm_s=_first(time_s, alarm),
        detection_time_s=_first(time_s, alarm & ~before) if component is not None else None,
        isolation_time_s=first_error[component] if component is not None else None,
        isolated_component=isolated, isolated_component_time_s=isolated_time)
