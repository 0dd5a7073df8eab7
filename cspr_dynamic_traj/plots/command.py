"""The ``cspr-traj plot BAG --out DIR`` subcommand."""

import argparse
import sys

from .bag_figures import FIGURES, plot_bag
from .canvas import PlotError
from ..bag.errors import BagError

EXIT_OK, EXIT_BAD_INPUT = 0, 2


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add the plot subcommand."""
    parser = sub.add_parser('plot', help='write PNG figures of a recorded run',
                            description='Write ' + ', '.join(FIGURES) + ' from a bag.')
    parser.add_argument('bag', help='rosbag2 MCAP bag directory or .mcap file')
    parser.add_argument('--out', default='.', metavar='DIR',
                        help='output directory, created if needed (default: .)')
    parser.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    """Run ``plot BAG --out DIR``: print the written paths; one-line errors, status 2."""
    try:
        written = plot_bag(args.bag, args.out)
    except (BagError, PlotError) as err:
        print(f'cspr-traj plot: error: {_one_line(err)}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except ImportError as err:  # matplotlib or the ROS 2 message packages
        print(f'cspr-traj plot: error: missing Python module {err.name or err}: install '
              'matplotlib and the ROS 2 Python packages to plot', file=sys.stderr)
        return EXIT_BAD_INPUT
    if not written:
        print(f'cspr-traj plot: error: {args.bag}: no figure could be made', file=sys.stderr)
        return EXIT_BAD_INPUT
    for path in written:
        print(path)
    return EXIT_OK


def _one_line(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return ' '.join(text.split())
