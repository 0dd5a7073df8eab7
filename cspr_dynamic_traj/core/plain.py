"""
Plain Python data for YAML and JSON: the one conversion of every report and status.

numpy scalars and arrays become Python numbers and lists, tuples become lists. What NaN and
infinity become is the format's: YAML writes them (``.nan``, ``.inf``); JSON has neither,
so a check or plan report writes infinity as the string ``"inf"`` (an unbounded range end)
and NaN as null, and the status view writes both as null.
"""

import math
from typing import Any

import numpy as np

NONFINITE = ('keep', 'text', 'null')
# JSON has no infinity: in a report an unbounded value (a range without an upper end) is
# this string, and null stays what it is everywhere else, none or undefined (NaN).
INFINITY = 'inf'
# Beyond 2^53 an int has more digits than a JSON reader's double keeps.
JSON_INT_LIMIT = 2 ** 53


def plain_data(value: Any, nonfinite: str = 'keep') -> Any:
    """
    Return value as plain data: dicts, lists, str, int, float, bool and None.

    Parameters
    ----------
    value : any
        Nested dicts, lists and tuples of numbers (numpy's too), strings, bools and None.
    nonfinite : {'keep', 'text', 'null'}
        ``keep`` (YAML): mapping keys become strings, NaN and inf stay floats. ``text`` (JSON
        of check and plan reports): NaN becomes None, inf ``"inf"`` (-inf ``"-inf"``) and an
        int beyond 2^53 a float. ``null`` (JSON of the status view): NaN and inf become None.

    Returns
    -------
    any
        The same structure in plain Python types: dicts, lists, str, int, float, bool and
        None (a numpy array of shape (n, 3) becomes a list of n lists of 3 numbers).

    """
    if isinstance(value, dict):
        return {(str(k) if nonfinite == 'keep' else k): plain_data(v, nonfinite)
                for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_data(v, nonfinite) for v in value]
    if isinstance(value, np.ndarray):
        return plain_data(value.tolist(), nonfinite)
    if isinstance(value, np.generic):
        return plain_data(value.item(), nonfinite)
    if nonfinite == 'keep' or isinstance(value, bool):
        return value
    if isinstance(value, float) and not math.isfinite(value):
        if nonfinite == 'null' or math.isnan(value):
            return None
        return INFINITY if value > 0 else '-' + INFINITY
    if nonfinite == 'text' and isinstance(value, int) and abs(value) >= JSON_INT_LIMIT:
        return float(value)
    return value
