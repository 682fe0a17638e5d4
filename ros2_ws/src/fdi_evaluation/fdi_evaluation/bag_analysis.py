"""Offline analysis of a bag: recompute residuals and diagnoses with the batch cores of
uio_bank and fdi_supervisor (no ROS graph), compare with what the bag holds, and score
the faults injected (/building/fault_truth) against the faults diagnosed; no rclpy."""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sil_bag.reader import (
    BagError,
    JointStates,
    RawTopic,
    bag_time_range,
    read_accel_x,
    read_bag,
    read_diagnostics,
    read_joint_states,
)
from sil_bag.topics import ACCEL_STAMPED, JOINT_STATE, TopicSelection, observer_of_topic
from sil_common import contract
from sil_common.parameters import get_float

NS = 1_000_000_000
ERROR_LEVEL = 2       # diagnostic_msgs/DiagnosticStatus.ERROR
SUMMARY_STATUS = 'fdi'
GROUND_STATUS = 'ground_motion'


@dataclass
class BagRecord:
    """A bag's per-sample streams on one time base: the samples with both y_k and u_k."""

    path: Path
    time_ns: np.ndarray                     # (N,) stamps k*Ts
    measurement: np.ndarray                 # (N, p) m/s
    command: np.ndarray                     # (N, m) N (/control/command effort; MR: desired)
    residuals: np.ndarray                   # (N, n_obs, p) m/s as recorded, NaN if absent
    fault_truth: list                       # [(stamp ns, {name: Status})] on change
    diagnosis: list                         # [(stamp ns, {name: Status})] on change
    ground_time_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ground_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state_time_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    state_drift: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    dropped: int = 0                        # measurements without their command
    # MR dampers (docs/interfaces.md); (N, 0) with ideal actuators
    measured_force: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # load cells, N
    voltage: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))   # commanded, V
    notes: list[str] = field(default_factory=list)

    @property
    def time_s(self) -> np.ndarray:
        return self.time_ns / NS


# the residuals in either form: /uio/residuals, or /uio/residual_1..N (TopicSelection)
MONITOR_TOPICS = [contract.MEASUREMENT, contract.COMMAND, contract.FAULT_TRUTH,
                  contract.DIAGNOSIS, contract.RESIDUALS]
RESPONSE_TOPICS = [contract.GROUND_ACCELERATION, contract.STATE]
# Reading is split over processes only for bags long enough to pay for the fork.
PARALLEL_MIN_SPAN_NS = 5 * NS


def _decode_part(path, topics: list[str], time_range) -> dict:
    """Read (part of) a bag and decode its per-sample topics to arrays (runs in a worker)."""
    bag = read_bag(path, TopicSelection(topics), time_range)
    part: dict[str, Any] = {'notes': bag.notes, 'path': bag.path}
    types = contract_topics_types(bag.types)
    for topic in sorted(set(topics) | {t for t in bag.types if observer_of_topic(t)}):
        raw = bag.raw(topic)  # empty if the bag lacks it; a wrong type is a BagError
        if types[topic] == JOINT_STATE:
            part[topic] = read_joint_states(raw)
        elif types[topic] == ACCEL_STAMPED:
            part[topic] = read_accel_x(raw)
        else:  # DiagnosticArray: few distinct messages, decoded once merged
            part[topic] = raw
    return part


def contract_topics_types(bag_types: Mapping[str, str]) -> dict[str, str]:
    """The message type each monitor topic must have: the contract's, whatever the bag says
    (a wrong type then fails to decode with a one-line error naming the topic)."""
    from sil_bag.topics import contract_topics
    observers = [observer_of_topic(t) for t in bag_types]
    return contract_topics(max([o for o in observers if o] + [0]), clock=True)


def _merge(parts: list[dict], topics: list[str]) -> dict:
    # every part's notes, once each (a corrupt chunk is noted by the part that read it)
    notes = list(dict.fromkeys(note for p in parts for note in p['notes']))
    merged = {'notes': notes, 'path': parts[0]['path']}
    topics = [t for t in parts[0] if t not in ('notes', 'path')]
    for topic in topics:
        pieces = [p[topic] for p in parts]
        first = pieces[0]
        if isinstance(first, JointStates):
            full = [s for s in pieces if len(s.stamp_ns)] or pieces[:1]
            merged[topic] = JointStates(
                np.concatenate([s.stamp_ns for s in full]), full[0].names,
                *(np.concatenate([getattr(s, f) for s in full])
                  for f in ('position', 'velocity', 'effort')))
        elif isinstance(first, tuple):
            merged[topic] = tuple(np.concatenate([p[i] for p in pieces]) for i in range(2))
        else:
            merged[topic] = RawTopic(topic, first.msgtype,
                                     np.concatenate([r.log_time_ns for r in pieces]),
                                     [d for r in pieces for d in r.data])
    return merged


