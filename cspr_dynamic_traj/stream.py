"""
What the generator sends when: the setpoint grid, look-ahead trajectories and the lapse rule.

ROS-free (the node, ``ros/trajectory_generator.py``, only publishes what this decides), on
any clock that gives plan time in seconds, so the tests drive it with a fake one.

Two outputs, from one plan:

* **setpoints** (``cable_setpoints``): one per point of an absolute grid of the control
  rate, at its time. A stream late by up to ``catch_up`` periods sends the missed points at
  once; later ones are skipped as stale. It never drifts. A consumer that holds the last
  setpoint when the stream stops is not safe outside the static workspace.
* **trajectories** (``cable_trajectory``), at the trajectory rate: the control grid from now
  to now + horizon, then the **stop tail**: the path to rest that a ``stop`` requested at the
  end of the horizon would give (``Generator.stop_tail``, the code path of a stop request).
  A follower that gets nothing more runs to the end of the tail and rests, taut.

The generator's state follows what it sent: a request starts no earlier than the end of the
horizon already sent (``committed``), and when the stream runs again after a stall longer
than the horizon of its last trajectory, the robot is on that trajectory's tail, so the
generator adopts exactly that tail as its plan (``check_lapse``), before anything else is
sent or planned. A stall shorter than the horizon changes nothing the robot follows: the
next trajectory agrees with the last one up to its horizon. A generator that ran on while
its messages did not reach the drive learns it from the drive's joint_states
(``check_drive``, ``follow_watch.py``) and adopts the tail the robot is on in the same way.
"""

import math
from typing import Callable, List, NamedTuple, Optional, Protocol, Tuple

import numpy as np

from .core.errors import Infeasible
from .core.plan import Plan
from .follow_watch import FollowWatch, Found, Measurement
from .generator import Generator, Tail
from .interpolation import between

# Tail point spacings tried, coarsest first [s]; rounded to whole control periods.
TAIL_SPACINGS = (0.2, 0.1, 0.05, 0.04, 0.03, 0.025, 0.02, 0.01, 0.005, 0.002)
# Where between two tail points the interpolation is compared with the plan (fractions of
# the interval): both errors are smooth and vanish at the points, largest near the middle;
# CHECK_MARGIN of the tolerance covers a peak that falls between the checked fractions.
CHECK_FRACTIONS = np.array([0.25, 0.5, 0.75])
CHECK_MARGIN = 0.9
# One trajectory in PROBE_EVERY also tries a coarser tail spacing than the last one's.
PROBE_EVERY = 10


class Tolerance(NamedTuple):
    """How far a follower's interpolation of the tail may be from the plan."""

    length: float = 5e-5   # m
    tension: float = 0.01  # fraction of the plan's tension


class Trajectory(NamedTuple):
    """
    One look-ahead trajectory in plan time: the horizon on the control grid, then the tail.

    ``t`` has shape (n,), the points' plan times [s] (``t[0]`` is the first point, on the
    control grid at or before the time it was built); ``rho`` [m], ``rho_dot`` [m/s],
    ``rho_ddot`` [m/s^2] and ``tau`` [N] have shape (n, 3). ``horizon_end`` is the last
    horizon point's time, where the tail starts (points from ``tail_from`` on);
    ``tail`` is what the robot does after it when nothing else comes; ``spacing`` [s] is the
    tail's point spacing (0 without a tail: the robot rests).
    """

    t: np.ndarray
    rho: np.ndarray
    rho_dot: np.ndarray
    rho_ddot: np.ndarray
    tau: np.ndarray
    horizon_end: float
    tail_from: int
    tail: Tail
    spacing: float
    built_at: float


class Lapse(NamedTuple):
    """A lapse of the stream: the robot went onto a sent trajectory's tail (plan times)."""

    sent_at: float      # the trajectory whose tail the robot is on was built then [s]
    horizon_end: float  # the robot entered its tail then [s]
    detected_at: float  # the generator ran again (or its joint_states showed it) then [s]
    stop_at: float      # the tail's stop starts then [s] (inf: the plan was stopping anyway)
    rest_at: float      # the robot is at rest from then on [s]
    # 'clock': the generator stalled (its own clock); 'joint_states': its messages did not
    # reach the drive, whose joint_states show the robot on that tail (follow_watch.py)
    detected_by: str = 'clock'
    found: Optional[Found] = None


