"""Command line of the bag tool without ROS: recover (no ROS graph, no rclpy).

    recover BAG [-o OUT] [--overwrite]

Every failure is one line ``error: <file>: <problem>`` and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from sil_bag.reader import BagError
from sil_bag.writer import BagWriteError


def _run(main: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser,
         args) -> int:
    options = parser.parse_args(args)
    try:
        return main(options)
    except (BagError, BagWriteError, ValueError, OSError) as error:
        text = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f'error: {text}', file=sys.stderr)
        return 2


def _recover(options) -> int:
    from sil_bag.recovery import recover_bag
    target, count, notes = recover_bag(options.bag, options.output, overwrite=options.overwrite)
    for note in notes:
        print(f'note: {note}')
    print(f'recovered {count} messages into {target}')
    return 0


def recover_main(args=None) -> int:
    parser = argparse.ArgumentParser(prog='recover', description='Rewrite a bag whose '
                                     'recorder was killed as a closed bag.')
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('-o', '--output', default=None,
                        help='output bag (default: <bag>_recovered)')
    parser.add_argument('--overwrite', action='store_true', help='replace the output')
    return _run(_recover, parser, args)
