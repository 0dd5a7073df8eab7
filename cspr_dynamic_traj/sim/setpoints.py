"""
One cable setpoint (``sensor_msgs/JointState`` on ``cable_setpoints``), validated (ROS-free).

The message is read by duck typing (``name``, ``position``, ``velocity``, ``effort`` and
``header.stamp.sec/nanosec``), so tests and tools may pass any object of that shape.
"""

import math
from typing import NamedTuple, Tuple

from .commands import BadCommand, cable_order
from ..wire import stamp_ns

Vec3 = Tuple[float, float, float]
ZERO3 = (0.0, 0.0, 0.0)
isfinite = math.isfinite


class Setpoint(NamedTuple):
    """One validated cable setpoint, in anchor order."""

    stamp_ns: int
    rho: Vec3  # m
    rate: Vec3  # m/s
    tau: Vec3  # N


def parse_setpoint(msg, max_tension: float = math.inf) -> 'Setpoint | BadCommand':
    """
    Validate a JointState setpoint and return it in anchor order, or why it is bad.

    Names must be cable_1..3 (any order); position must hold 3 lengths > 0; velocity and
    effort hold 3 values each, or none (rate 0, tension 0: no stretch compensation); every
    tension is below ``max_tension`` in magnitude (the node passes the cable's EA: a tension
    of EA is a strain of 100 %, and far larger ones overflow the interpolated feed-forward).
    """
    order = cable_order(msg.name)
    if isinstance(order, BadCommand):
        return order
    fields = []
    for label, values, optional in (('position', msg.position, False),
                                    ('velocity', msg.velocity, True),
                                    ('effort', msg.effort, True)):
        if optional and len(values) == 0:
            fields.append(ZERO3)
            continue
        if len(values) != 3:
            need = '3 values or none' if optional else '3 values'
            return BadCommand('sizes', f'{label} needs {need}, got {len(values)}')
        # rclpy gives the arrays as array('d'): their items are floats already.
        a, b, c = float(values[order[0]]), float(values[order[1]]), float(values[order[2]])
        if not (isfinite(a) and isfinite(b) and isfinite(c)):
            return BadCommand('non-finite', f'{label} is not finite: {[a, b, c]}')
        fields.append((a, b, c))
    if min(fields[0]) <= 0.0:
        return BadCommand('lengths', f'lengths must be > 0 m, got {list(fields[0])}')
    if max(abs(x) for x in fields[2]) >= max_tension:
        return BadCommand('tensions', f'tensions must be within +-{max_tension:g} N (the '
                                      f'cable EA), got {list(fields[2])}')
    return Setpoint(stamp_ns(msg.header.stamp), *fields)
