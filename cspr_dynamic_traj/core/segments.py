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
from typing import Any, Mapping, NamedTuple

import numpy as np

from .errors import InvalidInput
from .laws import DEFAULT_FREQUENCY_LAW, DEFAULT_LAW, FREQUENCY_LAW_NAMES, get_frequency_law
from .laws import get_law, LAWS, UnknownLawError
from .plain import plain_data
from .validate import array_of, finite_float

KINDS = ('rest', 'start', 'hold', 'change_frequency', 'rescale', 'move_center', 'stop')
PHASES = {'rest': 'REST', 'start': 'RAMP_UP', 'hold': 'PERIODIC',
          'change_frequency': 'FREQUENCY_CHANGE', 'rescale': 'RESCALE',
          'move_center': 'CENTER_SHIFT', 'stop': 'RAMP_DOWN'}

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
        """
        Return the kinematics at plan times, clamped to the segment.

        Parameters
        ----------
        t : float or array_like, shape S
            Plan times [s].

        Returns
        -------
        Kinematics
            p [m], v [m/s], a [m/s^2] of shape S + (3,), psi [rad] and psi_dot [rad/s] of
            shape S.

        """
        tau = np.asarray(t, dtype=float) - self.t_start
        return self.local(tau)

    def local(self, tau: Any) -> Kinematics:
        """
        Return the kinematics at local times tau in [0, duration] (clamped there).

        Parameters
        ----------
        tau : float or array_like, shape S
            Times since t_start [s].

        Returns
        -------
        Kinematics
            As ``at``.

        """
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
        """Return psi [rad] at the end of the segment."""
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
    Return the kinematics at local times tau, with xi = tau / T clipped to [0, 1].

    Parameters
    ----------
    segment : Segment
        The segment (its own duration is ignored: big_t replaces it).
    tau : array of shape (n,)
        Local times [s].
    xi : array of shape (n,)
        tau / big_t clipped to [0, 1].
    big_t : float or array of shape (n,)
        The duration T [s], or one per sample (a batch of durations at once).

    Returns
    -------
    Kinematics
        p, v, a of shape (n, 3) [m, m/s, m/s^2], psi and psi_dot of shape (n,).

    """
    p, v, a, psi, psi_dot = motion(segment, tau, xi, big_t, True)
    return Kinematics(p.T, v.T, a.T, psi, psi_dot)


def motion(segment: Segment, tau: np.ndarray, xi: np.ndarray, big_t: Any,
           velocity: bool) -> tuple:
    """
    Return p, v, a, psi and psi_dot at tau, position and derivatives as (3, n) arrays.

    ``p = C + s p_d(psi)`` (eqs. 32, 44 with psi(t) of Sec. 5) and its derivatives are
    linear in (C0, delta C, p_dc, p_ds): one product of a per-sample coefficient table with
    those four vectors gives p, v and a.

    Parameters
    ----------
    segment, tau, xi, big_t
        As ``kinematics``.
    velocity : bool
        Compute v (else it is None).

    Returns
    -------
    tuple
        p [m], v [m/s] or None, a [m/s^2], each of shape (3, n); psi [rad] and psi_dot
        [rad/s], each of shape (n,).

    """
    delta_c = segment.center1 - segment.center0
    delta_s = segment.scale1 - segment.scale0
    psi, w1, w2 = _phase(segment, tau, xi, big_t)  # psi, psi_dot, psi_ddot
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
        s, s1, s2 = segment.scale0 + delta_s * u, delta_s * u1, delta_s * u2  # s, s', s''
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
