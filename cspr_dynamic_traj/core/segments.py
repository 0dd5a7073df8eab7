"""
One segment of a plan: an ellipse whose centre, size and phase rate may each change.

Every trajectory of the paper is ``p(t) = C(t) + s(t) p_d(psi(t))`` on a fixed ellipse shape
``p_d = p_dc sin(psi) + p_ds cos(psi)``: a ramp-up or ramp-down moves the scale ``s`` between
0 and 1 (eq. 32), a rescale between 1 and F, a centre shift moves ``C`` (eq. 44), a frequency
change shapes ``psi_dot`` (Sec. 5), and rest and periodic motion keep all three fixed.
Motion laws have zero first and second derivatives at both ends, so position, velocity and
acceleration are continuous where segments meet.
"""

import dataclasses
from dataclasses import dataclass, field
import math
from types import MappingProxyType
from typing import Any, List, Mapping, NamedTuple, Optional

import numpy as np

from .errors import InvalidInput
from .laws import DEFAULT_FREQUENCY_LAW, DEFAULT_LAW, FREQUENCY_LAW_NAMES, get_frequency_law
from .laws import get_law, LAWS, UnknownLawError
from .plain import plain_data
from .robot import Robot
from .validate import array_of, finite_float

KINDS = ('rest', 'start', 'hold', 'change_frequency', 'rescale', 'move_center', 'stop')
PHASES = {'rest': 'REST', 'start': 'RAMP_UP', 'hold': 'PERIODIC',
          'change_frequency': 'FREQUENCY_CHANGE', 'rescale': 'RESCALE',
          'move_center': 'CENTER_SHIFT', 'stop': 'RAMP_DOWN'}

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
# The keys of Segment.to_dict that rebuild the segment; every other key is its report.
SHAPE_KEYS = ('kind', 't_start', 'duration', 'omega', 'scale', 'center', 'psi0', 'p_dc', 'p_ds',
              'law', 'frequency_law', 'phase')


class Kinematics(NamedTuple):
    """
    The kinematics of a segment at times of some shape S.

    Attributes
    ----------
    p, v, a : arrays of shape S + (3,)
        Position [m], velocity [m/s] and acceleration [m/s^2].
    psi, psi_dot : arrays of shape S
        The phase [rad] and its rate [rad/s].

    """

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    psi: np.ndarray
    psi_dot: np.ndarray


