"""
The trajectory in force on a cable drive, with joint_trajectory_controller semantics (ROS-free).

A ``cable_trajectory`` message (``trajectory_msgs/JointTrajectory``, decoded by
``ros.trajectory_cdr``) is validated into ``Points``: absolute times and, per point and in
anchor order, cable lengths, rates, their second derivatives and tensions.  The follower
holds one trajectory in force and answers what it commands at any time:

* between points, position, velocity and acceleration follow the quintic through both
  points' three values (ros2_control's joint_trajectory_controller, JTC, "spline" with all
  three given); tensions are linear in between (JTC's rule for effort);
* after the last point the trajectory holds it (it is at rest: ``validate`` refuses a
  trajectory that does not end at rest), and ``state`` says so;
* a new trajectory replaces the old from its first point's time on; one whose first point
  is already past is applied from the present on (trimmed).

The join. ROS 2's JTC, on a new message, samples it at once from the present and
interpolates from the state before the message only while the first point is still in the
future; a message whose first point is past is sampled where it is now, so a sender that
disagrees with the path in force makes the command jump. ROS 1's JTC ("Understanding
trajectory replacement") splices instead: the trajectory in force up to the new start, the
new points in the past dropped, and a spline from the state in force to the first point
still ahead. This follower splices as ROS 1 did: at ``ts = max(first point, now)`` the old
trajectory is cut, a join point carrying its exact state at ``ts`` (length, rate,
acceleration, tension) is inserted, and the new points after ``ts`` follow (a first one
closer to ``ts`` than half its own interval is dropped, so that the join quintic is not
squeezed; a message of a single point, ahead, is reached from the state in force now, as
JTC reaches a first point ahead). The command is therefore C2 through every replacement; up
to ``ts`` it is the old trajectory exactly (a quintic is fixed by its six end values, and
the join point's are the old quintic's), and when the new message lies on the same plan the
join differs from it by the interpolation error only. A new message whose lengths at ``ts``
differ from the trajectory in force by more than ``join_tolerance`` is refused (kind
``jump``): what the drive received last is the contract, and a path that does not continue
it is not one. The difference is taken up within one point interval (a rest-to-rest quintic
over T peaks at 5.77 d / T^2: 0.1 mm over 1 ms is 580 m/s^2), so the tolerance is small.

Everything is in integer nanoseconds on the drive's clock; the values are plain floats
where the physics reads them at the control rate.
"""

import bisect
import math
from typing import NamedTuple, Optional, Tuple

import numpy as np

from .commands import BadCommand, cable_order, off_clock
from ..ros import trajectory_cdr
from ..wire import NS

Vec3 = Tuple[float, float, float]
ZERO3 = (0.0, 0.0, 0.0)
# A trajectory ends at rest when its last point's rates and accelerations are this small.
REST_RATE = 1e-6  # m/s
REST_ACC = 1e-4  # m/s^2
# From the time a trajectory's points stay this close to its last point (at rest there).
REST_DRIFT = 1e-6  # m
# A JointTrajectory of more points than this is refused unread (10 s at 5 kHz is 50000).
MAX_POINTS = 200_000
# The follower's states (diagnostics key ``follower``).
WAITING = 'holding the initial rest'
FOLLOWING = 'following'
HOLDING = 'holding the last point'


class Points(NamedTuple):
    """A validated trajectory in anchor order: absolute times [ns] and per-point values."""

    t_ns: np.ndarray  # (n,) int64, strictly increasing
    rho: np.ndarray  # (n, 3) cable lengths [m]
    rate: np.ndarray  # (n, 3) [m/s]
    acc: np.ndarray  # (n, 3) [m/s^2]
    tau: np.ndarray  # (n, 3) tensions [N]


class Sample(NamedTuple):
    """What the trajectory in force commands at one time, per cable in anchor order."""

    rho: Vec3
    rate: Vec3
    acc: Vec3
    tau: Vec3


