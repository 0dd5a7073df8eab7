"""
The simulated cable drive: the physics at rest from its first moment, its time base, its steps.

``Drive`` owns the ``WinchSimulator`` and the simulated time on the stamp scale (integer
nanoseconds, ``origin_ns + elapsed_ns``), and advances the physics by one of three kinds
of command, whatever brings them (ROS-free):

* ``step_between``: from one setpoint to the next, the winch command on the cubic Hermite
  curve of both (lockstep, and the wall clock towards a queued setpoint);
* ``step_held``: a setpoint held and ramped by its rate (the wall clock with nothing queued);
* ``step_along``: whole control periods along a trajectory (``Follower.sample``), each one
  fed to ``step_hermite`` with the trajectory's length, rate and tension at both ends.  The
  physics' winch command is a cubic per period; the Hermite cubic through the quintic's
  values and rates at both ends misses the quintic by at most ``h**4 max|L''''| / 384``, a
  few picometres at 1 kHz on the lab ellipse, so nothing finer would change the physics.
  A period that ends after the trajectory in force (``covered_ns``) while the mass still
  moves faster than ``REST_SPEED`` is **starved** (counted in ``starved_periods``): the
  drive ran out of commands before the robot was at rest.  A follower of a stream whose
  every message ends at rest, and in time, has none.

The tracking reference is where the commanded lengths meet (trilateration below the anchor
plane), sampled at the start of each step.
"""

import math
import time
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from .commands import NS
from .follower import Sample
from .physics import CableParams, ServoParams, SlackEvent, WinchSimulator
from .setpoints import Setpoint, ZERO3
from ..core.dynamics import Trilaterator
from ..core.robot import Robot

Vec3 = Tuple[float, float, float]
# A slack event closes once the cable has been taut this long (the physics' default).
SLACK_DWELL_S = 2.0e-3
# A mass slower than this is at rest (for starved periods; the fault tests' rest criterion).
REST_SPEED = 1.0e-3  # m/s


