"""
The replay and record commands: argparse wiring, one-line errors and exit status 2.

And replay next to a live generator and simulator (real processes): refused without
--force, published beside the pair with --remap-prefix, and, with --force, harmless once
the simulator ignores stale setpoints.
"""

import argparse
from pathlib import Path
import random
import re
import subprocess
import sys

from conftest import child_env, new_domain_id
from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag import record_cli
from cspr_dynamic_traj.bag import replay as bag_replay
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.memcheck import joint_state_cdr
from cspr_dynamic_traj.bag.writer import BagWriter
import live_nodes
import pytest

ensure_ament_prefix_path()

ROOT = Path(__file__).resolve().parents[1]
TOPIC = '/cspr/cable_setpoints'


@pytest.fixture(autouse=True)
def own_domain(monkeypatch):
    """Give every test that may init rclpy a domain of its own, on this host only."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(new_domain_id()))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


@pytest.fixture
def good_bag(tmp_path):
    """Return a small complete bag (60 JointState messages 1 ms apart, 4 KiB chunks)."""
    path = tmp_path / 'good'
    with BagWriter(path, chunk_size=1024) as writer:
        writer.add_topic(TOPIC, 'sensor_msgs/msg/JointState',
                         bag_qos.to_yaml([bag_qos.make_profile()]))
        for i in range(60):
            stamp = 10**9 + i * 10**6
            writer.write(TOPIC, joint_state_cdr(stamp, (i, 0.0, 0.0)), stamp)
    return path


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert re.match(r'^(cspr-traj )?(replay|record): error: ', lines[0]), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def _mcap(bag: Path) -> Path:
    return next(bag.glob('*.mcap'))


def test_missing_file(tmp_path, capsys):
    missing = tmp_path / 'nowhere'
    assert bag_replay.replay_main([str(missing)]) == 2
    _one_line_error(capsys, str(missing), 'no such file')


def test_random_bytes(tmp_path, capsys):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(random.Random(3).randbytes(4096))
    assert bag_replay.replay_main([str(junk)]) == 2
    _one_line_error(capsys, str(junk), 'not an MCAP file')


def test_empty_file(tmp_path, capsys):
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    assert bag_replay.replay_main([str(empty)]) == 2
    _one_line_error(capsys, str(empty), 'empty file')


@pytest.mark.parametrize('keep', [5, 20])
def test_truncated_header(good_bag, tmp_path, capsys, keep):
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(_mcap(good_bag).read_bytes()[:keep])
    assert bag_replay.replay_main([str(cut)]) == 2
    _one_line_error(capsys, str(cut), 'truncated header')


def test_truncated_before_any_complete_chunk(good_bag, tmp_path, capsys):
    cut = tmp_path / 'cut.mcap'
    data = _mcap(good_bag).read_bytes()
    cut.write_bytes(data[:200])  # past the header, inside the first chunk
    assert bag_replay.replay_main([str(cut)]) == 2
    _one_line_error(capsys, str(cut), 'no complete message to replay', 'cut short')


def test_truncated_after_some_chunks_replays_with_a_warning(good_bag, tmp_path, capsys):
    cut = tmp_path / 'cut.mcap'
    data = _mcap(good_bag).read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    assert bag_replay.replay_main([str(cut), '--rate', '10']) == 0
    err = capsys.readouterr().err
    assert f'replay: warning: {cut}: cut short' in err
    assert 'replay: published ' in err


def test_unknown_topic_lists_the_bag_topics(good_bag, capsys):
    assert bag_replay.replay_main([str(good_bag), '--topics', '/nope']) == 2
    _one_line_error(capsys, 'topic /nope is not in the bag', f'(topics: {TOPIC})')


def test_bad_rate(good_bag, capsys):
    assert bag_replay.replay_main([str(good_bag), '--rate', '0']) == 2
    _one_line_error(capsys, 'rate must be positive')


def test_register_cli_wires_both_subcommands(good_bag, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog='cspr-traj')
    subparsers = parser.add_subparsers(dest='command', required=True)
    bag_replay.register_cli(subparsers)
    record_cli.register_cli(subparsers)
    args = parser.parse_args(['replay', str(good_bag), '--rate', '4', '--topics', TOPIC,
                              '--loop', '--clock'])
    assert args.func is bag_replay.run_replay and args.rate == 4.0 and args.loop and args.clock
    args = parser.parse_args(['replay', str(tmp_path / 'nope')])
    assert args.func(args) == 2
    assert _one_line_error(capsys, 'no such file').startswith('cspr-traj replay: error: ')
    args = parser.parse_args(['record', str(tmp_path / 'out'), '--topics', '/a:bad'])
    assert args.func is record_cli.run_record and args.func(args) == 2
    _one_line_error(capsys, 'bad topic spec')
    args = parser.parse_args(['record', str(tmp_path / 'out')])
    assert args.func(args) == 2
    _one_line_error(capsys, 'nothing to record')


def test_record_into_non_empty_directory(good_bag):
    proc = subprocess.run(
        [sys.executable, '-c', 'import sys; from cspr_dynamic_traj.bag.record_cli import '
         'record_main; sys.exit(record_main(sys.argv[1:]))', str(good_bag),
         '--topics', f'{TOPIC}:sensor_msgs/msg/JointState'],
        env=child_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == \
        f'record: error: {good_bag}: bag directory exists and is not empty'


def test_exit_status_of_a_real_process(tmp_path):
    missing = tmp_path / 'missing'
    proc = subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.bag.replay', str(missing)],
                          env=child_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f'replay: error: {missing}: no such file or directory'


# ------------------------------------------------------------- replay next to a live pair

# What a recording of the live pair holds: the generator's two streams, the drive's state.
TRAJECTORY_TOPIC, SETPOINT_TOPIC = '/cspr/cable_trajectory', '/cspr/cable_setpoints'
LIVE_TOPICS = (TRAJECTORY_TOPIC, SETPOINT_TOPIC, '/cspr/joint_states')
TYPES = {TRAJECTORY_TOPIC: 'trajectory_msgs/msg/JointTrajectory'}


def _recorded_run(path, seconds=8.0, rate=500.0, topics=LIVE_TOPICS):
    """Write the streams of a start on the lab's small ellipse, recorded an hour ago."""
    import math
    import time
    import numpy as np
    from rclpy.serialization import serialize_message
    from cspr_dynamic_traj.core.transitions import Options
    from cspr_dynamic_traj.generator import Generator, request_from_values
    from cspr_dynamic_traj.requests import robot_from_file
    from cspr_dynamic_traj.ros.messages import cable_state, cable_trajectory
    from cspr_dynamic_traj.stream import TrajectoryStream
    gen = Generator(robot_from_file(live_nodes.ROBOT_FILE), Options(frequency_law='quintic'),
                    live_nodes.REST, 0.1)
    small = {'center': live_nodes.REST, 'amplitude': [0.3, 0.3, 0.1],
             'phase': [0.0, math.pi / 2, 0.6], 'omega': 2.26}
    assert gen.handle('start', request_from_values(small), 0.0).success
    t = np.arange(0.0, seconds, 1.0 / rate)
    sample = gen.sample(t)
    origin = time.time_ns() - 3600 * 10**9
    messages = []  # (stamp, topic, CDR bytes)
    for k, tk in enumerate(t):
        stamp = origin + int(round(tk * 1e9))
        data = serialize_message(cable_state(stamp, sample.rho[k], sample.rho_dot[k],
                                             sample.tau[k], 'world'))
        messages += [(stamp, topic, data) for topic in topics if topic != TRAJECTORY_TOPIC]
    if TRAJECTORY_TOPIC in topics:
        # The generator's look-ahead trajectories at its 20 Hz, stop tails included.
        stream = TrajectoryStream(gen, rate, 0.5)
        for now in np.arange(0.0, seconds, 0.05):
            sent = stream.build(float(now))
            stream.sent(sent)
            t_ns = np.round(sent.t * 1e9).astype(np.int64)
            stamp = origin + int(t_ns[0])
            messages.append((stamp, TRAJECTORY_TOPIC, cable_trajectory(
                stamp, 'world', t_ns - t_ns[0], sent.rho, sent.rho_dot, sent.rho_ddot,
                sent.tau)))
    with BagWriter(path) as writer:
        for topic in topics:
            writer.add_topic(topic, TYPES.get(topic, 'sensor_msgs/msg/JointState'),
                             bag_qos.to_yaml([bag_qos.make_profile()]))
        for stamp, topic, data in sorted(messages, key=lambda m: m[0]):
            writer.write(topic, data, stamp)
    return path, len(messages)


