"""
The process launcher (cspr_dynamic_traj.processes) on small Python children, no ROS.

Each child is a few lines of Python: it prints, ignores a signal, or waits; the test checks
the log capture, the JSON events, the deadline of every wait, the stop sequence (SIGINT,
then SIGTERM, then SIGKILL), suspend and resume, and the environment a child gets.
"""

import os
import signal
import sys
import time

from cspr_dynamic_traj import processes
import pytest

# Prints a JSON line and a plain one, then ignores `argv[1]` signals until it is killed.
STUBBORN = r"""
import json, signal, sys, time
for name in sys.argv[1:]:
    signal.signal(getattr(signal, name), signal.SIG_IGN)
print(json.dumps({'event': 'up', 'domain': __import__('os').environ.get('ROS_DOMAIN_ID')}),
      flush=True)
print('plain line', flush=True)
sys.stderr.write('to the log\n')
sys.stderr.flush()
while True:
    print(json.dumps({'event': 'tick', 't': time.monotonic()}), flush=True)
    time.sleep(0.01)
"""


def _child(tmp_path, *ignored: str) -> processes.Process:
    return processes.Process('child', [sys.executable, '-c', STUBBORN, *ignored],
                             processes.environment(7), str(tmp_path), stdout='lines')


def test_lines_events_log_and_environment(tmp_path):
    """JSON lines become events, stderr goes to the log, the domain and package are set."""
    proc = _child(tmp_path)
    try:
        took = proc.wait_for(lambda: len(proc.events) >= 3, 20.0, 'three events')
        assert took < 20.0
        assert proc.events[0] == {'event': 'up', 'domain': '7'}
        assert 'plain line' in proc.lines
        proc.wait_for(lambda: 'to the log' in proc.log_text(), 5.0, 'the log line')
    finally:
        code = proc.stop()
    assert code == -signal.SIGINT or code == 1  # a KeyboardInterrupt traceback exits 1
    env = processes.environment(3, base={'ROS_STATIC_PEERS': '10.0.0.1', 'PYTHONPATH': 'x'})
    assert env['ROS_DOMAIN_ID'] == '3' and 'ROS_STATIC_PEERS' not in env
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['PYTHONPATH'].split(os.pathsep) == [processes.PACKAGE_PARENT, 'x']


def test_stop_goes_on_to_sigterm_then_sigkill(tmp_path):
    """A child deaf to SIGINT gets SIGTERM; deaf to both, SIGKILL, each after its deadline."""
    short = ((signal.SIGINT, 0.5), (signal.SIGTERM, 0.5), (signal.SIGKILL, 5.0))
    for ignored, expected in ((('SIGINT',), -signal.SIGTERM),
                              (('SIGINT', 'SIGTERM'), -signal.SIGKILL)):
        proc = _child(tmp_path, *ignored)
        proc.wait_for(lambda: proc.events, 20.0, 'the first event')
        start = time.monotonic()
        assert proc.stop(short) == expected
        took = time.monotonic() - start
        print(f'\nignoring {ignored}: stopped by {expected} in {took:.2f} s')
        assert 0.4 < took < 5.0 * len(ignored)


def test_suspend_resume_and_kill(tmp_path):
    """A suspended child prints nothing; resumed it goes on; kill reaps it at once."""
    proc = _child(tmp_path)
    try:
        proc.wait_for(lambda: proc.events, 20.0, 'the first event')
        stop_ns = proc.suspend()
        time.sleep(0.3)  # the fault itself: 0.3 s suspended
        count = len(proc.events)
        time.sleep(0.3)
        assert len(proc.events) == count  # nothing printed while stopped
        cont_ns = proc.resume()
        proc.wait_for(lambda: len(proc.events) > count + 2, 10.0, 'events after SIGCONT')
        ticks = [e['t'] for e in proc.events if e['event'] == 'tick']
        gap = max(b - a for a, b in zip(ticks, ticks[1:]))
        suspended = (cont_ns - stop_ns) / 1e9
        print(f'\nlargest gap between ticks {gap:.3f} s (suspended {suspended:.3f} s)')
        assert gap >= 0.55
        proc.suspend()
        killed = proc.kill()  # a suspended process dies of SIGKILL too
        assert killed > cont_ns and proc.returncode == -signal.SIGKILL
    finally:
        proc.stop()


def test_stdout_to_a_file_of_its_own(tmp_path):
    """stdout='file': what the child prints on stdout apart from its stderr (the log)."""
    proc = processes.Process('cli', [sys.executable, '-c', 'import sys; print("out"); '
                                     'sys.stderr.write("err\\n")'], None, str(tmp_path),
                             stdout='file')
    assert proc.wait(20.0) == 0
    assert proc.out_text() == 'out\n' and proc.log_text() == 'err\n'
    with pytest.raises(ValueError, match='accepted log, lines, file'):
        processes.Process('bad', [sys.executable, '-c', 'pass'], stdout='pipe')


def test_waits_fail_with_the_deadline_or_the_exit(tmp_path):
    """A wait past its deadline names what it waited for; a dead child fails it at once."""
    with pytest.raises(processes.ProcessError, match='no nothing within 0.2 s'):
        processes.poll(lambda: False, 0.2, 'nothing')
    with processes.Processes(str(tmp_path)) as group:
        dead = group.start('dead', [sys.executable, '-c', 'import sys; sys.exit(3)'])
        start = time.monotonic()
        with pytest.raises(processes.ProcessError, match='dead exited with status 3'):
            dead.wait_for(lambda: False, 30.0, 'anything')
        assert time.monotonic() - start < 10.0
        with pytest.raises(processes.ProcessError, match='dead exited'):
            group.check_alive()
        alive = group.start('alive', [sys.executable, '-c', 'import time; time.sleep(60)'])
        with pytest.raises(processes.ProcessError, match='already running'):
            group.start('alive', [sys.executable, '-c', 'pass'])
    assert alive.returncode == -signal.SIGINT or alive.returncode == 1
    assert processes.cli_command('status')[-3:] == ['-m', 'cspr_dynamic_traj.cli', 'status']
    assert processes.node_command('winch_simulator', 'robot.yaml', '-p', 'x:=1')[2:] == [
        'cspr_dynamic_traj.ros.winch_simulator', '--ros-args', '--params-file', 'robot.yaml',
        '-p', 'x:=1']
