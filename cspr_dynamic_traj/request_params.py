"""
The ``request.*`` parameters of the trajectory generator: one table that everyone reads.

The node declares them from it and refuses a value of the wrong type or size
(``bad_value``); the client sets every one of them in one atomic call, an unset one to
``unset_value``; the generator reads them back through ``given``. What "not set" is, is
decided here: an empty array, the number 0, or no value at all. Limits on the values (a
centre within +-1e6 m, omega at most 1e4 rad/s, ...) are the generator's validation
(``generator.request_from_values``). Contract: msg_docs/interfaces.md.
"""

import math
from typing import Any, NamedTuple, Optional


class RequestParameter(NamedTuple):
    """One ``request.*`` parameter: its key, how many numbers (0: one number), its unit."""

    key: str
    size: int
    unit: str
    note: str = ''

    @property
    def description(self) -> str:
        """Return the parameter's description, as the node declares it."""
        what = f'{self.size} numbers' if self.size else 'a number'
        unit = f'{self.unit} {self.note}' if self.note else self.unit
        return f'request {self.key} [{unit}]: {what}, read at each trigger'


REQUEST_PARAMETERS = (
    RequestParameter('center', 3, 'm'),
    RequestParameter('amplitude', 3, 'm'),
    RequestParameter('phase', 3, 'rad'),
    RequestParameter('semi_axes', 2, 'm'),
    RequestParameter('normal', 3, ''),
    RequestParameter('major_axis', 3, ''),
    RequestParameter('omega', 0, 'rad/s'),
    RequestParameter('factor', 0, ''),
    RequestParameter('duration', 0, 's', '(0 = chosen by duration_mode)'),
)
PARAMETERS = {p.key: p for p in REQUEST_PARAMETERS}
KEYS = tuple(PARAMETERS)


def unset_value(key: str) -> Any:
    """Return what a parameter is set to when a request leaves it unset: [] or 0.0."""
    return [] if PARAMETERS[key].size else 0.0


def given(value: Any) -> Any:
    """Return a parameter's value as the request has it (a list for an array), or None."""
    if value is None:
        return None
    if not isinstance(value, (str, bytes)) and hasattr(value, '__len__'):
        return list(value) if len(value) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value == 0.0:
        return None
    return value


def bad_value(key: str, value: Any) -> Optional[str]:
    """Return why a value is unacceptable for ``request.<key>`` (wrong type or size), or None."""
    if value is None:
        return None
    size = PARAMETERS[key].size if key in PARAMETERS else 0
    if size:
        if isinstance(value, (str, bytes, bool)) or not hasattr(value, '__len__'):
            return f'request.{key}: got {value!r}; accepted: {size} numbers or []'
        if len(value) not in (0, size):
            return f'request.{key}: got {len(value)} numbers; accepted: {size} numbers or []'
        numbers = list(value)
    else:
        numbers = [value]
    for x in numbers:
        if isinstance(x, (bool, str, bytes)) or not isinstance(x, (int, float)):
            return f'request.{key}: got {value!r}; accepted: finite numbers'
        if not math.isfinite(x):
            return f'request.{key}: got {value!r}; accepted: finite numbers'
    return None
