"""
Does the drive follow what the generator sent? Judged from its joint_states (ROS-free).

The generator's own lapse rule (stream.py) catches a generator that stalled: its clock
says it sent nothing for longer than the horizon. A generator that kept running while its
messages stopped arriving (a cut link, a drive that refuses them: a clock off by more than
its tolerance, a jump) cannot tell from its clock. The drive went on along the last
trajectory it accepted, to the end of its stop tail, and rests there; when the generator's
trajectories come again they do not continue what the drive does, and the drive refuses
them. The joint_states the drive publishes tell the generator: each says where the robot
was (its cable lengths) at the time it is stamped, and the generator compares that with
its plan at that time (``FollowWatch.observe``):

* within ``OFF_PLAN`` of the plan: the drive follows the plan.
* off it in ``MISSES`` consecutive measurements over at least ``MISS_SPAN``: the drive
  follows something else. Whatever a drive follows was sent: the generator keeps each
  distinct stop tail it sent (``sent``; one record per tail: successive trajectories of a
  hold share one until the hold reaches its next stop phase) and looks for the one on
  which every such measurement lies (within ``MATCH``): first the tails that had come to
  rest by then (the robot rests where that tail ends; of several, which end at the same
  point and so have the same future, one at rest by now, and of those the last sent before
  the last measurement on the plan), then those still running, newest first. Found: the
  generator adopts that tail as its plan, as after its own stall, so its next trajectory
  continues what the drive does and is accepted (``Found``). Not found:
  state ``off plan`` (reported; the drive's own diagnostics say what it follows instead);
  searched again every ``SEARCH_INTERVAL``.
* no new measurement for ``SILENT`` (the horizon): state ``silent``. If the drive gets
  nothing either it is on its stop tail now; nothing changes until joint_states come
  again and show where it is.

Adopting a tail sent, rather than the measured point, keeps the generator's plan exactly
on the drive's: the drive holds the tail's last point, and a measured point (off by the
cables' stretch or the sensor) would make the next trajectory a jump the drive refuses.

Tolerances: ``OFF_PLAN`` 3 cm is 30 times the tracking error a drive that follows is held
to (1 mm), above the worst seen on the per-period setpoint path of a loaded machine (9 mm),
and a stop tail is that far off the plan about 0.4 s after its stop began (lab ellipse);
``MATCH`` 1 cm: a robot on a tail sent is that close to it however it got there. A robot
within 1 cm of a tail and 3 cm off the plan is on that tail, not lagging the plan.
"""

from dataclasses import dataclass
import math
from typing import List, NamedTuple, Optional, Tuple

import numpy as np

from .core.plan import Plan
from .generator import Tail

OFF_PLAN = 0.03        # m: a measurement this far off the plan is a miss
MATCH = 0.01           # m: a measurement this close to a sent tail lies on it
MISSES = 3             # consecutive misses before the drive is judged not to follow
MISS_SPAN = 0.05       # s: ... spanning at least this long (one glitch is no verdict)
SILENT = 0.5           # s: no new measurement for this long: silent (the horizon)
STALLED = 0.2          # s: a call this long after the previous one: the generator stalled
SEARCH_INTERVAL = 0.5  # s: while off every tail, how often to search again
KEEP = 10.0            # s: older records at rest are merged per rest point
PRUNE_AT = 256         # records: when to merge the old ones

WAITING = 'waiting'
FOLLOWING = 'following'
SILENT_STATE = 'silent'
OFF_PLAN_STATE = 'off plan'


class Measurement(NamedTuple):
    """One joint_states message on the plan's timeline."""

    t: float            # plan time it was measured at (its stamp) [s]
    rho: np.ndarray     # cable lengths in anchor order, shape (3,) [m]
    arrived: float      # plan time it was first seen [s]


@dataclass
class SentTail:
    """One distinct stop tail sent: the path the drive follows if nothing newer arrives."""

    tail: Tail
    first_built: float  # plan time the first trajectory carrying it was built [s]
    last_built: float   # ... the last one [s]
    horizon_end: float  # the first one's horizon end: the robot could enter the tail then
    rest_at: float      # the robot is at rest from then on [s]
    rest_rho: np.ndarray  # cable lengths there [m]
    key: tuple


class Found(NamedTuple):
    """The tail the drive is on, as its joint_states show."""

    sent: SentTail
    off_plan: float     # m: how far the newest measurement was off the plan
    at: float           # plan time of the first measurement off the plan [s]
    at_rest: bool       # the robot rested at the tail's end
    matches: int        # records that agree with the measurements (same future if > 1)


