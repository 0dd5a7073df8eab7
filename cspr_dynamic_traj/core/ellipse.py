"""
Elliptical trajectories in the sinusoid form of eq. (1) and the geometric form (App. A).

Sinusoid form: ``p = p_C + [x_A sin(psi + phi_x), y_A sin(psi + phi_y), z_A sin(psi + phi_z)]``,
so ``p_d = p_dc sin(psi) + p_ds cos(psi)`` with ``p_dc = A cos(phi)`` and ``p_ds = A sin(phi)``
(eq. 22; the suffix names the trig function of the phase). Geometric form (eq. 53):
``p = p_C + R [A cos(psi), B sin(psi), 0]`` with semi-axes ``A >= B >= 0``. Circles (A = B)
and line segments (B = 0) are ordinary values of both forms.
"""

from dataclasses import dataclass
import math
from typing import Any, Optional

import numpy as np

from .errors import InvalidInput
from .validate import array_of, finite_float, MAX_LENGTH, vector

_ROTATION_TOL = 1e-6


@dataclass(frozen=True)
class Ellipse:
    """
    An ellipse in the sinusoid form of eq. (1): centre, amplitudes >= 0 and phases.

    ``p(psi) = center + amplitude * sin(psi + phase)`` componentwise.

    Attributes
    ----------
    center : (float, float, float)
        p_C [m].
    amplitude : (float, float, float)
        x_A, y_A, z_A >= 0 [m], not all zero.
    phase : (float, float, float)
        phi_x, phi_y, phi_z [rad].

    """

    center: tuple
    amplitude: tuple
    phase: tuple

    def __post_init__(self) -> None:
        """Validate and normalise to tuples of floats."""
        center = vector('center', self.center)
        amplitude = vector('amplitude', self.amplitude)
        phase = vector('phase', self.phase)
        if np.any(amplitude < 0.0):
            raise InvalidInput('amplitude', f'got {amplitude.tolist()}',
                               'amplitudes >= 0 [m]; use phase + pi to flip a sign')
        if not np.any(amplitude > 0.0):
            raise InvalidInput('amplitude', 'all amplitudes are zero: the ellipse is a point',
                               'at least one amplitude > 0 [m]')
        object.__setattr__(self, 'center', tuple(center.tolist()))
        object.__setattr__(self, 'amplitude', tuple(amplitude.tolist()))
        object.__setattr__(self, 'phase', tuple(phase.tolist()))

    @classmethod
    def from_vectors(cls, center: Any, p_dc: Any, p_ds: Any) -> 'Ellipse':
        """
        Build from p_C and ``p_d = p_dc sin(psi) + p_ds cos(psi)`` (eq. 22).

        Parameters
        ----------
        center : array_like, shape (3,)
            p_C [m].
        p_dc, p_ds : array_like, shape (3,)
            p_{d,c} = A cos(phi), p_{d,s} = A sin(phi) componentwise [m].

        Returns
        -------
        Ellipse
            Amplitudes hypot(p_dc, p_ds) [m], phases atan2(p_ds, p_dc) [rad].

        Raises
        ------
        InvalidInput
            When a vector is malformed or both are zero.

        """
        p_dc = vector('p_dc', p_dc)
        p_ds = vector('p_ds', p_ds)
        amplitude = np.hypot(p_dc, p_ds)
        phase = np.arctan2(p_ds, p_dc)
        return cls(tuple(center), tuple(amplitude.tolist()), tuple(phase.tolist()))

    @classmethod
    def from_geometric(cls, center: Any, semi_axes: Any, normal: Any = None,
                       major_axis: Any = None, rotation: Any = None) -> 'Ellipse':
        """
        Build from the geometric form of App. A (eqs. 53-56).

        Parameters
        ----------
        center : array_like, shape (3,)
            p_C [m].
        semi_axes : array_like, shape (2,)
            [A, B] with A >= B >= 0, A > 0 [m].
        normal : array_like, shape (3,), optional
            The plane's normal (any length); with ``major_axis`` unless a circle.
        major_axis : array_like, shape (3,), optional
            A direction in the plane (projected onto it).
        rotation : array_like, shape (3, 3), optional
            Instead of normal and major_axis: the columns major, minor, normal.

        Returns
        -------
        Ellipse
            The same ellipse in the sinusoid form of eq. (1) (amplitudes and phases of
            eq. 55).

        Raises
        ------
        InvalidInput
            Naming the field: semi-axes out of order, a zero or missing normal, a major axis
            along the normal, a rotation that is not one.

        """
        return GeometricEllipse.build(center, semi_axes, normal, major_axis, rotation) \
            .to_sinusoid()

    @property
    def p_dc(self) -> np.ndarray:
        """Coefficient of sin(psi) in p_d, [x_A cos(phi_x), ...] (eq. 22)."""
        return np.array(self.amplitude) * np.cos(self.phase)

    @property
    def p_ds(self) -> np.ndarray:
        """Coefficient of cos(psi) in p_d, [x_A sin(phi_x), ...] (eq. 22)."""
        return np.array(self.amplitude) * np.sin(self.phase)

    @property
    def normal(self) -> np.ndarray:
        """n_e of eq. (22): p_ds x p_dc, normal to the ellipse's plane (zero for a segment)."""
        return np.cross(self.p_ds, self.p_dc)

    def displacement(self, psi: Any) -> np.ndarray:
        """
        Return the displacement p_d(psi) of eq. (1) from the centre.

        Parameters
        ----------
        psi : float or array_like, shape (...)
            Phases psi [rad].

        Returns
        -------
        array of shape (..., 3)
            p_d [m].

        """
        psi = np.asarray(psi, dtype=float)[..., None]
        return self.p_dc * np.sin(psi) + self.p_ds * np.cos(psi)

    def derivative(self, psi: Any) -> np.ndarray:
        """
        Return the derivative d p_d / d psi (the velocity divided by psi_dot).

        Parameters
        ----------
        psi : float or array_like, shape (...)
            Phases psi [rad].

        Returns
        -------
        array of shape (..., 3)
            d p_d / d psi [m/rad].

        """
        psi = np.asarray(psi, dtype=float)[..., None]
        return self.p_dc * np.cos(psi) - self.p_ds * np.sin(psi)

    def position(self, psi: Any) -> np.ndarray:
        """
        Return the position p(psi) = p_C + p_d(psi) of eq. (1).

        Parameters
        ----------
        psi : float or array_like, shape (...)
            Phases psi [rad].

        Returns
        -------
        array of shape (..., 3)
            p [m].

        """
        return np.array(self.center) + self.displacement(psi)

    def scaled(self, factor: float) -> 'Ellipse':
        """
        Return the same ellipse with its amplitudes multiplied by a factor F (Sec. 6.1).

        Parameters
        ----------
        factor : float
            F > 0.

        Returns
        -------
        Ellipse
            Same centre and phases, amplitudes F x_A, F y_A, F z_A [m].

        Raises
        ------
        InvalidInput
            When factor is not a finite number > 0.

        """
        factor = finite_float('factor', factor, 'a finite number > 0')
        if factor <= 0.0:
            raise InvalidInput('factor', f'got {factor}', 'a finite number > 0')
        return Ellipse(self.center, tuple(factor * a for a in self.amplitude), self.phase)

    def shifted(self, center: Any) -> 'Ellipse':
        """
        Return the same ellipse moved to another centre (Sec. 6.2).

        Parameters
        ----------
        center : array_like, shape (3,)
            The new centre p_{C,f} [m].

        Returns
        -------
        Ellipse
            Same amplitudes and phases.

        Raises
        ------
        InvalidInput
            When center is not three finite numbers.

        """
        return Ellipse(tuple(vector('center', center).tolist()), self.amplitude, self.phase)

    def to_geometric(self) -> 'GeometricEllipse':
        """Return the principal axes, semi-axes [m] and offset psi0 (App. A backwards)."""
        return GeometricEllipse.from_sinusoid(self)

    def to_dict(self) -> dict:
        """Plain-data form for reports."""
        return {'center': list(self.center), 'amplitude': list(self.amplitude),
                'phase': list(self.phase)}


