"""
Clean exits: record, run_recorder, replay, status --follow and call on SIGINT and SIGTERM.

(The two nodes' exits are test_node_logs.py's.)

Each command runs as a real process, is given time to reach its main loop (a marker in its
output, or its messages arriving), then gets the signal. Its logs must hold no ERROR or
WARN line, no traceback and none of rcl's complaints about an invalid context; the exit
status is the documented one and a recording is a finished bag.
"""

import signal
import sys
import time

from conftest import child_env, new_domain_id, spin_until
from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag.memcheck import joint_state_cdr
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.bag.writer import BagWriter
from cspr_dynamic_traj.ros.stop_signals import StopSignals
import live_nodes
import pytest

SIGNALS = [signal.SIGINT, signal.SIGTERM]
TOPIC = '/h14/points'


def _bag(path, count=2000):
    """Write a bag of ``count`` JointState messages 10 ms apart on TOPIC."""
    with BagWriter(path) as writer:
        writer.add_topic(TOPIC, 'sensor_msgs/msg/JointState',
                         bag_qos.to_yaml([bag_qos.make_profile()]))
        for i in range(count):
            stamp = 10**9 + i * 10**7
            writer.write(TOPIC, joint_state_cdr(stamp, (i, 0.0, 0.0)), stamp)
    return path


def _check_clean(proc, code):
    logs = proc.out + proc.err
    assert proc.proc.returncode == code, proc.logs()
    assert live_nodes.bad_lines(logs) == [], proc.logs()


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_record_finishes_the_bag_and_logs_no_error(tmp_path, sig):
    domain = new_domain_id()
    proc = live_nodes.cli('record', ['record', str(tmp_path / 'bag'), '--topics',
                                     f'{TOPIC}:sensor_msgs/msg/JointState'], domain, tmp_path)
    proc.wait_for(lambda: 'recording to' in proc.err, 60, 'recording start')
    proc.stop(sig)
    _check_clean(proc, 0)
    assert 'finished: 0 messages' in proc.err
    with open_bag(tmp_path / 'bag') as bag:
        assert not bag.truncated and bag.message_count == 0


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_run_recorder_node_exits_cleanly(tmp_path, sig):
    domain = new_domain_id()
    proc = live_nodes.start('run_recorder', [
        sys.executable, '-m', 'cspr_dynamic_traj.bag.run_recorder', '--ros-args', '-p',
        f'output:={tmp_path / "bag"}', '-p', f"topics:=['{TOPIC}:sensor_msgs/msg/JointState']"],
        child_env(domain), tmp_path)
    proc.wait_for(lambda: 'recording to' in proc.err, 60, 'recording start')
    proc.stop(sig)
    _check_clean(proc, 0)
    with open_bag(tmp_path / 'bag') as bag:
        assert not bag.truncated


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_replay_stops_mid_bag_and_logs_no_error(tmp_path, sig):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    domain = new_domain_id()
    bag = _bag(tmp_path / 'long')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    watcher = rclpy.create_node('replay_watcher', context=context)
    received = []
    watcher.create_subscription(JointState, TOPIC, received.append, 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(watcher)
    # --force: no 4-8 s watch for live publishers first (test_bag_cli covers it).
    proc = live_nodes.cli('replay', ['replay', str(bag), '--delay', '1', '--force'], domain,
                          tmp_path)
    try:
        spin_until(executor, lambda: len(received) >= 5, 60, 'five replayed messages',
                   step=0.05, check=proc.check_alive)
        proc.stop(sig)
    finally:
        executor.shutdown()
        watcher.destroy_node()
        rclpy.shutdown(context=context)
    _check_clean(proc, 0)
    published = int(proc.err.split('published ')[1].split()[0])
    assert 5 <= published < 2000, proc.err  # stopped in the middle, said how far it got


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_status_follow_exits_cleanly(tmp_path, sig):
    domain = new_domain_id()
    proc = live_nodes.cli('status', ['status', '--follow', '--timeout', '0.5'], domain,
                          tmp_path)
    proc.wait_for(lambda: 'no status from /cspr/trajectory_generator' in proc.out, 60,
                  'the first view')
    proc.stop(sig)
    _check_clean(proc, 3)  # 3: no generator was seen, stopped by a signal or not


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_call_interrupted_while_waiting_exits_cleanly(tmp_path, sig):
    domain = new_domain_id()
    proc = live_nodes.cli('call', ['call', 'stop', '--timeout', '60'], domain, tmp_path)
    proc.wait_for(lambda: 'waiting up to 60 s' in proc.err, 60, 'the waiting line')
    start = time.monotonic()
    proc.stop(sig)
    took = time.monotonic() - start
    lines = proc.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('cspr-traj call: waiting up to 60 s for '
                                                   '/cspr/trajectory_generator'), proc.logs()
    _check_clean(proc, 130)
    assert took < 5.0, f'{took:.1f} s from the signal to the exit'


def test_stop_signals_set_the_flag_and_absorb_a_second_signal():
    import os
    calls = []
    before = signal.getsignal(signal.SIGINT)
    with StopSignals(on_stop=lambda: calls.append(1)) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested.wait(5.0)
        os.kill(os.getpid(), signal.SIGINT)  # absorbed while stopping: no KeyboardInterrupt
        assert stop.requested.is_set()  # the handler has run: signals are taken between lines
        assert stop.signal_name == 'SIGTERM'  # the first one: what the nodes say they stop on
    assert calls == [1]
    assert signal.getsignal(signal.SIGINT) is before


def test_stop_signals_interrupt_mode_raises_keyboard_interrupt():
    import os
    with pytest.raises(KeyboardInterrupt):
        with StopSignals(interrupt=True):
            os.kill(os.getpid(), signal.SIGTERM)
            pytest.fail('SIGTERM did not interrupt')  # the handler raises before this line


def test_a_clean_up_that_hangs_ends_the_process_after_the_deadline(tmp_path):
    """A stop deadline: still running 0.5 s after SIGINT, the process says so and exits 1."""
    import subprocess
    script = (
        'import os, signal, sys, time\n'
        'from cspr_dynamic_traj.ros.stop_signals import StopSignals\n'
        'with StopSignals(exit_after_s=0.5) as signals:\n'
        '    print("ready", flush=True)\n'
        '    signals.requested.wait()\n'
        '    time.sleep(60)  # a clean-up that never ends\n')
    proc = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'ready'
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    code = proc.wait(timeout=30)
    took = time.monotonic() - sent
    err = proc.stderr.read()
    assert code == 1 and 0.5 <= took < 20.0, (code, took, err)
    assert 'the clean-up after SIGINT did not finish within 0.5 s: exiting with status 1' in err