class FollowWatch:
    """Judges from joint_states whether the drive follows the plan, and finds what it does."""

    def __init__(self) -> None:
        """Start with nothing sent and nothing measured."""
        self.records: List[SentTail] = []
        self.state = WAITING
        self.detail = 'no joint_states received yet'
        self._misses: List[Tuple[Measurement, float]] = []
        self._last_t: Optional[float] = None
        self._last_call: Optional[float] = None
        self._next_search = -math.inf
        self._on_plan_at = -math.inf  # stamp of the last measurement on the plan

    def sent(self, tail: Tail, built_at: float, horizon_end: float) -> None:
        """Record the tail of a trajectory that went out."""
        rest_at = tail.plan.end_time
        key = (tail.moving, tail.stop_at, rest_at)
        if self.records and self.records[-1].key == key:
            self.records[-1].last_built = built_at
            return
        rest_rho = tail.plan.sample(np.array([rest_at])).rho[0]
        self.records.append(SentTail(tail, built_at, built_at, horizon_end, rest_at, rest_rho,
                                     key))
        if len(self.records) > PRUNE_AT:
            self._prune(built_at)

    def observe(self, plan: Plan, measured: Optional[Measurement],
                now: float) -> Optional[Found]:
        """Take the newest measurement at plan time now; return the tail to adopt, if any."""
        stalled = self._last_call is not None and now - self._last_call > STALLED
        self._last_call = now
        if measured is None:
            return None
        if measured.t == self._last_t:
            silent = now - measured.arrived
            # After a stall of the generator itself, the measurements queued meanwhile have
            # not been read yet: no verdict on silence at the first look.
            if silent > SILENT and not stalled:
                self._set(SILENT_STATE, f'no joint_states for {silent:.1f} s (the last stamped '
                          f't = {measured.t:.3f} s): if the drive gets nothing either, it '
                          'stops on the last stop tail it got')
            return None
        self._last_t = measured.t
        off = float(np.max(np.abs(plan.sample(np.array([measured.t])).rho[0] - measured.rho)))
        if off <= OFF_PLAN:
            self._on_plan_at = measured.t
            self._misses.clear()
            self._set(FOLLOWING, 'joint_states follow the plan')
            return None
        self._misses = (self._misses + [(measured, off)])[-MISSES:]
        if len(self._misses) < MISSES or now < self._next_search or \
                self._misses[-1][0].t - self._misses[0][0].t < MISS_SPAN:
            return None
        found = self._search(now)
        if found is not None:
            self._misses.clear()
            self._set(FOLLOWING, 'joint_states follow the plan (a sent stop tail, adopted)')
            return found
        self._next_search = now + SEARCH_INTERVAL
        self._set(OFF_PLAN_STATE, f'the robot is {off:.3g} m off the plan at t = '
                  f'{measured.t:.3f} s and on no stop tail sent: the drive follows something '
                  'else (see its diagnostics)')
        return None

    def _search(self, now: float) -> Optional[Found]:
        """Return the sent tail every miss lies on (resting ones first), or None."""
        times = np.array([m.t for m, _ in self._misses])
        rho = np.array([m.rho for m, _ in self._misses])
        off = self._misses[-1][1]
        resting = [r for r in self.records if r.rest_at <= times[0]]
        if resting:
            ends = np.array([r.rest_rho for r in resting])
            err = np.max(np.abs(rho[None, :, :] - ends[:, None, :]), axis=(1, 2))
            hits = np.flatnonzero(err <= MATCH)
            if hits.size:
                # They all rest there: the same future. One at rest by now, if any (stamps
                # ahead of now mean the drive's clock is ahead: it did not move meanwhile);
                # of those, most likely the last sent before the last measurement on the
                # plan (a link cut both ways).
                hits = [k for k in hits if resting[k].rest_at <= now] or list(hits)
                before = [k for k in hits if resting[k].first_built <= self._on_plan_at]
                pick = before[-1] if before else hits[-1]
                return Found(resting[pick], off, times[0], True, len(hits))
        for record in reversed(self.records):
            if record.rest_at <= times[0] or record.first_built > times[0]:
                continue
            err = np.max(np.abs(record.tail.plan.sample(times).rho - rho))
            if err <= MATCH:
                return Found(record, off, times[0], False, 1)
        return None

    def _prune(self, now: float) -> None:
        """Keep, of the old records at rest, only the newest per rest point."""
        old = [r for r in self.records if r.last_built < now - KEEP and r.rest_at < now]
        newest = {}
        for record in old:
            newest[tuple(np.round(record.rest_rho, 9))] = record
        drop = {id(r) for r in old} - {id(r) for r in newest.values()}
        self.records = [r for r in self.records if id(r) not in drop]

    def _set(self, state: str, detail: str) -> None:
        self.state, self.detail = state, detail