@dataclass(frozen=True)
class GeometricEllipse:
    """
    Geometric form: centre, semi-axes A >= B >= 0 and rotation R = [major, minor, normal].

    ``psi0`` relates the parameters: the sinusoid form at psi equals the geometric form at
    ``psi - psi0``.

    Attributes
    ----------
    center : array of shape (3,)
        p_C [m].
    semi_major, semi_minor : float
        A >= B >= 0 [m] (eq. 53).
    rotation : array of shape (3, 3)
        R of App. A: columns major axis, minor axis, normal (unit vectors).
    psi0 : float
        The parameter offset [rad].

    """

    center: np.ndarray
    semi_major: float
    semi_minor: float
    rotation: np.ndarray
    psi0: float = 0.0

    @classmethod
    def build(cls, center: Any, semi_axes: Any, normal: Any = None, major_axis: Any = None,
              rotation: Any = None) -> 'GeometricEllipse':
        """
        Validate the user's geometric form: a rotation, or a normal plus a major axis.

        The parameters are ``Ellipse.from_geometric``'s.

        Returns
        -------
        GeometricEllipse
            With psi0 = 0.

        Raises
        ------
        InvalidInput
            Naming the field, as ``Ellipse.from_geometric``.

        """
        center = vector('center', center)
        axes = vector('semi_axes', semi_axes, 2)
        big, small = float(axes[0]), float(axes[1])
        if small < 0.0 or big < small or big <= 0.0:
            raise InvalidInput('semi_axes', f'got {axes.tolist()}',
                               '[A, B] with A >= B >= 0, A > 0')
        if rotation is not None:
            if normal is not None or major_axis is not None:
                raise InvalidInput('rotation', 'given together with normal/major_axis',
                                   'either rotation, or normal with major_axis')
            return cls(center, big, small, _check_rotation(rotation))
        if normal is None:
            raise InvalidInput('normal', 'missing', 'a unit normal [nx, ny, nz] or a rotation')
        return cls(center, big, small, _rotation_from_axes(normal, major_axis, big == small))

    @classmethod
    def from_sinusoid(cls, ellipse: Ellipse) -> 'GeometricEllipse':
        """
        Return the principal axes of p_d = p_dc sin(psi) + p_ds cos(psi) (App. A backwards).

        Parameters
        ----------
        ellipse : Ellipse
            The sinusoid form.

        Returns
        -------
        GeometricEllipse
            Semi-axes [m], rotation and psi0 [rad], where |p_d| is largest.

        """
        u, v = ellipse.p_dc, ellipse.p_ds
        psi0 = 0.5 * math.atan2(2.0 * float(u @ v), float(v @ v - u @ u))
        major = ellipse.displacement(psi0)
        minor = ellipse.displacement(psi0 + 0.5 * math.pi)
        big, small = float(np.linalg.norm(major)), float(np.linalg.norm(minor))
        x_axis = major / big
        if small > 1e-12 * big:
            y_axis = minor / small
        else:
            y_axis = _any_perpendicular(x_axis)
            small = 0.0
        rotation = np.column_stack([x_axis, y_axis, np.cross(x_axis, y_axis)])
        return cls(np.array(ellipse.center), big, small, rotation, psi0)

    @property
    def normal(self) -> np.ndarray:
        """Return the unit normal of the ellipse plane."""
        return self.rotation[:, 2]

    @property
    def major_axis(self) -> np.ndarray:
        """Return the unit direction of the major axis."""
        return self.rotation[:, 0]

    def to_sinusoid(self) -> Ellipse:
        """Return the sinusoid form: amplitudes and phases of eq. (55) (Ellipse)."""
        rot = _rotate_parameter(self.rotation, self.semi_major, self.semi_minor, self.psi0)
        return Ellipse.from_vectors(self.center, rot[1], rot[0])

    def to_dict(self) -> dict:
        """Plain-data form for reports."""
        return {'center': self.center.tolist(), 'semi_axes': [self.semi_major, self.semi_minor],
                'normal': self.normal.tolist(), 'major_axis': self.major_axis.tolist(),
                'psi0': self.psi0}