def validate(traj, now_ns: int, stamp_tolerance_ns: int,
             max_tension: float = math.inf, lag_ns: int = 0) -> 'Points | BadCommand':
    """
    Return a decoded trajectory (``trajectory_cdr.Trajectory``) as Points, or why it is bad.

    Kinds: ``names``/``sizes`` (joints other than cable_1..3 in any order; positions,
    velocities or accelerations missing; effort may be absent: tension 0), ``empty`` (no
    points), ``non-finite``, ``times`` (time_from_start not strictly increasing, or < 0),
    ``lengths`` (<= 0), ``tensions`` (magnitude ``max_tension`` or more), ``stamp`` (header
    stamp further than the tolerance from ``now_ns``, or behind the robot's present,
    ``lag_ns`` before it: ``commands.off_clock``), ``stale`` (every point in the past),
    ``not at rest`` (the last point moves: the drive would stop dead there).
    """
    order = cable_order(traj.joint_names)
    if isinstance(order, BadCommand):
        return order
    n = int(traj.time_from_start_ns.shape[0])
    if n == 0:
        return BadCommand('empty', 'the trajectory has no points')
    fields = _fields(traj, list(order), n)
    if isinstance(fields, BadCommand):
        return fields
    bad = _check_values(traj.time_from_start_ns, fields, max_tension)
    if bad is None:
        bad = off_clock(traj.stamp_ns, now_ns, stamp_tolerance_ns, lag_ns)
    if bad is not None:
        return bad
    t_ns = traj.stamp_ns + traj.time_from_start_ns.astype(np.int64)
    if t_ns[-1] <= now_ns:
        return BadCommand('stale', f'the trajectory ended {(now_ns - int(t_ns[-1])) / NS:.6g} '
                                   's ago')
    rate, acc = fields[1][-1], fields[2][-1]
    if np.max(np.abs(rate)) > REST_RATE or np.max(np.abs(acc)) > REST_ACC:
        return BadCommand('not at rest', f'the last point moves (rates {rate.tolist()} m/s, '
                                         f'accelerations {acc.tolist()} m/s^2): a trajectory '
                                         'must end at rest')
    return Points(t_ns, *fields)


def take(follower: 'Follower', data: bytes, now_ns: int, stamp_tolerance_ns: int,
         max_tension: float = math.inf, keep_from_ns: Optional[int] = None) -> 'int | BadCommand':
    """
    Decode, validate and offer the CDR bytes of one cable_trajectory message.

    Return its header stamp [ns] once it is in force, or why it was refused (kind
    ``decode`` for bytes that are no JointTrajectory, else as ``validate`` and ``offer``):
    a refused message changes nothing.
    """
    lag = 0 if keep_from_ns is None else max(now_ns - keep_from_ns, 0)
    try:
        # The stamp first, from the first bytes: a replay's flood of messages of another
        # hour costs no decoding.
        bad = off_clock(trajectory_cdr.header_stamp_ns(data), now_ns, stamp_tolerance_ns, lag)
        if bad is not None:
            return bad
        traj = trajectory_cdr.decode(data, MAX_POINTS)
    except ValueError as err:
        return BadCommand('decode', f'malformed JointTrajectory: {err}')
    points = validate(traj, now_ns, stamp_tolerance_ns, max_tension, lag)
    if isinstance(points, BadCommand):
        return points
    bad = follower.offer(points, now_ns, keep_from_ns)
    return traj.stamp_ns if bad is None else bad


def _fields(traj, order: list, n: int) -> 'tuple | BadCommand':
    """Return positions, velocities, accelerations and effort in anchor order."""
    out = []
    for name in ('positions', 'velocities', 'accelerations', 'effort'):
        values = getattr(traj, name)
        if values is None:
            if name == 'effort':
                out.append(np.zeros((n, 3)))
                continue
            return BadCommand('sizes', f'{name} missing (positions, velocities and '
                                       'accelerations are all needed: quintic interpolation)')
        out.append(np.ascontiguousarray(values[:, order], dtype=float))
    return tuple(out)


def _check_values(times: np.ndarray, fields: tuple, max_tension: float
                  ) -> Optional[BadCommand]:
    """Return why finite values, increasing times, lengths or tensions fail, else None."""
    for name, values in zip(('positions', 'velocities', 'accelerations', 'effort'), fields):
        rows = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
        if rows.size:
            return BadCommand('non-finite', f'{name} of point {rows[0]} not finite: '
                                            f'{values[rows[0]].tolist()}')
    steps = np.flatnonzero(np.diff(times) <= 0)
    if steps.size or times[0] < 0:
        k = int(steps[0]) + 1 if steps.size else 0
        return BadCommand('times', f'time_from_start must be >= 0 and increase strictly: point '
                                   f'{k} at {times[k] / NS:.9g} s')
    if fields[0].min() <= 0.0:
        return BadCommand('lengths', f'lengths must be > 0 m, got {fields[0].min():g}')
    if np.max(np.abs(fields[3])) >= max_tension:
        return BadCommand('tensions', f'tensions must be within +-{max_tension:g} N (the '
                                      f'cable EA), got {np.max(np.abs(fields[3])):g}')
    return None