def _wait_for_the_pair(watcher):
    watcher.spin_until(lambda: all(watcher.publishers(t) for t in LIVE_TOPICS), 60,
                       'publishers of the pair')


@pytest.mark.slow
def test_replay_next_to_a_live_pair_is_refused_or_goes_under_a_prefix(tmp_path):
    """Refused naming the topic and the node; --remap-prefix publishes beside the pair."""
    from sensor_msgs.msg import JointState
    domain = new_domain_id()
    bag, count = _recorded_run(tmp_path / 'run', seconds=2.0)
    procs, watcher = [], live_nodes.Watcher(domain)
    try:
        # 100 Hz: what is tested is the graph, and the shared machine is spared the load.
        procs = live_nodes.start_pair(domain, tmp_path, '-p', 'control_rate:=100.0',
                                      rest=live_nodes.REST)
        _wait_for_the_pair(watcher)
        refused = live_nodes.run_cli(['replay', str(bag)], domain, tmp_path)
        assert refused.proc.returncode == 3, refused.logs()
        # Which live topic is named first depends on what discovery showed first.
        lines = refused.err.splitlines()
        assert len(lines) == 1 and re.fullmatch(
            r'cspr-traj replay: error: /cspr/(cable_trajectory|cable_setpoints|joint_states) '
            r'already has a publisher that is not a replay, node '
            r'/cspr/(trajectory_generator|winch_simulator)'
            r'( \(and (1 more topic|2 more topics)\))?: refusing to publish into a live system; '
            r'--remap-prefix NS publishes under another namespace, --force publishes anyway',
            lines[0]), refused.logs()
        assert refused.out == ''

        under = []
        watcher.node.create_subscription(JointState, '/replay/cspr/cable_setpoints',
                                         under.append, 1000)
        looping = live_nodes.cli('replay_loop', ['replay', str(bag), '--loop',
                                                 '--remap-prefix', '/replay'], domain, tmp_path)
        procs.append(looping)
        watcher.spin_until(lambda: under, 60, 'a message under /replay')
        # A second replay beside the first: a replay is not a live publisher.
        second = live_nodes.cli('replay', ['replay', str(bag), '--rate', '4',
                                           '--remap-prefix', 'replay'], domain, tmp_path)
        assert watcher.spin_while(second, 60) == 0, second.logs()
        assert f'published {count} messages' in second.err
        for topic in (TRAJECTORY_TOPIC, SETPOINT_TOPIC):
            assert set(watcher.publishers(topic)) == {'/cspr/trajectory_generator'}
            replays = watcher.publishers(f'/replay{topic}')
            assert len(replays) == 1 and replays[0].startswith('/cspr_bag_replay_'), replays
        assert looping.stop() == 0 and live_nodes.bad_lines(looping.err) == []
    finally:
        live_nodes.stop_all(procs)
        watcher.close()


