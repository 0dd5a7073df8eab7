"""
Wall-clock scheduling of ``cable_setpoints``: each setpoint in force at its stamp (ROS-free).

The physics runs ``stream_delay`` behind the clock (a jitter buffer: on a stiff cable 1 mm
of length error is ~25 N, i.e. 0.5 ms at 2 m/s, so a setpoint applied when it arrives
instead of at its stamp would turn transport and scheduling jitter into tension noise).
A setpoint stamped ahead of the physics waits in a queue; one later than the physics takes
effect on arrival (counted as late).  Towards the next queued setpoint the winch follows
the Hermite curve of the one in force and that one, so a hole in the stream up to
``stream_delay`` long (periods a late generator skipped) is bridged smoothly; with nothing
queued the physics waits ``wait_ns`` for the next setpoint, then goes on with the one in
force held and ramped by its rate for at most ``hold_ramp_ns``, after which its length is
frozen (a lost stream leaves the winches holding, not paying out cable for ever).
"""

import bisect
from typing import List, Optional, Tuple

from .drive import Drive
from .setpoints import Setpoint, ZERO3

Vec3 = Tuple[float, float, float]


class SetpointScheduler:
    """The setpoint in force and the queue of those stamped ahead of the physics."""

    def __init__(self, drive: Drive, delay_ns: int, wait_ns: int, hold_ramp_ns: int) -> None:
        """Start with the drive's rest in force (stamped at its origin) and nothing queued."""
        self.drive = drive
        self.delay_ns = delay_ns
        self.wait_ns = wait_ns
        self.hold_ramp_ns = hold_ramp_ns
        self.command: Setpoint = drive.rest
        self.pending: List[Setpoint] = []
        self.late = 0

    def schedule(self, setpoint: Setpoint) -> None:
        """Queue a setpoint for its stamp, or put it in force if that is past."""
        if setpoint.stamp_ns <= self.drive.sim_time_ns:
            self.late += 1
            self.command = setpoint  # late: in force now, ramped from its stamp
            return
        stamps = [p.stamp_ns for p in self.pending]
        index = bisect.bisect_left(stamps, setpoint.stamp_ns)
        if index < len(stamps) and stamps[index] == setpoint.stamp_ns:
            self.pending[index] = setpoint  # a newer version of the same setpoint
        else:
            self.pending.insert(index, setpoint)

    def advance(self, end_ns: int) -> None:
        """
        Step towards ``end_ns``, putting each queued setpoint in force at its stamp.

        The physics advances by whole intervals between setpoints, lagging ``end_ns`` by less
        than one, and within one only in a gap over ``wait_ns``; with nothing queued it waits
        that long for the next setpoint, then goes on with the held command (as towards a
        setpoint after an outage longer than ``stream_delay``).
        """
        drive = self.drive
        t_ns = drive.sim_time_ns
        while t_ns < end_ns:
            if self.pending and self.pending[0].stamp_ns <= t_ns:
                self.command = self.pending.pop(0)
            elif self.pending:
                upcoming = self.pending[0]
                if upcoming.stamp_ns > end_ns and end_ns - t_ns <= self.wait_ns:
                    break  # whole intervals, one physics call each, unless in a gap
                stop = min(end_ns, upcoming.stamp_ns)
                if upcoming.stamp_ns - self.command.stamp_ns <= max(self.delay_ns, self.wait_ns):
                    drive.step_between(self.command, upcoming, t_ns, stop)
                else:
                    self._step_held(t_ns, stop)
                t_ns = stop
            elif end_ns - t_ns > self.wait_ns:
                self._step_held(t_ns, end_ns)
                t_ns = end_ns
            else:
                break
        while self.pending and self.pending[0].stamp_ns <= t_ns:
            self.command = self.pending.pop(0)

    def _step_held(self, start_ns: int, end_ns: int) -> None:
        """Step with the setpoint in force held (ramped by its rate) from start to end."""
        rho, rate = self.command_at(start_ns)
        self.drive.step_held(rho, rate, self.command.tau, start_ns, end_ns)

    def command_at(self, at_ns: int) -> Tuple[Vec3, Vec3]:
        """
        Return the command at ``at_ns``: the setpoint in force ramped by its rate.

        The ramp runs from the setpoint's stamp for at most ``hold_ramp_ns``; after that
        the length is frozen.
        """
        cmd = self.command
        age = (at_ns - cmd.stamp_ns) * 1e-9
        limit = self.hold_ramp_ns * 1e-9
        rate = cmd.rate if age < limit else ZERO3
        age = min(max(age, -limit), limit)
        return tuple(r + v * age for r, v in zip(cmd.rho, cmd.rate)), rate

    def stale(self, setpoint: Setpoint) -> Optional[int]:
        """Return by how much (ns, >= 0) a setpoint is not newer than the one in force, or None."""
        behind = self.command.stamp_ns - setpoint.stamp_ns
        return behind if behind >= 0 else None
