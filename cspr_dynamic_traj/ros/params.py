"""
Parameter declaration shared by the nodes: descriptors with units and ranges, one-line errors.

Every parameter is declared with a ``ParameterDescriptor`` whose description carries the
unit, with a ``FloatingPointRange`` / ``IntegerRange`` where the accepted values form one,
and read-only where a change at run time would invalidate what the node has built from it.
A rejected value (wrong type, out of range, or refused by the core's validation) raises
``InvalidInput`` naming the parameter, so a node's ``main`` can refuse to start with one
line.  Names, defaults and units follow ``msg_docs/interfaces.md``.
"""

import math
import re
from typing import Any, Optional, Sequence

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

from ..core.errors import InvalidInput
from ..core.robot import DEFAULT_ACCEL_MAX, Limits, Robot

# The robot of the paper's Fig. 2 in a z-up frame (as config/fig2_robot.yaml).
FIG2_ANCHORS = (2.0, 1.0, 0.0, -3.0, -2.0, 0.0, -1.0, 3.0, 0.0)
CONTROL_RATE_RANGE = (1.0, 5000.0)
_UNITS = {'anchors': 'm', 'mass': 'kg', 'gravity': 'm/s^2', 'tension_min': 'N',
          'tension_max': 'N', 'cable_speed_max': 'm/s', 'accel_max': 'm/s^2'}
ROBOT_PARAMETERS = ('anchors', 'mass', 'gravity', 'frame_id', 'control_rate', 'tension_min',
                    'tension_max', 'cable_speed_max', 'accel_max')


def descriptor(description: str, unit: str = '', low: Optional[float] = None,
               high: Optional[float] = None, integer: bool = False, read_only: bool = False,
               constraints: str = '') -> ParameterDescriptor:
    """
    Return a descriptor whose description ends with the unit in brackets.

    ``low`` and ``high`` (inclusive, either may be infinite) become an ``IntegerRange`` or
    a ``FloatingPointRange``; ``constraints`` is free text for what a range cannot say
    (a strict bound, a special value).
    """
    text = f'{description} [{unit}]' if unit else description
    out = ParameterDescriptor(description=text, read_only=read_only,
                              additional_constraints=constraints)
    if low is not None or high is not None:
        lo = -math.inf if low is None else low
        hi = math.inf if high is None else high
        if integer:
            out.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            out.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                           to_value=float(hi), step=0.0)]
    return out


def declare(node: Node, name: str, default: Any, description: str, unit: str = '',
            low: Optional[float] = None, high: Optional[float] = None,
            read_only: bool = False, constraints: str = '') -> Any:
    """
    Declare one statically typed parameter and return its value (override or default).

    The type is the default's (float, int, bool, str or a list of floats).  A value of
    another type, or outside [low, high], raises ``InvalidInput`` naming the parameter.
    """
    integer = isinstance(default, int) and not isinstance(default, bool)
    desc = descriptor(description, unit, low, high, integer, read_only, constraints)
    try:
        return node.declare_parameter(name, default, desc).value
    except InvalidParameterTypeException as err:
        raise InvalidInput(f'parameter {name}', _type_problem(err),
                           f'a {_type_name(default)}{_unit(unit)}') from None
    except InvalidParameterValueException as err:
        raise InvalidInput(f'parameter {name}', _value_problem(err),
                           f'{_range_text(low, high)}{_unit(unit)}') from None


def _type_problem(err: InvalidParameterTypeException) -> str:
    """Return 'got VALUE of type TYPE' from rclpy's message (its whole text if unknown)."""
    found = re.search(r"to '(.*)' of type '(\w+)'", str(err), re.DOTALL)
    if found is None:
        return ' '.join(str(err).split())
    return f'got {found.group(1)} of type {found.group(2)}'


