"""
Lockstep: the physics stepped by ``cable_setpoints`` stamps, not by a clock (ROS-free).

Each setpoint advances the physics by the difference of its stamp and the previous one;
over that interval the winch command follows the cubic Hermite curve through both
setpoints, as a drive with one sample of look-ahead would.  A stamp that goes back or jumps
by more than 1 s is rejected (``StampGate``); if the next stamp follows the rejected one
consistently, the stream is re-synchronised there (the jump is not simulated and simulated
time stays on the stream's stamp scale).  Lockstep is a ``cable_setpoints`` mode only: a
trajectory carries its own future, and stepping by its stamps would skip it.
"""

from typing import Optional

from .commands import BadCommand
from .drive import Drive
from .setpoints import Setpoint
from .stamp_gate import StampGate


class Lockstep:
    """The setpoint in force and the stamp gate of a lockstep drive."""

    def __init__(self, drive: Drive, gate: Optional[StampGate] = None) -> None:
        """Start with the drive's rest in force and no time base."""
        self.drive = drive
        self.gate = StampGate() if gate is None else gate
        self.command: Setpoint = drive.rest

    def start(self, setpoint: Setpoint) -> None:
        """Take the first setpoint's stamp as the simulated time and put it in force."""
        self.drive.rebase(setpoint.stamp_ns)
        self.gate.reset(setpoint.stamp_ns)
        self.command = setpoint

    def admit(self, setpoint: Setpoint) -> 'tuple[int, int] | BadCommand':
        """Return (step, skipped) in ns for an admissible stamp, or why it is rejected."""
        step_ns, skipped_ns, why = self.gate.admit(setpoint.stamp_ns)
        if step_ns is None:
            return BadCommand('stamp', why)
        if skipped_ns:
            # Keep simulated time on the stream's stamp scale across the jump.
            self.drive.skip(skipped_ns)
        return step_ns, skipped_ns

    def advance(self, setpoint: Setpoint, step_ns: int) -> None:
        """Follow the setpoint in force to this one over ``step_ns``, then hold this one."""
        if step_ns > 0:
            command = self.command
            self.drive.step_between(command, setpoint._replace(
                stamp_ns=command.stamp_ns + step_ns))
        self.command = setpoint
