"""
Normalised motion laws for the transition planner (Mottola, Gosselin, Carricato, 2018).

Two families share one interface (``MotionLaw``), defined on a normalised abscissa in [0, 1]
with a unit rise:

* amplitude/centre laws U(xi) (paper Sec. 6.1, eq. 33): polynomials with U(0) = 0, U(1) = 1 and
  V = U', W = U'' zero at both ends (``QUINTIC``, ``SEPTIC``, registry ``LAWS``);
* frequency-change laws for psi_dot (paper Sec. 5): the same polynomials, or the linear law with
  parabolic blends (``LinearParabolicBlendLaw``), whose derivative (the psi_ddot shape) is a
  trapezoid, so psi_dot is C1 and psi_ddot vanishes at both ends.

Outside [0, 1] every law is continued by its end states (u = 0 before, u = 1 after, all
derivatives zero), and ``integral`` is continued consistently, so motions built on top of a law
need no special cases at the ends of the transition.

The extrema (``v_e``, ``w_e``, ``uv_e``, ``w_min``, ``w_max``) are exact: for the polynomial laws
they come from the real roots of the derivative polynomial, built with rational arithmetic; for
the blend law they are closed forms in the blend fraction.
"""

from fractions import Fraction
import math
from typing import Protocol, Sequence

import numpy as np
from numpy.polynomial import polynomial as npoly
import numpy.typing as npt

FloatOrArray = float | np.ndarray
Poly = tuple[Fraction, ...]

DEFAULT_BLEND = 0.25
LSPB_NAME = 'lspb'
# The one default of every planner, node and command: quintic for ramps, rescales and shifts,
# and for frequency changes too (LSPB's jerk steps ring an elastic cable; see interfaces.md).
DEFAULT_LAW = 'quintic'
DEFAULT_FREQUENCY_LAW = 'quintic'

# A polynomial root is taken as real below this imaginary part; keeping a spurious candidate only
# costs one extra evaluation, missing a real one would understate a peak.
_IMAG_TOL = 1e-6


class UnknownLawError(ValueError):
    """Raised when a motion law name is not in the registry."""


