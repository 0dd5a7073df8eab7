"""RunRecorder and Replayer through real rclpy nodes (one private DDS domain per test)."""

import random
import statistics
import time
from types import SimpleNamespace

from conftest import new_domain_id, spin_until
from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.reader import deserialize
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.bag.writer import BagWriter
import pytest

ensure_ament_prefix_path()

JOINTS = '/cspr/cable_setpoints'
POINT = '/cspr/platform_point'
CONFIG = '/cspr/config'


@pytest.fixture
def ros():
    """Yield a fresh rclpy context on a random domain, an executor and a node factory."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain_id())
    executor = SingleThreadedExecutor(context=context)
    nodes = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    def make(name):
        return add(rclpy.create_node(name, context=context))

    def until(predicate, timeout_s=10.0):
        spin_until(executor, predicate, timeout_s, 'condition reached', step=0.02)

    yield SimpleNamespace(context=context, executor=executor, node=make, add=add,
                          spin_until=until)
    executor.shutdown()
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=context)


def _latched_qos(depth=1):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    return QoSProfile(depth=depth, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _keep_all(reliability=None):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                      reliability=reliability or ReliabilityPolicy.RELIABLE)


def test_run_recorder_records_topics_with_offered_qos(ros, tmp_path):
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from cspr_dynamic_traj.bag.run_recorder import RunRecorder
    pubs = ros.node('publishers')
    joints = pubs.create_publisher(JointState, JOINTS, 1000)
    points = pubs.create_publisher(
        PointStamped, POINT, QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    config = pubs.create_publisher(String, CONFIG, _latched_qos())
    config.publish(String(data='before the recorder'))
    recorder = ros.add(RunRecorder(
        tmp_path / 'run', [f'{JOINTS}:sensor_msgs/msg/JointState',
                           f'{POINT}:geometry_msgs/msg/PointStamped',
                           f'{CONFIG}:std_msgs/msg/String'], context=ros.context))
    ros.spin_until(lambda: len(recorder.recorded_topics()) == 3)
    ros.spin_until(lambda: joints.get_subscription_count() and points.get_subscription_count())
    for i in range(50):
        joints.publish(JointState(name=['c1', 'c2', 'c3'], position=[float(i), 1.0, 2.0]))
        if i % 10 == 0:
            points.publish(PointStamped())
        ros.executor.spin_once(timeout_sec=0)
    ros.spin_until(lambda: recorder.recorder.writer.message_count == 56)
    recorder.finish()
    with open_bag(recorder.bag_directory) as bag:
        topics = bag.topics
        recorded = list(bag.messages())
    assert {n: t.count for n, t in topics.items()} == {JOINTS: 50, POINT: 5, CONFIG: 1}
    assert bag_qos.from_yaml(topics[POINT].qos_yaml)[0]['reliability'] == 'best_effort'
    assert bag_qos.from_yaml(topics[CONFIG].qos_yaml)[0]['durability'] == 'transient_local'
    latched = [deserialize(m.type, m.data).data for m in recorded if m.topic == CONFIG]
    assert latched == ['before the recorder']  # published before the recorder existed
    positions = [deserialize(m.type, m.data).position[0] for m in recorded if m.topic == JOINTS]
    assert positions == [float(i) for i in range(50)]
    assert all(b.log_time_ns >= a.log_time_ns for a, b in zip(recorded, recorded[1:]))


def test_run_recorder_all_discovers_topics(ros, tmp_path):
    from std_msgs.msg import String
    from cspr_dynamic_traj.bag.run_recorder import RunRecorder
    status = ros.node('status').create_publisher(String, '/cspr/status', 10)
    recorder = ros.add(RunRecorder(tmp_path / 'all', record_all=True, context=ros.context))
    ros.spin_until(lambda: '/cspr/status' in recorder.recorded_topics())
    ros.spin_until(lambda: status.get_subscription_count() > 0)
    for i in range(3):
        status.publish(String(data=f'status {i}'))
    counts = recorder.recorder.writer.topic_counts
    ros.spin_until(lambda: counts().get('/cspr/status') == 3)
    recorder.finish()
    assert not any('/_' in name for name in recorder.recorded_topics())
    with open_bag(recorder.bag_directory) as bag:
        assert bag.topics['/cspr/status'].count == 3
        assert [deserialize(m.type, m.data).data for m in bag.messages(['/cspr/status'])] == \
            ['status 0', 'status 1', 'status 2']


def test_run_recorder_needs_topics(ros, tmp_path):
    from cspr_dynamic_traj.bag.run_recorder import RunRecorder
    with pytest.raises(BagError, match='nothing to record'):
        RunRecorder(tmp_path / 'none', context=ros.context)
    with pytest.raises(BagError, match='bad topic spec'):
        RunRecorder(tmp_path / 'bad', ['no_type'], context=ros.context)


def _write_timing_bag(path, count, gap_ms, seed=7, latched=False):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    rng = random.Random(seed)
    stamp, sent = 5_000_000_000, []
    with BagWriter(path) as writer:
        writer.add_topic(JOINTS, 'sensor_msgs/msg/JointState',
                         bag_qos.to_yaml([bag_qos.make_profile()]))
        if latched:
            writer.add_topic(CONFIG, 'std_msgs/msg/String',
                             bag_qos.to_yaml([bag_qos.latched_profile()]))
            writer.write(CONFIG, serialize_message(_string('latched config')), stamp)
        for i in range(count):
            stamp += int(rng.uniform(*gap_ms) * 1e6)
            data = serialize_message(JointState(name=['c1'], position=[float(i)], effort=[1.0]))
            writer.write(JOINTS, data, stamp)
            sent.append((stamp, data))
    return sent


def _string(text):
    from std_msgs.msg import String
    return String(data=text)


def _raw_subscriber(ros, msg_type, topic, qos, name='timing_subscriber'):
    got = []
    node = ros.node(name)
    node.create_subscription(msg_type, topic, lambda data, info: got.append(
        (info['received_timestamp'], data)), qos, raw=True)
    return got


def _timed_replay(ros, path, sent, attempt):
    from sensor_msgs.msg import JointState
    from cspr_dynamic_traj.bag.replay import Replayer
    got = _raw_subscriber(ros, JointState, JOINTS, _keep_all(), f'timing_{attempt}')
    replayer = Replayer(ros.node(f'replayer_{attempt}'), path)
    ros.spin_until(lambda: replayer.wait_for_subscribers(0.0))
    # Nothing spins while playing: DDS stamps each sample on reception and the KEEP_ALL
    # reader queues it, so the receive times measure the player, not this executor.
    assert replayer.play() == len(sent)
    ros.spin_until(lambda: len(got) == len(sent))
    ros.executor.remove_node(replayer.node)
    assert [data for _, data in got] == [data for _, data in sent]
    errors = [abs((got[k][0] - got[k - 1][0]) - (sent[k][0] - sent[k - 1][0]))
              for k in range(1, len(sent))]
    # No drift: the whole run lasts as recorded, plus the stalls the player slipped by.
    span = (got[-1][0] - got[0][0]) - (sent[-1][0] - sent[0][0])
    assert abs(span - replayer.stats.slipped_ns) <= 1_000_000
    return errors, replayer.stats


def _busy_loop_probe(duration_s=0.3, seed=11):
    """Return the share of 1-8 ms busy waits that a bare loop (no ROS) overshot by 1 ms."""
    rng = random.Random(seed)
    late = total = 0
    stop = time.monotonic_ns() + int(duration_s * 1e9)
    while time.monotonic_ns() < stop:
        target = time.monotonic_ns() + int(rng.uniform(1.0, 8.0) * 1e6)
        while time.monotonic_ns() < target:
            pass
        late += time.monotonic_ns() - target > 1_000_000
        total += 1
    return late / total


def test_replay_keeps_order_bytes_and_spacing(ros, tmp_path):
    sent = _write_timing_bag(tmp_path / 'timing', 150, (1.0, 8.0))
    # This VM loses whole vCPUs for 5-50 ms a few times a second, more when other jobs
    # run, which no player can hide. The player slips its schedule after a stall, so a
    # stall costs only the gap it falls in: demand the 1 ms for 95% of the gaps in one of
    # up to four runs. Each run is preceded by a bare busy-loop probe; if even the probe
    # kept missing 1 ms, only the median gap is held to 1 ms (nothing is skipped).
    results, noise = [], []
    for attempt in range(4):
        noise.append(_busy_loop_probe())
        errors, stats = _timed_replay(ros, tmp_path / 'timing', sent, attempt)
        within = sum(e <= 1_000_000 for e in errors) / len(errors)
        results.append(within)
        print(f'replay run {attempt}: spacing error median '
              f'{statistics.median(errors) / 1e3:.0f} us, {100 * within:.1f}% within 1 ms, '
              f'max {max(errors) / 1e6:.2f} ms; {stats.slips} slips, '
              f'{stats.slipped_ns / 1e6:.1f} ms in all; bare-loop misses '
              f'{100 * noise[-1]:.1f}%')
        if within >= 0.95:
            assert statistics.median(errors) <= 100_000
            return
    if min(noise) > 0.02:
        # Too busy for 1 ms per gap (the bare loop itself misses it): the player must still
        # keep the typical gap to 1 ms, which a stall cannot fake.
        assert statistics.median(errors) <= 1_000_000, (results, noise)
        return
    assert max(results) >= 0.95, (results, noise)


def test_replay_rate_and_loop(ros, tmp_path):
    from sensor_msgs.msg import JointState
    from cspr_dynamic_traj.bag.replay import Replayer
    sent = _write_timing_bag(tmp_path / 'rate', 30, (4.0, 10.0))
    got = _raw_subscriber(ros, JointState, JOINTS, _keep_all())
    replayer = Replayer(ros.node('replayer'), tmp_path / 'rate', rate=2.0, loop=True)
    ros.spin_until(lambda: replayer.wait_for_subscribers(0.0))
    publisher = replayer.publishers[JOINTS]

    class StopAfterTwoPasses:
        count = 0

        first_pass_slips = 0

        def publish(self, data):
            publisher.publish(data)
            self.count += 1
            if self.count == len(sent):
                self.first_pass_slips = replayer.stats.slipped_ns
            if self.count == 2 * len(sent):
                replayer.stop()

    wrapper = replayer.publishers[JOINTS] = StopAfterTwoPasses()
    assert replayer.play() == 2 * len(sent)
    ros.spin_until(lambda: len(got) == 2 * len(sent))
    assert [d for _, d in got] == [d for _, d in sent] * 2
    # Half the recorded span (plus any stall the player slipped by), however busy the
    # machine: deadlines are absolute, so lateness below the slip threshold never adds up.
    span = got[len(sent) - 1][0] - got[0][0] - wrapper.first_pass_slips
    assert abs(span - (sent[-1][0] - sent[0][0]) / 2) <= 2_500_000


def test_replay_publishes_clock(ros, tmp_path):
    from rclpy.qos import ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from cspr_dynamic_traj.bag.replay import Replayer
    sent = _write_timing_bag(tmp_path / 'clock', 30, (8.0, 12.0))
    clocks = []
    ros.node('clock_listener').create_subscription(
        Clock, '/clock', lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
        _keep_all(ReliabilityPolicy.BEST_EFFORT))
    replayer = Replayer(ros.node('replayer'), tmp_path / 'clock', clock=True,
                        clock_rate_hz=100.0)
    ros.spin_until(lambda: replayer._clock_pub.get_subscription_count() > 0)
    replayer.play()
    span_s = (sent[-1][0] - sent[0][0]) / 1e9
    ros.spin_until(lambda: len(clocks) >= int(span_s * 100 * 0.5))  # stalls skip ticks
    assert clocks == sorted(clocks)
    assert sent[0][0] <= clocks[0] <= clocks[-1] <= sent[-1][0]


def test_replay_keeps_latched_topics_latched(ros, tmp_path):
    from std_msgs.msg import String
    from cspr_dynamic_traj.bag.replay import Replayer
    _write_timing_bag(tmp_path / 'latched', 3, (1.0, 2.0), latched=True)
    replayer = Replayer(ros.node('replayer'), tmp_path / 'latched')
    replayer.play()  # nobody listens yet
    late = []
    ros.node('late_joiner').create_subscription(
        String, CONFIG, lambda m: late.append(m.data), _latched_qos())
    ros.spin_until(lambda: late == ['latched config'])


def test_replay_unknown_topic_lists_bag_topics(ros, tmp_path):
    from cspr_dynamic_traj.bag.replay import Replayer
    _write_timing_bag(tmp_path / 'topics', 2, (1.0, 2.0))
    with pytest.raises(BagError, match=f'topic /nope is not in the bag \\(topics: {JOINTS}\\)'):
        Replayer(ros.node('replayer'), tmp_path / 'topics', topics=['/nope'])


def test_a_bag_recorded_from_a_replay_holds_the_same_messages(ros, tmp_path):
    """Replay a bag while run_recorder records it: same topics, bytes, order and QoS."""
    from cspr_dynamic_traj.bag.reader import open_bag
    from cspr_dynamic_traj.bag.replay import Replayer
    from cspr_dynamic_traj.bag.run_recorder import RunRecorder
    sent = _write_timing_bag(tmp_path / 'original', 60, (1.0, 3.0), latched=True)
    recorder = ros.add(RunRecorder(tmp_path / 'again', [
        f'{JOINTS}:sensor_msgs/msg/JointState', f'{CONFIG}:std_msgs/msg/String'],
        context=ros.context))
    replayer = Replayer(ros.node('re_player'), tmp_path / 'original')
    ros.spin_until(lambda: replayer.wait_for_subscribers(0.0)
                   and len(recorder.recorded_topics()) == 2)
    assert replayer.play() == len(sent) + 1
    counts = recorder.recorder.writer.topic_counts
    ros.spin_until(lambda: counts().get(JOINTS, 0) == len(sent) and counts().get(CONFIG, 0))
    recorder.finish()
    with open_bag(tmp_path / 'original') as original, open_bag(tmp_path / 'again') as again:
        first = [(m.topic, m.data) for m in original.messages()]
        second = [(m.topic, m.data) for m in again.messages()]
        assert sorted(first) == sorted(second)
        assert [d for t, d in first if t == JOINTS] == [d for t, d in second if t == JOINTS]
        assert 'transient_local' in again.topics[CONFIG].qos_yaml


def test_live_publishers_name_live_nodes_and_pass_replays(ros):
    """A publisher of a node that is not a replay is live; ours, rosbag2's and /rosout not."""
    from sensor_msgs.msg import JointState
    from cspr_dynamic_traj.bag.replay import live_publishers, watch_for_live_publishers
    import rclpy
    live = ros.add(rclpy.create_node('trajectory_generator', namespace='/cspr',
                                     context=ros.context))
    live.create_publisher(JointState, 'cable_setpoints', 10)
    ours = ros.node('cspr_bag_replay_4242')
    ours.create_publisher(JointState, JOINTS, 10)
    ros.node('rosbag2_player').create_publisher(JointState, POINT, 10)
    checker = ros.node('cspr_bag_replay_1')
    checker.create_publisher(JointState, JOINTS, 10)  # its own publisher does not count
    topics = [JOINTS, POINT, '/rosout', '/cspr/nobody']
    ros.spin_until(lambda: len(checker.get_publishers_info_by_topic(JOINTS)) == 3
                   and checker.get_publishers_info_by_topic(POINT))
    assert live_publishers(checker, topics) == [(JOINTS, '/cspr/trajectory_generator')]
    assert watch_for_live_publishers(checker, topics, min_s=0.1, quiet_s=0.1) == \
        [(JOINTS, '/cspr/trajectory_generator')]
    assert watch_for_live_publishers(checker, [POINT, '/rosout'], min_s=0.1, quiet_s=0.1) == []


