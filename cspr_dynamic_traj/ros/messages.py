"""
ROS message builders: the only place where core numbers become messages.

Topic names and types are documented in ``msg_docs/interfaces.md``.
"""

from array import array
from typing import Any, Callable, Iterable, Optional, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, Point, PointStamped, TwistStamped
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from visualization_msgs.msg import Marker, MarkerArray

from ..wire import CABLE_NAMES, stamp_parts


def stamp(nanoseconds: int) -> Time:
    """Return a builtin_interfaces/Time for an integer time in nanoseconds."""
    sec, nsec = stamp_parts(nanoseconds)
    return Time(sec=sec, nanosec=nsec)


def header(nanoseconds: int, frame_id: str) -> Header:
    """Return a Header stamped at the given time."""
    return Header(stamp=stamp(nanoseconds), frame_id=frame_id)


def cable_state(nanoseconds: int, rho: Sequence[float], rho_dot: Sequence[float],
                tau: Sequence[float], frame_id: str = '') -> JointState:
    """Return a JointState of cable_1..3: length [m], rate [m/s], tension [N]."""
    msg = JointState(header=header(nanoseconds, frame_id), name=list(CABLE_NAMES))
    msg.position = [float(x) for x in rho]
    msg.velocity = [float(x) for x in rho_dot]
    msg.effort = [float(x) for x in tau]
    return msg


def reference(nanoseconds: int, frame_id: str, p: Sequence[float], v: Sequence[float],
              a: Sequence[float]) -> tuple:
    """Return the reference position, velocity and acceleration messages."""
    h = header(nanoseconds, frame_id)
    position = PointStamped(header=h)
    position.point.x, position.point.y, position.point.z = (float(x) for x in p)
    velocity = TwistStamped(header=h)
    velocity.twist.linear.x, velocity.twist.linear.y, velocity.twist.linear.z = \
        (float(x) for x in v)
    accel = AccelStamped(header=h)
    accel.accel.linear.x, accel.accel.linear.y, accel.accel.linear.z = (float(x) for x in a)
    return position, velocity, accel


def cable_trajectory(stamp_ns: int, frame_id: str, t_ns: np.ndarray, rho: np.ndarray,
                     rho_dot: np.ndarray, rho_ddot: np.ndarray, tau: np.ndarray) -> bytes:
    """
    Return the CDR bytes of a JointTrajectory of cable_1..3 (see trajectory_cdr.encode).

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` [ns]: the absolute time of the first point.
    frame_id : str
        ``header.frame_id``.
    t_ns : array of int, shape (n,)
        ``time_from_start`` of each point [ns], the first 0.
    rho, rho_dot, rho_ddot, tau : arrays, shape (n, 3)
        Lengths [m], rates [m/s], their derivatives [m/s^2] and tensions [N] (positions,
        velocities, accelerations, effort).

    """
    from .trajectory_cdr import encode
    return encode(stamp_ns, frame_id, CABLE_NAMES, t_ns, rho, rho_dot, rho_ddot, tau)


def float_array(values: Iterable[float]) -> Float64MultiArray:
    """Return a Float64MultiArray (the forward_command_controller input)."""
    return Float64MultiArray(data=[float(x) for x in values])


def set_stamp(msg, nanoseconds: int) -> None:
    """Set msg.header.stamp in place to an integer time in nanoseconds."""
    stamp_ = msg.header.stamp
    stamp_.sec, stamp_.nanosec = stamp_parts(nanoseconds)


def packer(build: Callable[[], Any], vectors: Sequence[str],
           raw: bool = True) -> 'RawPacker | RefillPacker':
    """
    Return what a stream publishes ``build()``'s message with, period after period.

    A RawPacker where one can be made safely (and ``raw``), else a RefillPacker: the same
    ``pack(nanoseconds, *vectors)``, giving CDR bytes or the refilled message object.
    """
    made = RawPacker.make(build(), vectors) if raw else None
    return made if made is not None else RefillPacker(build(), vectors)


def all_raw(*packers: 'RawPacker | RefillPacker') -> bool:
    """Return True if every packer gives CDR bytes (none fell back to a RefillPacker)."""
    return all(isinstance(p, RawPacker) for p in packers)


FALLBACK_WARNING = ('no CDR template could be checked for every stream message: publishing '
                    'message objects, which costs more CPU')


class RefillPacker:
    """
    RawPacker's fallback: one message object, its stamp and 3-vectors refilled in place.

    rclpy serialises at publish, so the one object serves every period.
    """

    def __init__(self, msg, vectors: Sequence[str]) -> None:
        """Keep ``msg``; ``vectors`` name its 3-vectors in pack() order, as for RawPacker."""
        self._msg = msg
        self._vectors = tuple(vectors)
        self.has_stamp = hasattr(msg, 'header')

    def pack(self, nanoseconds: int, *vectors: Sequence[float]):
        """Return the message with this stamp (ignored without header) and vectors."""
        if self.has_stamp:
            set_stamp(self._msg, nanoseconds)
        for path, values in zip(self._vectors, vectors):
            _set_vector(self._msg, path, values)
        return self._msg


