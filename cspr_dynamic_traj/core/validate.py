"""
Small validators shared by the core's constructors.

Each takes the request field's name, the value and what is accepted, returns the value as a
float or a float array, and raises ``InvalidInput`` naming the field otherwise.
"""

import math
from typing import Any, Optional

import numpy as np

from .errors import InvalidInput

# Positions and sizes [m] beyond this are refused: no cable robot is 1000 km across, and
# the core's products of lengths (cross products, squared norms, 3x3 solves) stay far from
# overflow and from the singular matrices of a point seen from 1e20 m away.
MAX_LENGTH = 1e6
# Frequencies [rad/s] beyond this are refused: 1e4 rad/s is 1.6 kHz, beyond the bandwidth of
# any cable drive (a 1 mm ellipse would need 1e5 m/s^2), and tensions, which grow with
# omega^2, lose every digit of their meaning long before omega overflows.
MAX_OMEGA = 1e4


def finite_float(field: str, value: Any, accepted: str = 'a finite number') -> float:
    """Return value as a finite float or raise InvalidInput naming the field (a string is not)."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        raise InvalidInput(field, f'got {_short(value)}', accepted)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidInput(field, f'got {value!r}', accepted) from None
    except OverflowError:  # an integer beyond any float (YAML has no size limit)
        raise InvalidInput(field, f'got {_short(value)}', accepted) from None
    if not math.isfinite(number):
        raise InvalidInput(field, f'got {number!r}', accepted)
    return number


def positive_float(field: str, value: Any, accepted: str = 'a finite number > 0') -> float:
    """Return value as a finite float > 0, or raise InvalidInput naming the field."""
    number = finite_float(field, value, accepted)
    if number <= 0.0:
        raise InvalidInput(field, f'got {number!r}', accepted)
    return number


def optional_positive(field: str, value: Any, accepted: str) -> Optional[float]:
    """Return None for None, else value as a finite float > 0."""
    return None if value is None else positive_float(field, value, accepted)


def omega_value(field: str, value: Any, accepted: str = '') -> float:
    """Return value as a frequency in (0, MAX_OMEGA] rad/s."""
    accepted = accepted or f'a finite number in (0, {MAX_OMEGA:g}] [rad/s]'
    number = positive_float(field, value, accepted)
    if number > MAX_OMEGA:
        raise InvalidInput(field, f'got {number:.6g} rad/s, above the physical bound '
                           f'{MAX_OMEGA:g} rad/s', accepted)
    return number


def vector(field: str, value: Any, size: int = 3, limit: float = math.inf) -> np.ndarray:
    """Return value as a finite float array of shape (size,), each |x| <= limit."""
    accepted = f'a list of {size} finite numbers'
    if math.isfinite(limit):
        accepted += f' within +-{limit:g}'
    array = array_of(field, value, (size,), accepted, limit)
    return array


def array_of(field: str, value: Any, shape: tuple, accepted: str,
             limit: float = math.inf) -> np.ndarray:
    """Return value as a finite float array of the given shape, each |x| <= limit."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise InvalidInput(field, f'got {value!r}', accepted)
    if _has_non_number(value):  # numpy would take True as 1.0 and '2' as 2.0
        raise InvalidInput(field, f'got {_short(value)}', accepted)
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise InvalidInput(field, f'got {_short(value)}', accepted) from None
    if array.shape != shape:
        raise InvalidInput(field, f'got shape {array.shape}', accepted)
    if not np.all(np.isfinite(array)):
        raise InvalidInput(field, f'got non-finite values {array.tolist()}', accepted)
    if np.any(np.abs(array) > limit):
        raise InvalidInput(field, f'got {array.tolist()}, beyond +-{limit:g}', accepted)
    return array


def _has_non_number(value: Any, depth: int = 0) -> bool:
    """Whether a (nested) list holds a bool or a string; deeper than ours is not looked at."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return True
    if isinstance(value, (list, tuple)) and depth < 3:
        return any(_has_non_number(x, depth + 1) for x in value)
    return isinstance(value, np.ndarray) and value.dtype.kind not in 'iuf'


def _short(value: Any) -> str:
    """Return repr(value), cut to a readable length (a 400-digit integer, a deep list)."""
    try:
        text = repr(value)
    except RecursionError:
        text = f'a {type(value).__name__} nested too deeply'
    return text if len(text) <= 80 else text[:77] + '...'