def test_watch_stops_at_once_on_a_stop_request(ros):
    import threading
    from cspr_dynamic_traj.bag.replay import watch_for_live_publishers
    stop = threading.Event()
    stop.set()
    start = time.monotonic()
    assert watch_for_live_publishers(ros.node('checker'), [JOINTS], stop) == []
    assert time.monotonic() - start < 0.5


def test_replay_under_a_remap_prefix(ros, tmp_path):
    """Every topic, /clock included, goes under the prefix; nothing on the original names."""
    from rclpy.qos import ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from cspr_dynamic_traj.bag.replay import Replayer
    sent = _write_timing_bag(tmp_path / 'remap', 20, (1.0, 2.0))
    under = _raw_subscriber(ros, JointState, f'/replay{JOINTS}', _keep_all(), 'under')
    original = _raw_subscriber(ros, JointState, JOINTS, _keep_all(), 'original')
    clocks = []
    ros.node('clock_listener').create_subscription(
        Clock, '/replay/clock', clocks.append, _keep_all(ReliabilityPolicy.BEST_EFFORT))
    replayer = Replayer(ros.node('replayer'), tmp_path / 'remap', remap_prefix='replay/',
                        clock=True)
    assert replayer.publishers[JOINTS].topic_name == f'/replay{JOINTS}'
    assert replayer._clock_pub.topic_name == '/replay/clock'
    ros.spin_until(lambda: replayer.wait_for_subscribers(0.0))
    assert replayer.play() == len(sent)
    ros.spin_until(lambda: len(under) == len(sent) and clocks)
    assert [d for _, d in under] == [d for _, d in sent] and original == []