@dataclass(frozen=True, kw_only=True)
class Segment:
    """
    A timed piece of trajectory: ``p(t) = C(t) + s(t) p_d(psi(t))`` on one ellipse shape.

    Built by keyword only, and immutable: its vectors are read-only float arrays of shape
    (3,) and its report a read-only mapping (``with_report`` returns a new segment).

    Attributes
    ----------
    kind : str
        One of ``KINDS``: rest, start, hold, change_frequency, rescale, move_center, stop.
    t_start, duration : float
        Plan time of the start and the duration [s]; duration is inf for an open-ended rest
        or hold.
    p_dc, p_ds : arrays of shape (3,)
        The shape ``p_d = p_dc sin(psi) + p_ds cos(psi)`` (eq. 22) [m].
    center0, center1 : arrays of shape (3,)
        The centre C at the start and the end [m], moved along ``law`` (eq. 44).
    scale0, scale1 : float
        The scale s on the shape at the start and the end (0: at rest), along ``law``
        (eq. 32).
    omega0, omega1 : float
        psi_dot at the start and the end [rad/s], along ``frequency_law`` (Sec. 5).
    psi0 : float
        The phase at the start [rad].
    law, frequency_law : str
        The motion laws (``laws.get_law``, ``laws.get_frequency_law``).
    report : mapping
        What the planner found: bound, exact, margins, ... (msg_docs/requests.md).

    """

    kind: str
    t_start: float
    duration: float
    p_dc: np.ndarray
    p_ds: np.ndarray
    center0: np.ndarray
    center1: np.ndarray
    scale0: float
    scale1: float
    omega0: float
    omega1: float
    psi0: float
    law: str = DEFAULT_LAW
    frequency_law: str = DEFAULT_FREQUENCY_LAW
    report: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        """Freeze the vectors (float arrays of shape (3,)) and the report."""
        for name in ('p_dc', 'p_ds', 'center0', 'center1'):
            object.__setattr__(self, name, _frozen_vector(getattr(self, name)))
        object.__setattr__(self, 'report', MappingProxyType(dict(self.report)))

    @property
    def t_end(self) -> float:
        """End time [s] (inf for an open-ended segment)."""
        return self.t_start + self.duration

    @property
    def phase(self) -> str:
        """Return the generator phase name of this kind (REST, RAMP_UP, ...)."""
        return PHASES[self.kind]

    def with_duration(self, duration: float) -> 'Segment':
        """Return the same segment with another duration (to close an open-ended one)."""
        return dataclasses.replace(self, duration=duration)

    def with_report(self, entries: Mapping[str, Any]) -> 'Segment':
        """Return the same segment with its report extended (or overridden) by entries."""
        return dataclasses.replace(self, report={**self.report, **entries})

    def at(self, t: Any) -> Kinematics:
        """Return the kinematics at plan times t [s] (scalar or array), clamped to the segment."""
        tau = np.asarray(t, dtype=float) - self.t_start
        return self.local(tau)

    def local(self, tau: Any) -> Kinematics:
        """Return the kinematics at local times tau [s] in [0, duration] (a scalar or array)."""
        tau = np.asarray(tau, dtype=float)
        shape = tau.shape
        tau = np.ravel(tau)
        big_t = self.duration
        if math.isfinite(big_t) and big_t > 0.0:
            # np.clip costs more than the two ufuncs on short arrays
            xi = np.minimum(np.maximum(tau / big_t, 0.0), 1.0)
        else:
            xi = np.zeros_like(tau)
        p, v, a, psi, psi_dot = kinematics(self, tau, xi, big_t)
        full = shape + (3,)
        return Kinematics(p.reshape(full), v.reshape(full), a.reshape(full),
                          psi.reshape(shape), psi_dot.reshape(shape))

    def end_phase(self) -> float:
        """Return psi at the end of the segment."""
        return float(self.local(np.array([self.duration])).psi[0])

    def to_dict(self) -> dict:
        """
        Plain data: what rebuilds the segment (SHAPE_KEYS, laws included), then its report.

        The one serialisation of a segment: the generator's status, ``cspr-traj plan --json``
        and the plots all use it, and ``from_dict`` inverts it exactly.
        """
        shape = {'kind': self.kind, 't_start': float(self.t_start),
                 'duration': float(self.duration) if math.isfinite(self.duration) else None,
                 'omega': [float(self.omega0), float(self.omega1)],
                 'scale': [float(self.scale0), float(self.scale1)],
                 'center': [self.center0.tolist(), self.center1.tolist()],
                 'psi0': float(self.psi0), 'p_dc': np.asarray(self.p_dc, float).tolist(),
                 'p_ds': np.asarray(self.p_ds, float).tolist(), 'law': self.law,
                 'frequency_law': self.frequency_law, 'phase': self.phase}
        return {**shape, **{k: plain_data(v) for k, v in self.report.items() if k not in shape}}

    @classmethod
    def from_dict(cls, data: Any) -> 'Segment':
        """
        Rebuild a segment from ``to_dict`` output (or its JSON or YAML); other keys: its report.

        Raises
        ------
        InvalidInput
            Naming the bad or missing key (``segment.<key>``) and what is accepted.

        """
        if not isinstance(data, dict):
            raise InvalidInput('segment', f'got {type(data).__name__}', 'a mapping (to_dict)')
        missing = [key for key in SHAPE_KEYS if key not in data and key != 'phase']
        if missing:
            raise InvalidInput(f'segment.{missing[0]}', 'missing',
                               f'every key of {", ".join(SHAPE_KEYS)}')
        kind = data['kind']
        if kind not in KINDS:
            raise InvalidInput('segment.kind', f'got {kind!r}', ', '.join(KINDS))
        _check_law('segment.law', data['law'], tuple(LAWS), get_law)
        _check_law('segment.frequency_law', data['frequency_law'], FREQUENCY_LAW_NAMES,
                   get_frequency_law)
        duration = data['duration']
        duration = math.inf if duration is None else finite_float(
            'segment.duration', duration, 'a number >= 0 [s], or null for an open end')
        pairs = array_of('segment.omega', data['omega'], (2,), '[omega0, omega1] [rad/s]')
        scales = array_of('segment.scale', data['scale'], (2,), '[scale0, scale1]')
        centers = array_of('segment.center', data['center'], (2, 3), '[[x, y, z], [x, y, z]]')
        report = {k: v for k, v in data.items() if k not in SHAPE_KEYS}
        return cls(kind=kind, t_start=finite_float('segment.t_start', data['t_start']),
                   duration=duration,
                   p_dc=array_of('segment.p_dc', data['p_dc'], (3,), '[x, y, z] [m]'),
                   p_ds=array_of('segment.p_ds', data['p_ds'], (3,), '[x, y, z] [m]'),
                   center0=centers[0], center1=centers[1], scale0=float(scales[0]),
                   scale1=float(scales[1]), omega0=float(pairs[0]), omega1=float(pairs[1]),
                   psi0=finite_float('segment.psi0', data['psi0']), law=data['law'],
                   frequency_law=data['frequency_law'], report=report)


