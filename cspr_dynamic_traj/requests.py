"""
Request files and parameter sets -> core objects, with one-line errors for bad input.

A request is a mapping (from YAML, or from ``request.*`` parameters) with a ``robot`` (a
mapping, or a path to a robot file which may be a ROS 2 parameter file), an ``ellipse`` in
either form, an optional ``omega`` and, for plans, a ``sequence`` of steps. The schema is
documented in ``msg_docs/requests.md``.
"""

import os
import re
from typing import Any, Optional

import yaml

from .core.ellipse import ellipse_from_mapping
from .core.errors import InvalidInput
from .core.robot import DEFAULT_ACCEL_MAX, Limits, Robot
from .core.validate import omega_value

ROBOT_KEYS = {'anchors', 'mass', 'gravity', 'tension_min', 'tension_max', 'cable_speed_max',
              'accel_max', 'frame_id'}
CHECK_KEYS = {'robot', 'ellipse', 'omega'}


class RequestLoader(yaml.SafeLoader):
    """
    PyYAML's safe loader with two rules of its own for request files.

    A key given twice in one mapping is an error (PyYAML keeps the last silently), and a
    plain number with an exponent but no dot or no exponent sign (``1e-3``, ``2.5e3``) is a
    float, as in YAML 1.2 (PyYAML's YAML 1.1 reads it as a string). A quoted ``'2'`` stays a
    string, which no number field accepts.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        """Build a mapping; a duplicate key raises a ConstructorError with its line."""
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: the constructor reports it
                continue
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    'while constructing a mapping', node.start_mark,
                    f'duplicate key {key!r}', key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


RequestLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'))


def load_yaml(path: str) -> Any:
    """Read a YAML file; raise InvalidInput naming the file on any problem."""
    try:
        with open(path, encoding='utf-8') as stream:
            return yaml.load(stream, Loader=RequestLoader)
    except FileNotFoundError:
        raise InvalidInput(path, 'no such file', 'a readable YAML file') from None
    except IsADirectoryError:
        raise InvalidInput(path, 'is a directory', 'a readable YAML file') from None
    except (OSError, UnicodeDecodeError) as err:
        raise InvalidInput(path, f'cannot be read ({err.__class__.__name__})',
                           'a readable UTF-8 YAML file') from None
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(err, 'problem', None) or 'invalid YAML'
        if problem.startswith('duplicate key'):
            raise InvalidInput(path, f'{problem}{where}', 'each key once per mapping') from None
        raise InvalidInput(path, f'malformed YAML{where}: {problem}', 'valid YAML') from None
    except RecursionError:  # PyYAML recurses once per level: '[[[[...' a thousand deep
        raise InvalidInput(path, 'YAML nested too deeply', 'valid YAML of a request') from None


def load_request(path: str, allowed: set = CHECK_KEYS) -> dict:
    """Read a request file into a mapping with a Robot under 'robot'."""
    data = load_yaml(path)
    if not isinstance(data, dict):
        raise InvalidInput(path, f'top level is {type(data).__name__}',
                           'a mapping with robot, ellipse and optional omega')
    base = os.path.dirname(os.path.abspath(path))
    return parse_request(data, base, allowed)


def parse_request(data: dict, base_dir: str = '.', allowed: set = CHECK_KEYS) -> dict:
    """Validate a request mapping: robot, ellipse, omega (and others named in allowed)."""
    unknown = sorted(set(data) - allowed, key=str)  # YAML keys may be numbers or null
    if unknown:
        raise InvalidInput(str(unknown[0]), 'unknown key', ', '.join(sorted(allowed)))
    for key in ('robot', 'ellipse'):
        if key not in data:
            raise InvalidInput(key, 'missing', 'see msg_docs/requests.md')
    out = dict(data)
    out['robot'] = robot_from_any(data['robot'], base_dir)
    out['ellipse'] = ellipse_from_mapping(data['ellipse'])
    out['omega'] = optional_omega(data.get('omega'))
    return out


def optional_omega(value: Any, field: str = 'omega') -> Optional[float]:
    """None, or an omega in (0, MAX_OMEGA] [rad/s]."""
    return None if value is None else omega_value(field, value)


def robot_from_any(value: Any, base_dir: str = '.') -> Robot:
    """Build a Robot from a mapping or a path (robot YAML or a ROS 2 parameter file)."""
    if isinstance(value, str):
        return robot_from_file(resolve_path(value, base_dir))
    if isinstance(value, dict):
        return robot_from_mapping(value)
    raise InvalidInput('robot', f'got {type(value).__name__}',
                       'a mapping with anchors, mass, gravity, or a path to a robot file')


def resolve_path(path: str, base_dir: str) -> str:
    """Resolve a relative path against the request's folder, then the shipped config/."""
    if os.path.isabs(path):
        return path
    candidate = os.path.join(base_dir, path)
    if os.path.exists(candidate):
        return candidate
    shipped = os.path.join(config_dir(), os.path.basename(path))
    return shipped if os.path.exists(shipped) else candidate


