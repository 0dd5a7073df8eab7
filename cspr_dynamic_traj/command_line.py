"""
Running a ``cspr-traj`` command line: its exit codes and the errors every subcommand shares.

``run_command`` parses a command line and runs the subcommand it names: bad input is one
line on stderr and exit 2, a closed output (``| head``) ends quietly with 141, Ctrl-C with
130. ``cli.main`` runs it with every subcommand; a subcommand module's own ``main`` (its
``python -m`` entry) runs it with a parser holding that subcommand alone
(``subcommand_main``), so that both print and exit alike without the module importing the
command line that lists it.
"""

import argparse
import math
import os
import sys
from typing import Callable, Optional, Sequence

from .core.errors import InvalidInput

PROG = 'cspr-traj'
EXIT_OK, EXIT_INFEASIBLE, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED = 130
EXIT_OUTPUT_CLOSED = 141  # as a shell reports a process ended by SIGPIPE
Register = Callable[[argparse._SubParsersAction], None]


def new_parser(description: Optional[str] = None) -> tuple:
    """Return a ``cspr-traj`` parser and its subparsers (each subcommand adds itself)."""
    parser = argparse.ArgumentParser(prog=PROG, description=description)
    return parser, parser.add_subparsers(dest='command', required=True)


def seconds_problem(option: str, value: float) -> Optional[str]:
    """Say what is wrong with a seconds option (it must be finite and >= 0), or None."""
    if not value >= 0 or math.isinf(value):
        return f'{option}: got {value}; accepted: a finite number of seconds >= 0'
    return None


def run_command(build_parser: Callable[[], argparse.ArgumentParser],
                argv: Optional[Sequence[str]] = None) -> int:
    """Parse argv with the parser ``build_parser`` returns, run the subcommand: its status."""
    from .bag.ament_env import ensure_ament_prefix_path
    ensure_ament_prefix_path()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = args.func(args)
        sys.stdout.flush()
        return status
    except InvalidInput as err:
        print(f'{PROG} {args.command}: error: {err}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # The reader went away (`| head`): stop quietly, and let no later flush complain.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OUTPUT_CLOSED
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


def subcommand_main(register: Register, name: str,
                    argv: Optional[Sequence[str]] = None) -> int:
    """Run ``cspr-traj NAME ARGV`` with only the subcommand that ``register`` adds."""
    def build() -> argparse.ArgumentParser:
        parser, sub = new_parser()
        register(sub)
        return parser

    return run_command(build, [name] + list(sys.argv[1:] if argv is None else argv))