class Outbox(Protocol):
    """Where Stream.step sends things (the node's publishers; a recorder in the tests)."""

    def allowed(self) -> bool:
        """Return whether anything may be sent (the robot's state is known)."""

    def setpoint(self, index: int, row: Optional[tuple]) -> None:
        """Send grid point index (row: p, v, a, rho, rho_dot, tau; None if non-finite)."""

    def trajectory(self, trajectory: Trajectory) -> bool:
        """Send a trajectory; return False if it could not go out (then it is not sent)."""

    def lapsed(self, lapse: Lapse) -> None:
        """Report a lapse (the plan now is the adopted tail)."""

    def trajectory_failed(self, reason: str) -> None:
        """Report that no trajectory could be built (nothing went out)."""

    def measurement(self) -> Optional[Measurement]:
        """Return the drive's newest joint state (asked only when a FollowWatch is set)."""

    def follow_changed(self) -> None:
        """Report that the FollowWatch's state changed (asked only when one is set)."""


class ControlGrid:
    """The absolute grid of the control rate: point k is for plan time k / rate."""

    def __init__(self, rate: float, catch_up_periods: int) -> None:
        self.rate = rate
        self.catch_up = catch_up_periods

    def time(self, index: int) -> float:
        """Return the plan time of grid point index [s]."""
        return index / self.rate

    def due(self, last: int, now: float) -> Tuple[int, bool]:
        """
        Return the point to send after ``last`` at plan time ``now``, and if it skipped.

        Behind by more than ``catch_up`` periods, the missed points are stale: the stream
        jumps to the latest due point instead of sending them all.
        """
        index = last + 1
        if now * self.rate > index + self.catch_up:
            return int(now * self.rate), True
        return index, False


class LatenessStats:
    """Publish lateness against the grid time [ns]: counts within 0.5 ms, worst case."""

    def __init__(self) -> None:
        self.count = 0
        self.on_time = 0
        self.worst = 0

    def add(self, late_ns: float) -> None:
        """Record one publish."""
        self.count += 1
        self.on_time += late_ns <= 500_000
        self.worst = max(self.worst, late_ns)

    def to_dict(self) -> dict:
        """Plain numbers for diagnostics."""
        fraction = self.on_time / self.count if self.count else 1.0
        return {'published': self.count, 'on_time_fraction': fraction,
                'worst_lateness_ms': self.worst * 1e-6}


class SetpointBuffer:
    """
    Setpoints of the control grid evaluated a block at a time (numpy pays per call).

    Each block becomes plain Python lists once, and its finiteness is checked once: get()
    then costs a list index per period. A row with a non-finite number is None.
    """

    BLOCK = 50

    def __init__(self, sample: Callable, rate: float) -> None:
        self._sample = sample
        self._rate = rate
        self._start = 0
        self._rows = None

    def invalidate(self) -> None:
        """Forget the block: the plan changed."""
        self._rows = None

    def prefetch(self, index: int) -> None:
        """Evaluate the block that starts at grid index now if get(index) would."""
        if self._rows is None or not 0 <= index - self._start < self.BLOCK:
            self._fill(index)

    def get(self, index: int) -> Optional[tuple]:
        """Return p, v, a, rho, rho_dot, tau (lists) at grid index, or None if non-finite."""
        k = index - self._start
        if self._rows is None or not 0 <= k < self.BLOCK:
            self._fill(index)
            k = 0
        return self._rows[k]

    def _fill(self, index: int) -> None:
        t = (index + np.arange(self.BLOCK)) / self._rate
        s = self._sample(t)
        arrays = (s.p, s.v, s.a, s.rho, s.rho_dot, s.tau)
        rows = list(zip(*(x.tolist() for x in arrays)))
        if not all(np.isfinite(x).all() for x in arrays):
            finite = np.logical_and.reduce([np.isfinite(x).all(axis=1) for x in arrays])
            rows = [row if ok else None for row, ok in zip(rows, finite.tolist())]
        self._rows = rows
        self._start = index


