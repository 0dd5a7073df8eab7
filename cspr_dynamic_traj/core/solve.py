"""
Dense direct solves along a segment: the tensions by Cramer's rule, and every limit's extreme.

The ground truth of every duration: a segment is sampled densely (``SAMPLES_PER_REV`` per
revolution of psi), the tensions are solved from Newton's law at each sample (eqs. 6-7,
``Cramer``), and each extreme that may hold a limit's worst value is refined, by a parabola
through its neighbours and by zooming. ``margins`` gives one segment's extremes,
``margins_at`` one segment's at several durations together, ``Sweep`` the signed slack to the
limits at many durations in one pass (what the duration searches scan).
"""

import math
from typing import Any, List, NamedTuple, Optional

import numpy as np

from .robot import Robot
from .segments import motion, Segment

# Dense checks: samples per revolution of psi and per segment, and the refinement zoom:
# each round spans +-1 step of the previous grid with ZOOM_POINTS points, so two rounds of
# 33 end on a grid 256 times finer than the samples (as four rounds of 9, in half the solves).
SAMPLES_PER_REV = 48
MIN_SAMPLES = 96
MAX_SAMPLES = 4000
ZOOM_POINTS = 33
ZOOM_ROUNDS = 2
MAX_CANDIDATES = 64
# Columns of a dense solve: -tau_1..3, tau_1..3, |rho_dot_1..3| and |p_ddot| (three times, so
# every limit is a group of three columns that the zoom treats alike).
COLUMNS = 12
# margins_at refines an upper limit's extreme only where the samples come this close to it.
NEAR_LIMIT = 0.05


class Margins(NamedTuple):
    """
    Extremes of a segment from a dense direct solve: the binding values and where.

    Attributes
    ----------
    tension_min : float
        The lowest tension [N] ...
    tension_min_t : float
        ... at this plan time [s] ...
    tension_min_cable : int
        ... of this cable (1..3).
    tension_max : float
        The highest tension [N].
    speed_max : float
        The highest |rho_dot| [m/s] (0 when the robot has no cable speed limit).
    accel_max : float
        The highest end-effector acceleration |p_ddot| [m/s^2].

    """

    tension_min: float
    tension_min_t: float
    tension_min_cable: int
    tension_max: float
    speed_max: float
    accel_max: float

    def feasible(self, robot: Robot, margin: float = 0.0) -> bool:
        """
        Return whether every limit of the robot holds, tensions margin above the floor.

        Parameters
        ----------
        robot : Robot
            Its limits are checked.
        margin : float
            Extra tension [N] above tension_min.

        Returns
        -------
        bool
            tension_min + margin <= tensions <= tension_max, speeds and acceleration within
            their limits.

        """
        lim = robot.limits
        return (self.tension_min >= lim.tension_min + margin
                and self.tension_max <= lim.tension_max
                and self.speed_max <= lim.cable_speed_max and self.accel_max <= lim.accel_max)


def sample_count(segment: Segment, duration: Optional[float] = None) -> int:
    """
    Return the dense sample count of a segment (at another duration if given).

    ``SAMPLES_PER_REV`` per revolution of psi plus ``MIN_SAMPLES``, at most ``MAX_SAMPLES``.

    Parameters
    ----------
    segment : Segment
        Its omega0, omega1 [rad/s] set the revolutions.
    duration : float, optional
        The duration [s] (the segment's own by default).

    Returns
    -------
    int
        The sample count.

    """
    big_t = segment.duration if duration is None else duration
    revolutions = 0.5 * (abs(segment.omega0) + abs(segment.omega1)) * big_t / (2 * math.pi)
    return int(min(MAX_SAMPLES, max(MIN_SAMPLES, SAMPLES_PER_REV * revolutions + MIN_SAMPLES)))