class Drive:
    """A point mass on three elastic cables and winches, at rest at ``p0`` from origin_ns."""

    def __init__(self, robot: Robot, cable: CableParams, servo: ServoParams, period_ns: int,
                 substeps: int, integrator: str, p0: Sequence[float], origin_ns: int) -> None:
        """Build the physics at rest at p0; ValueError if p0 cannot be held at rest."""
        args = (robot.anchors, robot.mass, robot.gravity, cable, servo)
        period = period_ns / NS
        probe = WinchSimulator(*args, slack_dwell=SLACK_DWELL_S, integrator=integrator)
        probe.reset_at_rest(np.asarray(p0, dtype=float))  # ValueError outside the workspace
        # The physics' automatic step is the integrator's stability bound (>= 10 a period): a
        # larger `substeps` may refine it, never coarsen it.
        self.substep = min(period / substeps, probe.substep_for(period))
        self.sim = WinchSimulator(*args, substep=self.substep, slack_dwell=SLACK_DWELL_S,
                                  integrator=integrator)
        tau = self.sim.reset_at_rest(np.asarray(p0, dtype=float))
        self.start_position = np.asarray(p0, dtype=float)
        rho = tuple(np.linalg.norm(robot.anchors - self.start_position, axis=1).tolist())
        self.rest = Setpoint(origin_ns, rho, ZERO3, tuple(tau.tolist()))
        self.period_ns = period_ns
        self.origin_ns, self.elapsed_ns = origin_ns, 0
        self.physics_seconds = 0.0  # wall time spent inside the physics
        self.started_wall = self.last_step_wall = time.monotonic()
        self.on_slack: Callable[[List[SlackEvent]], None] = lambda events: None
        # The reference is where the commanded lengths meet: no reference topic to match.
        self.reference = Trilaterator(robot.anchors, robot.gravity_vector)
        self._along: Optional[Tuple[int, Sample]] = None  # the last period end sampled
        self.starved_periods = 0
        self.max_lag_ns = 0  # the largest lag of the physics behind the clock (follow)

    @property
    def sim_time_ns(self) -> int:
        """Return the simulated time on the stamp scale (ns)."""
        # Integer nanoseconds summed step by step: the physics' float time, rounded, could
        # fall 1 ns short of a stamp after hours and put the next interval before its start.
        return self.origin_ns + self.elapsed_ns

    def rebase(self, stamp_ns: int) -> None:
        """Put the simulated time at ``stamp_ns`` without simulating (lockstep's first stamp)."""
        self.origin_ns = stamp_ns - self.elapsed_ns
        self._along = None

    def skip(self, span_ns: int) -> None:
        """Move the stamp scale by ``span_ns`` that are not simulated (a suspended process)."""
        self.origin_ns += span_ns
        self._along = None

    def step_between(self, start: Setpoint, end: Setpoint, from_ns: Optional[int] = None,
                     to_ns: Optional[int] = None) -> None:
        """Step along the Hermite curve from setpoint ``start`` to ``end`` (or part of it)."""
        began = time.monotonic()
        length_ns = end.stamp_ns - start.stamp_ns
        span = None
        if from_ns is not None:
            span = ((from_ns - start.stamp_ns) * 1e-9, (to_ns - start.stamp_ns) * 1e-9)
        self.sim.step_hermite(length_ns * 1e-9, start[1:], end[1:],
                              self.reference(*start.rho), span)
        self.elapsed_ns += length_ns if span is None else to_ns - from_ns
        self._account(began)

    def step_held(self, rho: Vec3, rate: Vec3, tau: Vec3, start_ns: int, end_ns: int) -> None:
        """Step from start_ns to end_ns with the command (rho, rate, tau) held from start_ns."""
        began = time.monotonic()
        self.sim.step((end_ns - start_ns) * 1e-9, rho, rate, tau, self.reference(*rho))
        self.elapsed_ns += end_ns - start_ns
        self._account(began)

    def step_along(self, sample: Callable[[int], Sample], end_ns: int, max_periods: int,
                   covered_ns: Optional[int] = None) -> int:
        """
        Step whole control periods along ``sample(t_ns)`` while they end by ``end_ns``.

        At most ``max_periods`` (the executor stays responsive after a stall); return how
        many.  The sample at a period's end is kept for the next period's start: a new
        trajectory never changes the past, only what lies at or after the present.
        ``covered_ns``: the end of the trajectory behind ``sample``; a period past it while
        the mass moves is counted in ``starved_periods``.
        """
        period_ns, period = self.period_ns, self.period_ns * 1e-9
        step, steps = self.sim.step_hermite, 0
        began = time.monotonic()
        t_ns = self.sim_time_ns
        while steps < max_periods and t_ns + period_ns <= end_ns:
            along = self._along
            a = along[1] if along is not None and along[0] == t_ns else sample(t_ns)
            b = sample(t_ns + period_ns)
            if covered_ns is not None and t_ns + period_ns > covered_ns and self._moving():
                self.starved_periods += 1
            step(period, (a.rho, a.rate, a.tau), (b.rho, b.rate, b.tau), self.reference(*a.rho))
            t_ns += period_ns
            self.elapsed_ns += period_ns
            self._along = (t_ns, b)
            steps += 1
            if self.sim.slack_changed:
                self._account(began)
                began = time.monotonic()
        if steps:
            self._account(began)
        return steps

    def follow(self, follower, now_ns: int, max_periods: int, max_lag_ns: int
               ) -> Tuple[int, int]:
        """
        Advance along the follower's trajectory in force towards ``now_ns``.

        At most ``max_periods`` whole periods are stepped a call, so a physics behind the
        clock (a suspended or starved process) catches up along the trajectory over several
        calls, however far behind: the trajectory says where the robot goes at every time.
        Only a span over which the trajectory in force is at rest (from the physics' time on)
        and that lags more than ``max_lag_ns`` (a clock jump, a long suspension) is skipped,
        not simulated, to one period behind now: nothing moves there, so that is exact.
        Skipping a moving span froze the robot mid-motion while the winches went on from a
        point that far along the path: every cable went slack (a 1.6 s stall of the
        simulator in the faults bench). Return (periods stepped, ns skipped).
        """
        lag = now_ns - self.sim_time_ns
        self.max_lag_ns = max(self.max_lag_ns, lag)
        skipped = 0
        if lag > max_lag_ns and not follower.moving(self.sim_time_ns):
            skipped = lag - self.period_ns
            self.skip(skipped)
        steps = self.step_along(follower.sample, now_ns, max_periods, follower.end_ns)
        return steps, skipped

    def _moving(self) -> bool:
        """Return whether the mass moves faster than REST_SPEED."""
        return float(np.linalg.norm(self.sim.velocity)) > REST_SPEED

    def _account(self, start: float) -> None:
        """Count the physics time since ``start``; hand on slack events that changed."""
        self.last_step_wall = time.monotonic()
        self.physics_seconds += self.last_step_wall - start
        if self.sim.slack_changed:
            self.on_slack(self.sim.take_slack_changes())

    def measured(self) -> Tuple[List[float], List[float], List[float]]:
        """Return position, velocity and tensions as plain floats."""
        return self.sim.measured()

    def position_error(self, p: Sequence[float], rho_ref: Vec3) -> float:
        """Return |p - p_ref| [m], p_ref where ``rho_ref`` meet (nan if they do not)."""
        p_ref = self.reference(*rho_ref)
        return math.nan if p_ref is None else math.dist(p, p_ref)
