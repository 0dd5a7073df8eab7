"""The sections of ``cspr-traj bench``, in the order they run, and the command that runs them."""

import argparse
from typing import List, Tuple

from . import core, faults, hosts, stream, transitions
from .harness import Context, run_sections, Section, SectionSkipped
from .transitions import KINDS

SECTIONS: List[Tuple[str, Section]] = [
    ('core', core.run),
    ('transitions', transitions.run),
    ('stream', stream.run),
    ('hosts', hosts.run),
    ('faults', faults.run),
]

__all__ = ['Context', 'KINDS', 'run', 'SECTIONS', 'SectionSkipped']


def run(args: argparse.Namespace) -> int:
    """Run every section; print the text report or one JSON object; 1 if a target fails."""
    return run_sections(SECTIONS, args)
