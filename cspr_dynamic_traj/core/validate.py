"""Small validators shared by the core's constructors."""

import math
from typing import Any

import numpy as np

from .errors import InvalidInput


def finite_float(field: str, value: Any, accepted: str = 'a finite number') -> float:
    """Return value as a finite float or raise InvalidInput naming the field."""
    if isinstance(value, bool) or value is None:
        raise InvalidInput(field, f'got {value!r}', accepted)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidInput(field, f'got {value!r}', accepted) from None
    if not math.isfinite(number):
        raise InvalidInput(field, f'got {number!r}', accepted)
    return number


def positive_float(field: str, value: Any) -> float:
    """Return value as a finite float > 0."""
    number = finite_float(field, value, 'a finite number > 0')
    if number <= 0.0:
        raise InvalidInput(field, f'got {number!r}', 'a finite number > 0')
    return number


def vector(field: str, value: Any, size: int = 3) -> np.ndarray:
    """Return value as a finite float array of shape (size,)."""
    accepted = f'a list of {size} finite numbers'
    array = array_of(field, value, (size,), accepted)
    return array


def array_of(field: str, value: Any, shape: tuple, accepted: str) -> np.ndarray:
    """Return value as a finite float array of the given shape."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise InvalidInput(field, f'got {value!r}', accepted)
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInput(field, f'got {value!r}', accepted) from None
    if array.shape != shape:
        raise InvalidInput(field, f'got shape {array.shape}', accepted)
    if not np.all(np.isfinite(array)):
        raise InvalidInput(field, f'got non-finite values {array.tolist()}', accepted)
    return array