def config_dir() -> str:
    """Return the shipped config/ folder: the source tree's, or the installed share/ copy."""
    here = os.path.dirname(os.path.abspath(__file__))
    source = os.path.join(os.path.dirname(here), 'config')
    if os.path.isdir(source):
        return source
    import sys
    return os.path.join(sys.prefix, 'share', 'cspr_dynamic_traj', 'config')


def robot_from_file(path: str) -> Robot:
    """Read a robot file: a plain mapping or a ROS 2 parameter file (ros__parameters)."""
    data = load_yaml(path)
    params = ros_parameters(data)
    if params is None:
        if not isinstance(data, dict):
            raise InvalidInput(path, f'top level is {type(data).__name__}',
                               'a robot mapping or a ROS 2 parameter file')
        params = data.get('robot', data)
        if not isinstance(params, dict):
            raise InvalidInput(f'{path}: robot', f'got {type(params).__name__}',
                               'a robot mapping or a ROS 2 parameter file')
    try:
        return robot_from_mapping({k: v for k, v in params.items() if k in ROBOT_KEYS})
    except InvalidInput as err:
        raise InvalidInput(f'{path}: {err.field}', err.problem, err.accepted) from None


def ros_parameters(data: Any) -> Optional[dict]:
    """Return the merged ros__parameters of a ROS 2 parameter file, or None."""
    if not isinstance(data, dict):
        return None
    merged: dict = {}
    found = False
    for section in data.values():
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            merged.update(section['ros__parameters'])
            found = True
    return merged if found else None


def robot_from_mapping(data: dict) -> Robot:
    """Build a Robot from anchors (3x3 or 9 numbers), mass, gravity and optional limits."""
    unknown = sorted(set(data) - ROBOT_KEYS, key=str)
    if unknown:
        raise InvalidInput(f'robot.{unknown[0]}', 'unknown key', ', '.join(sorted(ROBOT_KEYS)))
    if 'anchors' not in data:
        raise InvalidInput('robot.anchors', 'missing', '[[x, y, z], [x, y, z], [x, y, z]] [m]')
    anchors = data['anchors']
    if isinstance(anchors, (list, tuple)) and len(anchors) == 9 and \
            not any(isinstance(a, (list, tuple)) for a in anchors):
        anchors = [anchors[0:3], anchors[3:6], anchors[6:9]]
    try:
        limits = Limits(data.get('tension_min', 0.0), data.get('tension_max'),
                        data.get('cable_speed_max'), data.get('accel_max', DEFAULT_ACCEL_MAX))
        return Robot(anchors, data.get('mass', 1.0), data.get('gravity', 9.81), limits)
    except InvalidInput as err:
        raise InvalidInput(f'robot.{err.field}', err.problem, err.accepted) from None
