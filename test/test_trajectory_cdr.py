"""The numpy JointTrajectory codec against rclpy's own serialisation."""

import random

from builtin_interfaces.msg import Duration
from cspr_dynamic_traj.ros import trajectory_cdr as cdr
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NS = 1_000_000_000


def _random_case(rng: np.random.Generator, n: int, names: list, frame_id: str) -> dict:
    joints = len(names)
    return {'stamp_ns': int(rng.integers(0, 2 ** 31)) * NS + int(rng.integers(0, NS)),
            'frame_id': frame_id, 'joint_names': names,
            'time_from_start_ns': np.sort(rng.integers(0, 10 * NS, n)),
            **{name: rng.normal(size=(n, joints)) * 10.0 ** rng.integers(-3, 4)
               for name in cdr.FIELDS}}


def _message(case: dict) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(case['stamp_ns'], NS)
    msg.header.frame_id = case['frame_id']
    msg.joint_names = list(case['joint_names'])
    for k, t in enumerate(case['time_from_start_ns'].tolist()):
        sec, nsec = divmod(t, NS)
        msg.points.append(JointTrajectoryPoint(
            **{name: case[name][k].tolist() for name in cdr.FIELDS},
            time_from_start=Duration(sec=sec, nanosec=nsec)))
    return msg


CASES = [(n, names, frame) for n in (0, 1, 2, 7, 300)
         for names in (['cable_1', 'cable_2', 'cable_3'], ['a'], ['joint_long_name', 'b'])
         for frame in ('', 'w', 'world', 'base_link_7')]


@pytest.mark.parametrize('n, names, frame_id', CASES)
def test_encode_is_what_rclpy_serialises(n, names, frame_id):
    """Same length as rclpy's bytes, and rclpy reads back exactly the message."""
    case = _random_case(np.random.default_rng(n + len(frame_id)), n, names, frame_id)
    ours = cdr.encode(**case)
    msg = _message(case)
    theirs = serialize_message(msg)
    assert len(ours) == len(theirs)
    assert deserialize_message(ours, JointTrajectory) == msg
    # Every byte but rclpy's unwritten padding: zero ours where rclpy's differ, compare again.
    diff = [k for k in range(len(ours)) if ours[k] != theirs[k]]
    assert all(ours[k] == 0 for k in diff)
    # At most 3 pad bytes after each string (frame_id, every name) and 4 before each
    # 8-aligned sequence and point time: the most rclpy's padding can differ in.
    assert len(diff) <= 3 * (1 + len(names)) + 4 * (4 * n + 1)


@pytest.mark.parametrize('n, names, frame_id', CASES)
def test_decode_reads_rclpy_bytes(n, names, frame_id):
    """Decoding rclpy's bytes gives the arrays back bit for bit."""
    case = _random_case(np.random.default_rng(7 * n + len(names)), n, names, frame_id)
    out = cdr.decode(serialize_message(_message(case)))
    assert out.stamp_ns == case['stamp_ns']
    assert out.frame_id == frame_id and out.joint_names == tuple(names)
    assert np.array_equal(out.time_from_start_ns, case['time_from_start_ns'])
    for name in cdr.FIELDS:
        if n == 0:
            assert getattr(out, name) is None
        else:
            assert np.array_equal(getattr(out, name), case[name])


def test_decode_empty_fields_and_mixed_sizes():
    """A field empty in every point is None; one empty in some points only is malformed."""
    case = _random_case(np.random.default_rng(1), 4, ['cable_1', 'cable_2', 'cable_3'], 'w')
    msg = _message(case)
    for point in msg.points:
        point.accelerations = []
        point.effort = []
    out = cdr.decode(serialize_message(msg))
    assert out.accelerations is None and out.effort is None
    assert np.array_equal(out.velocities, case['velocities'])
    msg.points[2].velocities = []
    with pytest.raises(ValueError, match='velocities: sizes'):
        cdr.decode(serialize_message(msg))


def test_decode_rejects_damage_with_value_error_only():
    """Truncations, flipped bytes and garbage raise ValueError, never anything else."""
    case = _random_case(np.random.default_rng(2), 20, ['cable_1', 'cable_2', 'cable_3'], 'world')
    data = serialize_message(_message(case))
    rng = random.Random(5)
    outcomes = {'ok': 0, 'error': 0}
    for cut in range(0, len(data) - 8, 7):
        with pytest.raises(ValueError):
            cdr.decode(data[:cut])
    for _ in range(300):
        damaged = bytearray(data)
        for _ in range(rng.randint(1, 6)):
            damaged[rng.randrange(4, len(damaged))] = rng.randrange(256)
        try:
            cdr.decode(bytes(damaged))
            outcomes['ok'] += 1
        except ValueError:
            outcomes['error'] += 1
    assert sum(outcomes.values()) == 300
    for junk in (b'', b'\x00\x01', b'\x01\x01\x00\x00' + data[4:], bytes(rng.randbytes(64))):
        with pytest.raises(ValueError):
            cdr.decode(junk)


def test_encode_refuses_shapes_and_negative_times():
    """Arrays of the wrong shape and negative times are refused, naming the field."""
    case = _random_case(np.random.default_rng(3), 3, ['cable_1', 'cable_2', 'cable_3'], 'w')
    with pytest.raises(ValueError, match='effort'):
        cdr.encode(**{**case, 'effort': case['effort'][:2]})
    with pytest.raises(ValueError, match='>= 0'):
        cdr.encode(**{**case, 'time_from_start_ns': np.array([-1, 0, 1])})
