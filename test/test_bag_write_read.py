"""Bags written by BagWriter read back with rosbags, the mcap reader and our reader."""

from pathlib import Path

from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.reader import deserialize
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.bag.schema import DELIMITER
from cspr_dynamic_traj.bag.schema import schema_text
from cspr_dynamic_traj.bag.schema import type_description_hash
from cspr_dynamic_traj.bag.writer import BagWriter
from cspr_dynamic_traj.bag.yamlio import load as yaml_load
import pytest

ensure_ament_prefix_path()

JOINTS = '/cspr/cable_setpoints'
POINT = '/cspr/platform_point'
NOTE = '/cspr/note'
CONFIG = '/cspr/config'
BEST_EFFORT = bag_qos.make_profile(reliability='best_effort', depth=5)


def _messages():
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    out = []
    for i in range(25):
        # A trailing empty float64[] makes rclpy's Fast CDR append 4 pad bytes, which
        # rosbags 0.11 rejects (it allows 3): fill effort so rosbags can check the rest.
        joints = JointState(name=['c1', 'c2', 'c3'], position=[0.1 * i, 0.2 * i, -0.3 * i],
                            velocity=[1.0, 2.0, float(i)], effort=[-1.0, 0.0, 1.0])
        joints.header.stamp.sec, joints.header.stamp.nanosec = 100 + i, 5 * i
        joints.header.frame_id = 'world'
        out.append((JOINTS, joints, 1_000_000_000 + i * 1_000_000))
        if i % 5 == 0:
            point = PointStamped()
            point.header.frame_id = 'base'
            point.point.x, point.point.y, point.point.z = float(i), -1.5, 2.25
            out.append((POINT, point, 1_000_000_000 + i * 1_000_000 + 500))
    out.append((NOTE, String(data='hello "bag": ünïcode'), 1_000_100_000))
    out.append((CONFIG, String(data='robot: lab'), 999_000_000))
    return [(topic, msg, stamp, serialize_message(msg)) for topic, msg, stamp in out]


TYPES = {JOINTS: 'sensor_msgs/msg/JointState', POINT: 'geometry_msgs/msg/PointStamped',
         NOTE: 'std_msgs/msg/String', CONFIG: 'std_msgs/msg/String'}


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """Write one bag with four topics, including a latched one; return (dir, msgs)."""
    directory = tmp_path_factory.mktemp('bags') / 'run'
    messages = _messages()
    with BagWriter(directory, chunk_size=2048) as writer:
        writer.add_topic(JOINTS, TYPES[JOINTS], bag_qos.to_yaml([bag_qos.make_profile()]))
        writer.add_topic(POINT, TYPES[POINT], bag_qos.to_yaml([BEST_EFFORT]))
        writer.add_topic(NOTE, TYPES[NOTE], '')
        writer.add_topic(CONFIG, TYPES[CONFIG], bag_qos.to_yaml([bag_qos.latched_profile()]))
        for topic, _, stamp, data in messages:
            writer.write(topic, data, stamp)
    return directory, messages


def _fields_equal(ours, theirs, fields):
    return all(getattr(ours, f) == getattr(theirs, f) for f in fields)


def test_rosbags_reads_every_message_with_right_type_and_values(bag):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, get_types_from_msg, Stores
    directory, sent = bag
    store = get_typestore(Stores.EMPTY)
    with Reader(directory) as reader:
        for connection in reader.connections:
            # Decoding with types parsed from the bag's own schema proves the text complete.
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        got = [(c.topic, c.msgtype, t, store.deserialize_cdr(d, c.msgtype))
               for c, t, d in reader.messages()]
    expected = sorted(sent, key=lambda m: m[2])
    assert [(t, s) for t, _, s, _ in expected] == [(t, s) for t, _, s, _ in got]
    for (topic, msg, _, _), (_, msgtype, _, decoded) in zip(expected, got):
        assert msgtype == TYPES[topic]
        if topic == JOINTS:
            assert list(decoded.position) == list(msg.position)
            assert list(decoded.velocity) == list(msg.velocity)
            assert decoded.name == msg.name and decoded.header.frame_id == 'world'
            assert decoded.header.stamp.sec == msg.header.stamp.sec
        elif topic == POINT:
            assert _fields_equal(decoded.point, msg.point, ('x', 'y', 'z'))
        else:
            assert decoded.data == msg.data


def test_schema_text_hash_matches_rosidl(bag):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, get_types_from_msg, Stores
    directory, _ = bag
    with Reader(directory) as reader:
        for connection in reader.connections:
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
            # RIHS01 covers every field of every nested type: equal hashes, equal types.
            assert store.hash_rihs01(connection.msgtype) == \
                type_description_hash(connection.msgtype)