class TrajectoryStream:
    """Builds look-ahead trajectories with their stop tails and keeps the last one sent."""

    def __init__(self, generator: Generator, rate: float, horizon: float,
                 tolerance: Tolerance = Tolerance()) -> None:
        self.generator = generator
        self.rate = rate
        self.horizon = horizon
        self.tolerance = tolerance
        self.last: Optional[Trajectory] = None
        self._spacing: Optional[float] = None
        self._built = 0
        self._cache: Optional[tuple] = None

    @property
    def committed(self) -> float:
        """Return the end of the horizon sent (-inf before any): no plan changes before it."""
        return -math.inf if self.last is None else self.last.horizon_end

    def build(self, now: float, barrier: float = math.inf) -> Optional[Trajectory]:
        """
        Return the trajectory to send at plan time now (None if barrier < the first point).

        ``barrier`` (a request being planned starts there) clips the horizon: nothing sent
        may commit the plan beyond it. Raises Infeasible if no stop tail can be made (the
        plan holds a state without a verified stop; accepted motions never do).
        """
        first = math.floor(now * self.rate + 1e-9)
        last = math.floor(min(now + self.horizon, barrier) * self.rate + 1e-9)
        if last < first:
            return None
        horizon = np.arange(first, last + 1) / self.rate
        t_h = float(horizon[-1])
        tail = self.generator.stop_tail(t_h)
        # The tail's plan is the generator's up to t_h: the horizon is the generator's plan.
        arrays = self._horizon(first, last)
        spacing = 0.0
        if tail.moving:
            self._built += 1
            points = tail_points(tail.plan, t_h, tail.plan.end_time, self.rate, self.tolerance,
                                 self._spacing, probe=self._built % PROBE_EVERY == 1)
            arrays = [np.concatenate((a, b)) for a, b in zip(arrays, points[1:5])]
            spacing = self._spacing = points.spacing
            horizon = np.concatenate((horizon, points.t))
        return Trajectory(horizon, *arrays, t_h, last - first + 1, tail, spacing, now)

    def _horizon(self, first: int, last: int) -> List[np.ndarray]:
        """
        Return rho, rho_dot, rho_ddot, tau of the plan at grid points first..last.

        Successive trajectories share most of their horizon: the rows of the last one are
        kept while the plan is the same object, and only the new grid points are sampled.
        """
        plan = self.generator.plan
        cached = self._cache
        if cached is not None and cached[0] is plan and cached[1] <= first <= cached[2] + 1:
            kept = [a[first - cached[1]:last - cached[1] + 1] for a in cached[3]]
            start = cached[2] + 1
        else:
            kept, start = None, first
        if start <= last:
            s = plan.sample(np.arange(start, last + 1) / self.rate)
            new = [s.rho, s.rho_dot, s.rho_ddot, s.tau]
            arrays = new if kept is None else [np.concatenate(x) for x in zip(kept, new)]
        else:
            arrays = kept
        self._cache = (plan, first, last, arrays)
        return arrays

    def sent(self, trajectory: Trajectory) -> None:
        """Record a trajectory as sent: the robot follows it from now on."""
        self.last = trajectory

    def check_lapse(self, now: float) -> Optional[Lapse]:
        """
        Adopt the last trajectory's tail if the stream lapsed at plan time now.

        Lapsed: now is past the end of the last horizon sent, so a follower is on its tail.
        Returns the lapse when the plan moved after that horizon (the robot's motion
        changed), None otherwise: a plan at rest from there on is its own tail, and stays
        (a request being planned meanwhile may still be committed).
        """
        last = self.last
        if last is None or now <= last.horizon_end:
            return None
        self.last = None
        if not _moves_after(self.generator.plan, last.horizon_end):
            return None
        self.generator.adopt(last.tail)
        return Lapse(last.built_at, last.horizon_end, now, last.tail.stop_at,
                     last.tail.plan.end_time)