def _frozen_vector(value: Any) -> np.ndarray:
    """Return value as a read-only float array (itself, if it is one already)."""
    if isinstance(value, np.ndarray) and value.dtype == float and not value.flags.writeable:
        return value
    array = np.array(value, dtype=float)
    array.setflags(write=False)
    return array


def _check_law(field_name: str, name: Any, names: tuple, lookup: Any) -> None:
    """Raise InvalidInput unless name is a registered law."""
    try:
        lookup(name)
    except (UnknownLawError, TypeError):
        raise InvalidInput(field_name, f'got {name!r}', ', '.join(names)) from None


def kinematics(segment: Segment, tau: np.ndarray, xi: np.ndarray, big_t: Any) -> Kinematics:
    """
    Kinematics at local times tau (1-D), xi = tau / T clipped, for durations big_t.

    big_t is the segment's duration or one per sample (a batch of durations at once).
    """
    p, v, a, psi, psi_dot = _motion(segment, tau, xi, big_t, True)
    return Kinematics(p.T, v.T, a.T, psi, psi_dot)


def _motion(segment: Segment, tau: np.ndarray, xi: np.ndarray, big_t: Any,
            velocity: bool) -> tuple:
    """
    Return p, v (None unless velocity), a as (3, n) arrays, psi and psi_dot at tau.

    ``p = C + s p_d(psi)`` and its derivatives are linear in (C0, delta C, p_dc, p_ds): one
    product of a per-sample coefficient table with those four vectors gives p, v and a.
    """
    delta_c = segment.center1 - segment.center0
    delta_s = segment.scale1 - segment.scale0
    psi, w1, w2 = _phase(segment, tau, xi, big_t)
    sin, cos = np.sin(psi), np.cos(psi)
    # rows p, a (and v): coefficients of C0, delta C, p_dc and p_ds per sample
    coef = np.zeros((3 if velocity else 2, 4, tau.shape[0]))
    coef[0, 0] = 1.0
    if delta_s or np.any(delta_c):
        table = get_law(segment.law).table(xi)
        inv = 1.0 / np.asarray(big_t, dtype=float)
        u, u2 = coef[0, 1], coef[1, 1]
        u[:] = table[:, 0]
        np.multiply(table[:, 2], inv * inv, out=u2)
        u1 = coef[2, 1] if velocity else np.empty(tau.shape)
        np.multiply(table[:, 1], inv, out=u1)
        s, s1, s2 = segment.scale0 + delta_s * u, delta_s * u1, delta_s * u2
    else:
        s, s1, s2 = segment.scale0, 0.0, 0.0
    sw = s * w1
    # a = (s'' - s psi'^2) p_d + (2 s' psi' + s psi'') p_d', with p_d' = p_dc cos - p_ds sin
    radial, tangent = s2 - sw * w1, 2.0 * s1 * w1 + s * w2
    coef[0, 2], coef[0, 3] = s * sin, s * cos
    coef[1, 2] = radial * sin + tangent * cos
    coef[1, 3] = radial * cos - tangent * sin
    if velocity:
        coef[2, 2], coef[2, 3] = s1 * sin + sw * cos, s1 * cos - sw * sin
    basis = np.stack((segment.center0, delta_c, segment.p_dc, segment.p_ds), axis=1)
    rows = basis.astype(float) @ coef
    psi_dot = w1 if isinstance(w1, np.ndarray) else np.full(tau.shape, w1)
    return rows[0], (rows[2] if velocity else None), rows[1], psi, psi_dot


