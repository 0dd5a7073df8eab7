"""
One segment of a plan: an ellipse whose centre, size and phase rate may each change.

Every trajectory of the paper is ``p(t) = C(t) + s(t) p_d(psi(t))`` on a fixed ellipse shape
``p_d = p_dc sin(psi) + p_ds cos(psi)``: a ramp-up or ramp-down moves the scale ``s`` between
0 and 1 (eq. 32), a rescale between 1 and F, a centre shift moves ``C`` (eq. 44), a frequency
change shapes ``psi_dot`` (Sec. 5), and rest and periodic motion keep all three fixed.
Motion laws have zero first and second derivatives at both ends, so position, velocity and
acceleration are continuous where segments meet.
"""

from dataclasses import dataclass, field
import math
from typing import Any, NamedTuple, Optional

import numpy as np

from .dynamics import cable_rates, tensions
from .laws import get_frequency_law, get_law
from .robot import Robot

KINDS = ('rest', 'start', 'hold', 'change_frequency', 'rescale', 'move_center', 'stop')
PHASES = {'rest': 'REST', 'start': 'RAMP_UP', 'hold': 'PERIODIC',
          'change_frequency': 'FREQUENCY_CHANGE', 'rescale': 'RESCALE',
          'move_center': 'CENTER_SHIFT', 'stop': 'RAMP_DOWN'}

# Dense checks: samples per revolution of psi and per segment, and the refinement zoom.
SAMPLES_PER_REV = 48
MIN_SAMPLES = 96
MAX_SAMPLES = 4000
ZOOM_POINTS = 9
ZOOM_ROUNDS = 4
MAX_CANDIDATES = 64