def _start_reading(path, topics: list[str], workers: int,
                   min_span_ns: int = PARALLEL_MIN_SPAN_NS):
    """Futures of the bag's parts: split by time over ``workers`` processes when it pays."""
    span = bag_time_range(path) if workers > 1 else None
    if span is None or span[1] - span[0] < min_span_ns:
        return None, [_decode_part(path, topics, None)]
    bounds = np.linspace(span[0], span[1] + 1, workers + 1).astype(np.int64)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context('fork'))
    futures = [pool.submit(_decode_part, path, topics, (int(a), int(b)))
               for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return pool, futures


def _finish_reading(pool, futures, topics: list[str]) -> dict:
    if pool is None:
        return _merge(futures, topics)
    try:
        return _merge([f.result() for f in futures], topics)
    finally:
        pool.shutdown()


def load_record(path: Path | str, response: bool = False, workers: int = 1,
                min_parallel_span_s: float = PARALLEL_MIN_SPAN_NS / NS) -> BagRecord:
    """Arrays of a bag; ``response`` also reads ground motion and true drifts (plots).

    With ``workers`` > 1 a closed bag spanning at least ``min_parallel_span_s`` is read
    by that many processes, each a time slice (measured on the loaded 2-core machine
    here it did not pay: 1.3-1.5 s with one process, 1.6-1.7 s with two)."""
    topics = MONITOR_TOPICS + (RESPONSE_TOPICS if response else [])
    pool, futures = _start_reading(path, topics, workers, int(min_parallel_span_s * NS))
    return _build_record(_finish_reading(pool, futures, topics), response)


def _build_record(parts: dict, response: bool) -> BagRecord:
    path = parts['path']
    measurement, command = parts[contract.MEASUREMENT], parts[contract.COMMAND]
    if not len(measurement.stamp_ns) or not len(command.stamp_ns):
        raise BagError(f'{path}: needs {contract.MEASUREMENT} and {contract.COMMAND}, '
                       f'has {len(measurement.stamp_ns)} and {len(command.stamp_ns)} messages')
    # pair y_k with u_k by equal stamp (the graph's timing convention)
    time_ns, i_y, i_u = np.intersect1d(measurement.stamp_ns, command.stamp_ns,
                                       return_indices=True)
    from uio_bank.runtime import known_input
    residuals, carried = _residuals(parts, time_ns, measurement.velocity.shape[1])
    notes = list(parts['notes'])
    bank_input = known_input('mr' if measurement.effort.shape[1] else 'ideal',
                             command.effort[i_u], measurement.effort[i_y])
    differing = _differing_inputs(carried, measurement.velocity[i_y], bank_input)
    if differing:
        notes.append(f'{differing} samples of {contract.RESIDUALS} carry inputs other than '
                     f'the recorded {contract.MEASUREMENT} and its known input: the '
                     'residuals were computed from other data')
    record = BagRecord(path, time_ns, measurement.velocity[i_y], command.effort[i_u],
                       residuals, read_diagnostics(parts[contract.FAULT_TRUTH]),
                       read_diagnostics(parts[contract.DIAGNOSIS]),
                       dropped=len(measurement.stamp_ns) - len(time_ns), notes=notes,
                       measured_force=measurement.effort[i_y], voltage=command.position[i_u])
    if response:
        record.ground_time_ns, record.ground_acceleration = parts[contract.GROUND_ACCELERATION]
        state = parts[contract.STATE]
        record.state_time_ns, record.state_drift = state.stamp_ns, state.position
    return record


def _differing_inputs(carried, measurement: np.ndarray, bank_input: np.ndarray) -> int:
    """Samples whose /uio/residuals carry a y_k or u_k other than the bag's own;
    ``carried`` from :func:`_residuals` (None: the residuals carry none, as in a bag of an
    earlier version or the eight-node form's)."""
    if carried is None:
        return 0
    i_t, carried = carried
    expected = np.hstack([measurement[i_t], bank_input[i_t]])
    if carried.shape != expected.shape:     # another building's inputs: not comparable
        return 0
    # bit for bit: the bank publishes the very values it received
    return int(np.count_nonzero(np.any((carried != expected)
                                       & ~(np.isnan(carried) & np.isnan(expected)), axis=1)))


def _residuals(parts: dict, time_ns: np.ndarray, p: int):
    """((N, n_obs, p) residuals as recorded, NaN where a sample is absent; the inputs
    they carry as (indices into ``time_ns``, their rows (n, p + m)), or None): from
    /uio/residuals (with or without the inputs after the residuals) or, when the bag has
    none, from /uio/residual_1..N (no inputs)."""
    merged = parts.get(contract.RESIDUALS)
    if merged is not None and len(merged.stamp_ns):
        n_obs, n_out, _ = contract.residual_layout(merged.names)
        if n_out != p:
            raise BagError(f'{parts["path"]}: {contract.RESIDUALS} has {n_out} outputs per '
                           f'observer, {contract.MEASUREMENT} {p}')
        residuals = np.full((len(time_ns), n_obs, p), np.nan)
        _, i_t, i_r = np.intersect1d(time_ns, merged.stamp_ns, return_indices=True)
        rows, inputs = contract.residual_rows(merged.names, merged.velocity[i_r])
        residuals[i_t] = rows
        return residuals, (None if inputs is None else (i_t, inputs))
    split = sorted((observer_of_topic(t), t) for t in parts if isinstance(t, str)
                   and observer_of_topic(t))
    n_obs = split[-1][0] if split else 0
    residuals = np.full((len(time_ns), n_obs, p), np.nan)
    for number, topic in split:
        states = parts[topic]
        if not len(states.stamp_ns):
            continue
        _, i_t, i_r = np.intersect1d(time_ns, states.stamp_ns, return_indices=True)
        if states.velocity.shape[1] == p:
            residuals[i_t, number - 1] = states.velocity[i_r]
    return residuals


def analyze_bag(path: Path | str, params: Mapping[str, Any], workers: int = 1
                ) -> tuple[Analysis, float]:
    """load_record + analyze, with the bank designed while the workers read the bag.

    Returns the analysis and the seconds spent waiting for the bag's data."""
    from fdi_evaluation.closed_loop import design
    topics = MONITOR_TOPICS
    pool, futures = _start_reading(path, topics, workers)
    bank = design(params)
    start = time.perf_counter()
    record = _build_record(_finish_reading(pool, futures, topics), False)
    return analyze(record, params, bank), time.perf_counter() - start


def fault_onsets(changes: list) -> dict[str, tuple[float, float | None]]:
    """{component: (first ERROR time s, end time s or None)} of a fault_truth stream.

    The truth is published on change and every 100 samples, so its stamps are the exact
    onset and end samples."""
    onsets: dict[str, tuple[float, float | None]] = {}
    for stamp, statuses in changes:
        for name, status in statuses.items():
            if name == GROUND_STATUS:
                continue
            if status.level == ERROR_LEVEL and name not in onsets:
                onsets[name] = (stamp / NS, None)
            elif status.level != ERROR_LEVEL and name in onsets and onsets[name][1] is None:
                onsets[name] = (onsets[name][0], stamp / NS)
    return onsets


def first_errors(changes: list) -> dict[str, float]:
    """{component: time s of its first ERROR} of a /fdi/diagnosis stream."""
    first: dict[str, float] = {}
    for stamp, statuses in changes:
        for name, status in statuses.items():
            if name not in (SUMMARY_STATUS, GROUND_STATUS) and status.level == ERROR_LEVEL:
                first.setdefault(name, stamp / NS)
    return first


@dataclass
class Analysis:
    record: BagRecord
    bank_kind: str
    bank: Any                              # uio_bank BankDesign
    residuals: np.ndarray                  # (N, n_obs, p) recomputed
    diagnosis: Any                         # fdi_supervisor DiagnosisRecord
    residual_difference: np.ndarray        # (n_obs,) max |recorded - recomputed|, NaN if none
    level_mismatches: int                  # recorded diagnosis levels != recomputed ones
    levels_compared: int
    injected: dict[str, tuple[float, float | None]]
    diagnosed: dict[str, float]            # recomputed
    diagnosed_in_bag: dict[str, float]
    watchdog_messages: int = 0             # the supervisor's wall-clock STALE: not compared


def analyze(record: BagRecord, params: Mapping[str, Any], bank=None) -> Analysis:
    """Residuals and diagnoses of the bag recomputed by the batch cores, and compared;
    ``bank``: the uio_bank design of ``params`` if already made."""
    from fdi_evaluation.closed_loop import design, monitor_residuals, supervisor_config
    from fdi_supervisor.supervisor import supervise
    from uio_bank.extended import ExtendedDesign
    from uio_bank.runtime import known_input

    bank = bank if bank is not None else design(params)
    # MR dampers (an ExtendedDesign): u and e_u = the load cells, the damper models on the
    # voltages (as the graph's nodes); ideal actuators: the commanded forces
    bank_input = known_input('mr' if isinstance(bank, ExtendedDesign) else 'ideal',
                             record.command, record.measured_force)
    if bank_input.shape != record.command.shape:
        raise ValueError(f'{record.path}: the parameters are of the MR building but the bag '
                         'has no load-cell forces (give the parameter file it was recorded '
                         'with)')
    residuals = monitor_residuals(bank, record.measurement, bank_input,
                                  record.measured_force, record.voltage, record.time_ns,
                                  contract.sample_time_ns(get_float(params, 'sample_time_s')))
    diagnosis = supervise(supervisor_config(params, bank), record.time_ns, residuals,
                          record.measurement, bank_input)
    recorded = record.residuals
    difference = np.full(recorded.shape[1], np.nan)
    for o in range(min(recorded.shape[1], residuals.shape[1])):
        present = ~np.isnan(recorded[:, o]).any(axis=1)
        if present.any():
            difference[o] = np.max(np.abs(recorded[present, o] - residuals[present, o]))
    mismatches = compared = watchdog = 0
    index = {int(t): k for k, t in enumerate(record.time_ns)}
    last_stamp = -1
    for stamp, statuses in record.diagnosis:
        k = index.get(int(stamp))
        summary = statuses.get(SUMMARY_STATUS)
        if stamp <= last_stamp or (summary is not None and summary.message.startswith(
                contract.WATCHDOG_MESSAGES)):
            # the supervisor's wall-clock watchdog: STALE once no complete sample has come
            # for its timeout (a graph stalled under load, or the run's end), stamped with
            # the last sample decided (or again with it): not a decision on a sample, and
            # nothing the bag's data can reproduce
            watchdog += 1
            continue
        last_stamp = stamp
        if k is None:
            continue
        for name, status in statuses.items():
            if name in diagnosis.status_names:
                compared += 1
                mismatches += int(diagnosis.levels[k, diagnosis.status_names.index(name)]
                                  != status.level)
    recomputed = {}
    for name in diagnosis.status_names:
        if name in (SUMMARY_STATUS, GROUND_STATUS):
            continue
        first = diagnosis.first_time_s(name, ERROR_LEVEL)
        if first is not None:
            recomputed[name] = first
    return Analysis(record, getattr(bank, 'kind', '?'), bank, residuals, diagnosis, difference,
                    mismatches, compared, fault_onsets(record.fault_truth), recomputed,
                    first_errors(record.diagnosis), watchdog)


def summary_lines(analysis: Analysis) -> list[str]:
    record = analysis.record
    lines = [f'bag {record.path}: {len(record.time_ns)} samples, '
             f'{record.time_s[0]:.3f}-{record.time_s[-1]:.3f} s, bank {analysis.bank_kind}'
             + (f', {record.dropped} measurements without command' if record.dropped else '')]
    lines += [f'note: {note}' for note in record.notes]
    steps = np.diff(record.time_ns)
    if len(steps) and (steps > steps.min()).any():
        gaps = np.flatnonzero(steps > steps.min())
        missing = int(np.sum(steps[gaps] // steps.min() - 1))
        lines.append(f'note: {missing} samples missing in {len(gaps)} gap(s), the first after '
                     f'{record.time_s[gaps[0]]:.3f} s: bridged in the recomputation as the '
                     'bank node bridges them')
    has_truth = bool(record.fault_truth)
    if not has_truth:
        lines.append('note: the bag has no /building/fault_truth: what was injected is unknown')
    diffs = ', '.join('-' if np.isnan(d) else f'{d:.1e}' for d in analysis.residual_difference)
    lines.append(f'residuals recomputed vs bag, max |difference| (m/s) per observer: {diffs}')
    if analysis.levels_compared:
        lines.append(f'diagnosis levels recomputed vs bag: {analysis.level_mismatches} of '
                     f'{analysis.levels_compared} differ'
                     + (f' ({analysis.watchdog_messages} messages of the wall-clock '
                        'watchdog not compared)' if analysis.watchdog_messages else ''))
    else:
        lines.append('diagnosis levels recomputed vs bag: the bag has no /fdi/diagnosis')
    lines.append(f'{"component":<12} {"injected (s)":>12} {"diagnosed (s)":>13} '
                 f'{"delay (ms)":>10} {"in bag (s)":>10}')
    names = sorted(set(analysis.injected) | set(analysis.diagnosed)
                   | set(analysis.diagnosed_in_bag))
    for name in names:
        onset = analysis.injected.get(name, (None, None))[0]
        found = analysis.diagnosed.get(name)
        in_bag = analysis.diagnosed_in_bag.get(name)
        delay = (f'{(found - onset) * 1e3:10.1f}' if onset is not None and found is not None
                 else f'{"-":>10}')
        verdict = ('  FALSE ISOLATION' if has_truth and onset is None and found is not None
                   else '')
        lines.append(f'{name:<12} {_s(onset):>12} {_s(found):>13} {delay} {_s(in_bag):>10}'
                     + verdict)
    if not names:
        lines.append('no fault injected, none diagnosed' if has_truth else 'none diagnosed')
    return lines


def _s(value: float | None) -> str:
    return '-' if value is None else f'{value:.3f}'
