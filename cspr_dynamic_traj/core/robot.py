"""
The robot: three cable anchors, a point-mass end effector, gravity and actuator limits.

Frames follow REP 103: z up, SI units, gravity (0, 0, -g). Anchors may be given in any
order and at any heights; the orientation the paper assumes for eq. (13) (det M < 0) is
handled here through ``sigma``, the sign of the anchor triangle's upward normal.
"""

from dataclasses import dataclass
import math
from typing import Any, Tuple

import numpy as np

from .errors import InvalidInput
from .validate import array_of, finite_float, MAX_LENGTH, positive_float

Vec = Tuple[float, float, float]

# Cyclic cable triples (i, j, k): nu_i = (a_j - p) x (a_k - p).
CYCLIC = ((0, 1, 2), (1, 2, 0), (2, 0, 1))

# The anchor triangle must have an area above this fraction of its squared size, and its
# plane must be tilted less than acos(1e-6) from horizontal, else there is no workspace.
_COLLINEAR_TOL = 1e-9
_VERTICAL_TOL = 1e-6
# Beyond these m g overflows, or its products with lengths do: no plan would mean anything.
MAX_MASS = 1e9  # kg
MAX_GRAVITY = 1e6  # m/s^2
# The end-effector acceleration limit every plan keeps unless a robot sets its own: 5 g is
# far above what the paper's ellipses need (Fig. 2 at omega_max: 8.8 m/s^2) and far below the
# near-impulsive transitions a planner with no limit finds (1500 m/s^2 in 1 ms).
DEFAULT_ACCEL_MAX = 50.0  # m/s^2


@dataclass(frozen=True)
class Limits:
    """
    Actuator limits beyond the paper.

    The defaults are the paper's ideal robot (taut cables, no tension or speed limit) with
    one exception: the end-effector acceleration |p_ddot| is bounded by DEFAULT_ACCEL_MAX, so
    no plan asks the drive for a near-impulsive motion.

    Attributes
    ----------
    tension_min : float
        The least tension every cable keeps [N], >= 0 (0: taut, the paper's tau_i > 0).
    tension_max : float
        The largest tension [N], > tension_min; inf (or 0, None on input) for no limit.
    cable_speed_max : float
        The largest |d rho_i / dt| [m/s]; inf for no limit.
    accel_max : float
        The largest |p_ddot| [m/s^2]; inf for no limit.

    Raises
    ------
    InvalidInput
        Naming the field out of range.

    """

    tension_min: float = 0.0
    tension_max: float = math.inf
    cable_speed_max: float = math.inf
    accel_max: float = DEFAULT_ACCEL_MAX

    def __post_init__(self) -> None:
        """Validate: 0 <= tension_min < tension_max, cable_speed_max > 0, accel_max > 0."""
        tmin = finite_float('tension_min', self.tension_min, 'a finite number >= 0 [N]')
        if tmin < 0.0:
            raise InvalidInput('tension_min', f'got {tmin}', 'a finite number >= 0 [N]')
        tmax = _limit('tension_max', self.tension_max)
        if tmax <= tmin:
            raise InvalidInput('tension_max', f'got {tmax} <= tension_min {tmin}',
                               'a number > tension_min [N], or inf / 0 for no limit')
        vmax = _limit('cable_speed_max', self.cable_speed_max)
        amax = _limit('accel_max', self.accel_max)
        object.__setattr__(self, 'tension_min', tmin)
        object.__setattr__(self, 'tension_max', tmax)
        object.__setattr__(self, 'cable_speed_max', vmax)
        object.__setattr__(self, 'accel_max', amax)

    @property
    def active(self) -> bool:
        """Whether any limit differs from the paper's ideal robot."""
        return (self.tension_min > 0.0 or math.isfinite(self.tension_max)
                or math.isfinite(self.cable_speed_max) or math.isfinite(self.accel_max))

    @property
    def numerical(self) -> bool:
        """Whether a limit binds that has no closed form on an ellipse (tensions, speeds)."""
        return (self.tension_min > 0.0 or math.isfinite(self.tension_max)
                or math.isfinite(self.cable_speed_max))