def _simulator_statuses(watcher):
    from diagnostic_msgs.msg import DiagnosticArray
    seen = []

    def take(msg):
        for s in msg.status:
            if s.hardware_id == 'cspr_winch_simulator':
                seen.append({kv.key: kv.value for kv in s.values} | {'_message': s.message})
    watcher.node.create_subscription(DiagnosticArray, '/diagnostics', take, 100)
    return seen


def _reports_second_publisher(status):
    """Whether a simulator status counts two or more publishers of its command topic."""
    for key, value in status.items():
        if 'publisher' in key.lower() and value.strip().isdigit() and int(value) >= 2:
            return True
    return False


RATE = 100.0  # Hz, the forced replay's pair


def _refused_by_stamp(statuses) -> int:
    """Return how many commands the simulator's last status says it refused by their stamps."""
    for status in reversed(statuses):
        match = re.search(r'\bstamp: (\d+)', status.get('bad commands by kind', ''))
        if match:
            return int(match[1])
    return 0


@pytest.mark.slow
def test_forced_replay_leaves_the_robot_on_its_plan(tmp_path):
    """
    --force next to a running pair: 0 slack events, on the plan, second publisher seen.

    The bag holds both of an hour-old run's command streams: the trajectories the simulator
    follows (refused by their stamps) and the setpoints it does not subscribe to.
    """
    import numpy as np
    from geometry_msgs.msg import PointStamped
    domain = new_domain_id()
    bag, _ = _recorded_run(tmp_path / 'run', topics=(TRAJECTORY_TOPIC, SETPOINT_TOPIC))
    procs, watcher = [], live_nodes.Watcher(domain)
    try:
        statuses = _simulator_statuses(watcher)
        refs, actual = [], []

        def point(into):
            return lambda m: into.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                          m.point.x, m.point.y, m.point.z))
        watcher.node.create_subscription(PointStamped, '/cspr/reference/position',
                                         point(refs), 1000)
        watcher.node.create_subscription(PointStamped, '/cspr/winch_simulator/end_effector',
                                         point(actual), 1000)
        # 100 Hz: this process takes the reference and the robot's position at the control
        # rate, and at 500 Hz a loaded machine left it only a third of them.
        procs = live_nodes.start_pair(domain, tmp_path, '-p', f'control_rate:={RATE}',
                                      rest=live_nodes.REST)
        start = live_nodes.cli('call', ['call', 'start', *live_nodes.SMALL], domain, tmp_path)
        assert watcher.spin_while(start, 60) == 0, start.logs()
        watcher.spin_until(lambda: len(refs) > 3 * RATE, 30, '3 s of the ellipse')  # periodic
        first_ns = refs[-1][0]
        # Looped until a second of it reached the simulator: --force publishes at once, and
        # on a loaded machine the simulator may discover the replay seconds later.
        replay = live_nodes.cli('replay', ['replay', str(bag), '--force', '--rate', '4',
                                           '--loop'], domain, tmp_path)
        procs.append(replay)
        watcher.spin_until(lambda: _refused_by_stamp(statuses) >= 80, 60,
                           'a second of replayed trajectories refused by their stamps')
        assert replay.stop() == 0 and live_nodes.bad_lines(replay.err) == [], replay.logs()
        watcher.spin_until(lambda: len(statuses) >= 4 and actual and actual[-1][0] >
                           refs[-1][0] - 200_000_000, 10, 'the simulator after the replay')
    finally:
        live_nodes.stop_all(procs)
        watcher.close()
    slack = [int(s['slack events']) for s in statuses if 'slack events' in s]
    assert slack and max(slack) == 0, f'slack events {max(slack)} ({statuses[-1]})'
    # On its plan: where the robot is against the generator's reference at the same stamp,
    # interpolated between neighbouring grid points only (a loaded generator skips stale
    # points: across a 0.2 s gap a chord of the ellipse is 8 mm off it).
    ref = np.array(refs, dtype=float)
    during = np.array([a for a in actual if a[0] >= first_ns and ref[0, 0] < a[0] <
                       ref[-1, 0]], dtype=float)
    after = np.searchsorted(ref[:, 0], during[:, 0])
    close = ref[after, 0] - ref[after - 1, 0] <= 2.5e9 / RATE  # neighbours on the grid
    assert np.count_nonzero(close) > 0.5 * len(during), (np.count_nonzero(close), len(during))
    during = during[close]
    expected = np.stack([np.interp(during[:, 0], ref[:, 0], ref[:, k]) for k in (1, 2, 3)], 1)
    worst = float(np.max(np.linalg.norm(during[:, 1:] - expected, axis=1)))
    print(f'\nforced replay: {_refused_by_stamp(statuses)} commands refused by their stamps, '
          f'slack events {max(slack)}, worst {worst * 1e3:.3f} mm off the plan over '
          f'{len(during)} samples')
    assert worst < 0.005, f'{worst * 1e3:.1f} mm off the plan during the replay'
    assert any(_reports_second_publisher(s) for s in statuses), statuses[-1]
    # Seen by name and marked as a replay.
    assert any(s['_message'].startswith('2 publishers on /cspr/cable_trajectory: ') and
               '(a replay)' in s['_message'] for s in statuses), [s['_message'] for s in statuses]
