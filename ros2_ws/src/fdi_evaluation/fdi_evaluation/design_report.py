"""Design report of the UIO bank: conditions, orders, poles, gains, structure, trade-off.

``design_report(params)`` returns the report as Markdown text; ``design_report`` (the
console script) prints it: ``ros2 run uio_bank design_report [--params-file F]
[--bank paper|robust|both] [--no-sweep] [--mr] [--figures DIR]`` (``--figures``: residual plots
of the paper's scenarios, ``plot_residuals``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

from sil_common.model import load_model
from sil_common.parameters import ParameterError, get_str, load_parameters
from uio_bank.bank import GROUND_MOTION, BankDesign, DesignSettings, design_bank, isolation
from uio_bank.design import UIODesignError
from uio_bank.extended import ExtendedDesign, extended_from_parameters

SWEEP_NOISE_WEIGHTS = (1e-2, 1.0, 1e2, 1e4, 1e6, 1e8)
DETECTION_SIGMAS = 3.0


def _unit(name: str) -> str:
    if name.startswith(('actuator', 'load_cell')):
        return 'N'
    return 'm/s^2' if name == GROUND_MOTION else 'm/s'


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    return lines + ['| ' + ' | '.join(row) + ' |' for row in rows]


def observer_lines(bank: BankDesign) -> list[str]:
    """Per observer: existence conditions, orders, poles, conditioning, noise gain."""
    sigma = bank.settings.measurement_noise_std_m_s
    rows = []
    for observer, tau, noise in zip(bank.observers, bank.time_constants_s, bank.residual_rms(),
                                    strict=True):
        d = observer.design
        unobservable = d.detectability.unobservable_modes
        poles = np.abs(d.generator.poles)
        rows.append([
            str(observer.number), observer.role,
            ', '.join(observer.decoupled_from) or '-',
            f'{d.rank.rank_CE1} = {d.rank.rank_E1}',
            f'{d.rank.smallest_singular_value:.2e}',
            f'{np.linalg.norm(d.H, 2):.3g}',
            ', '.join(f'{z.real:.6f}' for z in unobservable) or 'none',
            f'{d.F.shape[0]} / {d.observable_basis.shape[1]} / {d.generator.order}',
            f'{poles.max():.5f}' if poles.size else '-',
            f'{tau * 1e3:.1f}',
            f'{noise * 1e6:.1f}',
            'yes' if bank.usable[observer.number - 1] else '**no (blind)**'])
    header = ['#', 'role', 'decoupled from', 'rank CE1 = rank E1', 'sigma_min(C E1)',
              '||H||', 'unobservable modes of (C, TA)', 'order full / observable / run',
              'max |pole|', 'slowest tau (ms)', f'noise RMS (um/s at {sigma:g} m/s)', 'usable']
    return _table(header, rows)


def gain_lines(bank: BankDesign) -> list[str]:
    """Structure matrix with the band-peak gains, DC gains and detectable fault sizes."""
    names = bank.fault_names
    lo, hi = bank.settings.band_hz
    lines = [f'Peak gain over {lo:g}-{hi:g} Hz (2-norm of the residual vector per unit '
             f'fault sinusoid; S = sensitive: > {bank.settings.structure_threshold:g} x the '
             f'largest gain of that fault, . = decoupled):', '']
    header = ['#'] + [f'{n} ({_unit(n)})' for n in names]
    rows = []
    for i, observer in enumerate(bank.observers):
        rows.append([str(observer.number)] + [
            f'{"S" if bank.structure[i, j] else "."} {bank.peak_gain[i, j]:.2e}'
            for j in range(len(names))])
    lines += _table(header, rows)
    lines += ['', 'DC gain (constant fault) to the residual:', '']
    rows = [[str(o.number)] + [f'{bank.dc_gain[i, j]:.2e}' for j in range(len(names))]
            for i, o in enumerate(bank.observers)]
    lines += _table(header, rows)
    sizes = bank.detectable_size(DETECTION_SIGMAS)
    lines += ['', f'Fault-to-noise: smallest sinusoidal fault amplitude (at its worst band '
              f'frequency) whose residual peak reaches {DETECTION_SIGMAS:g} x the noise RMS '
              f'(inf = insensitive):', '']
    rows = [[str(o.number)] + [f'{sizes[i, j]:.3g}' for j in range(len(names))]
            for i, o in enumerate(bank.observers)]
    lines += _table(['#'] + [f'{n} ({_unit(n)})' for n in names], rows)
    iso = isolation(bank)
    lines += ['', f'Isolable one at a time, no ground motion: {", ".join(iso.quiet) or "none"}.',
              f'Isolable during ground motion (rows insensitive to it only): '
              f'{", ".join(iso.during_ground_motion) or "none"}.']
    blind = [str(o.number) for i, o in enumerate(bank.observers) if not bank.usable[i]]
    if blind:
        lines.append(f'Blind observer(s) {", ".join(blind)}: residual identically zero for '
                     f'every input (order-0 generator with zero feedthrough); no isolation '
                     f'decision uses them.')
    return lines


def extended_lines(design: ExtendedDesign) -> list[str]:
    """The MR building's extended structure: which residual (bank observers on the load
    cells, damper-model residuals) responds to which fault, computed from the designs
    (uio_bank.extended), with the gains and the fault-to-noise figures."""
    names = design.fault_names
    d, figures = design.damper, design.damper_figures
    noise = ', '.join(f'{v:.1f}' for v in figures.noise_rms_N)
    lines = [f'## Extended structure, MR building ({design.bank.kind} bank on the load cells '
             f'+ damper-model residuals)', '',
             f'Bank input u = the load cells\' forces. Damper-model residual i = load cell i '
             f'- Bouc-Wen force of damper i from its voltage command, the measured velocity '
             f'(W = G C_v^+) and a leaky drift integrator (tau = '
             f'{d.drift_time_constant_s:g} s); noise RMS {noise} N '
             f'(velocity noise {design.noise_std_m_s:g} m/s, still building, 0 V); damping '
             f'at 0 V c_0V = {figures.damping_0V_N_s_per_m:.3g} N s/m. actuator_i = the damper '
             f'(MR degradation, driver failure, stuck voltage, additive force: the load cell '
             f'reads what it produces), load_cell_i = its force sensor.', '',
             'S = sensitive, . = not; bank rows: band peak gain in m/s per unit fault (the '
             'actuator columns: plant + y-part + u-part, the cancellation left by rounding); '
             'damper rows: N per unit fault. Sensitive against the largest gain of the '
             'column within the same block of rows.', '']
    header = ['residual'] + [f'{n} ({_unit(n)})' for n in names]
    rows = [[name] + [f'{"S" if design.structure[i, j] else "."} {design.gain[i, j]:.2e}'
                      for j in range(len(names))]
            for i, name in enumerate(design.residual_names)]
    lines += _table(header, rows)
    lines += ['', 'Signatures (usable residuals sensitive to each component):', '']
    usable = design.usable
    for j, name in enumerate(names):
        rows_ = [design.residual_names[i] for i in range(design.n_observers)
                 if design.structure[i, j] and usable[i]]
        lines.append(f'- {name}: {", ".join(rows_) or "none"}')
    columns = [tuple(design.structure[usable, j]) for j in range(len(names))]
    alike = sorted({names[j] for j in range(len(names)) for k in range(len(names))
                    if j != k and columns[j] == columns[k]})
    lines += ['', 'Every signature differs from every other: each component is isolable one at '
              'a time.' if not alike else f'Equal signatures (not isolable): {", ".join(alike)}.']
    return lines


def sweep_lines(model, settings: DesignSettings) -> list[str]:
    """Trade-off of the Riccati K1: fault-to-noise against detection speed."""
    lines = [f'K1 trade-off ({settings.kind} bank, riccati, q = {settings.process_weight:g}, '
             f'r swept): slower observers keep a constant sensor bias in the residual (DC '
             f'gain towards 1) and see smaller faults, at the price of a longer transient '
             f'and more reliance on the model.', '']
    rows = []
    for weight in SWEEP_NOISE_WEIGHTS:
        variant = dataclasses.replace(settings, k1_method='riccati', noise_weight=weight)
        try:
            bank = design_bank(model, settings=variant)
        except UIODesignError as error:
            rows.append([f'{weight:g}', f'design fails: {error}', '', '', '', ''])
            continue
        usable = bank.usable
        sizes = bank.detectable_size(DETECTION_SIGMAS)[usable]
        best = np.min(sizes, axis=0)  # best observer per fault
        names = bank.fault_names
        sensors = [j for j, n in enumerate(names) if n.startswith('sensor')]
        actuators = [j for j, n in enumerate(names) if n.startswith('actuator')]
        dc = bank.dc_gain[usable][:, sensors][bank.structure[usable][:, sensors]]
        rows.append([f'{weight:g}', f'{np.max(bank.time_constants_s[usable]) * 1e3:.0f}',
                     f'{np.median(dc):.3g}',
                     f'{np.max(best[sensors]) * 1e3:.3g}',
                     f'{np.max(best[actuators]) / 1e3:.3g}',
                     f'{np.median(bank.residual_rms()[usable]) * 1e6:.0f}'])
    header = ['r', 'slowest tau (ms)', 'median DC gain sensor bias', 'worst sensor fault '
              'seen (mm/s)', 'worst damper fault seen (kN)', 'median noise RMS (um/s)']
    return lines + _table(header, rows)


def design_report(params: Mapping[str, Any], kinds: tuple[str, ...] | None = None,
                  sweep: bool = True) -> str:
    """The report as Markdown for the bank(s) of ``params`` (``uio.bank`` by default)."""
    _, model = load_model(params)
    settings = DesignSettings.from_parameters(params)
    kinds = kinds or (settings.kind,)
    lines = ['# UIO bank design report', '',
             f'Model: n = {model.n_outputs} velocity outputs, m = {model.n_inputs} dampers, '
             f'Ts = {model.sample_time:g} s. K1: {settings.k1_method}'
             + (f' (q = {settings.process_weight:g}, r = {settings.noise_weight:g})'
                if settings.k1_method == 'riccati'
                else f' (bandwidth {settings.bandwidth_rad_s:g} rad/s)') + '.', '']
    for kind in kinds:
        bank = design_bank(model, settings=dataclasses.replace(settings, kind=kind))
        lines += [f'## {kind} bank', '']
        lines += observer_lines(bank) + ['']
        for observer in bank.observers:
            poles = observer.design.generator.poles
            listed = ', '.join(f'{z.real:.5f}{z.imag:+.5f}j' for z in poles if z.imag >= 0)
            lines.append(f'- observer {observer.number} poles (one of each conjugate pair): '
                         f'{listed or "none (static)"}')
            for note in observer.design.notes:
                lines.append(f'- observer {observer.number}: {note}')
        lines += [''] + gain_lines(bank) + ['']
        if sweep:
            lines += sweep_lines(model, dataclasses.replace(settings, kind=kind)) + ['']
        if get_str(params, 'building.actuator') == 'mr':
            lines += extended_lines(extended_from_parameters(params, bank)) + ['']
    return '\n'.join(lines)


FIGURE_SCENARIOS = ('fault_free', 'paper_sensor_fault', 'paper_actuator_fault',
                    'paper_sinusoid', 'elcentro_sensor_fault')


def plot_residuals(params: Mapping[str, Any], kind: str, path: str) -> str:
    """Residual norms |r_i(k)| of every observer on the paper's scenarios (closed loop,
    LQR, sensor noise as in each scenario file): one PNG, observers in rows."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from building_sim.scenario import load_scenario
    from building_sim.simulation import simulate
    from uio_bank.runtime import run_bank
    _, model = load_model(params)
    bank = design_bank(model, dict(params, **{'uio.bank': kind}))
    figure, axes = plt.subplots(bank.n_observers, len(FIGURE_SCENARIOS), sharex='col',
                                figsize=(3.2 * len(FIGURE_SCENARIOS), 1.3 * bank.n_observers))
    for column, name in enumerate(FIGURE_SCENARIOS):
        record = simulate(params, load_scenario(name))
        residuals = run_bank(bank, record.measurement, record.command)
        for row, residual in enumerate(residuals):
            ax = axes[row, column]
            ax.plot(record.time_s, np.linalg.norm(residual, axis=1) * 1e3, lw=0.6)
            ax.tick_params(labelsize=6)
            if column == 0:
                ax.set_ylabel(f'#{row + 1} (mm/s)', fontsize=7)
            if row == 0:
                ax.set_title(name, fontsize=8)
        axes[-1, column].set_xlabel('t (s)', fontsize=7)
    figure.suptitle(f'{kind} bank: |r_i| (K1 {bank.settings.k1_method}, '
                    f'r = {bank.settings.noise_weight:g})', fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description='Print the UIO bank design report.')
    parser.add_argument('--params-file', default=None, help='ROS parameter file '
                        '(default: the shipped sil_params.yaml)')
    parser.add_argument('--bank', choices=('paper', 'robust', 'both'), default=None,
                        help='bank(s) to report (default: uio.bank of the parameters)')
    parser.add_argument('--no-sweep', action='store_true', help='skip the K1 trade-off sweep')
    parser.add_argument('--mr', action='store_true', help='the MR building (building.actuator: '
                        'mr, clipped-optimal): add the extended structure of the bank on the '
                        'load cells and the damper-model residuals')
    parser.add_argument('--figures', metavar='DIR', default=None,
                        help='also write residual plots of the paper scenarios to DIR')
    args = parser.parse_args(argv)
    try:
        params = load_parameters(args.params_file)
        if args.mr:
            params = dict(params, **{'building.actuator': 'mr',
                                     'controller.kind': 'clipped_optimal'})
        kinds = None if args.bank is None else (
            ('paper', 'robust') if args.bank == 'both' else (args.bank,))
        print(design_report(params, kinds, sweep=not args.no_sweep))
        if args.figures:
            for kind in kinds or (DesignSettings.from_parameters(params).kind,):
                path = plot_residuals(params, kind, f'{args.figures}/uio_residuals_{kind}.png')
                print(f'wrote {path}', file=sys.stderr)
    except (ParameterError, UIODesignError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