def _columns(robot: Robot, segment: Segment, tau: np.ndarray, big_t: Any = None,
             speeds: bool = True) -> np.ndarray:
    """Per sample the COLUMNS maximised: -tau_1..3, tau_1..3, |rho_dot_1..3|, |p_ddot| x 3."""
    big_t = segment.duration if big_t is None else big_t
    xi = np.minimum(np.maximum(tau / big_t, 0.0), 1.0)
    p, v, a, _, _ = motion(segment, tau, xi, big_t, True)
    solver = Cramer(robot)
    p = p - solver.origin[:, None]
    force, rho = solver.tensions(p, a)
    out = np.empty((tau.shape[0], COLUMNS))
    out[:, 3:6] = force.T
    out[:, 0:3] = -out[:, 3:6]
    out[:, 6:9] = np.abs(np.einsum('jn,jn->n', p, v) - solver.anchors @ v).T / rho.T \
        if speeds else 0.0
    out[:, 9:12] = np.sqrt(np.einsum('jn,jn->n', a, a))[:, None]
    return out


def margins(robot: Robot, segment: Segment, samples: Optional[int] = None,
            early_exit: bool = False) -> Margins:
    """
    Return the extremes of a finite segment by a dense direct solve (eqs. 6-7).

    Parameters
    ----------
    robot : Robot
        Its anchors, mass and gravity solve the tensions; speeds are solved only where it
        limits them.
    segment : Segment
        A segment of finite duration.
    samples : int, optional
        The sample count (``sample_count`` by default).
    early_exit : bool
        Refine each sampled extreme only by a parabola through its neighbours, not by
        zooming: cheap enough for a search, whose result is verified after.

    Returns
    -------
    Margins
        Tensions [N], cable speed [m/s] and acceleration [m/s^2] extremes.

    """
    if not early_exit:
        return margins_at(robot, segment, [segment.duration], samples)[0]
    n = samples or sample_count(segment)
    tau = np.linspace(0.0, segment.duration, n)
    values = _columns(robot, segment, tau, speeds=math.isfinite(robot.limits.cable_speed_max))
    return Margins(*_summary(values, tau))