class Stream:
    """
    Everything the generator sends, on one clock: ``step(now, out)`` sends what is due.

    Setpoints go out on the control grid, trajectories every trajectory period (on their
    own absolute grid: after a stall, one goes out at once, then the grid resumes). Before
    anything goes out the lapse rule is applied. ``barrier`` is the start of a request being
    planned: setpoints wait before it, and trajectories commit nothing beyond it; where the
    request's start state lasts (``barrier_step``) the barrier moves on instead, and the
    request is started that much later when it is committed (``Generator.delayed``).
    """

    def __init__(self, generator: Generator, rate: float, catch_up_periods: int,
                 horizon: float, trajectory_rate: float,
                 tolerance: Tolerance = Tolerance()) -> None:
        self.generator = generator
        self.grid = ControlGrid(rate, catch_up_periods)
        self.buffer = SetpointBuffer(generator.sample, rate)
        self.trajectories = TrajectoryStream(generator, rate, horizon, tolerance)
        self.trajectory_period = 1.0 / trajectory_rate
        self.last_index = -1
        self.next_trajectory = -math.inf
        self.barrier = math.inf
        # While a request is planned: how its start may move (generator.waiting), so that
        # slow planning does not clip the horizon: a hold's period, 0.0 at rest, None fixed.
        self.barrier_step: Optional[float] = None
        self.skipped = 0
        self.lateness = LatenessStats()
        # Set by a node whose drive publishes joint_states: see check_drive.
        self.follow: Optional[FollowWatch] = None

    def check_lapse(self, now: float, out: Outbox) -> Optional[Lapse]:
        """Apply the lapse rule at plan time now; report a lapse that changed the motion."""
        last = self.trajectories.last
        if last is None or now <= last.horizon_end:  # every period: the common case first
            return None
        before = self.generator.plan
        lapse = self.trajectories.check_lapse(now)
        if self.generator.plan is not before:
            self.buffer.invalidate()
        if lapse is not None:
            out.lapsed(lapse)
        return lapse

    def check_drive(self, now: float, out: Outbox) -> Optional[Lapse]:
        """
        Adopt the sent tail the drive's joint_states show the robot on (follow_watch.py).

        The generator ran on, but its messages stopped reaching the drive, which went on
        along the last one it accepted: that tail is the plan now, as after a lapse of the
        generator's own, and the next trajectory continues it.
        """
        follow = self.follow
        if follow is None:
            return None
        before = follow.state
        found = follow.observe(self.generator.plan, out.measurement(), now)
        if found is None:
            if follow.state != before:
                out.follow_changed()
            return None
        sent = found.sent
        self.generator.adopt(sent.tail)
        self.trajectories.last = None  # its tail is not the one the robot is on
        self.buffer.invalidate()
        lapse = Lapse(sent.first_built, sent.horizon_end, now, sent.tail.stop_at, sent.rest_at,
                      'joint_states', found)
        out.lapsed(lapse)
        return lapse

    def send_setpoint(self, index: int, now: float, out: Outbox) -> None:
        """Send grid point index at plan time now (the lapse rule first)."""
        self.check_lapse(now, out)
        self.last_index = index
        out.setpoint(index, self.buffer.get(index))
        # The next block is evaluated now, in this period's slack, not at the next grid
        # time: evaluating 50 points takes 0.2-1 ms on a loaded machine.
        self.buffer.prefetch(index + 1)

    def advance_barrier(self, now: float) -> None:
        """Keep a movable barrier a horizon and a trajectory period ahead of now."""
        step = self.barrier_step
        need = now + self.trajectories.horizon + self.trajectory_period - self.barrier
        if step is None or need <= 0.0 or not math.isfinite(self.barrier):
            return
        self.barrier += need if step == 0.0 else math.ceil(need / step) * step

    def send_trajectory(self, now: float, out: Outbox) -> Optional[Trajectory]:
        """Build and send the trajectory of plan time now (the lapse rules first)."""
        self.check_lapse(now, out)
        self.check_drive(now, out)
        self.advance_barrier(now)
        try:
            trajectory = self.trajectories.build(now, self.barrier)
        except Infeasible as err:
            # Sending nothing keeps the follower on the last tail: a lapse, detected later.
            out.trajectory_failed(f'no stop tail at t = {now:.3f} s: {err}')
            return None
        if trajectory is None or not out.trajectory(trajectory):
            return None
        self.trajectories.sent(trajectory)
        if self.follow is not None:
            self.follow.sent(trajectory.tail, trajectory.built_at, trajectory.horizon_end)
        return trajectory

    def step(self, now: float, out: Outbox, early: float = 0.0) -> float:
        """
        Send what is due at plan time now; return the plan time to call again.

        A grid point counts as due ``early`` seconds before its time (a timer that fires a
        little early still sends its point).
        """
        if not out.allowed():
            # Nothing goes out until the robot's state allows; the plan rests meanwhile, and
            # the grid starts at the present once it does (no burst of withheld points).
            self.last_index = math.floor((now + 0.01) * self.grid.rate) - 1
            return now + 0.01
        index, skipped = self.grid.due(self.last_index, now + early)
        due = self.grid.time(index)
        blocked = due >= self.barrier
        if due <= now + early and not blocked:
            self.skipped += skipped
            self.lateness.add(max(now - due, 0.0) * 1e9)
            self.send_setpoint(index, now, out)
        if now >= self.next_trajectory:
            self.send_trajectory(now, out)
            # the next one on the trajectory grid (rounding must not make it now again)
            self.next_trajectory = (math.floor(now / self.trajectory_period + 1e-6) + 1) * \
                self.trajectory_period
        upcoming = now + 1e-3 if blocked else self.grid.time(self.last_index + 1) - early
        return min(upcoming, self.next_trajectory)


