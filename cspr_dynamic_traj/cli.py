"""The ``cspr-traj`` command line: check, plan, bench, demo, call, status, record, replay, plot."""

import argparse
import sys
from typing import List, Optional

from .command_line import EXIT_INFEASIBLE, EXIT_OK, new_parser, run_command


def _check(args: argparse.Namespace) -> int:
    """Check one ellipse request offline."""
    from .core.feasibility import full_check
    from .report import check_text, to_json
    from .requests import load_request

    request = load_request(args.request)
    report = full_check(request['robot'], request['ellipse'], request['omega'])
    print(to_json(report) if args.json else check_text(report))
    if args.plot:
        from .plots import check_plot
        check_plot(report, request['robot'], request['ellipse'], args.plot)
    return EXIT_OK if report['feasible'] else EXIT_INFEASIBLE


def _bench(args: argparse.Namespace) -> int:
    """Run the benchmark and print figures and ratios measured in this run."""
    from .bench.sections import run

    return run(args)


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every subcommand."""
    parser, sub = new_parser(__doc__)
    check = sub.add_parser('check', help='check an ellipse request offline')
    check.add_argument('request', help='request YAML (robot, ellipse, optional omega)')
    check.add_argument('--json', action='store_true', help='print one JSON object')
    check.add_argument('--plot', metavar='OUT.png', help='also draw the admissible ranges')
    check.set_defaults(func=_check)
    bench = sub.add_parser('bench', help='measure speed of the core')
    bench.add_argument('--quick', action='store_true', help='fewer repetitions')
    bench.add_argument('--json', action='store_true', help='print one JSON object')
    bench.set_defaults(func=_bench)
    _register_optional(sub)
    return parser


def _register_optional(sub: argparse._SubParsersAction) -> None:
    """Subcommands from other modules; each adds itself with register_cli(subparsers)."""
    import importlib

    for name in ('.plan_cli', '.bag.record_cli', '.bag.replay', '.client', '.status_view',
                 '.demo', '.plots'):
        try:
            module = importlib.import_module(name, __package__)
        except ImportError as err:
            if err.name and err.name.startswith(__package__):
                continue
            raise
        module.register_cli(sub)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``cspr-traj``."""
    return run_command(build_parser, argv)


if __name__ == '__main__':
    sys.exit(main())