class RawPacker:
    """
    One message serialised once, then re-packed as CDR bytes with a new stamp and 3-vectors.

    rclpy publishes bytes as they are (publish_raw): no Python-to-C conversion and no
    serialisation per message, the stream's largest Python cost after the DDS write. The
    layout comes from rclpy's own serialisation of a prototype with sentinel numbers, and a
    round trip is checked; ``RawPacker.make`` returns None where either fails (``packer``
    then gives a RefillPacker). The round trip compares messages, not bytes: Fast CDR skips
    alignment padding without writing it, so two serialisations of one message may differ
    there (the padding holds whatever the reused buffer held). ``vectors`` name the
    3-vectors in pack() order: a float64 sequence (``position``, made 3 long) or an x/y/z
    message (``twist.linear``). The prototype's other fields (frame_id, names) are kept; its
    numbers are overwritten.
    """

    STAMP = (0x5EC0_71D5, 0x1A2B_3C4D)  # sec, nanosec of the prototype (nanosec < 1e9)

    def __init__(self, msg, vectors: Sequence[str]) -> None:
        import struct

        from rclpy.serialization import deserialize_message, serialize_message
        self.has_stamp = hasattr(msg, 'header')
        sentinels = [[-1.0e-290 * (1 + 3 * k + i) for i in range(3)]
                     for k in range(len(vectors))]
        for path, values in zip(vectors, sentinels):
            _set_vector(msg, path, values)
        if self.has_stamp:
            msg.header.stamp.sec, msg.header.stamp.nanosec = self.STAMP
        proto = serialize_message(msg)
        if proto[:2] != b'\x00\x01':  # CDR little endian: the '<' formats below
            raise ValueError('not little-endian CDR')
        # (offset, key): key k is vector k, -1 the stamp
        slots = [(_find_once(proto, struct.pack('<3d', *v)), k) for k, v in enumerate(sentinels)]
        if self.has_stamp:
            slots.append((_find_once(proto, struct.pack('<iI', *self.STAMP)), -1))
        slots.sort()
        fmt, self._chunks, at = '<', [], 0
        for offset, key in slots:
            if offset < at:
                raise ValueError('overlapping fields')
            code = 'iI' if key < 0 else '3d'
            fmt += f'{offset - at}s{code}'
            self._chunks.append(proto[at:offset])
            at = offset + struct.calcsize('<' + code)
        fmt += f'{len(proto) - at}s'
        self._tail = proto[at:]
        self._keys = [key for _, key in slots]
        self._struct = struct.Struct(fmt)
        # Round trip: what pack() writes is what rclpy would have serialised.
        values = [[0.25 + 3 * k + i for i in range(3)] for k in range(len(vectors))]
        for path, v in zip(vectors, values):
            _set_vector(msg, path, v)
        ns = 1_700_000_000_123_456_789
        if self.has_stamp:
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_parts(ns)
        packed = self.pack(ns, *values)
        if len(packed) != len(serialize_message(msg)) or \
                deserialize_message(packed, type(msg)) != msg:
            raise ValueError('round trip failed')

    @classmethod
    def make(cls, msg, vectors: Sequence[str]) -> Optional['RawPacker']:
        """Return a packer for this message's layout, or None if it cannot be made safely."""
        try:
            return cls(msg, vectors)
        except (ValueError, TypeError, ImportError):
            return None

    def pack(self, nanoseconds: int, *vectors: Sequence[float]) -> bytes:
        """Return the message's CDR bytes with this stamp (ignored without header) and vectors."""
        args = []
        for chunk, key in zip(self._chunks, self._keys):
            args.append(chunk)
            args.extend(stamp_parts(nanoseconds) if key < 0 else vectors[key])
        args.append(self._tail)
        return self._struct.pack(*args)


def _set_vector(msg, path: str, values: Sequence[float]) -> None:
    *parents, last = path.split('.')
    for name in parents:
        msg = getattr(msg, name)
    field = getattr(msg, last)
    if hasattr(field, 'x'):
        field.x, field.y, field.z = (float(x) for x in values)
    else:
        setattr(msg, last, array('d', values))


def _find_once(data: bytes, pattern: bytes) -> int:
    offset = data.find(pattern)
    if offset < 0 or data.find(pattern, offset + 1) >= 0:
        raise ValueError('sentinel not found exactly once')
    return offset


def diagnostic(name: str, hardware_id: str, level: bytes, message: str,
               values: dict) -> DiagnosticStatus:
    """Return a DiagnosticStatus (level DiagnosticStatus.OK/WARN/ERROR) with key-values."""
    return DiagnosticStatus(level=level, name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=_text(v))
                                    for k, v in values.items()])


def _text(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def markers(frame_id: str, nanoseconds: int, anchors: np.ndarray, position: np.ndarray,
            path: np.ndarray) -> MarkerArray:
    """Return anchors (spheres), cables (lines to the end effector) and the planned path."""
    h = header(nanoseconds, frame_id)
    out = MarkerArray()
    spheres = Marker(header=h, ns='anchors', id=0, type=Marker.SPHERE_LIST,
                     action=Marker.ADD)
    spheres.scale.x = spheres.scale.y = spheres.scale.z = 0.08
    spheres.color.r, spheres.color.g, spheres.color.b, spheres.color.a = 0.2, 0.4, 1.0, 1.0
    spheres.points = [_point(a) for a in anchors]
    cables = Marker(header=h, ns='cables', id=1, type=Marker.LINE_LIST, action=Marker.ADD)
    cables.scale.x = 0.01
    cables.color.r, cables.color.g, cables.color.b, cables.color.a = 0.9, 0.9, 0.9, 1.0
    for a in anchors:
        cables.points += [_point(a), _point(position)]
    line = Marker(header=h, ns='planned_path', id=2, type=Marker.LINE_STRIP,
                  action=Marker.ADD)
    line.scale.x = 0.01
    line.color.r, line.color.g, line.color.b, line.color.a = 1.0, 0.5, 0.0, 1.0
    line.points = [_point(p) for p in path]
    out.markers = [spheres, cables, line]
    return out


def _point(p: Sequence[float]) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