def quintic_coefficients(dt: np.ndarray, p: np.ndarray, v: np.ndarray,
                         a: np.ndarray) -> np.ndarray:
    """
    Return (n - 1, 3, 6) coefficients c0..c5 of the quintic per interval, in local seconds.

    ``dt`` (n - 1,) interval lengths [s]; ``p``, ``v``, ``a`` (n, 3).  The same polynomial
    as JTC's ``interpolate_between_points`` with position, velocity and acceleration given.
    """
    t1 = dt[:, None]
    t2, t3 = t1 * t1, t1 * t1 * t1
    p0, p1, v0, v1, a0, a1 = p[:-1], p[1:], v[:-1], v[1:], a[:-1], a[1:]
    dp = p1 - p0
    c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * t1 - (3.0 * a0 - a1) * t2) / (2.0 * t3)
    c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * t1 + (3.0 * a0 - 2.0 * a1) * t2) / (2.0 * t3 * t1)
    c5 = (12.0 * dp - 6.0 * (v1 + v0) * t1 - (a0 - a1) * t2) / (2.0 * t3 * t2)
    return np.stack([p0, v0, 0.5 * a0, c3, c4, c5], axis=-1)


def rest_from(points: Points) -> int:
    """Return the time [ns] from which the points stay at rest at the last one."""
    p, last = points.rho, points.rho[-1]
    moving = np.any(np.abs(points.rate) > REST_RATE, axis=1) \
        | np.any(np.abs(points.acc) > REST_ACC, axis=1) \
        | np.any(np.abs(p - last) > REST_DRIFT, axis=1)
    index = np.flatnonzero(moving)
    if not index.size:
        return int(points.t_ns[0])
    # A last point that moves (``validate`` refuses such a message; ``offer`` alone does
    # not) rests only from where it is held: its own time.
    return int(points.t_ns[min(index[-1] + 1, points.t_ns.shape[0] - 1)])


