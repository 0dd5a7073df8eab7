"""
``trajectory_msgs/JointTrajectory`` as CDR bytes, written and read with numpy.

A look-ahead trajectory holds hundreds of points; building as many ``JointTrajectoryPoint``
objects (or reading them back) costs rclpy 10-20 us each, which at 20 messages a second
would be a large share of a core. The wire format (XCDR1, little endian, the encoding
rmw_fastrtps_cpp uses for these plain types) is simple enough to write and read directly:
a header, the joint names, then per point four ``float64`` sequences and a
``builtin_interfaces/Duration``. Alignment is relative to the payload after the 4-byte
encapsulation header; a sequence of doubles is aligned to 8 only when it has elements.
Padding is written as zeros (readers ignore it; Fast CDR leaves it unwritten).

This module imports no rclpy: the follower and its tests use it without ROS. The tests
check every byte against rclpy's own serialisation and read rclpy's bytes back.
"""

from typing import NamedTuple, Optional, Sequence

import numpy as np

from ..wire import cdr_header_stamp, NS, stamp_parts

ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR, little endian
FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
_U32 = np.dtype('<u4')
_I32 = np.dtype('<i4')


class Trajectory(NamedTuple):
    """
    A decoded JointTrajectory: times and values of its points, in the message's joint order.

    ``time_from_start_ns`` has shape (n,); each of ``positions``, ``velocities``,
    ``accelerations`` and ``effort`` has shape (n, joints), or is None when every point
    leaves that sequence empty (the message does not carry the field).
    """

    stamp_ns: int
    frame_id: str
    joint_names: tuple
    time_from_start_ns: np.ndarray
    positions: Optional[np.ndarray]
    velocities: Optional[np.ndarray]
    accelerations: Optional[np.ndarray]
    effort: Optional[np.ndarray]


def _string(text: str, offset: int) -> bytes:
    """Return a CDR string (4-aligned length with its NUL, then the bytes) at offset."""
    data = text.encode('utf-8') + b'\x00'
    return _pad(offset, 4) + len(data).to_bytes(4, 'little') + data


def _pad(offset: int, align: int) -> bytes:
    """Return the zero bytes that align offset (relative to the payload) to align."""
    return b'\x00' * (-offset % align)


def encode(stamp_ns: int, frame_id: str, joint_names: Sequence[str],
           time_from_start_ns: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
           accelerations: np.ndarray, effort: np.ndarray) -> bytes:
    """
    Return the CDR bytes of a JointTrajectory whose points all carry the four fields.

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` [ns since the epoch of the publisher's clock], >= 0.
    frame_id, joint_names
        ``header.frame_id`` and ``joint_names``.
    time_from_start_ns : array of int, shape (n,)
        ``time_from_start`` of each point [ns], >= 0.
    positions, velocities, accelerations, effort : arrays, shape (n, len(joint_names))
        Per point values (lengths [m], rates [m/s], second derivatives [m/s^2], tensions [N]
        for a cable robot).

    """
    times = np.asarray(time_from_start_ns, dtype=np.int64)
    joints = len(joint_names)
    values = [np.asarray(x, dtype='<f8') for x in (positions, velocities, accelerations, effort)]
    n = times.shape[0]
    for name, array in zip(FIELDS, values):
        if array.shape != (n, joints):
            raise ValueError(f'{name}: shape {array.shape}, expected {(n, joints)}')
    if n and times.min() < 0:
        raise ValueError('time_from_start must be >= 0')
    sec, nsec = stamp_parts(stamp_ns)
    head = bytearray(np.array([sec], _I32).tobytes() + np.array([nsec], _U32).tobytes())
    head += _string(frame_id, len(head))
    head += _pad(len(head), 4) + joints.to_bytes(4, 'little')
    for name in joint_names:
        head += _string(name, len(head))
    head += _pad(len(head), 4) + n.to_bytes(4, 'little')
    body = _points(len(head), joints, times, values)
    return ENCAPSULATION + bytes(head) + body


def _point_dtype(first_offset: int, joints: int) -> np.dtype:
    """Return the record of one point starting at payload offset first_offset (4-aligned)."""
    names, formats, offsets, at = [], [], [], first_offset
    for name in FIELDS:
        names.append(f'n_{name}')
        formats.append(_U32)
        offsets.append(at - first_offset)
        at += 4
        if joints:
            at += -at % 8
            names.append(name)
            formats.append(('<f8', (joints,)))
            offsets.append(at - first_offset)
            at += 8 * joints
    at += -at % 4
    names += ['sec', 'nanosec']
    formats += [_I32, _U32]
    offsets += [at - first_offset, at + 4 - first_offset]
    at += 8
    return np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                     'itemsize': at - first_offset})


def _points(offset: int, joints: int, times: np.ndarray, values: list) -> bytes:
    """Return the points' bytes: the first record may differ in padding, the rest repeat."""
    n = times.shape[0]
    if n == 0:
        return b''
    first = _point_dtype(offset, joints)
    rest = _point_dtype(offset + first.itemsize, joints)
    out = bytearray(first.itemsize + (n - 1) * rest.itemsize)
    head = np.frombuffer(out, dtype=first, count=1)
    tail = np.frombuffer(out, dtype=rest, count=n - 1, offset=first.itemsize)
    sec, nsec = np.divmod(times, NS)
    for records, part in ((head, slice(0, 1)), (tail, slice(1, n))):
        for name, array in zip(FIELDS, values):
            records[f'n_{name}'] = joints
            if joints:
                records[name] = array[part]
        records['sec'] = sec[part]
        records['nanosec'] = nsec[part]
    return bytes(out)