def test_topics_to_publish_and_bad_prefixes(tmp_path):
    from cspr_dynamic_traj.bag.reader import open_bag
    from cspr_dynamic_traj.bag.replay import is_replay_node, normalize_prefix
    from cspr_dynamic_traj.bag.replay import replay_node_name, topics_to_publish
    _write_timing_bag(tmp_path / 'names', 2, (1.0, 2.0), latched=True)
    with open_bag(tmp_path / 'names') as bag:
        assert sorted(topics_to_publish(bag, None)) == sorted([CONFIG, JOINTS])
        assert topics_to_publish(bag, [JOINTS], '/r', clock=True) == ['/r' + JOINTS, '/r/clock']
    assert is_replay_node(replay_node_name()) and is_replay_node('rosbag2_player')
    assert not is_replay_node('trajectory_generator')
    assert not is_replay_node('cspr_bag_replayer_x') and not is_replay_node('my_cspr_bag_replay')
    assert normalize_prefix('/a/b_2/') == '/a/b_2'
    for bad in ('/', '9x', 'a-b', 'a//b', '~x'):
        with pytest.raises(BagError, match=r'^--remap-prefix: got .*; accepted: a namespace'):
            normalize_prefix(bad)


def test_a_bag_of_cable_trajectory_replays_byte_for_byte(ros, tmp_path):
    """cable_trajectory (JointTrajectory, ~75 kB a message) replays as recorded, in order."""
    import numpy as np
    from trajectory_msgs.msg import JointTrajectory
    from cspr_dynamic_traj.bag.replay import Replayer
    from cspr_dynamic_traj.ros import trajectory_cdr
    topic = '/cspr/cable_trajectory'
    sent, stamp = [], 5_000_000_000
    rng = np.random.default_rng(3)
    with BagWriter(tmp_path / 'trajectory') as writer:
        writer.add_topic(topic, 'trajectory_msgs/msg/JointTrajectory',
                         bag_qos.to_yaml([bag_qos.make_profile()]))
        for _ in range(8):
            stamp += 50_000_000
            values = [rng.uniform(1.0, 3.0, (550, 3)) for _ in range(4)]
            data = trajectory_cdr.encode(stamp, 'world', ['cable_1', 'cable_2', 'cable_3'],
                                         np.arange(550, dtype=np.int64) * 1_000_000, *values)
            writer.write(topic, data, stamp)
            sent.append(data)
    got = _raw_subscriber(ros, JointTrajectory, f'/replay{topic}', _keep_all(), 'under')
    replayer = Replayer(ros.node('replayer'), tmp_path / 'trajectory', remap_prefix='replay/')
    ros.spin_until(lambda: replayer.wait_for_subscribers(0.0))
    assert replayer.play() == len(sent)
    ros.spin_until(lambda: len(got) == len(sent))
    print(f'\nreplayed {len(sent)} cable_trajectory messages of {len(sent[0])} bytes')
    assert [bytes(d) for _, d in got] == sent
    assert trajectory_cdr.decode(bytes(got[-1][1])).stamp_ns == stamp