def _rotate_parameter(rotation: np.ndarray, big: float, small: float, psi0: float) -> tuple:
    """Cos and sin coefficients of p_d(psi) = R [A cos(psi - psi0), B sin(psi - psi0), 0]."""
    ax, ay = big * rotation[:, 0], small * rotation[:, 1]
    c, s = math.cos(psi0), math.sin(psi0)
    # A cos(psi - psi0) = A (cos psi c + sin psi s); B sin(psi - psi0) = B (sin psi c - cos psi s)
    cos_coef = ax * c - ay * s
    sin_coef = ax * s + ay * c
    return cos_coef, sin_coef


def _check_rotation(rotation: Any) -> np.ndarray:
    """Return rotation as a (3, 3) array, refusing one that is not orthonormal with det +1."""
    rot = array_of('rotation', rotation, (3, 3), 'a 3x3 rotation matrix (orthonormal, det +1)')
    if (np.max(np.abs(rot.T @ rot - np.eye(3))) > _ROTATION_TOL
            or abs(np.linalg.det(rot) - 1.0) > _ROTATION_TOL):
        raise InvalidInput('rotation', 'not orthonormal with det +1',
                           'a 3x3 rotation matrix whose columns are major, minor, normal')
    return rot


def _rotation_from_axes(normal: Any, major_axis: Any, circle: bool) -> np.ndarray:
    """Return R = [major, minor, normal] (App. A) from a normal and a major axis."""
    n = _direction(vector('normal', normal))
    if n is None:
        raise InvalidInput('normal', 'zero vector', 'a non-zero normal [nx, ny, nz]')
    if major_axis is None:
        if not circle:
            raise InvalidInput('major_axis', 'missing', 'a direction in the ellipse plane '
                               '(may be omitted only for a circle, A == B)')
        x_axis = _any_perpendicular(n)
    else:
        x = _direction(vector('major_axis', major_axis))
        if x is None:
            raise InvalidInput('major_axis', 'zero vector', 'a direction in the ellipse plane')
        x = x - (x @ n) * n
        length = float(np.linalg.norm(x))
        if length <= 1e-9:
            raise InvalidInput('major_axis', 'parallel to the normal',
                               'a direction in the ellipse plane, not along the normal')
        x_axis = x / length
    return np.column_stack([x_axis, np.cross(n, x_axis), n])


