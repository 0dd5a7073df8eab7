"""The replay and record commands: argparse wiring, one-line errors and exit status 2."""

import argparse
import os
from pathlib import Path
import random
import re
import subprocess
import sys

from conftest import new_domain_id
from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag import recorder as bag_recorder
from cspr_dynamic_traj.bag import replay as bag_replay
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.memcheck import joint_state_cdr
from cspr_dynamic_traj.bag.writer import BagWriter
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
    bag_recorder.register_cli(subparsers)
    args = parser.parse_args(['replay', str(good_bag), '--rate', '4', '--topics', TOPIC,
                              '--loop', '--clock'])
    assert args.func is bag_replay.run_replay and args.rate == 4.0 and args.loop and args.clock
    args = parser.parse_args(['replay', str(tmp_path / 'nope')])
    assert args.func(args) == 2
    assert _one_line_error(capsys, 'no such file').startswith('cspr-traj replay: error: ')
    args = parser.parse_args(['record', str(tmp_path / 'out'), '--topics', '/a:bad'])
    assert args.func is bag_recorder.run_record and args.func(args) == 2
    _one_line_error(capsys, 'bad topic spec')
    args = parser.parse_args(['record', str(tmp_path / 'out')])
    assert args.func(args) == 2
    _one_line_error(capsys, 'nothing to record')


def test_record_into_non_empty_directory(good_bag):
    proc = subprocess.run(
        [sys.executable, '-c', 'import sys; from cspr_dynamic_traj.bag.recorder import '
         'record_main; sys.exit(record_main(sys.argv[1:]))', str(good_bag),
         '--topics', f'{TOPIC}:sensor_msgs/msg/JointState'],
        env=_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == \
        f'record: error: {good_bag}: bag directory exists and is not empty'


def _env():
    paths = [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]
    return dict(os.environ, PYTHONPATH=os.pathsep.join(paths))


def test_exit_status_of_a_real_process(tmp_path):
    missing = tmp_path / 'missing'
    proc = subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.bag.replay', str(missing)],
                          env=_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f'replay: error: {missing}: no such file or directory'
