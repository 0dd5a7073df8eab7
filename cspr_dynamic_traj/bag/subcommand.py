"""How the bag commands (``record``, ``replay``) join ``cspr-traj`` and run on their own."""

import argparse
from typing import Any, Callable, Optional, Sequence

AddArguments = Callable[[argparse.ArgumentParser], None]
Run = Callable[[argparse.Namespace], int]


def register(subparsers: Any, name: str, help_text: str, description: str,
             add_arguments: AddArguments, run: Run) -> argparse.ArgumentParser:
    """Add subcommand ``name`` to an argparse subparsers object; errors name its prog."""
    parser = subparsers.add_parser(name, help=help_text, description=description)
    add_arguments(parser)
    parser.set_defaults(func=run, bag_prog=parser.prog)
    return parser


def standalone(name: str, add_arguments: AddArguments, run: Run,
               argv: Optional[Sequence[str]]) -> int:
    """Run ``name ARGV`` from a command line of its own; return the exit status."""
    parser = argparse.ArgumentParser(prog=name)
    add_arguments(parser)
    return run(parser.parse_args(argv))