def _direction(v: np.ndarray) -> Optional[np.ndarray]:
    """Return v as a unit vector, or None if it is zero; any finite scale (1e-300, 1e308)."""
    big = float(np.max(np.abs(v)))
    if big == 0.0:
        return None
    v = v / big  # the largest component is now +-1: the norm neither overflows nor underflows
    return v / float(np.linalg.norm(v))


def _any_perpendicular(n: np.ndarray) -> np.ndarray:
    """Return a unit vector perpendicular to n, chosen deterministically."""
    trial = np.eye(3)[int(np.argmin(np.abs(n)))]
    x = np.cross(n, trial)
    return x / np.linalg.norm(x)


def ellipse_from_mapping(data: Any, field: str = 'ellipse') -> Ellipse:
    """
    Build an Ellipse from a request mapping in either form (msg_docs/requests.md).

    Parameters
    ----------
    data : dict
        ``center``, ``amplitude``, ``phase`` (eq. 1), or ``center``, ``semi_axes``, ``normal``,
        ``major_axis`` | ``rotation`` (App. A); lengths within +-MAX_LENGTH [m].
    field : str
        The request key, prefixed to every field named in an error.

    Raises
    ------
    InvalidInput
        Naming the field (``ellipse.semi_axes``) and what is accepted.

    Returns
    -------
    Ellipse
        In the sinusoid form of eq. (1).

    """
    if not isinstance(data, dict):
        raise InvalidInput(field, f'got {type(data).__name__}', 'a mapping with center and '
                           'amplitude/phase, or center and semi_axes/normal[/major_axis]')
    keys = set(data)
    sinusoid = {'center', 'amplitude', 'phase'}
    geometric = {'center', 'semi_axes', 'normal', 'major_axis', 'rotation'}
    if 'amplitude' in keys or 'phase' in keys:
        _require(field, data, sinusoid, sinusoid)
        return _field_errors(field, lambda: _within_reach(data, ('center', 'amplitude')) or
                             Ellipse(data['center'], data['amplitude'], data['phase']))
    if 'semi_axes' in keys:
        _require(field, data, {'center', 'semi_axes'}, geometric)
        return _field_errors(field, lambda: _within_reach(data, ('center', 'semi_axes')) or
                             Ellipse.from_geometric(data['center'], data['semi_axes'],
                                                    data.get('normal'), data.get('major_axis'),
                                                    data.get('rotation')))
    raise InvalidInput(field, f'has keys {sorted(keys, key=str)}', 'center, amplitude, phase '
                       '(eq. 1) or center, semi_axes, normal, major_axis | rotation (App. A)')


def _within_reach(data: dict, keys: tuple) -> None:
    """Refuse a requested centre or size beyond MAX_LENGTH (see core/validate.py)."""
    for key in keys:
        vector(key, data[key], 2 if key == 'semi_axes' else 3, limit=MAX_LENGTH)


def _require(field: str, data: dict, needed: set, allowed: set) -> None:
    """Refuse a mapping missing a needed key or holding one not allowed."""
    missing = sorted(needed - set(data))
    if missing:
        raise InvalidInput(f'{field}.{missing[0]}', 'missing', 'see msg_docs/requests.md')
    extra = sorted(set(data) - allowed, key=str)  # YAML keys may be numbers or null
    if extra:
        raise InvalidInput(f'{field}.{extra[0]}', 'unknown key', ', '.join(sorted(allowed)))


def _field_errors(field: str, build: Any) -> Ellipse:
    """Return build(), prefixing field to the field an InvalidInput names."""
    try:
        return build()
    except InvalidInput as err:
        raise InvalidInput(f'{field}.{err.field}', err.problem, err.accepted) from None