class Kinematics(NamedTuple):
    """Position, velocity, acceleration (shape (..., 3)) and the phase and its rate."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    psi: np.ndarray
    psi_dot: np.ndarray


@dataclass(frozen=True)
class Segment:
    """A timed piece of trajectory; duration is inf for an open-ended rest or hold."""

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
    law: str = 'quintic'
    frequency_law: str = 'lspb'
    report: dict = field(default_factory=dict, compare=False)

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
        return _replace(self, duration=duration)

    def at(self, t: Any) -> Kinematics:
        """Kinematics at absolute times t (clamped to the segment)."""
        tau = np.asarray(t, dtype=float) - self.t_start
        return self.local(tau)

    def local(self, tau: Any) -> Kinematics:
        """Kinematics at local times tau in [0, duration] (a 1-D array or a scalar)."""
        tau = np.asarray(tau, dtype=float)
        shape = tau.shape
        tau = np.ravel(tau)
        big_t = self.duration
        if math.isfinite(big_t) and big_t > 0.0:
            xi = np.clip(tau / big_t, 0.0, 1.0)
        else:
            xi = np.zeros_like(tau)
        delta_c = self.center1 - self.center0
        delta_s = self.scale1 - self.scale0
        if np.any(delta_c) or delta_s:
            table = get_law(self.law).table(xi)
            u, v, w = table[:, 0:1], table[:, 1:2] / big_t, table[:, 2:3] / big_t ** 2
            c, c_dot, c_ddot = self.center0 + u * delta_c, v * delta_c, w * delta_c
            s, s_dot, s_ddot = self.scale0 + delta_s * u, delta_s * v, delta_s * w
        else:
            c, c_dot, c_ddot = self.center0, 0.0, 0.0
            s, s_dot, s_ddot = self.scale0, 0.0, 0.0
        psi, psi_dot, psi_ddot = self._phase(tau, xi)
        sin, cos = np.sin(psi)[:, None], np.cos(psi)[:, None]
        d = self.p_dc * sin + self.p_ds * cos
        d1 = self.p_dc * cos - self.p_ds * sin
        w1, w2 = psi_dot[:, None], psi_ddot[:, None]
        p = c + s * d
        v = c_dot + s_dot * d + s * w1 * d1
        a = c_ddot + s_ddot * d + 2.0 * s_dot * w1 * d1 + s * (w2 * d1 - w1 * w1 * d)
        full = shape + (3,)
        return Kinematics(p.reshape(full), v.reshape(full), a.reshape(full),
                          psi.reshape(shape), psi_dot.reshape(shape))

    def end_phase(self) -> float:
        """Return psi at the end of the segment."""
        return float(self.local(np.array([self.duration])).psi[0])

    def _phase(self, tau: np.ndarray, xi: np.ndarray) -> tuple:
        delta = self.omega1 - self.omega0
        if delta == 0.0:
            return (self.psi0 + self.omega0 * tau, np.full(tau.shape, self.omega0),
                    np.zeros(tau.shape))
        table = get_frequency_law(self.frequency_law).table(xi)
        big_t = self.duration
        psi = self.psi0 + self.omega0 * tau + delta * big_t * table[:, 3]
        return psi, self.omega0 + delta * table[:, 0], delta * table[:, 1] / big_t

    def to_dict(self) -> dict:
        """Plain-data form for reports."""
        return {'kind': self.kind, 't_start': self.t_start,
                'duration': self.duration if math.isfinite(self.duration) else None,
                'omega': [self.omega0, self.omega1], 'scale': [self.scale0, self.scale1],
                'center': [self.center0.tolist(), self.center1.tolist()],
                'psi0': self.psi0, **self.report}


def _replace(segment: Segment, **changes: Any) -> Segment:
    from dataclasses import replace
    return replace(segment, **changes)


class Margins(NamedTuple):
    """Extremes of a segment from a dense direct solve: the binding values and where."""

    tension_min: float
    tension_min_t: float
    tension_min_cable: int
    tension_max: float
    speed_max: float

    def feasible(self, robot: Robot) -> bool:
        """Whether every limit of the robot holds."""
        lim = robot.limits
        return (self.tension_min >= lim.tension_min and self.tension_max <= lim.tension_max
                and self.speed_max <= lim.cable_speed_max)


def sample_count(segment: Segment, duration: Optional[float] = None) -> int:
    """Dense sample count: proportional to the revolutions of psi, bounded."""
    big_t = segment.duration if duration is None else duration
    revolutions = 0.5 * (abs(segment.omega0) + abs(segment.omega1)) * big_t / (2 * math.pi)
    return int(min(MAX_SAMPLES, max(MIN_SAMPLES, SAMPLES_PER_REV * revolutions + MIN_SAMPLES)))


def _columns(robot: Robot, segment: Segment, tau: np.ndarray, speeds: bool = True) \
        -> np.ndarray:
    """Per sample: -tau_1..3, tau_1..3 and |rho_dot_1..3| (everything is maximised)."""
    kin = segment.local(tau)
    out = np.empty((tau.shape[0], 9))
    out[:, 3:6] = tensions(robot, kin.p, kin.a)
    out[:, 0:3] = -out[:, 3:6]
    out[:, 6:9] = np.abs(cable_rates(robot, kin.p, kin.v)) if speeds else 0.0
    return out


def margins(robot: Robot, segment: Segment, samples: Optional[int] = None,
            early_exit: bool = False) -> Margins:
    """
    Minimum and maximum tension [N] and max cable speed along a finite segment.

    With early_exit the samples are not refined by zooming, only by parabolic interpolation
    through each sampled extreme: cheap enough for a search, whose result is verified after.
    """
    n = samples or sample_count(segment)
    tau = np.linspace(0.0, segment.duration, n)
    lim = robot.limits
    values = _columns(robot, segment, tau, not early_exit or math.isfinite(lim.cable_speed_max))
    coarse = _summary(values, tau)
    if early_exit:
        return Margins(*coarse)
    groups = [slice(0, 3)]
    if math.isfinite(lim.tension_max):
        groups.append(slice(3, 6))
    if math.isfinite(lim.cable_speed_max):
        groups.append(slice(6, 9))
    best = {g.start: _refine(robot, segment, tau, values, g) for g in groups}
    low_v, low_t, low_cable = best[0]
    high = best[3][0] if 3 in best else coarse[3]
    speed = best[6][0] if 6 in best else coarse[4]
    return Margins(-low_v, segment.t_start + low_t, low_cable, high, speed)


def _summary(values: np.ndarray, tau: np.ndarray) -> tuple:
    """Return the sampled extremes, each sharpened by a parabola through its neighbours."""
    peak = _parabolic_max(values)
    cable = int(np.argmax(peak[:3]))
    k = int(np.argmax(values[:, cable]))
    return (-float(peak[cable]), float(tau[k]), cable + 1, float(peak[3:6].max()),
            float(peak[6:9].max()))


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


def _refine(robot: Robot, segment: Segment, tau: np.ndarray, values: np.ndarray,
            group: slice) -> tuple:
    """Zoom on every sampled maximum of a column group that may hold the global one."""
    per_t = values[:, group].max(axis=1)
    chosen = _candidates(per_t)
    centers = tau[chosen]
    best_v = per_t[chosen].copy()
    best_col = values[chosen, group].argmax(axis=1)
    h = tau[1] - tau[0]
    offsets = np.linspace(-1.0, 1.0, ZOOM_POINTS)
    for _ in range(ZOOM_ROUNDS):
        grid = np.clip(centers[:, None] + h * offsets[None, :], 0.0, segment.duration)
        vals = _columns(robot, segment, grid.ravel())[:, group].reshape(
            len(chosen), ZOOM_POINTS, -1)
        flat = vals.reshape(len(chosen), -1)
        idx = flat.argmax(axis=1)
        top = flat[np.arange(len(chosen)), idx]
        better = top >= best_v
        point, col = np.divmod(idx, vals.shape[2])
        centers = np.where(better, grid[np.arange(len(chosen)), point], centers)
        best_col = np.where(better, col, best_col)
        best_v = np.where(better, top, best_v)
        h = 2.0 * h / (ZOOM_POINTS - 1)
    k = int(np.argmax(best_v))
    return float(best_v[k]), float(centers[k]), int(best_col[k]) + 1
