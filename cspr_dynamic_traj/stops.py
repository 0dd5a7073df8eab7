"""
Verified stops: the stops a motion may take, planned and checked before it is accepted.

For each transition that ends moving, the stop from its end; for each periodic hold, the
stops from ``STOP_PHASES`` evenly spaced phases of its first revolution. A stop, requested
or the stream's stop tail, leaves a hold only at one of those phases and a transition only
at its end (``generator.Generator.stop_tail``), so every stop that can ever start was
planned by ``core.transitions.stop_segments`` and verified before the motion was accepted.
"""

import dataclasses
import math
from typing import List, Optional

from .core import transitions as tr
from .core.durations import Options
from .core.errors import Infeasible
from .core.plan import Plan
from .core.robot import Robot
from .core.segments import Segment
from .core.transitions import end_state

# Stop phases per revolution of a periodic hold: a stop waits at most a period / 36 (10 deg;
# 87 ms at 2 rad/s) for the next one, and accepting a motion plans 36 stops (0.1-0.3 s).
STOP_PHASES = 36


class StopBook:
    """
    The stops verified when a motion was accepted, by the segment they leave from.

    For each transition that ends moving: the stop from its end. For each periodic hold: the
    stops from ``STOP_PHASES`` evenly spaced phases, planned over its first revolution (a
    later revolution passes through the same states, so its stops are the same segments
    shifted by whole periods). A stop, requested or a stream tail, leaves a hold only at one
    of these phases, so every stop that can ever start was planned and verified by
    ``core.transitions.stop_segments`` before the motion was accepted: no instant of the
    motion relies on a stop between checked states.
    """

    def __init__(self, entries: Optional[dict] = None) -> None:
        self._entries = dict(entries or {})

    def kept_for(self, plan: Plan) -> 'StopBook':
        """Return a book with the entries of the plan's segments only."""
        keys = {_key(s) for s in plan.segments}
        return StopBook({k: v for k, v in self._entries.items() if k in keys})

    def union(self, other: 'StopBook') -> 'StopBook':
        """Return a book with the entries of both (other's where both have one)."""
        return StopBook({**self._entries, **other._entries})

    def verify(self, robot: Robot, segments: List[Segment], options: Options) -> None:
        """Plan and verify the stops of new segments; Infeasible names the first missing."""
        for segment in segments:
            if segment.kind == 'hold':
                self._entries[_key(segment)] = _hold_stops(robot, segment, options)
            elif segment.scale1 != 0.0 and math.isfinite(segment.duration):
                self._entries[_key(segment)] = _stop_after(robot, segment, options)

    @staticmethod
    def ends_in(segments: List[Segment]) -> int:
        """Return how many of the segments are transitions that end moving."""
        return sum(1 for s in segments
                   if s.kind != 'hold' and s.scale1 != 0.0 and math.isfinite(s.duration))

    def from_end(self, robot: Robot, segment: Segment, options: Options) -> List[Segment]:
        """Return the verified stop from the end of a transition (planned now if missing)."""
        key = _key(segment)
        if key not in self._entries:
            self._entries[key] = _stop_after(robot, segment, options)
        return list(self._entries[key])

    @staticmethod
    def next_phase(hold: Segment, t: float) -> float:
        """Return the first stop phase time of a periodic hold at or after t [s]."""
        step = 2.0 * math.pi / hold.omega0 / STOP_PHASES
        return hold.t_start + max(0, math.ceil((t - hold.t_start) / step)) * step

    def from_hold(self, robot: Robot, hold: Segment, t_stop: float,
                  options: Options) -> List[Segment]:
        """Return the verified stop of a hold from its stop phase at t_stop (a next_phase)."""
        key = _key(hold)
        if key not in self._entries:
            self._entries[key] = _hold_stops(robot, hold, options)
        step = 2.0 * math.pi / hold.omega0 / STOP_PHASES
        turns, phase = divmod(int(round((t_stop - hold.t_start) / step)), STOP_PHASES)
        stop = self._entries[key][phase]
        dt = t_stop - stop[0].t_start
        return [shifted(s, dt, 2.0 * math.pi * turns, t_stop if i == 0 else None)
                for i, s in enumerate(stop)]

    def moved(self, segments: List[Segment], dt: float, dpsi: float) -> 'StopBook':
        """Return a book with these segments' entries also under the segments moved by dt."""
        out = StopBook(self._entries)
        for segment in segments:
            entry = self._entries.get(_key(segment))
            if entry is None:
                continue
            if segment.kind == 'hold':
                value = tuple(tuple(shifted(s, dt, dpsi) for s in stop) for stop in entry)
            else:
                value = tuple(shifted(s, dt, dpsi) for s in entry)
            out._entries[(segment.kind, segment.t_start + dt)] = value
        return out


def _key(segment: Segment) -> tuple:
    """Identify a segment across copies of a plan (closing a hold keeps its start)."""
    return segment.kind, segment.t_start


def _stop_after(robot: Robot, segment: Segment, options: Options) -> tuple:
    """Return the stop from the end of a transition; Infeasible says where it fails."""
    try:
        return tuple(tr.stop_segments(robot, end_state(segment), options))
    except Infeasible as err:
        raise Infeasible(f'no feasible stop from the end of the {segment.kind} at t = '
                         f'{segment.t_end:.3f} s ({err}): a motion that could not be stopped '
                         'there is refused', err.report) from None


def _hold_stops(robot: Robot, hold: Segment, options: Options) -> tuple:
    """Return the stops from each stop phase of a hold's first revolution."""
    step = 2.0 * math.pi / hold.omega0 / STOP_PHASES
    out = []
    for j in range(STOP_PHASES):
        state = end_state(hold.with_duration(j * step))
        try:
            out.append(tuple(tr.stop_segments(robot, state, options)))
        except Infeasible as err:
            raise Infeasible(f'no feasible stop from phase {360.0 * j / STOP_PHASES:.0f} deg '
                             f'of the periodic hold at omega {hold.omega0:.4g} rad/s ({err}): '
                             'a motion that could not be stopped there is refused',
                             err.report) from None
    return tuple(out)


def shifted(segment: Segment, dt: float, dpsi: float,
            t_start: Optional[float] = None) -> Segment:
    """
    Return a segment moved by dt [s] and whole turns dpsi [rad] of its phase.

    The motion is the same, later: kinematics depend on the time since the segment's start
    and on its phase only through sin and cos. ``t_start`` overrides the moved start (to
    land exactly on a time computed elsewhere).
    """
    report = dict(segment.report)
    if isinstance(report.get('min_tension_time'), float):
        report['min_tension_time'] += dt
    start = segment.t_start + dt if t_start is None else t_start
    return dataclasses.replace(segment, t_start=start, psi0=segment.psi0 + dpsi, report=report)
