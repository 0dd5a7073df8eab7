"""
What the command and state messages share on the wire, ROS-free: cable names and stamps.

Every JointState and JointTrajectory of the package (``cable_setpoints``,
``cable_trajectory``, ``joint_states``) names the cables ``CABLE_NAMES`` in anchor order,
in any order on the wire. Stamps are integer nanoseconds, carried by
``builtin_interfaces/Time`` as (``sec``, ``nanosec``): ``stamp_ns`` and ``stamp_parts``
convert between the two, here and nowhere else (``ros.messages.stamp`` builds the Time), and
``cdr_header_stamp`` reads one from a serialised message.
"""

import struct
from typing import Any, Optional, Tuple

NS = 1_000_000_000  # nanoseconds per second
CABLE_NAMES = ('cable_1', 'cable_2', 'cable_3')


def stamp_ns(stamp: Any) -> int:
    """Return a builtin_interfaces/Time (anything with sec and nanosec) in integer ns."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def stamp_parts(nanoseconds: int) -> Tuple[int, int]:
    """Return integer nanoseconds as builtin_interfaces/Time's (sec, nanosec)."""
    return divmod(int(nanoseconds), NS)


def cdr_header_stamp(data: bytes) -> Optional[int]:
    """
    Return ``header.stamp`` [ns] of CDR bytes whose message starts with a std_msgs/Header.

    The stamp is the payload's first 8 bytes after the 4-byte encapsulation, in the byte
    order the encapsulation names; None if the bytes are too short to hold one.
    """
    if len(data) < 12:
        return None
    sec, nanosec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * NS + nanosec
