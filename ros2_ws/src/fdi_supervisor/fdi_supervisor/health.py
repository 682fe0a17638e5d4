"""The supervisor's decision on ``/diagnostics`` (no rclpy): diagnostic tasks that mirror
the last Diagnosis, so aggregator and rqt_robot_monitor users see the fault diagnosis
that ``/fdi/diagnosis`` carries in full.

One status per component, ``ground_motion`` and the summary ``fdi`` (level, message and
values as on /fdi/diagnosis), and ``evaluation``: J_i and Th_i of every observer.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fdi_supervisor.supervisor import Diagnosis, SupervisorConfig
from sil_common import diagnostics as health


def diagnosis_tasks(last: Callable[[], Diagnosis | None],
                    config: SupervisorConfig) -> list[health.DiagnosticTask]:
    """Tasks reading ``last()``, the supervisor's latest decision (None before any)."""

    def decision_of(name: str):
        diagnosis = last()
        if diagnosis is None:
            return None
        status = diagnosis.status(name)
        return status.level, status.message, status.values

    def evaluation(stat):
        diagnosis = last()
        if diagnosis is None or np.all(np.isnan(diagnosis.evaluation)):
            stat.summary(health.STALE, 'not evaluating (no data, or warming up)')
            return stat
        stat.add('sim time (s)', f'{diagnosis.time_ns / 1e9:.3f}')
        pairs = list(enumerate(zip(diagnosis.evaluation, diagnosis.threshold, strict=True), 1))
        for i, (j, th) in pairs:
            stat.add(f'J_{i} (-)', f'{j:.6g}')
            stat.add(f'Th_{i} (-)', f'{th:.6g}')
        alarms = [i for i, (j, th) in pairs if config.evaluation.usable[i - 1] and j > th]
        stat.summary(health.WARN if alarms else health.OK,
                     f'J > Th on observers {alarms}' if alarms else 'every J below its Th')
        return stat

    return [health.MirrorTask(name, lambda name=name: decision_of(name))
            for name in config.status_names] + [health.FunctionTask('evaluation', evaluation)]