def test_mcap_schemas_channels_and_statistics(bag):
    from mcap.reader import make_reader
    directory, sent = bag
    with open(next(directory.glob('*.mcap')), 'rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == 'ros2' and header.library.startswith('cspr_dynamic_traj ')
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == set(TYPES.values())  # one schema per type, shared by 2 topics
    joint_schema = schemas['sensor_msgs/msg/JointState']
    assert joint_schema.encoding == 'ros2msg'
    text = joint_schema.data.decode()
    assert text == schema_text('sensor_msgs/msg/JointState')
    assert f'\n\n{DELIMITER}MSG: std_msgs/Header\n' in text
    assert f'\n{DELIMITER}MSG: builtin_interfaces/Time\n' in text
    channels = {c.topic: c for c in summary.channels.values()}
    assert all(c.message_encoding == 'cdr' for c in channels.values())
    latched = bag_qos.from_yaml(channels[CONFIG].metadata['offered_qos_profiles'])
    assert latched[0]['durability'] == 'transient_local'
    assert channels[JOINTS].metadata['topic_type_hash'].startswith('RIHS01_')
    stats = summary.statistics
    assert stats.message_count == len(sent) and stats.chunk_count > 1
    assert stats.message_start_time == min(s for _, _, s, _ in sent)
    counts = {channels_topic: stats.channel_message_counts[c.id]
              for channels_topic, c in channels.items()}
    assert counts == {t: sum(1 for m in sent if m[0] == t) for t in TYPES}


def test_metadata_yaml_matches_file(bag):
    from rosbags.rosbag2 import Reader
    directory, sent = bag
    info = yaml_load((directory / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy' and info['compression_format'] == ''
    assert info['relative_file_paths'] == ['run_0.mcap']
    assert info['files'][0]['message_count'] == len(sent) == info['message_count']
    stamps = [s for _, _, s, _ in sent]
    assert info['starting_time']['nanoseconds_since_epoch'] == min(stamps)
    assert info['duration']['nanoseconds'] == max(stamps) - min(stamps)
    by_name = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    with Reader(directory) as reader:
        rosbags_counts = {c.topic: c.msgcount for c in reader.connections}
    assert {n: t['message_count'] for n, t in by_name.items()} == rosbags_counts
    config = by_name[CONFIG]['topic_metadata']
    assert config['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert config['serialization_format'] == 'cdr'
    assert config['type_description_hash'] == type_description_hash('std_msgs/msg/String')
    assert by_name[NOTE]['topic_metadata']['offered_qos_profiles'] == []


def test_our_reader_round_trip(bag):
    directory, sent = bag
    with open_bag(directory) as reader:
        assert reader.indexed and not reader.truncated
        assert {n: i.count for n, i in reader.topics.items()} == \
            {t: sum(1 for m in sent if m[0] == t) for t in TYPES}
        got = list(reader.messages())
        only_points = list(reader.messages([POINT]))
    assert [m.log_time_ns for m in got] == sorted(s for _, _, s, _ in sent)
    assert all(m.topic == POINT for m in only_points) and len(only_points) == 5
    first = next(m for m in got if m.topic == JOINTS)
    decoded = deserialize(first.type, first.data)
    assert list(decoded.position) == [0.0, 0.0, -0.0] and decoded.name == ['c1', 'c2', 'c3']
    file_reader = open_bag(next(directory.glob('*.mcap')))
    assert file_reader.message_count == len(sent)
    file_reader.close()


def test_schema_follows_rosbag2_rules():
    text = schema_text('geometry_msgs/msg/PointStamped')
    sections = text.split(DELIMITER)
    assert sections[0].startswith('# This represents a Point') and sections[0].endswith('\n\n')
    names = [s.splitlines()[0] for s in sections[1:]]
    # Sorted within each level, depth first, each type once, names as written in fields.
    assert names == ['MSG: geometry_msgs/Point', 'MSG: std_msgs/Header',
                     'MSG: builtin_interfaces/Time']
    marker = schema_text('visualization_msgs/msg/MarkerArray')
    assert marker.count('MSG: std_msgs/Header\n') == 1
    from ament_index_python.packages import get_package_share_directory
    own_text = Path(get_package_share_directory('std_msgs'), 'msg', 'String.msg').read_text()
    assert schema_text('std_msgs/msg/String') == own_text
    with pytest.raises(BagError, match='no .msg or .idl'):
        schema_text('std_msgs/msg/NoSuchType')
    with pytest.raises(BagError, match='invalid message type name'):
        schema_text('not a type')


def test_qos_yaml_round_trip_and_format():
    from rclpy.duration import Infinite
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    profile = QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL, deadline=Infinite)
    text = bag_qos.to_yaml([profile])
    assert text.splitlines()[:5] == [
        '- history: keep_last', '  depth: 7', '  reliability: best_effort',
        '  durability: transient_local', '  deadline:']
    assert '    sec: 9223372036\n    nsec: 854775807' in text
    back = bag_qos.qos_profiles_from_yaml(text)[0]
    assert back.depth == 7 and back.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert back.reliability == ReliabilityPolicy.BEST_EFFORT
    assert bag_qos.to_yaml([back]) == text
    # Version 8 metadata stored the rmw enum integers.
    old = bag_qos.from_yaml('- {history: 1, depth: 1, reliability: 1, durability: 1, '
                            'deadline: {sec: 0, nsec: 0}, lifespan: {sec: 0, nsec: 0}, '
                            'liveliness: 1, liveliness_lease_duration: {sec: 0, nsec: 0}, '
                            'avoid_ros_namespace_conventions: false}')
    assert old[0]['durability'] == 'transient_local' and old[0]['liveliness'] == 'automatic'
    assert bag_qos.to_yaml([]) == '[]' and bag_qos.from_yaml('') == []


def test_writer_refuses_bad_directories_and_topics(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(BagError, match='not empty'):
        BagWriter(tmp_path / 'full')
    (tmp_path / 'file').write_text('x')
    with pytest.raises(BagError, match='cannot create'):
        BagWriter(tmp_path / 'file' / 'bag')
    with BagWriter(tmp_path / 'ok') as writer:
        with pytest.raises(BagError, match='was not added'):
            writer.write('/nope', b'', 0)
        writer.add_topic('/a', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='already added'):
            writer.add_topic('/a', 'std_msgs/msg/Bool')
    with pytest.raises(BagError, match='closed'):
        writer.write('/a', b'', 0)
    with open_bag(tmp_path / 'ok') as empty:
        assert empty.message_count == 0 and list(empty.messages()) == []