class MotionLaw(Protocol):
    """
    Normalised law on [0, 1] with unit rise, constant outside [0, 1].

    Every method takes xi = t / T (dimensionless, float or array) and returns a float for a
    scalar, an array of xi's shape otherwise; derivatives are with respect to xi.

    Attributes
    ----------
    name : str
        The registry name.
    v_e, w_e, uv_e : float
        V_e = max |V|, W_e = max |W| and (UV)_e = max |U V| on [0, 1] (before eq. 38).
    w_min, w_max : float
        W_min < 0 and W_max > 0, the extrema of W on [0, 1] (eq. 47).
    integral_total : float
        The integral of U over [0, 1].

    """

    name: str
    v_e: float
    w_e: float
    uv_e: float
    w_min: float
    w_max: float
    integral_total: float

    def u(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return U(xi): 0 before the interval, 1 after it."""

    def v(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return V = dU/dxi (0 outside [0, 1])."""

    def w(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return W = d2U/dxi2 (0 outside [0, 1])."""

    def j(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return d3U/dxi3 (0 outside [0, 1])."""

    def integral(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return the integral of U from 0 to xi, continued with slope 1 after xi = 1."""


# --------------------------------------------------------------------------- input validation

def _finite_scalar(value: object, what: str) -> float:
    """Return value as a finite float, or raise ValueError naming what."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{what} must be a finite number, got {value!r}') from None
    if not math.isfinite(number):
        raise ValueError(f'{what} must be a finite number, got {value!r}')
    return number


def _finite_array(values: npt.ArrayLike, what: str) -> np.ndarray:
    """Return values as a float array, or raise ValueError naming what if any is not finite."""
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{what} must be finite numbers, got {values!r}') from None
    bad = np.count_nonzero(~np.isfinite(array))
    if bad:
        raise ValueError(f'{what} must be finite numbers, got {bad} non-finite value(s)')
    return array


def _output(values: np.ndarray) -> FloatOrArray:
    """Return a float for a 0-d array (callers doing scalar maths), else the array."""
    values = np.asarray(values, dtype=float)
    return float(values) if values.ndim == 0 else values


# ----------------------------------------------------------------- exact polynomial arithmetic

def _trim(poly: Sequence[Fraction]) -> Poly:
    """Return the polynomial (ascending powers) without its trailing zero coefficients."""
    coefficients = list(poly)
    while len(coefficients) > 1 and coefficients[-1] == 0:
        coefficients.pop()
    return tuple(coefficients) if coefficients else (Fraction(0),)


def _derivative(poly: Poly) -> Poly:
    """Return the derivative of a polynomial in ascending powers."""
    return _trim([k * poly[k] for k in range(1, len(poly))])


def _antiderivative(poly: Poly) -> Poly:
    """Return the antiderivative vanishing at 0 of a polynomial in ascending powers."""
    return _trim([Fraction(0)] + [c / (k + 1) for k, c in enumerate(poly)])


def _product(p: Poly, q: Poly) -> Poly:
    """Return the product of two polynomials in ascending powers."""
    result = [Fraction(0)] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for k, b in enumerate(q):
            result[i + k] += a * b
    return _trim(result)


def _value(poly: Poly, x: Fraction) -> Fraction:
    """Return poly(x) exactly (Horner)."""
    result = Fraction(0)
    for coefficient in reversed(poly):
        result = result * x + coefficient
    return result


def _divide_by_x_minus_one(poly: Poly) -> Poly:
    """Return poly / (x - 1) by synthetic division; the caller guarantees poly(1) == 0."""
    quotient = []
    carry = Fraction(0)
    for coefficient in reversed(poly[1:]):
        carry += coefficient
        quotient.append(carry)
    return _trim(quotient[::-1])


def _deflate_unit_interval_ends(poly: Poly) -> Poly:
    """Remove the factors x and (1 - x), whose multiple roots would spoil the eigen-solver."""
    coefficients = list(poly)
    while len(coefficients) > 1 and coefficients[0] == 0:
        coefficients.pop(0)
    reduced = _trim(coefficients)
    while len(reduced) > 1 and sum(reduced) == 0:
        reduced = _divide_by_x_minus_one(reduced)
    return reduced


def _interior_roots(poly: Poly) -> list[float]:
    """Return the real roots of poly strictly inside (0, 1)."""
    reduced = _deflate_unit_interval_ends(poly)
    if len(reduced) < 2:
        return []
    roots = npoly.polyroots([float(c) for c in reduced])
    real = roots[np.abs(roots.imag) <= _IMAG_TOL].real
    return [float(r) for r in real if 0.0 < r < 1.0]


def _range_on_unit_interval(poly: Poly) -> tuple[float, float]:
    """Exact min and max of poly on [0, 1]: ends plus the roots of its derivative."""
    candidates = [0.0, 1.0] + _interior_roots(_derivative(poly))
    values = [float(_value(poly, Fraction(x))) for x in candidates]
    return min(values), max(values)


def _abs_max_on_unit_interval(poly: Poly) -> float:
    """Return max |poly| on [0, 1]."""
    low, high = _range_on_unit_interval(poly)
    return max(abs(low), abs(high))


def _powers(x: np.ndarray, count: int) -> np.ndarray:
    """Rows 1, x, x^2, ... x^(count - 1), shape (count, n): faster than np.vander."""
    out = np.empty((count, x.size))
    out[0] = 1.0
    out[1] = x
    for k in range(2, count):
        np.multiply(out[k - 1], x, out=out[k])
    return out


# ---------------------------------------------------------------------------- polynomial laws

class PolynomialLaw:
    """
    Polynomial law U(xi) rising from 0 to 1 with V and W zero at both ends (eq. 33).

    Parameters
    ----------
    name : str
        The registry name.
    coefficients : sequence of int or Fraction
        U's coefficients in ascending powers of xi.

    Raises
    ------
    ValueError
        When U misses eq. (33)'s boundary conditions or is not monotone on [0, 1].

    """

    def __init__(self, name: str, coefficients: Sequence[int | Fraction]) -> None:
        """Build the law from its coefficients in ascending powers of xi (exact rationals)."""
        self.name = name
        self.coefficients = _trim([Fraction(c) for c in coefficients])
        u_poly = self.coefficients
        v_poly = _derivative(u_poly)
        w_poly = _derivative(v_poly)
        self._check_shape(u_poly, v_poly, w_poly)
        self._polys = (u_poly, v_poly, w_poly, _derivative(w_poly), _antiderivative(u_poly))
        self._floats = tuple(np.array([float(c) for c in p]) for p in self._polys)
        self.v_e = _abs_max_on_unit_interval(v_poly)
        self.w_min, self.w_max = _range_on_unit_interval(w_poly)
        self.w_e = max(-self.w_min, self.w_max)
        self.uv_e = _abs_max_on_unit_interval(_product(u_poly, v_poly))
        self.integral_total = float(_value(self._polys[4], Fraction(1)))
        self._table = np.zeros((len(self._polys[4]), 4))
        for row, poly in enumerate((u_poly, v_poly, w_poly, self._polys[4])):
            self._table[:len(poly), row] = [float(c) for c in poly]

    def table(self, xi: np.ndarray) -> np.ndarray:
        """
        Return U, V, W and the integral of U at once, unchecked (fast).

        Parameters
        ----------
        xi : array
            n abscissae in [0, 1] (not checked, not continued outside).

        Returns
        -------
        array of shape (n, 4)
            Columns U, V, W and the integral of U.

        """
        return (self._table.T @ _powers(np.ravel(xi), self._table.shape[0])).T

    def _check_shape(self, u_poly: Poly, v_poly: Poly, w_poly: Poly) -> None:
        """Refuse a U missing eq. (33)'s boundary conditions or not monotone increasing."""
        zero, one = Fraction(0), Fraction(1)
        ends_ok = _value(u_poly, zero) == 0 and _value(u_poly, one) == 1 and all(
            _value(p, x) == 0 for p in (v_poly, w_poly) for x in (zero, one))
        if not ends_ok:
            raise ValueError(
                f'law {self.name!r}: need U(0)=0, U(1)=1 and V, W zero at both ends')
        if _range_on_unit_interval(v_poly)[0] < -1e-12:
            raise ValueError(f'law {self.name!r}: U must be monotone increasing on [0, 1]')

    def __repr__(self) -> str:
        """Return PolynomialLaw('name')."""
        return f'PolynomialLaw({self.name!r})'

    def _evaluate(self, index: int, xi: npt.ArrayLike, flat_outside: bool) -> FloatOrArray:
        """Return polynomial index (U, V, W, d3U, integral) at xi, clipped to [0, 1]."""
        x = _finite_array(xi, 'xi')
        values = npoly.polyval(np.clip(x, 0.0, 1.0), self._floats[index])
        if flat_outside:
            values = np.where((x < 0.0) | (x > 1.0), 0.0, values)
        return _output(values)

    def u(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return U(xi); 0 before the interval, 1 after it."""
        return self._evaluate(0, xi, flat_outside=False)

    def v(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return V = dU/dxi."""
        return self._evaluate(1, xi, flat_outside=True)

    def w(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return W = d2U/dxi2."""
        return self._evaluate(2, xi, flat_outside=True)

    def j(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return d3U/dxi3 (zero outside [0, 1], so it jumps at the ends)."""
        return self._evaluate(3, xi, flat_outside=True)

    def integral(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return the integral of U from 0 to xi, continued with slope 1 after xi = 1."""
        x = _finite_array(xi, 'xi')
        inside = npoly.polyval(np.clip(x, 0.0, 1.0), self._floats[4])
        return _output(inside + np.maximum(x - 1.0, 0.0))


QUINTIC = PolynomialLaw('quintic', (0, 0, 0, 10, -15, 6))
SEPTIC = PolynomialLaw('septic', (0, 0, 0, 0, 35, -84, 70, -20))

LAWS = {'quintic': QUINTIC, 'septic': SEPTIC}


def get_law(name: str) -> PolynomialLaw:
    """
    Return the amplitude/centre law U(xi) registered under name (``LAWS``: quintic, septic).

    Parameters
    ----------
    name : str
        'quintic' or 'septic'.

    Returns
    -------
    PolynomialLaw
        U(xi) meeting eq. (33).

    Raises
    ------
    UnknownLawError
        Naming what is accepted.

    """
    if not isinstance(name, str) or name not in LAWS:
        raise UnknownLawError(
            f'unknown motion law {name!r}; accepted: {", ".join(sorted(LAWS))}')
    return LAWS[name]


# ------------------------------------------------------------------- linear law, parabolic blends

class LinearParabolicBlendLaw:
    """
    Linear law with parabolic blends (Sec. 5): u' is a trapezoid, ramping over `blend`.

    Parameters
    ----------
    blend : float
        The fraction of the interval spent ramping u' at each end, in (0, 0.5].

    Raises
    ------
    ValueError
        When blend is outside (0, 0.5].

    """

    name = LSPB_NAME

    def __init__(self, blend: float = DEFAULT_BLEND) -> None:
        """Build the law; blend is the fraction of the interval spent ramping u' at each end."""
        b = _finite_scalar(blend, 'blend')
        if not 0.0 < b <= 0.5:
            raise ValueError(f'blend must be in (0, 0.5], got {b!r}')
        self.blend = b
        # Unit area under a trapezoid of height v_e, top (1 - 2b) and base 1.
        self.v_e = 1.0 / (1.0 - b)
        self.w_e = self.v_e / b
        self.w_max = self.w_e
        self.w_min = -self.w_e
        self.uv_e = self._uv_peak()
        self.integral_total = 0.5
        self._piece_table = self._pieces_in_powers()

    def _uv_peak(self) -> float:
        """Return (UV)_e = max u v on [0, 1] in closed form."""
        # u*v only decreases where v does: on the last blend, with r = 1 - s, it is
        # (v_e r / b)(1 - v_e r^2 / (2 b)), stationary at r^2 = 2 b / (3 v_e).
        b, v_e = self.blend, self.v_e
        r_star = math.sqrt(2.0 * b / (3.0 * v_e))
        if r_star < b:
            return 2.0 * v_e * r_star / (3.0 * b)
        return v_e * (1.0 - 0.5 * v_e * b)

    def __repr__(self) -> str:
        """Return LinearParabolicBlendLaw(blend=b)."""
        return f'LinearParabolicBlendLaw(blend={self.blend!r})'

    def _pieces(self, xi: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return xi checked, s = xi clipped to [0, 1] and r = 1 - s."""
        x = _finite_array(xi, 'xi')
        s = np.clip(x, 0.0, 1.0)
        return x, s, 1.0 - s

    def _select(self, s: np.ndarray, head, mid, tail) -> np.ndarray:
        """Return head on the first blend, mid on the line, tail on the last blend."""
        return np.select([s < self.blend, s <= 1.0 - self.blend], [head, mid], tail)

    def u(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return u, parabolic then linear then parabolic; 0 before and 1 after [0, 1]."""
        _, s, r = self._pieces(xi)
        k = self.v_e / (2.0 * self.blend)
        head = k * s * s
        mid = self.v_e * (s - 0.5 * self.blend)
        tail = 1.0 - k * r * r
        return _output(self._select(s, head, mid, tail))

    def v(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return v = du/ds, the trapezoidal (continuous) shape of psi_ddot."""
        _, s, r = self._pieces(xi)
        slope = self.v_e / self.blend
        return _output(self._select(s, slope * s, np.full_like(s, self.v_e), slope * r))

    def w(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return w = dv/ds: +w_e, 0, -w_e (piecewise constant; 0 outside [0, 1])."""
        x, s, _ = self._pieces(xi)
        values = np.select([s < self.blend, s > 1.0 - self.blend], [self.w_e, -self.w_e], 0.0)
        return _output(np.where((x < 0.0) | (x > 1.0), 0.0, values))

    def j(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return dw/ds, zero wherever defined (impulses at the blend joints are not sampled)."""
        x, _, _ = self._pieces(xi)
        return _output(np.zeros_like(x))

    def table(self, xi: np.ndarray) -> np.ndarray:
        """
        Return u, v, w and the integral at once, in one pass (fast).

        Parameters
        ----------
        xi : array
            n abscissae (clipped to [0, 1]).

        Returns
        -------
        array of shape (n, 4)
            Columns u, v, w and the integral of u.

        """
        s = np.minimum(np.maximum(np.ravel(xi), 0.0), 1.0)
        tail = s > 1.0 - self.blend
        # The last blend is a cubic in r = 1 - s: u(1) = 1 and v(1) = 0 stay exact there.
        values = self._piece_table.T @ _powers(np.where(tail, 1.0 - s, s), 4)
        return np.where(s < self.blend, values[0:4],
                        np.where(tail, values[8:12], values[4:8])).T

    def _pieces_in_powers(self) -> np.ndarray:
        """(4, 12): per piece (head, line, tail), u, v, w and the integral as cubics."""
        b, v_e, w_e = self.blend, self.v_e, self.w_e
        k, c = v_e / (2.0 * b), v_e / (6.0 * b)
        head = [[0.0, 0.0, k, 0.0], [0.0, w_e, 0.0, 0.0], [w_e, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, c]]
        line = [[-0.5 * b * v_e, v_e, 0.0, 0.0], [v_e, 0.0, 0.0, 0.0], [0.0] * 4,
                [v_e * b * b / 6.0, -0.5 * b * v_e, 0.5 * v_e, 0.0]]
        # in r = 1 - s: u = 1 - k r^2, v = (v_e / b) r, integral = s - 1/2 + c r^3
        tail = [[1.0, 0.0, -k, 0.0], [0.0, w_e, 0.0, 0.0], [-w_e, 0.0, 0.0, 0.0],
                [0.5, -1.0, 0.0, c]]
        return np.array(head + line + tail).T

    def integral(self, xi: npt.ArrayLike) -> FloatOrArray:
        """Return the integral of u from 0 to s, continued with slope 1 after s = 1."""
        x, s, r = self._pieces(xi)
        b, v_e = self.blend, self.v_e
        head = v_e * s ** 3 / (6.0 * b)
        mid = v_e * (0.5 * (s - 0.5 * b) ** 2 + b * b / 24.0)
        # u(s) + u(1 - s) = 1 gives the last blend from the first one.
        tail = s - 0.5 + v_e * r ** 3 / (6.0 * b)
        return _output(self._select(s, head, mid, tail) + np.maximum(x - 1.0, 0.0))


FREQUENCY_LAW_NAMES = (LSPB_NAME,) + tuple(sorted(LAWS))
_DEFAULT_LSPB = LinearParabolicBlendLaw(DEFAULT_BLEND)


def get_frequency_law(name: str, blend: float = DEFAULT_BLEND) -> MotionLaw:
    """
    Return the psi_dot law registered under name: lspb, quintic or septic (Sec. 5).

    Parameters
    ----------
    name : str
        ``FREQUENCY_LAW_NAMES``.
    blend : float
        The fraction of the interval spent ramping psi_ddot at each end, for 'lspb' only.

    Returns
    -------
    MotionLaw
        U(xi) with psi_dot = omega_I + (omega_F - omega_I) U and V its psi_ddot shape.

    Raises
    ------
    UnknownLawError
        Naming what is accepted.

    """
    if name == LSPB_NAME:
        if blend == DEFAULT_BLEND:
            # Planners ask for the default law for every segment they evaluate.
            return _DEFAULT_LSPB
        return LinearParabolicBlendLaw(blend)
    if isinstance(name, str) and name in LAWS:
        return LAWS[name]
    raise UnknownLawError(
        f'unknown frequency law {name!r}; accepted: {", ".join(FREQUENCY_LAW_NAMES)}')
