"""Figures of a bag (PNG, matplotlib Agg); no rclpy.

- residual evaluations J_i(t) of the eight observers with their thresholds Th_i(t),
  fault onsets and first alarms, as the paper's figures 2-5 show the residuals;
- the measured response (inter-story velocities) and the ground motion;
- the paper bank beside the robust bank, J_i / Th_i on the same bag.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the Agg backend)
import numpy as np  # noqa: E402

from fdi_evaluation.bag_analysis import NS, Analysis, BagRecord  # noqa: E402

ONSET_STYLE = dict(color='tab:red', linestyle='--', linewidth=1.0)


def _observer_title(analysis: Analysis, o: int) -> str:
    observers = getattr(analysis.bank, 'observers', ())
    if o < len(observers):
        observer = observers[o]
        blind = '' if analysis.bank.usable[o] else ' (blind)'
        decoupled = ', '.join(observer.decoupled_from) or 'nothing'
        return f'observer {observer.number}: decoupled from {decoupled}{blind}'

    return f'observer {o + 1}'


def _mark_events(axis, analysis: Analysis, alarms: np.ndarray | None) -> None:
    for onset, end in analysis.injected.values():
        axis.axvline(onset, **ONSET_STYLE)
        if end is not None:
            axis.axvline(end, color='tab:red', linestyle=':', linewidth=1.0)
    if alarms is not None and alarms.any():
        first = np.flatnonzero(alarms)[0]
        axis.axvline(analysis.record.time_s[first], color='tab:orange', linewidth=1.0)


def plot_residual_evaluations(analysis: Analysis, path: Path | str, title: str = '') -> Path:
    """Eight panels: J_i and Th_i (log scale), onset (red dashed), first alarm (orange)."""
    diagnosis = analysis.diagnosis
    t = diagnosis.time_ns / NS
    n_obs = diagnosis.evaluation.shape[1]
    rows = (n_obs + 1) // 2
    figure, axes = plt.subplots(rows, 2, figsize=(12, 2.2 * rows), sharex=True,
                                squeeze=False)
    for o in range(n_obs):
        axis = axes[o // 2][o % 2]
        if _plottable(diagnosis.evaluation[:, o]):
            axis.semilogy(t, diagnosis.evaluation[:, o], linewidth=0.8, label='J_i')
            axis.semilogy(t, diagnosis.threshold[:, o], linewidth=0.8, color='k', label='Th_i')
        else:
            _not_evaluated(axis)
        _mark_events(axis, analysis, diagnosis.alarms[:, o])
        axis.set_title(_observer_title(analysis, o), fontsize=8)
        axis.tick_params(labelsize=7)
        if o == 0:
            axis.legend(fontsize=7, loc='upper left')
    for o in range(n_obs, rows * 2):
        axes[o // 2][o % 2].axis('off')
    for axis in axes[-1]:
        axis.set_xlabel('time (s)')
    figure.suptitle(title or f'{analysis.record.path.name}: residual evaluations '
                    f'({analysis.bank_kind} bank); red: fault onset, orange: first alarm',
                    fontsize=10)
    figure.tight_layout()
    return _save(figure, path)


def plot_response(record: BagRecord, path: Path | str, title: str = '') -> Path:
    """Ground acceleration, measured inter-story velocities and true drifts."""
    panels = 3 if record.state_drift.size else 2
    figure, axes = plt.subplots(panels, 1, figsize=(10, 2.4 * panels), sharex=True)
    if record.ground_acceleration.size:
        axes[0].plot(record.ground_time_ns / NS, record.ground_acceleration, linewidth=0.7)
    axes[0].set_ylabel('a_g (m/s^2)')
    for j in range(record.measurement.shape[1]):
        axes[1].plot(record.time_s, record.measurement[:, j], linewidth=0.7,
                     label=f'story {j + 1}')
    axes[1].set_ylabel('measured velocity (m/s)')
    axes[1].legend(fontsize=7, loc='upper right')
    if panels == 3:
        for j in range(record.state_drift.shape[1]):
            axes[2].plot(record.state_time_ns / NS, record.state_drift[:, j] * 1e3,
                         linewidth=0.7, label=f'story {j + 1}')
        axes[2].set_ylabel('true drift (mm)')
    axes[-1].set_xlabel('time (s)')
    figure.suptitle(title or f'{record.path.name}: response and ground motion', fontsize=10)
    figure.tight_layout()
    return _save(figure, path)


def plot_banks(paper: Analysis, robust: Analysis, path: Path | str, title: str = '') -> Path:
    """J_i / Th_i of both banks on the same bag, side by side (alarm above 1)."""
    n_obs = paper.diagnosis.evaluation.shape[1]
    figure, axes = plt.subplots(n_obs, 2, figsize=(12, 1.5 * n_obs), sharex=True,
                                squeeze=False)
    for column, analysis in enumerate((paper, robust)):
        diagnosis = analysis.diagnosis
        t = diagnosis.time_ns / NS
        with np.errstate(invalid='ignore', divide='ignore'):
            ratio = diagnosis.evaluation / diagnosis.threshold
        for o in range(n_obs):
            axis = axes[o][column]
            if _plottable(ratio[:, o]):
                axis.semilogy(t, ratio[:, o], linewidth=0.7)
                axis.axhline(1.0, color='k', linewidth=0.8)
            else:
                _not_evaluated(axis)
            _mark_events(axis, analysis, diagnosis.alarms[:, o])
            axis.set_title(f'{analysis.bank_kind}: ' + _observer_title(analysis, o),
                           fontsize=7)
            axis.tick_params(labelsize=6)
        axes[-1][column].set_xlabel('time (s)')
    figure.suptitle(title or f'{paper.record.path.name}: J_i / Th_i, paper bank (left) '
                    'beside robust bank (right)', fontsize=10)
    figure.tight_layout()
    return _save(figure, path)


def _plottable(values: np.ndarray) -> bool:
    """Something to draw on a log axis (a blind observer is never evaluated: all NaN)."""
    return bool(np.any(np.isfinite(values) & (values > 0)))


def _not_evaluated(axis) -> None:
    axis.text(0.5, 0.5, 'not evaluated (blind observer)', ha='center', va='center',
              transform=axis.transAxes, fontsize=8, color='gray')


def _save(figure, path: Path | str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
