"""
What the simulated drive is commanded with, and how it tells a bad command (ROS-free).

Both command topics (``cable_setpoints`` and ``cable_trajectory``) name the cables
``cable_1..3`` in anchor order, in any order on the wire.  A command the drive cannot use
is not an error of the drive: it is ignored, counted by kind and reported, and the command
in force stays (``BadCommands``).  The clock check is the same for both topics: a stamp
further than ``stamp_tolerance`` from the drive's clock belongs to another clock (a replayed
bag, a host whose clock is off, sim time) and is refused, never restamped: restamping
moves a command in time and mixes two sources into one stream.
"""

from typing import Dict, NamedTuple, Optional, Sequence, Tuple

from ..wire import CABLE_NAMES, NS


class BadCommand(NamedTuple):
    """Why a command was ignored: a short kind (for counting) and a one-line text."""

    kind: str
    text: str


def cable_order(names: Sequence[str]) -> 'Tuple[int, int, int] | BadCommand':
    """Return where cable_1..3 sit in ``names`` (any order), or why the names are bad."""
    names = list(names)
    if len(names) != 3:
        return BadCommand('sizes', f'3 cables needed, got {len(names)} names {names}')
    if names == list(CABLE_NAMES):
        return (0, 1, 2)
    if sorted(names) == list(CABLE_NAMES):
        return tuple(names.index(name) for name in CABLE_NAMES)
    return BadCommand('names', f'names must be cable_1..3, got {names}')


def off_clock(stamp_ns: int, now_ns: int, tolerance_ns: int,
              lag_ns: int = 0) -> Optional[BadCommand]:
    """
    Return why a stamp is off the drive's clock by more than the tolerance, else None.

    ``lag_ns``: how far the drive's physics (the robot's present) is behind its clock. A
    drive that was itself starved handles its messages late, and its physics lags as much:
    a message stamped between the robot's present and the clock is on the drive's timeline
    (the follower joins it at the robot's present), so the tolerance behind counts from the
    present. Ahead it counts from the clock.
    """
    offset = stamp_ns - now_ns
    if -tolerance_ns - max(lag_ns, 0) <= offset <= tolerance_ns:
        return None
    side = 'ahead of' if offset > 0 else 'behind'
    lag = f', its physics {lag_ns / NS:.3g} s behind it' if lag_ns > 0 and offset < 0 else ''
    return BadCommand('stamp', f'stamp {abs(offset) / NS:.6g} s {side} the drive clock (more '
                               f'than stamp_tolerance {tolerance_ns / NS:g} s{lag})')


class BadCommands:
    """Counts of ignored commands by kind, the last one's text, and what is new since a report."""

    def __init__(self) -> None:
        """Start with nothing counted."""
        self.count = 0
        self.kinds: Dict[str, int] = {}
        self.last = ''
        self.since_report = 0

    def add(self, bad: BadCommand) -> None:
        """Count one ignored command."""
        self.count += 1
        self.since_report += 1
        self.kinds[bad.kind] = self.kinds.get(bad.kind, 0) + 1
        self.last = bad.text

    def reported(self) -> None:
        """Note that the counts went out in a report."""
        self.since_report = 0

    def by_kind(self) -> str:
        """Return 'kind: n, ...' in name order, or 'none'."""
        return ', '.join(f'{k}: {n}' for k, n in sorted(self.kinds.items())) or 'none'