def _moves_after(plan: Plan, t: float) -> bool:
    """Whether the plan has motion after time t (anything but a rest ends after it)."""
    return any(s.kind != 'rest' and s.t_end > t for s in plan.segments)


class TailPoints(NamedTuple):
    """The tail's points after its start: times (m,) [s], values (m, 3), spacing [s]."""

    t: np.ndarray
    rho: np.ndarray
    rho_dot: np.ndarray
    rho_ddot: np.ndarray
    tau: np.ndarray
    spacing: float


def tail_points(plan: Plan, t_from: float, t_end: float, rate: float, tolerance: Tolerance,
                hint: Optional[float] = None, probe: bool = True) -> TailPoints:
    """
    Return the tail's points after t_from, up to t_end (where rest begins).

    The coarsest of ``TAIL_SPACINGS`` (whole control periods from t_from on; the plan's
    segment boundaries are points too) whose points a JTC-style follower interpolates
    within the tolerance of the plan (``check_points``); the control grid if none does.
    The search starts at ``hint`` (the last tail's spacing; with ``probe``, one coarser)
    and goes finer until one passes: every tail sent is checked.
    """
    period = 1.0 / rate
    bounds = np.array(sorted({s.t_start for s in plan.segments if t_from < s.t_start <= t_end}
                             | {t_end}))
    ladder = spacings(period)
    k = 0 if hint is None else int(np.argmin(np.abs(np.array(ladder) - hint)))
    start = max(k - 1, 0) if probe or hint is None else k
    passed = None
    for spacing in ladder[start:]:
        points = check_points(plan, t_from, tail_grid(t_from, t_end, spacing, bounds),
                              tolerance)
        if points is not None:
            passed = (spacing, points)
            break
    if passed is None:
        grid = tail_grid(t_from, t_end, period, bounds)
        s = plan.sample(grid)
        return TailPoints(grid, s.rho, s.rho_dot, s.rho_ddot, s.tau, period)
    spacing, (t, rho, rho_dot, rho_ddot, tau) = passed
    return TailPoints(t, rho, rho_dot, rho_ddot, tau, spacing)


def spacings(period: float) -> List[float]:
    """Return the spacings to try, whole periods, coarsest first."""
    return sorted({max(1, round(s / period)) * period for s in TAIL_SPACINGS}, reverse=True)


def tail_grid(t_from: float, t_end: float, spacing: float, bounds: np.ndarray) -> np.ndarray:
    """Return t_from + k spacing up to t_end, merged with the boundaries (near ones drop)."""
    count = int(math.floor((t_end - t_from) / spacing + 1e-9))
    grid = t_from + spacing * np.arange(1, count + 1)
    if grid.size:
        # A grid point within a tenth of a spacing of a boundary would make a needless sliver.
        near = np.min(np.abs(grid[:, None] - bounds[None, :]), axis=1) < 0.1 * spacing
        grid = grid[~near]
    return np.union1d(grid, bounds)


def check_points(plan: Plan, t_from: float, times: np.ndarray,
                 tolerance: Tolerance) -> Optional[tuple]:
    """
    Return (times, rho, rho_dot, rho_ddot, tau) of the points if they follow the plan.

    The follower's interpolation (``interpolation.between``) of the points at t_from and
    ``times`` is compared with the plan at ``CHECK_FRACTIONS`` of every interval (one
    sample of the plan for the points and the checks): lengths within
    ``tolerance.length``, tensions within ``tolerance.tension`` of the plan's tension
    there (each with ``CHECK_MARGIN``). None if they do not.
    """
    knots = np.concatenate(([t_from], times))
    gaps = np.diff(knots)
    checks = (knots[:-1, None] + gaps[:, None] * CHECK_FRACTIONS[None, :]).ravel()
    s = plan.sample(np.concatenate((knots, checks)))
    n = knots.size
    model = between(checks, knots, s.rho[:n], s.rho_dot[:n], s.rho_ddot[:n], s.tau[:n])
    length = CHECK_MARGIN * tolerance.length
    tension = CHECK_MARGIN * tolerance.tension * np.abs(s.tau[n:])
    if not (np.all(np.abs(model.position - s.rho[n:]) <= length) and
            np.all(np.abs(model.effort - s.tau[n:]) <= tension)):
        return None
    return knots[1:], s.rho[1:n], s.rho_dot[1:n], s.rho_ddot[1:n], s.tau[1:n]
