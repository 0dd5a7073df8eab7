"""
Message definitions (MCAP schemas) built exactly as rosbag2 builds them.

rosbag2's ``LocalMessageDefinitionSource`` stores the root type's own ``.msg`` text,
then, depth first and each at most once, every type it depends on as an 80 ``=``
delimiter line, a ``MSG: <name as written in the field>`` line and that type's text.
Dependencies are found with rosbag2's regular expression and visited in sorted order,
so Foxglove and ``rosbags`` decode our bags exactly like ones ``ros2 bag record``
wrote. When a type has no ``.msg`` file the same walk is done over ``.idl`` files,
each definition preceded by an ``IDL:`` delimiter, as rosbag2 does.
"""

from functools import lru_cache
import json
from pathlib import Path
import re
from typing import NamedTuple

from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.errors import BagError

DELIMITER = '=' * 80 + '\n'
MAX_RECURSION_DEPTH = 50

# Same patterns as rosbag2_cpp/message_definitions/local_message_definition_source.cpp.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_ROS_NAME = '[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(f'^({_ROS_NAME})(?:/({_ROS_NAME}))?/({_ROS_NAME})$')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))


class MessageDefinition(NamedTuple):
    """A complete message definition: MCAP schema encoding and text."""

    encoding: str
    text: str


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (package, namespace, type)."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise BagError(f'invalid message type name {type_name!r}')
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def _share_dir(package: str) -> Path:
    ensure_ament_prefix_path()
    from ament_index_python.packages import get_package_share_directory
    from ament_index_python.packages import PackageNotFoundError
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError) as err:
        raise FileNotFoundError(f'package {package!r} not found: {err}') from None


def _parse_dependencies(fmt: str, text: str, package: str) -> list[str]:
    if fmt == 'idl':
        return sorted({m.group(1) for m in _IDL_INCLUDE.finditer(text)})
    deps = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


@lru_cache(maxsize=None)
def _load_spec(type_name: str, fmt: str) -> tuple[str, tuple[str, ...]]:
    """Return (definition text, sorted dependency names) of one interface file."""
    package, namespace, name = split_type_name(type_name)
    path = _share_dir(package) / namespace / f'{name}.{fmt}'
    try:
        # Bytes then decode: keep the file's exact line endings, as rosbag2 does.
        text = path.read_bytes().decode('utf-8')
    except OSError as err:
        raise FileNotFoundError(f'{path}: {err.strerror}') from None
    return text, tuple(_parse_dependencies(fmt, text, package))


def _delimiter(fmt: str, type_name: str) -> str:
    return DELIMITER + ('IDL: ' if fmt == 'idl' else 'MSG: ') + type_name + '\n'


def _full_text(root: str, fmt: str) -> str:
    seen: set[str] = set()

    def append_recursive(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'reached max recursion depth resolving definition of {root}')
        text, deps = _load_spec(type_name, fmt)
        parts = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append('\n' + _delimiter(fmt, dep) + append_recursive(dep, depth - 1))
        return ''.join(parts)

    text = append_recursive(root, MAX_RECURSION_DEPTH)
    return _delimiter(fmt, root) + text if fmt == 'idl' else text


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """Return the rosbag2 complete definition of ``type_name`` (cached)."""
    split_type_name(type_name)
    try:
        return MessageDefinition('ros2msg', _full_text(type_name, 'msg'))
    except FileNotFoundError:
        pass
    try:
        return MessageDefinition('ros2idl', _full_text(type_name, 'idl'))
    except FileNotFoundError as err:
        raise BagError(f'no .msg or .idl definition found for {type_name}: {err}') from None


def schema_text(type_name: str) -> str:
    """Return the ``ros2msg`` schema text of ``type_name`` (cached)."""
    return message_definition(type_name).text


@lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """Return the RIHS01 type hash rosidl generated for ``type_name``, or '' if unknown."""
    try:
        package, namespace, name = split_type_name(type_name)
        path = _share_dir(package) / namespace / f'{name}.json'
        hashes = json.loads(path.read_text(encoding='utf-8'))['type_hashes']
    except (BagError, OSError, ValueError, KeyError, TypeError):
        return ''
    full_name = f'{package}/{namespace}/{name}'
    for entry in hashes:
        if entry.get('type_name') == full_name:
            return str(entry.get('hash_string', ''))
    return ''