def _phase(segment: Segment, tau: np.ndarray, xi: np.ndarray, big_t: Any) -> tuple:
    """Return psi, psi_dot and psi_ddot at local times tau (xi = tau / T, clipped)."""
    omega0, delta = segment.omega0, segment.omega1 - segment.omega0
    if delta == 0.0:
        return segment.psi0 + omega0 * tau, omega0, 0.0
    table = get_frequency_law(segment.frequency_law).table(xi)
    psi = segment.psi0 + omega0 * tau + delta * big_t * table[:, 3]
    return psi, omega0 + delta * table[:, 0], delta * table[:, 1] / big_t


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
        """Whether every limit of the robot holds, tensions at least margin [N] above the floor."""
        lim = robot.limits
        return (self.tension_min >= lim.tension_min + margin
                and self.tension_max <= lim.tension_max
                and self.speed_max <= lim.cable_speed_max and self.accel_max <= lim.accel_max)


def sample_count(segment: Segment, duration: Optional[float] = None) -> int:
    """
    Return the dense sample count of a segment (at another duration [s] if given).

    ``SAMPLES_PER_REV`` per revolution of psi plus ``MIN_SAMPLES``, at most ``MAX_SAMPLES``.
    """
    big_t = segment.duration if duration is None else duration
    revolutions = 0.5 * (abs(segment.omega0) + abs(segment.omega1)) * big_t / (2 * math.pi)
    return int(min(MAX_SAMPLES, max(MIN_SAMPLES, SAMPLES_PER_REV * revolutions + MIN_SAMPLES)))


def _columns(robot: Robot, segment: Segment, tau: np.ndarray, big_t: Any = None,
             speeds: bool = True) -> np.ndarray:
    """Per sample the COLUMNS maximised: -tau_1..3, tau_1..3, |rho_dot_1..3|, |p_ddot| x 3."""
    big_t = segment.duration if big_t is None else big_t
    xi = np.minimum(np.maximum(tau / big_t, 0.0), 1.0)
    p, v, a, _, _ = _motion(segment, tau, xi, big_t, True)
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
    """Return ``sample_count`` at each duration [s] (array of shape (n,)), times density."""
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
        """Return the slack at each duration (a 1-D array), tensions margin [N] above the floor."""
        low, other = self.parts(durations)
        return np.minimum(low - margin, other)

    def parts(self, durations: Any) -> tuple:
        """
        Return the slack at each duration [s] in two parts, arrays of shape (n,).

        The lowest tension minus tension_min [N], and the signed distance to the nearest other
        limit (tension_max, cable_speed_max, accel_max; inf without one): each >= 0 iff its
        limits hold at the samples.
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
        p, v, a, _, _ = _motion(self.segment, tau, np.minimum(tau / big_t, 1.0), big_t, speeds)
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
