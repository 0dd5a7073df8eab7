"""
A small block-style YAML emitter matching yaml-cpp's layout, plus a safe loader.

rosbag2 writes ``metadata.yaml`` and the ``offered_qos_profiles`` strings with
yaml-cpp; emitting the same layout keeps our files diffable against real bags.
"""

import json
import re
from typing import Any

_PLAIN = re.compile(r'^[A-Za-z_/][A-Za-z0-9_/.\-]*$')
_RESERVED = frozenset((
    'true', 'false', 'yes', 'no', 'on', 'off', 'null', 'y', 'n', '~', 'nan', 'inf'))


def _scalar(value: Any) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if _PLAIN.match(text) and text.lower() not in _RESERVED:
        return text
    # A JSON string is a valid YAML double-quoted scalar.
    return json.dumps(text)


def _is_block(value: Any) -> bool:
    return isinstance(value, (dict, list)) and len(value) > 0


def _empty(value: Any) -> str:
    return '{}' if isinstance(value, dict) else '[]'


def _lines(value: Any, indent: int) -> list[str]:
    pad = ' ' * indent
    out: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if _is_block(item):
                out.append(f'{pad}{_scalar(key)}:')
                # yaml-cpp indents a sequence under its key, as it does a mapping.
                out.extend(_lines(item, indent + 2))
            else:
                shown = _empty(item) if isinstance(item, (dict, list)) else _scalar(item)
                out.append(f'{pad}{_scalar(key)}: {shown}')
        return out
    for item in value:
        if _is_block(item):
            inner = _lines(item, indent + 2)
            out.append(f'{pad}- {inner[0].lstrip()}')
            out.extend(inner[1:])
        else:
            shown = _empty(item) if isinstance(item, (dict, list)) else _scalar(item)
            out.append(f'{pad}- {shown}')
    return out


def dump(value: Any) -> str:
    """Return ``value`` (dicts, lists, scalars) as block YAML without a final newline."""
    if not isinstance(value, (dict, list)):
        return _scalar(value)
    if not value:
        return _empty(value)
    return '\n'.join(_lines(value, 0))


def load(text: str) -> Any:
    """Parse YAML text safely (PyYAML)."""
    import yaml
    return yaml.safe_load(text)
