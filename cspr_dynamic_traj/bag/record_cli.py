"""
The ``cspr-traj record`` subcommand: record topics until Ctrl-C / SIGTERM.

The arguments are checked here, without rclpy; the node (``run_recorder.run_node``) is
imported only to record.
"""

import argparse
import sys
from typing import Any, Optional

from cspr_dynamic_traj.bag import subcommand
from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.recorder import parse_topic_spec


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``record`` command's arguments to ``parser``."""
    parser.add_argument('out_dir', metavar='OUT_DIR', help='bag directory to create')
    parser.add_argument('--topics', nargs='+', default=[], metavar='NAME:TYPE',
                        help='topics to record, e.g. /cspr/cable_setpoints:'
                             'sensor_msgs/msg/JointState')
    parser.add_argument('--all', action='store_true', help='record every visible topic')
    parser.add_argument('--compression', choices=('zstd', 'lz4', 'none'), default='zstd')


def run_record(args: argparse.Namespace) -> int:
    """Run the ``record`` command from parsed arguments; return the exit status."""
    prog = getattr(args, 'bag_prog', 'record')
    try:
        for spec in args.topics:
            parse_topic_spec(spec)
        if not args.topics and not args.all:
            raise BagError('nothing to record: give --topics NAME:TYPE ... or --all')
    except BagError as err:
        print(f'{prog}: error: {err}', file=sys.stderr)
        return 2
    from cspr_dynamic_traj.bag.run_recorder import run_node
    return run_node(None, {'output_dir': args.out_dir, 'topics': args.topics,
                           'record_all': args.all, 'compression': args.compression}, prog)


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``record`` subcommand to an argparse subparsers object."""
    return subcommand.register(
        subparsers, 'record', 'record ROS 2 topics to a rosbag2 (MCAP) bag',
        'Record topics to a rosbag2 MCAP bag until Ctrl-C / SIGTERM.', add_record_arguments,
        run_record)


def record_main(argv: Optional[list[str]] = None) -> int:
    """Run ``record OUT_DIR --topics ...`` from a command line; return the exit status."""
    return subcommand.standalone('record', add_record_arguments, run_record, argv)