def _limit(field: str, value: Any) -> float:
    """Parse an upper limit: positive, with inf, None or 0 meaning no limit."""
    if value is None:
        return math.inf
    if isinstance(value, (bool, str, bytes)):
        raise InvalidInput(field, f'got {value!r:.80}', 'a number > 0, or inf / 0 for no limit')
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InvalidInput(field, f'got {value!r:.80}',
                           'a number > 0, or inf / 0 for no limit') from None
    if math.isnan(number) or number < 0.0 or number == -math.inf:
        raise InvalidInput(field, f'got {number}', 'a number > 0, or inf / 0 for no limit')
    return math.inf if number == 0.0 else number


def _bounded(field: str, value: Any, limit: float, unit: str) -> float:
    """Parse a number in (0, limit]."""
    number = positive_float(field, value)
    if number > limit:
        raise InvalidInput(field, f'got {number:g}', f'a number in (0, {limit:g}] [{unit}]')
    return number


class Robot:
    """
    A three-cable suspended robot with a point-mass end effector (paper Sec. 2).

    Parameters
    ----------
    anchors : array_like, shape (3, 3)
        The cable exit points a_1, a_2, a_3 row by row [m], in any order and at any heights
        (z up, REP 103), within +-MAX_LENGTH.
    mass : float
        The end effector's mass m [kg], in (0, MAX_MASS].
    gravity : float
        g [m/s^2], in (0, MAX_GRAVITY]; gravity is (0, 0, -g).
    limits : Limits
        The actuator limits beyond the paper.

    Raises
    ------
    InvalidInput
        Naming the field: anchors collinear, or their plane vertical (no static workspace),
        mass or gravity out of range.

    """

    __slots__ = ('anchors', 'mass', 'gravity', 'limits', 'a', 'b', 'normal', 'normal_norm',
                 'sigma', 'n_up')

    def __init__(self, anchors: Any, mass: Any = 1.0, gravity: Any = 9.81,
                 limits: Limits = Limits()) -> None:
        accepted = 'three anchor points [[x, y, z], [x, y, z], [x, y, z]] in metres'
        a = array_of('anchors', anchors, (3, 3), f'{accepted}, within +-{MAX_LENGTH:g}',
                     MAX_LENGTH)
        self.mass = _bounded('mass', mass, MAX_MASS, 'kg')
        self.gravity = _bounded('gravity', gravity, MAX_GRAVITY, 'm/s^2')
        if not isinstance(limits, Limits):
            raise InvalidInput('limits', f'got {type(limits).__name__}', 'a Limits object')
        self.limits = limits
        normal = np.cross(a[1] - a[0], a[2] - a[0])
        size = max(np.max(np.linalg.norm(a - a.mean(axis=0), axis=1)), 1e-300)
        norm = float(np.linalg.norm(normal))
        if norm <= _COLLINEAR_TOL * size * size:
            raise InvalidInput('anchors', 'the three anchors are collinear or coincident',
                               'three anchors spanning a triangle')
        if abs(normal[2]) <= _VERTICAL_TOL * norm:
            raise InvalidInput('anchors', 'the anchor plane is vertical: no static workspace',
                               'anchors whose triangle has a non-zero horizontal projection')
        self.anchors = a
        self.a = tuple(tuple(float(x) for x in row) for row in a)
        self.b = tuple(_sub(self.a[k], self.a[j]) for _, j, k in CYCLIC)
        self.normal = tuple(float(x) for x in normal)
        self.normal_norm = norm
        self.sigma = 1.0 if normal[2] > 0.0 else -1.0
        self.n_up = tuple(self.sigma * x for x in self.normal)

    @property
    def gravity_vector(self) -> np.ndarray:
        """Gravity acceleration (0, 0, -g) in m/s^2, REP 103."""
        return np.array([0.0, 0.0, -self.gravity])

    def with_limits(self, limits: Limits) -> 'Robot':
        """
        Return the same robot with other limits.

        Parameters
        ----------
        limits : Limits
            The new limits.

        Returns
        -------
        Robot
            Same anchors [m], mass [kg] and gravity [m/s^2].

        """
        return Robot(self.anchors, self.mass, self.gravity, limits)

    def height_above_plane(self, p: Any) -> np.ndarray:
        """
        Return the signed height of points above the anchor plane Pi (eq. 8).

        Parameters
        ----------
        p : array_like, shape (..., 3)
            Points [m].

        Returns
        -------
        array of shape (...)
            Heights [m] along the plane's upward unit normal (< 0 below).

        """
        p = np.asarray(p, dtype=float)
        return (p - self.anchors[0]) @ np.array(self.n_up) / self.normal_norm

    def static_lambda_z(self, p: Any) -> np.ndarray:
        """
        Return lambda_zi of eq. (4), oriented z up, with p in place of the centre C.

        All three > 0 with p below the plane is the static equilibrium workspace (Sec. 3).

        Parameters
        ----------
        p : array_like, shape (..., 3)
            Points [m].

        Returns
        -------
        array of shape (..., 3)
            lambda_z1..3 [m^2].

        """
        p = np.asarray(p, dtype=float)
        a = self.anchors
        lam = np.stack([np.cross(a[j] - p, a[k] - p) for _, j, k in CYCLIC], axis=-2)
        return self.sigma * lam[..., 2]

    def in_static_workspace(self, p: Any) -> np.ndarray:
        """
        Return whether points are in the static equilibrium workspace (Sec. 3).

        Parameters
        ----------
        p : array_like, shape (..., 3)
            Points [m].

        Returns
        -------
        array of bool, shape (...)
            Below the anchor plane with every lambda_zi > 0.

        """
        below = self.height_above_plane(p) < 0.0
        return below & np.all(self.static_lambda_z(p) > 0.0, axis=-1)

    def static_tensions(self, p: Any) -> np.ndarray:
        """
        Return the tensions holding the mass at rest at p (eq. 7 with p_ddot = 0).

        Parameters
        ----------
        p : array_like, shape (3,)
            The rest point [m].

        Returns
        -------
        array of shape (3,)
            tau_1..3 [N]; negative where a cable would have to push.

        """
        p = np.asarray(p, dtype=float)
        u = self.anchors - p
        u = u / np.linalg.norm(u, axis=1, keepdims=True)
        return np.linalg.solve(u.T, -self.mass * self.gravity_vector)

    def to_dict(self) -> dict:
        """Return the robot as plain data: anchors [m], mass [kg], gravity [m/s^2], limits."""
        limits = self.limits
        return {
            'anchors': self.anchors.tolist(), 'mass': self.mass, 'gravity': self.gravity,
            'tension_min': limits.tension_min,
            'tension_max': None if math.isinf(limits.tension_max) else limits.tension_max,
            'cable_speed_max': (None if math.isinf(limits.cable_speed_max)
                                else limits.cable_speed_max),
            'accel_max': None if math.isinf(limits.accel_max) else limits.accel_max,
        }

    def __repr__(self) -> str:
        """Readable form."""
        return f'Robot(anchors={self.anchors.tolist()}, mass={self.mass}, ' \
               f'gravity={self.gravity}, limits={self.limits})'


def _sub(u: Vec, v: Vec) -> Vec:
    """Return u - v for 3-tuples."""
    return (u[0] - v[0], u[1] - v[1], u[2] - v[2])


def default_rest_position(anchors: Any) -> np.ndarray:
    """
    Return the rest point both nodes assume by default [m], shape (3,).

    Under the anchors' centroid, 1 m below the lowest anchor: a point every sane robot can
    hold at rest (the generator's ``rest_position`` and the simulator's ``initial_position``
    default to it, so a fresh pair agrees on where the robot is).

    Parameters
    ----------
    anchors : array_like, shape (3, 3)
        The anchors a_i row by row [m] (z up).

    Returns
    -------
    array of shape (3,)
        The rest point [m].

    """
    anchors = np.asarray(anchors, dtype=float)
    point = anchors.mean(axis=0)
    point[2] = anchors[:, 2].min() - 1.0
    return point
