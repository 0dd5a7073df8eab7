"""
What the command and state messages share on the wire, ROS-free: cable names and stamps.

Every JointState and JointTrajectory of the package (``cable_setpoints``,
``cable_trajectory``, ``joint_states``) names the cables ``CABLE_NAMES`` in anchor order,
in any order on the wire. Stamps are integer nanoseconds, carried by
``builtin_interfaces/Time`` as (``sec``, ``nanosec``): ``stamp_ns`` and ``stamp_parts``
convert between the two, here and nowhere else (``ros.messages.stamp`` builds the Time).
"""

from typing import Any, Tuple

NS = 1_000_000_000  # nanoseconds per second
CABLE_NAMES = ('cable_1', 'cable_2', 'cable_3')


def stamp_ns(stamp: Any) -> int:
    """Return a builtin_interfaces/Time (anything with sec and nanosec) in integer ns."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def stamp_parts(nanoseconds: int) -> Tuple[int, int]:
    """Return integer nanoseconds as builtin_interfaces/Time's (sec, nanosec)."""
    return divmod(int(nanoseconds), NS)