class _Reader:
    """Bounds-checked little-endian CDR reader over a payload (encapsulation stripped)."""

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[:2] != ENCAPSULATION[:2]:
            raise ValueError('not little-endian CDR (encapsulation 0x0001)')
        self.data = memoryview(data)[4:]
        self.at = 0

    def align(self, size: int) -> None:
        self.at += -self.at % size

    def take(self, size: int) -> memoryview:
        if self.at + size > len(self.data):
            raise ValueError(f'truncated: {size} bytes wanted at offset {self.at}')
        part = self.data[self.at:self.at + size]
        self.at += size
        return part

    def u32(self) -> int:
        self.align(4)
        return int.from_bytes(self.take(4), 'little')

    def i32(self) -> int:
        self.align(4)
        return int.from_bytes(self.take(4), 'little', signed=True)

    def string(self) -> str:
        size = self.u32()
        if size == 0:
            return ''
        raw = bytes(self.take(size))
        if raw[-1:] != b'\x00':
            raise ValueError('string without its terminating NUL')
        return raw[:-1].decode('utf-8', errors='replace')

    def doubles(self) -> np.ndarray:
        count = self.u32()
        if count == 0:
            return np.empty(0)
        self.align(8)
        return np.frombuffer(self.take(8 * count), dtype='<f8')


def decode(data: bytes, max_points: int = 1_000_000) -> Trajectory:
    """
    Return the Trajectory in CDR bytes (from a raw subscription); ValueError if malformed.

    A field must have the same size in every point: the number of joints, or 0 (absent).
    Points whose records repeat one layout (every point carrying the same fields, the
    usual case) are read in one numpy view; others one by one.
    """
    reader = _Reader(data)
    sec = reader.i32()
    nsec = reader.u32()
    frame_id = reader.string()
    count = reader.u32()
    if count > 4096:
        raise ValueError(f'{count} joint names: implausible')
    names = tuple(reader.string() for _ in range(count))
    n = reader.u32()
    if n > max_points:
        raise ValueError(f'{n} points: more than {max_points}')
    fields = _fast_points(reader, n, len(names))
    if fields is None:
        fields = _slow_points(reader, n, len(names))
    times, arrays = fields
    return Trajectory(sec * NS + nsec, frame_id, names, times, *arrays)


def header_stamp_ns(data: bytes) -> int:
    """
    Return ``header.stamp`` [ns] of CDR bytes whose message starts with a std_msgs/Header.

    JointTrajectory and JointState do: the stamp is the payload's first 8 bytes, so a
    command can be judged by its time before anything else is read.  ValueError if the
    bytes are too short or not little-endian CDR.
    """
    if len(data) < 12 or data[:2] != ENCAPSULATION[:2]:
        raise ValueError('not little-endian CDR with a header stamp')
    return cdr_header_stamp(data)


def _fast_points(reader: _Reader, n: int, joints: int) -> Optional[tuple]:
    """Read n uniform points (all four fields of size joints) as one view; None otherwise."""
    if n == 0:
        return np.empty(0, np.int64), [None] * 4
    first = _point_dtype(reader.at, joints)
    rest = _point_dtype(reader.at + first.itemsize, joints)
    size = first.itemsize + (n - 1) * rest.itemsize
    if reader.at + size > len(reader.data):
        return None
    base = reader.at
    records = [np.frombuffer(reader.data, dtype=first, count=1, offset=base),
               np.frombuffer(reader.data, dtype=rest, count=n - 1, offset=base + first.itemsize)]
    for part in records:
        if any(np.any(part[f'n_{name}'] != joints) for name in FIELDS):
            return None
    reader.at += size
    times = np.concatenate([_times(part['sec'], part['nanosec']) for part in records])
    arrays = [np.concatenate([part[name] for part in records]) if joints else
              np.empty((n, 0)) for name in FIELDS]
    return times, arrays


def _slow_points(reader: _Reader, n: int, joints: int) -> tuple:
    """Read n points one by one, allowing empty fields; ValueError on mixed sizes."""
    times = np.empty(n, np.int64)
    values = {name: [] for name in FIELDS}
    for k in range(n):
        for name in FIELDS:
            values[name].append(reader.doubles())
        sec, nsec = reader.i32(), reader.u32()
        times[k] = _times(np.array([sec]), np.array([nsec]))[0]
    arrays = []
    for name in FIELDS:
        sizes = {row.shape[0] for row in values[name]}
        if sizes == {0}:
            arrays.append(None)
        elif sizes == {joints}:
            arrays.append(np.array(values[name]).reshape(n, joints))
        else:
            raise ValueError(f'{name}: sizes {sorted(sizes)} per point, expected {joints} '
                             'in every point, or none')
    return times, arrays


def _times(sec: np.ndarray, nsec: np.ndarray) -> np.ndarray:
    """Return Durations as int64 ns; nanosec >= 1e9 is malformed."""
    if np.any(nsec >= NS):
        raise ValueError('time_from_start.nanosec >= 1e9')
    return sec.astype(np.int64) * NS + nsec.astype(np.int64)