def _value_problem(err: InvalidParameterValueException) -> str:
    """Return 'got VALUE' from rclpy's message (its whole text if unknown)."""
    found = re.search(r'Invalid parameter value \((.*)\) for parameter', str(err), re.DOTALL)
    return f'got {found.group(1)}' if found else ' '.join(str(err).split())


def _type_name(default: Any) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, int):
        return 'integer'
    if isinstance(default, float):
        return 'double (write 2.0, not 2)'
    if isinstance(default, str):
        return 'string'
    return 'double array (write 1.0, not 1)'


def _unit(unit: str) -> str:
    return f' [{unit}]' if unit else ''


def _range_text(low: Optional[float], high: Optional[float]) -> str:
    lo = '-inf' if low is None else f'{low:g}'
    hi = 'inf' if high is None else f'{high:g}'
    return f'a value in [{lo}, {hi}]'


def declare_robot_parameters(node: Node) -> Robot:
    """
    Declare the robot parameters of the contract (all read-only) and return the Robot.

    Declares anchors (9 doubles, a1 a2 a3 row by row), mass, gravity, frame_id,
    control_rate, tension_min, tension_max, cable_speed_max and accel_max.  Read ``frame_id`` and
    ``control_rate`` back with ``node.get_parameter``.  Raises ``InvalidInput`` naming the
    parameter when a value is of the wrong type, out of range, or makes no robot
    (collinear anchors, a vertical anchor plane, mass <= 0, ...).
    """
    anchors = declare(node, 'anchors', list(FIG2_ANCHORS),
                      'cable anchors a1, a2, a3 row by row (9 numbers)', 'm',
                      read_only=True, constraints='three non-collinear points')
    mass = declare(node, 'mass', 1.0, 'end-effector mass', 'kg', read_only=True,
                   constraints='> 0')
    gravity = declare(node, 'gravity', 9.81, 'gravity magnitude, acting along -z', 'm/s^2',
                      read_only=True, constraints='> 0')
    declare(node, 'frame_id', 'world', 'frame of every stamped message', read_only=True)
    declare(node, 'control_rate', 500.0, 'setpoint rate (one control period = 1 / rate)',
            'Hz', *CONTROL_RATE_RANGE, read_only=True)
    tension_min = declare(node, 'tension_min', 0.0, 'preload every plan keeps', 'N', 0.0,
                          read_only=True)
    tension_max = declare(node, 'tension_max', 0.0, 'cable tension limit', 'N', 0.0,
                          read_only=True, constraints='0 = no limit')
    speed_max = declare(node, 'cable_speed_max', 0.0, 'cable speed limit', 'm/s', 0.0,
                        read_only=True, constraints='0 = no limit')
    accel_max = declare(node, 'accel_max', DEFAULT_ACCEL_MAX,
                        'end-effector acceleration limit |p_ddot| every plan keeps', 'm/s^2',
                        0.0, read_only=True, constraints='0 = no limit (not recommended)')
    return robot_from_values(anchors, mass, gravity, tension_min, tension_max, speed_max,
                             accel_max)


def robot_from_values(anchors: Sequence[float], mass: float, gravity: float,
                      tension_min: float, tension_max: float, speed_max: float,
                      accel_max: float = DEFAULT_ACCEL_MAX) -> Robot:
    """Build the Robot from parameter values; InvalidInput names the parameter at fault."""
    flat = np.asarray(list(anchors), dtype=float)
    if flat.shape != (9,):
        raise InvalidInput('parameter anchors', f'got {flat.size} numbers',
                           '9 numbers: a1, a2, a3 row by row [m]')
    try:
        limits = Limits(tension_min, tension_max, speed_max, accel_max)
        return Robot(flat.reshape(3, 3), mass, gravity, limits)
    except InvalidInput as err:
        unit = _UNITS.get(err.field, '')
        accepted = err.accepted if not unit or unit in err.accepted else \
            f'{err.accepted}{_unit(unit)}'
        raise InvalidInput(f'parameter {err.field}', err.problem, accepted) from None
