"""Command lines of the offline evaluation of bags: analyze, plot (no ROS graph, no rclpy).

    analyze BAG [--params FILE] [--bank paper|robust]
    plot BAG [-o DIR] [--params FILE] [--bank paper|robust]
    plot --paper-figures DIR [--bags DIR] [--params FILE]   # the paper's figures 2-5

Every failure is one line ``error: <file>: <problem>`` and exit status 2. A bag that is read
only in part (a corrupt chunk skipped, a recorder that did not close it) is analysed and
plotted as far as it goes with a ``note:`` line saying what is missing; a corrupt chunk
(data written but lost) makes the exit status 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from sil_bag.reader import CORRUPT_CHUNK, BagError
from sil_bag.writer import BagWriteError
from sil_common.parameters import ParameterError, load_parameters

# The paper's figures 2-5 and the shipped scenarios that reproduce them.
PAPER_FIGURES = {'fig2': 'fault_free', 'fig3': 'paper_sensor_fault',
                 'fig4': 'paper_actuator_fault', 'fig5': 'paper_sinusoid'}
FIGURE_SUFFIXES = ('.png', '.jpg', '.jpeg', '.pdf', '.svg')


def _status(notes: list[str]) -> int:
    """1 if the reader lost data it found in the bag (a corrupt chunk), else 0."""
    return 1 if any(CORRUPT_CHUNK in note for note in notes) else 0


def _parameters(options, bank: str | None = None) -> dict:
    overrides = {'uio.bank': bank or options.bank} if (bank or options.bank) else None
    return load_parameters(options.params, overrides)


def _run(main: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser,
         args) -> int:
    options = parser.parse_args(args)
    try:
        return main(options)
    except (BagError, BagWriteError, ParameterError, ValueError, OSError) as error:
        text = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f'error: {text}', file=sys.stderr)
        return 2


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--params', default=None,
                        help='parameter file (default: the shipped sil_params.yaml)')
    parser.add_argument('--bank', choices=('paper', 'robust', 'both'), default=None,
                        help='observer bank (default: uio.bank of the parameter file)')


def _analyze(options) -> int:
    from fdi_evaluation.bag_analysis import analyze_bag, summary_lines
    if options.workers < 1:
        raise ValueError(f'--workers {options.workers}: need at least 1')
    params = _parameters(options)
    start = time.perf_counter()
    analysis, waited = analyze_bag(options.bag, params, workers=options.workers)
    done = time.perf_counter()
    for line in summary_lines(analysis):
        print(line)
    print(f'time: {done - start:.2f} s (the bag read by {options.workers} process(es) while '
          f'the bank is designed; {waited:.2f} s from then to the end)')
    return _status(analysis.record.notes)


def analyze_main(args=None) -> int:
    parser = argparse.ArgumentParser(prog='analyze', description='Recompute residuals and '
                                     'diagnoses of a bag offline and score them.')
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--workers', type=int, default=1,
                        help='processes reading a closed bag longer than 5 s (default 1)')
    _common(parser)
    return _run(_analyze, parser, args)


def _plot_bag(bag: str | Path, out: Path, options, stem: str | None = None
              ) -> tuple[list[Path], list[str]]:
    """(figure paths, the reader's notes) of one bag."""
    from fdi_evaluation.bag_analysis import analyze, load_record
    from fdi_evaluation.plots import plot_banks, plot_residual_evaluations, plot_response
    record = load_record(bag, response=True)
    stem = stem or record.path.name
    chosen_kind = options.bank or load_parameters(options.params)['uio.bank']
    analyses = {kind: analyze(record, _parameters(options, kind))
                for kind in dict.fromkeys(('paper', 'robust', chosen_kind))}
    chosen = analyses[chosen_kind]
    return [plot_residual_evaluations(chosen, out / f'{stem}_residuals.png'),
            plot_response(record, out / f'{stem}_response.png'),
            plot_banks(analyses['paper'], analyses['robust'], out / f'{stem}_banks.png')
            ], record.notes


def _figure_directory(text: str) -> Path:
    """-o: the directory of the figures; created if its parent exists."""
    out = Path(text)
    if out.suffix.lower() in FIGURE_SUFFIXES and not out.is_dir():
        raise ValueError(f'-o {out}: is the directory of the figures, not a file name '
                         f'(they are named <bag>_residuals.png, ...)')
    if out.exists() and not out.is_dir():
        raise ValueError(f'-o {out}: exists and is not a directory')
    if not out.parent.is_dir():
        raise ValueError(f'-o {out}: no such directory {out.parent}')
    out.mkdir(exist_ok=True)
    return out


def _plot(options) -> int:
    if options.paper_figures is not None:
        from building_sim.scenario import load_scenario
        from fdi_evaluation.simulated_bag import write_simulated_bag
        out = _figure_directory(options.paper_figures)
        bags = Path(options.bags or Path(os.environ.get('SIL_ROOT', '.')) / 'bags')
        for figure, scenario in PAPER_FIGURES.items():
            bag = bags / f'paper_{figure}_{scenario}'
            write_simulated_bag(bag, _parameters(options), load_scenario(scenario),
                                overwrite=True)
            for path in _plot_bag(bag, out, options, stem=f'{figure}_{scenario}')[0]:
                print(path)
        return 0
    if options.bag is None:
        raise ValueError('give a bag, or --paper-figures DIR')
    out = _figure_directory(options.output or '.')
    paths, notes = _plot_bag(options.bag, out, options)
    for note in notes:      # the figure of a half bag must not look complete
        print(f'note: {note}')
    for path in paths:
        print(path)
    return _status(notes)


def plot_main(args=None) -> int:
    parser = argparse.ArgumentParser(prog='plot', description='PNG figures of a bag.')
    parser.add_argument('bag', nargs='?', default=None, help='bag directory or .mcap file')
    parser.add_argument('-o', '--output', default=None, help='directory of the PNG files')
    parser.add_argument('--paper-figures', default=None, metavar='DIR',
                        help='simulate the scenarios of the paper\'s figures 2-5 into bags '
                             '(see --bags) and plot them into DIR')
    parser.add_argument('--bags', default=None,
                        help='--paper-figures: directory of the bags (default bags/)')
    _common(parser)
    return _run(_plot, parser, args)