class Follower:
    """The trajectory in force: replacement by time, quintic interpolation, the last point held."""

    def __init__(self, rho: Vec3, tau: Vec3, start_ns: int, join_tolerance: float) -> None:
        """Start holding a rest at lengths ``rho`` [m] with tensions ``tau`` [N] from start_ns."""
        self.join_tolerance = float(join_tolerance)
        self.accepted = 0
        zero = np.zeros((1, 3))
        self._install(Points(np.array([start_ns], np.int64), np.array([rho], float), zero,
                             zero, np.array([tau], float)))

    # ------------------------------------------------------------------ read-out
    @property
    def end_ns(self) -> int:
        """Return the time of the last point of the trajectory in force."""
        return self._times[-1]

    @property
    def rest_from_ns(self) -> int:
        """Return the time from which the trajectory in force is at rest for good."""
        return self._rest_from

    def moving(self, t_ns: int) -> bool:
        """Return whether the trajectory in force still has motion at or after t_ns."""
        return t_ns < self._rest_from

    def state(self, t_ns: int) -> str:
        """Return WAITING (nothing received yet), FOLLOWING or HOLDING (past the last point)."""
        if not self.accepted:
            return WAITING
        return HOLDING if t_ns >= self._times[-1] else FOLLOWING

    def sample(self, t_ns: int) -> Sample:
        """Return the command at t_ns (before the first point: the first; after the last: it)."""
        times = self._times
        k = bisect.bisect_right(times, t_ns) - 1
        if k < 0 or k >= len(times) - 1:
            return self._hold[0 if k < 0 else 1]
        if k != self._row_index:
            self._row_index, self._row = k, self._c[k].tolist()
            self._row_tau = (self._tau[k].tolist(), self._tau[k + 1].tolist(), self._dt[k])
        s = (t_ns - times[k]) * 1e-9
        (c1, c2, c3) = self._row
        rho, rate, acc = [], [], []
        for a0, a1, a2, a3, a4, a5 in (c1, c2, c3):
            rho.append(a0 + s * (a1 + s * (a2 + s * (a3 + s * (a4 + s * a5)))))
            rate.append(a1 + s * (2.0 * a2 + s * (3.0 * a3 + s * (4.0 * a4 + s * 5.0 * a5))))
            acc.append(2.0 * a2 + s * (6.0 * a3 + s * (12.0 * a4 + s * 20.0 * a5)))
        tau0, tau1, dt = self._row_tau
        w = s / dt
        tau = tuple(x + w * (y - x) for x, y in zip(tau0, tau1))
        return Sample(tuple(rho), tuple(rate), tuple(acc), tau)

    # --------------------------------------------------------------- replacement
    def offer(self, new: Points, now_ns: int, keep_from_ns: Optional[int] = None
              ) -> Optional[BadCommand]:
        """
        Put ``new`` in force from max(its first point, the present); return why not, or None.

        ``keep_from_ns`` (<= now) is the earliest time the caller may still sample (a
        physics that lags the clock): the robot's present. The trajectory in force is kept
        from there, and a message whose first point is past joins there, where the robot
        is, not at the clock's now: a drive starved for 0.7 s handles its messages that
        late and its physics lags as much; joined at the clock, each met the trajectory in
        force on its tail, off the plan, and was refused, while the robot stopped on that
        tail and the generator went on with the ellipse.
        """
        present = now_ns if keep_from_ns is None else min(keep_from_ns, now_ns)
        ts = max(int(new.t_ns[0]), present)
        gap = _gap_at(new, ts, self.sample(ts).rho)
        if gap > self.join_tolerance:
            return BadCommand('jump', f'{gap * 1e3:.4g} mm off the trajectory in force at '
                                      f'its start (join_tolerance {self.join_tolerance * 1e3:g} '
                                      'mm)')
        if new.t_ns.shape[0] == 1:
            ts = present  # one point ahead: reached from the state in force now, as JTC does
        self._install(_splice(self._points, self.sample(ts), ts, present, new))
        self.accepted += 1
        return None

    def _install(self, points: Points) -> None:
        """Make ``points`` the trajectory in force."""
        self._points = points
        self._times = points.t_ns.tolist()
        self._dt = (np.diff(points.t_ns) * 1e-9).tolist()
        self._c = quintic_coefficients(np.diff(points.t_ns) * 1e-9, points.rho, points.rate,
                                       points.acc)
        self._tau = points.tau
        self._rest_from = rest_from(points)
        first, last = (tuple(points.rho[i].tolist()) for i in (0, -1))
        self._hold = (Sample(first, ZERO3, ZERO3, tuple(points.tau[0].tolist())),
                      Sample(last, ZERO3, ZERO3, tuple(points.tau[-1].tolist())))
        self._row_index, self._row, self._row_tau = -1, None, None


def _gap_at(new: Points, ts: int, rho: Vec3) -> float:
    """Return the largest length difference [m] between ``new`` at ts and ``rho``."""
    k = int(np.searchsorted(new.t_ns, ts, side='right')) - 1
    if k >= new.t_ns.shape[0] - 1:
        at = new.rho[-1]
    else:
        part = Points(*(x[k:k + 2] for x in new))
        c = quintic_coefficients(np.diff(part.t_ns) * 1e-9, part.rho, part.rate, part.acc)[0]
        s = (ts - int(part.t_ns[0])) * 1e-9
        at = c @ (s ** np.arange(6))
    return float(np.max(np.abs(at - np.asarray(rho))))


def _splice(old: Points, state: Sample, ts: int, keep_ns: int, new: Points) -> Points:
    """Return the old points kept before ts, a join point with ``state`` at ts, the new after."""
    i0 = max(int(np.searchsorted(old.t_ns, keep_ns, side='right')) - 1, 0)
    i1 = int(np.searchsorted(old.t_ns, ts, side='left'))
    head = Points(*(x[i0:max(i1, i0)] for x in old))
    n = new.t_ns.shape[0]
    k = int(np.searchsorted(new.t_ns, ts, side='right'))
    if k < n - 1 and 2 * (int(new.t_ns[k]) - ts) < int(new.t_ns[k] - new.t_ns[k - 1]):
        k += 1  # too close to the join: the join quintic would be squeezed into a sliver
    join = Points(np.array([ts], np.int64), *(np.array([v], float) for v in state))
    tail = Points(*(x[k:] for x in new))
    return Points(*(np.concatenate(parts) for parts in zip(head, join, tail)))
