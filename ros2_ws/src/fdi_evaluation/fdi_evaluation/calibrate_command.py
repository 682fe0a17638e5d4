"""``calibrate``: compute the supervisor's constants from fault-free runs, write them.

    calibrate [--params-file FILE] [--output-dir DIR] [--bank paper robust both] [--runs 3]
              [--sequential-only]

Runs, for each bank, ``--runs`` quiet fault-free records (scenario ``fault_free``) and
``--runs`` El Centro records at each stiffness scale of ``--stiffness`` (default 0.95,
1.0, 1.05), with noise seeds from 1000 up (the benchmark uses others), and writes each
bank's calibration file: the one ``supervisor.calibration_files.<bank>`` names, relative
names beside the parameter file (or in ``--output-dir``). The parameter file itself is
not touched. ``--sequential-only`` reads the existing file instead and adds (or renews)
only the constants of the sequential test (CUSUM), keeping every other constant as it is.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

from building_sim.scenario import ScenarioError, load_scenario
from fdi_evaluation import closed_loop as offline
from fdi_supervisor.calibration import (
    find_calibration_file,
    read_calibration_file,
    write_calibration_file,
)
from sil_common.parameters import (
    ParameterError,
    default_parameter_file,
    get_float,
    get_str,
    load_parameters,
)

CALIBRATION_SEED = 1000


def quiet_and_excited(params, bank, runs: int, stiffness: list[float], duration_s=None):
    quiet_base, excited_base = load_scenario('fault_free'), load_scenario('elcentro')
    if get_str(params, 'building.actuator') == 'mr':
        # the load cells' noise the damper-model residuals are designed for (the shipped
        # scenarios have none)
        std = get_float(params, 'uio.damper_residual.load_cell_noise_std_N')
        quiet_base, excited_base = (s.replace(sensor_noise=dataclasses.replace(
            s.sensor_noise, load_cell_std_N=std)) for s in (quiet_base, excited_base))
    if duration_s:
        quiet_base = quiet_base.replace(duration_s=duration_s)
        excited_base = excited_base.replace(duration_s=duration_s)
    seed = CALIBRATION_SEED
    quiet, excited = [], []
    for _ in range(runs):
        noise = dataclasses.replace(quiet_base.sensor_noise, seed=seed)
        quiet.append(offline.run(params, bank, quiet_base.replace(sensor_noise=noise)))
        seed += 1
        for scale in stiffness:
            noise = dataclasses.replace(excited_base.sensor_noise, seed=seed)
            mismatch = dataclasses.replace(excited_base.model_mismatch, stiffness_scale=scale)
            excited.append(offline.run(params, bank, excited_base.replace(
                sensor_noise=noise, model_mismatch=mismatch)))
            seed += 1
    return quiet, excited


def output_path(params, kind: str, params_file: Path, output_dir: str | None) -> Path:
    """Where the calibration of bank ``kind`` goes: the file the parameters name, relative
    names in ``output_dir`` or beside the parameter file."""
    name = Path(get_str(params, f'supervisor.calibration_files.{kind}')).expanduser()
    if name.is_absolute():
        return name
    return Path(output_dir) / name if output_dir else params_file.parent / name


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='calibrate', description=__doc__.split('\n')[0])
    parser.add_argument('--params-file', default=str(default_parameter_file()))
    parser.add_argument('--output-dir', help='directory of relative calibration file names '
                        '(default: the parameter file\'s)')
    parser.add_argument('--bank', nargs='+', default=['paper', 'robust', 'both'])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--stiffness', type=float, nargs='+', default=[0.95, 1.0, 1.05])
    parser.add_argument('--duration-s', type=float, default=None)
    parser.add_argument('--sequential-only', action='store_true',
                        help='add the sequential test\'s constants to the existing files, '
                        'keep the others')
    args = parser.parse_args(argv)
    warnings.filterwarnings('ignore', module='scipy')
    try:
        base = load_parameters(args.params_file)
        for kind in args.bank:
            params = dict(base, **{'uio.bank': kind})
            bank = offline.design(params)     # with MR dampers: kind robust_mr / paper_mr
            kind = bank.kind
            target = output_path(params, kind, Path(args.params_file), args.output_dir)
            if not target.parent.is_dir():
                raise ParameterError(f'{target.parent}: no such directory for the {kind} '
                                     f'calibration file')
            quiet, excited = quiet_and_excited(params, bank, args.runs, args.stiffness,
                                               args.duration_s)
            if args.sequential_only:
                dirs = [Path(args.output_dir)] if args.output_dir else []
                source = find_calibration_file(
                    get_str(params, f'supervisor.calibration_files.{kind}'),
                    [*dirs, Path(args.params_file).parent])
                cal = offline.calibrate_bank_sequential(
                    params, bank, read_calibration_file(source), quiet, excited)
            else:
                cal = offline.calibrate_bank(params, bank, quiet, excited)
            written = write_calibration_file(target, cal)
            np.set_printoptions(precision=4, linewidth=120)
            q = cal.sequential
            print(f'{kind}: sequential kappa_e {q.drift_gain}  h {q.limit}\n'
                  f'  peak S/h quiet {q.quiet_peak}  excited {q.excited_peak}')
            print(f'{kind}: theta {cal.noise_threshold}  nu {cal.degrees_of_freedom}\n'
                  f'  a (s/m) {cal.output_gain}\n  b (1/N) {cal.input_gain}\n'
                  f'  from {cal.quiet_samples} quiet and {cal.excited_samples} excited samples'
                  f'\n  wrote {written}')
    except (ParameterError, ScenarioError, ValueError, OSError) as error:
        print(f'calibrate: error: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