def margins_at(robot: Robot, segment: Segment, durations: Any,
               samples: Optional[int] = None) -> List[Margins]:
    """
    Return ``margins`` of one segment at each of several durations, solved together.

    Every duration is sampled densely, then every sampled maximum that may hold the global
    one (per limit: low tension, high tension, cable speed) is zoomed on; each stage is one
    direct solve over all the durations and limits at once.

    Parameters
    ----------
    robot, segment
        As for ``margins``; only the segment's duration changes.
    durations : iterable of float
        The durations [s].
    samples : int, optional
        The sample count per duration (``sample_count`` of each by default).

    Returns
    -------
    list of Margins
        One per duration.

    """
    durations = [float(big_t) for big_t in durations]
    lim = robot.limits
    counts = [samples or sample_count(segment, big_t) for big_t in durations]
    taus = [np.linspace(0.0, big_t, n) for big_t, n in zip(durations, counts)]
    values = _columns(robot, segment, np.concatenate(taus), np.repeat(durations, counts),
                      math.isfinite(lim.cable_speed_max))
    limits = {3: lim.tension_max, 6: lim.cable_speed_max, 9: lim.accel_max}
    bounds = np.cumsum([0] + counts)
    coarse, zoom, pairs = [], _Zoom(), []
    for k, tau in enumerate(taus):
        own = values[bounds[k]:bounds[k + 1]]
        coarse.append(_summary(own, tau))
        # the low tension is always refined (it is reported with its cable and time); an
        # upper limit only where its sampled extreme comes within NEAR_LIMIT of it
        near = [g for g, limit in limits.items()
                if math.isfinite(limit) and coarse[k][2 + g // 3] >= (1.0 - NEAR_LIMIT) * limit]
        for g in [0] + near:
            zoom.add(own, tau, durations[k], g)
            pairs.append((k, g))
    found = dict(zip(pairs, zoom.run(robot, segment, math.isfinite(lim.cable_speed_max))))
    out = []
    for k, big_t in enumerate(durations):
        low_v, low_t, low_cable = found[(k, 0)]
        high, speed, accel = (found[(k, g)][0] if (k, g) in found else coarse[k][2 + g // 3]
                              for g in (3, 6, 9))
        out.append(Margins(-low_v, segment.t_start + low_t, low_cable, high, speed, accel))
    return out


def sample_counts(segment: Segment, durations: np.ndarray, density: float = 1.0) -> np.ndarray:
    """
    Return ``sample_count`` at each of several durations, times density.

    Parameters
    ----------
    segment : Segment
        Its omega0, omega1 [rad/s] set the revolutions.
    durations : array of shape (n,)
        The durations [s].
    density : float
        A factor on every count (at least 3 samples each).

    Returns
    -------
    array of int, shape (n,)
        The sample counts.

    """
    revolutions = 0.5 * (abs(segment.omega0) + abs(segment.omega1)) * durations / (2 * math.pi)
    n = np.minimum(MAX_SAMPLES, np.maximum(MIN_SAMPLES, SAMPLES_PER_REV * revolutions
                                           + MIN_SAMPLES))
    return np.maximum(density * n, 3).astype(np.intp)


class Sweep:
    """
    The slack of margins(early_exit=True) of one segment at many durations, batched.

    The slack is the signed distance to the nearest limit (mixed units): >= 0 iff every
    limit holds at the samples, and ``parts`` gives the tension floor's share apart, so one
    solve answers for several tension margins. All durations are solved in one pass over
    their concatenated sample grids (the grids of margins, ``density`` times denser), which
    costs little more than one duration: the duration searches call this, and verify their
    result with margins.
    """

    def __init__(self, robot: Robot, segment: Segment, density: float = 1.0) -> None:
        """Keep the robot's Cramer solver, the segment and the sampling density."""
        self.robot, self.segment, self.density = robot, segment, density
        self.solver = Cramer(robot)

    def __call__(self, durations: Any, margin: float = 0.0) -> np.ndarray:
        """
        Return the slack at each duration, tensions margin above the floor.

        Parameters
        ----------
        durations : array_like, shape (n,)
            The durations [s].
        margin : float
            Extra tension [N] above tension_min.

        Returns
        -------
        array of shape (n,)
            min(lowest tension - tension_min - margin, other limits' slack): >= 0 iff every
            limit holds at the samples.

        """
        low, other = self.parts(durations)
        return np.minimum(low - margin, other)

    def parts(self, durations: Any) -> tuple:
        """
        Return the slack at each duration [s] in two parts, arrays of shape (n,).

        The lowest tension minus tension_min [N], and the signed distance to the nearest other
        limit (tension_max, cable_speed_max, accel_max; inf without one): each >= 0 iff its
        limits hold at the samples.

        Parameters
        ----------
        durations : array_like, shape (n,)
            The durations [s].

        Returns
        -------
        (array, array), each of shape (n,)
            The tension slack [N] and the other limits' slack (mixed units).

        """
        durations = np.asarray(durations, dtype=float)
        counts = sample_counts(self.segment, durations, self.density)
        starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
        big_t = np.repeat(durations, counts)
        index = np.arange(big_t.size) - np.repeat(starts, counts)
        # as np.linspace: i * step, and the last sample exactly at the duration
        tau = index * np.repeat(durations / (counts - 1), counts)
        tau[starts + counts - 1] = durations
        lim = self.robot.limits
        speeds = math.isfinite(lim.cable_speed_max)
        p, v, a, _, _ = motion(self.segment, tau, np.minimum(tau / big_t, 1.0), big_t, speeds)
        p = p - self.solver.origin[:, None]
        force, rho = self.solver.tensions(p, a)
        low = -_sampled_max(-force, starts) - lim.tension_min
        # every other limit as value - limit, maximised in one pass; samples that all stay
        # NEAR_LIMIT below their limits need no parabola to tell the slack's sign
        rows, limits = [], []
        if math.isfinite(lim.tension_max):
            rows.append(force - lim.tension_max)
            limits.append(lim.tension_max)
        if speeds:
            # rho_dot_i = (p - a_i) . v / rho_i
            speed = np.abs(np.einsum('jn,jn->n', p, v) - self.solver.anchors @ v) / rho
            rows.append(speed - lim.cable_speed_max)
            limits.append(lim.cable_speed_max)
        if math.isfinite(lim.accel_max):
            rows.append(np.sqrt(np.einsum('jn,jn->n', a, a))[None, :] - lim.accel_max)
            limits.append(lim.accel_max)
        if not rows:
            return low, np.full(durations.shape, np.inf)
        stacked = np.concatenate(rows)
        plain = np.maximum.reduceat(stacked.max(axis=0), starts)
        if np.any(plain >= -NEAR_LIMIT * min(limits)):
            plain = _sampled_max(stacked, starts)
        return low, -plain


class Cramer:
    """
    Newton's law (eqs. 6-7) solved by Cramer's rule for one robot, anchor terms precomputed.

    ``sum_i (tau_i / rho_i) w_i = m (p_ddot - g)`` with ``w_i = a_i - p``: positions are taken
    about the anchors' centroid (``origin``), where nothing large cancels.
    """

    def __init__(self, robot: Robot) -> None:
        """Precompute the anchor terms, about the anchors' centroid (nothing large cancels)."""
        self.robot = robot
        self.origin = robot.anchors.mean(axis=0)
        a = robot.anchors - self.origin
        a_j, a_k = a[[1, 2, 0]], a[[2, 0, 1]]
        # With w_i = a_i - p and f = m (p_ddot - g), sum_i (tau_i / rho_i) w_i = f gives
        # tau_i / rho_i = f . (w_j x w_k) / det W, and w_j x w_k = a_j x a_k + p x (a_j - a_k):
        # f . (w_j x w_k) = (a_j x a_k) . f + (a_j - a_k) . (f x p), det W affine in p.
        nu = _cross_rows(a_j, a_k)
        self.numerator = np.concatenate((nu, a_j - a_k), axis=1).T
        self.det0 = float(a[0] @ nu[0])
        self.det_p = _cross_rows(a[1:2] - a[2:3], a[0:1])[0] - nu[0]
        self.anchors = a
        self.anchor_norm2 = np.einsum('ij,ij->i', a, a)

    def tensions(self, p: np.ndarray, acc: np.ndarray) -> tuple:
        """
        Return the tensions [N] and cable lengths [m], each of shape (3, n).

        Parameters
        ----------
        p : array of shape (3, n)
            Positions [m] from the anchors' centroid (``origin``).
        acc : array of shape (3, n)
            Accelerations [m/s^2].

        Returns
        -------
        (array, array), each of shape (3, n)
            tau_1..3 [N] (negative where a cable would push) and rho_1..3 [m].

        """
        robot = self.robot
        fp = np.empty((6, p.shape[1]))
        f = fp[:3]
        np.multiply(acc, robot.mass, out=f)
        f[2] += robot.mass * robot.gravity
        fp[3] = f[1] * p[2] - f[2] * p[1]
        fp[4] = f[2] * p[0] - f[0] * p[2]
        fp[5] = f[0] * p[1] - f[1] * p[0]
        det = self.det_p @ p + self.det0
        rho = np.sqrt(np.einsum('jn,jn->n', p, p) - 2.0 * (self.anchors @ p)
                      + self.anchor_norm2[:, None])
        return (self.numerator.T @ fp) * (rho / det), rho


def _cross_rows(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (np.cross costs more on a few rows)."""
    return np.stack((u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1], u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                     u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), axis=1)


def _sampled_max(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Per grid (columns from each start on): _parabolic_max over every row, then the max."""
    left, mid, right = values[:, :-2], values[:, 1:-1], values[:, 2:]
    curve = left - 2.0 * mid + right
    with np.errstate(divide='ignore', invalid='ignore'):
        vertex = mid - (right - left) ** 2 / (8.0 * curve)
    interior = (mid >= left) & (mid >= right) & (curve < 0.0)
    # a parabola through the last sample of one grid and the first of the next is no sample
    interior[:, starts[1:] - 1] = False
    interior[:, starts[1:] - 2] = False
    best = values.max(axis=0)
    best[1:-1] = np.maximum(best[1:-1], np.where(interior, vertex, -np.inf).max(axis=0))
    return np.maximum.reduceat(best, starts)


def _summary(values: np.ndarray, tau: np.ndarray) -> tuple:
    """Return the sampled extremes, each sharpened by a parabola through its neighbours."""
    peak = _parabolic_max(values)
    cable = int(np.argmax(peak[:3]))
    k = int(np.argmax(values[:, cable]))
    return (-float(peak[cable]), float(tau[k]), cable + 1, float(peak[3:6].max()),
            float(peak[6:9].max()), float(peak[9:12].max()))


def _parabolic_max(values: np.ndarray) -> np.ndarray:
    """Per column: the max of the samples and of the parabolas through interior maxima."""
    left, mid, right = values[:-2], values[1:-1], values[2:]
    curve = left - 2.0 * mid + right
    with np.errstate(divide='ignore', invalid='ignore'):
        vertex = mid - (right - left) ** 2 / (8.0 * curve)
    interior = (mid >= left) & (mid >= right) & (curve < 0.0)
    vertex = np.where(interior, np.maximum(vertex, mid), -np.inf)
    return np.maximum(values.max(axis=0), vertex.max(axis=0))


def _candidates(per_t: np.ndarray) -> list:
    """
    Return the sample indices to zoom on: the best three separated maxima, and every local one.

    A local maximum can hold the global one when it plus its rise over the lower neighbour
    reaches the best sample (a bound for smooth peaks and for corners alike); on long
    segments, sampled coarsely, many revolutions have nearly equal extremes.
    """
    chosen: list = []
    for k in np.argsort(per_t)[::-1][:24]:
        if all(abs(int(k) - c) > 2 for c in chosen):
            chosen.append(int(k))
        if len(chosen) == 3:
            break
    left = np.concatenate(([per_t[0]], per_t[:-1]))
    right = np.concatenate((per_t[1:], [per_t[-1]]))
    peak = (per_t >= left) & (per_t >= right)
    reach = per_t + np.maximum(per_t - left, per_t - right)
    extra = np.flatnonzero(peak & (reach >= per_t.max()))
    extra = extra[np.argsort(reach[extra])[::-1]]
    for k in extra[:MAX_CANDIDATES].tolist():
        if all(abs(k - c) > 2 for c in chosen):
            chosen.append(k)
    return chosen


class _Zoom:
    """Zoom on the candidate maxima of several (duration, column group) pairs at once."""

    def __init__(self) -> None:
        """Start with no candidates."""
        self.parts: list = []

    def add(self, values: np.ndarray, tau: np.ndarray, big_t: float, group: int) -> None:
        """Add every sampled maximum of columns group..group+2 that may hold the global one."""
        cols = values[:, group:group + 3]
        per_t = cols.max(axis=1)
        chosen = _candidates(per_t)
        self.parts.append((tau[chosen], per_t[chosen], cols[chosen].argmax(axis=1),
                           tau[1] - tau[0], big_t, group))

    def run(self, robot: Robot, segment: Segment, speeds: bool) -> list:
        """Return, per added pair, (max value, its local time, its cable 1..3)."""
        sizes = [len(part[0]) for part in self.parts]
        centers = np.concatenate([part[0] for part in self.parts])
        best_v = np.concatenate([part[1] for part in self.parts])
        best_col = np.concatenate([part[2] for part in self.parts])
        h = np.repeat([part[3] for part in self.parts], sizes)
        big_t = np.repeat([part[4] for part in self.parts], sizes)
        group = np.repeat([part[5] for part in self.parts], sizes)
        # each candidate sees only its group's three columns
        hidden = np.abs(np.arange(COLUMNS)[None, :] - 1 - group[:, None]) > 1
        offsets = np.linspace(-1.0, 1.0, ZOOM_POINTS)
        rows = np.arange(centers.size)
        for _ in range(ZOOM_ROUNDS):
            grid = np.minimum(np.maximum(centers[:, None] + h[:, None] * offsets, 0.0),
                              big_t[:, None])
            vals = _columns(robot, segment, grid.ravel(), np.repeat(big_t, ZOOM_POINTS),
                            speeds).reshape(centers.size, ZOOM_POINTS, COLUMNS)
            vals[np.broadcast_to(hidden[:, None, :], vals.shape)] = -np.inf
            flat = vals.reshape(centers.size, -1)
            idx = flat.argmax(axis=1)
            top = flat[rows, idx]
            better = top >= best_v
            point, col = np.divmod(idx, COLUMNS)
            centers = np.where(better, grid[rows, point], centers)
            best_col = np.where(better, col - group, best_col)
            best_v = np.where(better, top, best_v)
            h = 2.0 * h / (ZOOM_POINTS - 1)
        out, start = [], 0
        for size in sizes:
            k = start + int(np.argmax(best_v[start:start + size]))
            out.append((float(best_v[k]), float(centers[k]), int(best_col[k]) + 1))
            start += size
        return out
