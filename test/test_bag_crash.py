"""A recorder killed with SIGKILL, or stopped by SIGINT/SIGTERM, leaves a readable bag."""

from pathlib import Path
import signal
import subprocess
import sys
import time

from conftest import child_env, new_domain_id
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.reader import deserialize
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.bag.repair import repair_bag
from cspr_dynamic_traj.bag.yamlio import load as yaml_load
import live_nodes
import pytest

ensure_ament_prefix_path()

ROOT = Path(__file__).resolve().parents[1]
JOINTS = '/cspr/cable_setpoints'
CONFIG = '/cspr/config'

# Writes JointState messages as fast as it can until a signal ends it, then prints the count.
CORE_RECORDER = live_nodes.core_recorder(0.05)


def _metadata_count(directory: Path) -> int:
    try:
        text = (directory / 'metadata.yaml').read_text()
        return int(yaml_load(text)['rosbag2_bagfile_information']['message_count'])
    except (OSError, TypeError, KeyError):
        return -1


def _wait_for_count(directory: Path, at_least: int, proc, timeout_s: float = 20.0) -> int:
    """Poll metadata.yaml (rewritten after every flushed chunk) for a message count."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        count = _metadata_count(directory)
        if count >= at_least:
            return count
        assert proc.poll() is None, f'recorder exited early: {proc.returncode}'
        time.sleep(0.02)
    raise AssertionError(f'metadata.yaml never counted {at_least} messages')


def _start_core(out: Path):
    return subprocess.Popen([sys.executable, '-c', CORE_RECORDER, str(out)], env=child_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigkill_leaves_metadata_and_complete_chunks(tmp_path):
    from rosbags.rosbag2 import Reader
    out = tmp_path / 'killed'
    proc = _start_core(out)
    try:
        _wait_for_count(out, 3000, proc)
    finally:
        proc.kill()
        proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    in_metadata = _metadata_count(out)
    with open_bag(out) as bag:
        assert bag.truncated and not bag.indexed, 'a killed writer leaves no summary'
        assert bag.topics[JOINTS].count == bag.message_count >= in_metadata > 0
        positions = [deserialize(m.type, m.data).position[0] for m in bag.messages()]
    # Every message of every complete chunk, in order, none missing.
    assert positions == [float(i) for i in range(len(positions))]
    # rosbags finds the summary through the footer, which only close() writes: it cannot
    # open a killed bag, so say so rather than skip; repair_bag makes one it can open.
    with pytest.raises(Exception, match='magic|footer|summary'):
        with Reader(out) as reader:
            list(reader.messages())
    assert repair_bag(out, tmp_path / 'repaired') == len(positions)
    with Reader(tmp_path / 'repaired') as reader:
        assert [c.msgcount for c in reader.connections] == [len(positions)]


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_finishes_the_bag_with_a_summary(tmp_path, sig):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    out = tmp_path / 'stopped'
    proc = _start_core(out)
    _wait_for_count(out, 500, proc)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0, stderr
    written = int(stdout.split()[-1])
    with open(next(out.glob('*.mcap')), 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count == written
    assert summary.chunk_indexes and summary.statistics.chunk_count == len(summary.chunk_indexes)
    assert _metadata_count(out) == written
    with Reader(out) as reader:
        assert [c.msgcount for c in reader.connections] == [written]
    with open_bag(out) as bag:
        assert bag.indexed and not bag.truncated and bag.message_count == written


@pytest.mark.parametrize('reception_stamps', [False, True])
def test_run_recorder_main_stops_cleanly_on_sigint(tmp_path, reception_stamps):
    """Both executors of main(): EventsExecutor (default) and reception_stamps:=true."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    domain_id = new_domain_id()
    out = tmp_path / 'ros_run'
    topics = f"topics:=['{JOINTS}:sensor_msgs/msg/JointState','{CONFIG}:std_msgs/msg/String']"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('crash_test_publisher', context=context)
    proc = None
    try:
        joints = node.create_publisher(JointState, JOINTS, 1000)  # no drop if it lags
        latched = node.create_publisher(
            String, CONFIG, QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(String(data='published before the recorder started'))
        proc = subprocess.Popen(
            [sys.executable, '-m', 'cspr_dynamic_traj.bag.run_recorder', '--ros-args',
             '-p', f'output:={out}', '-p', topics,
             '-p', f'reception_stamps:={str(reception_stamps).lower()}'], env=child_env(domain_id),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 20
        while joints.get_subscription_count() < 1 or latched.get_subscription_count() < 1:
            assert time.monotonic() < deadline and proc.poll() is None, 'recorder never subscribed'
            time.sleep(0.01)
        sent_from = time.time_ns()
        for i in range(200):
            joints.publish(JointState(name=['c1'], position=[float(i)], effort=[0.0]))
            time.sleep(0.001)
        _wait_for_count(out, 201, proc)
        sent_to = time.time_ns()
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=20)
        assert proc.returncode == 0, stderr
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        node.destroy_node()
        rclpy.shutdown(context=context)
    with open_bag(out) as bag:
        assert bag.indexed and not bag.truncated
        assert {n: t.count for n, t in bag.topics.items()} == {JOINTS: 200, CONFIG: 1}
        assert 'transient_local' in bag.topics[CONFIG].qos_yaml
        config = next(bag.messages([CONFIG]))
        times = [m.log_time_ns for m in bag.messages([JOINTS])]
    assert deserialize(config.type, config.data).data == 'published before the recorder started'
    # Reception (DDS) or callback (clock) times: in order, within the publishing window.
    assert times == sorted(times) and sent_from <= times[0] and times[-1] <= sent_to
