"""
GeneratorClient.wait_ready and ``cspr-traj call``: wait until the generator can take a request.

In-process tests drive one executor with spin_once (the generator streams nothing:
``stream_mode`` manual); the real-process test types the README's "With ROS" block, line by
line as fast as a script can, nodes and all.
"""

import math
import os
from pathlib import Path
import re
import shlex
import signal
import time
from typing import List, Tuple

from conftest import child_env, new_domain_id
from cspr_dynamic_traj import cli
from cspr_dynamic_traj.client import GeneratorClient
from cspr_dynamic_traj.ros.trajectory_generator import TrajectoryGenerator
import live_nodes
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

ANCHORS = [1.6, 0.0, 3.0, -0.8, 1.4, 2.9, -0.8, -1.4, 3.1]
REST = [0.0, 0.0, 1.5]
SMALL = {'center': REST, 'amplitude': [0.3, 0.3, 0.1], 'phase': [0.0, math.pi / 2, 0.6]}


def _lab(require_state: bool) -> list:
    return [Parameter('anchors', value=ANCHORS), Parameter('mass', value=2.0),
            Parameter('tension_min', value=2.0), Parameter('tension_max', value=200.0),
            Parameter('cable_speed_max', value=4.0), Parameter('rest_position', value=REST),
            Parameter('require_state', value=require_state),
            Parameter('stream_mode', value='manual')]


@pytest.fixture
def pair(request):
    """Yield (generator, client, robot publisher, executor) in a private context."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain_id())
    gen = TrajectoryGenerator(context=context, parameter_overrides=_lab(request.param))
    node = rclpy.create_node('test_client', context=context)
    robot = node.create_publisher(JointState, '/cspr/joint_states', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(gen)
    executor.add_node(node)
    yield gen, GeneratorClient(node, executor=executor), robot, executor
    executor.shutdown()
    gen.destroy_node()
    node.destroy_node()
    rclpy.shutdown(context=context)


def _at_rest() -> JointState:
    """Measured joint states of a robot resting at REST."""
    anchors = np.reshape(ANCHORS, (3, 3))
    lengths = np.linalg.norm(anchors - np.array(REST), axis=1)
    return JointState(name=['cable_1', 'cable_2', 'cable_3'], position=lengths.tolist(),
                      velocity=[0.0, 0.0, 0.0], effort=[5.0, 5.0, 5.0])


@pytest.mark.parametrize('pair', [True], indirect=True)
def test_wait_ready_waits_for_the_robot_state_then_a_start_is_accepted(pair):
    gen, client, robot, executor = pair
    notes = []
    ready, missing = client.wait_ready(1.0, on_waiting=notes.append)
    assert not ready and missing == "the robot's state (unknown: no joint_states received yet)"
    assert notes == [missing]  # said once, after WAIT_NOTICE_S
    ok, message = client.request('start', omega=2.26, **SMALL)
    assert not ok and 'refusing to move' in message  # what the wait spares a user
    # The robot speaks up, at rest where the generator rests: known after 3 joint_states,
    # and the latched status is republished at once (nothing else publishes it with the
    # stream in manual mode).
    deadline = time.monotonic() + 10.0
    while (client.status or {}).get('robot_state') != 'known':
        assert time.monotonic() < deadline, client.status
        robot.publish(_at_rest())
        executor.spin_once(timeout_sec=0.01)
    assert gen.state == 'known'
    assert client.status['robot_state_detail'] == \
        'the robot rests where the generator says ([0.0, 0.0, 1.5] m)'
    assert client.wait_ready(1.0) == (True, '')
    ok, message = client.request('start', omega=2.26, **SMALL)
    assert ok, message


@pytest.mark.parametrize('pair', [False], indirect=True)
def test_wait_ready_needs_no_state_from_a_generator_that_requires_none(pair):
    gen, client, _, executor = pair
    assert client.wait_ready(10.0) == (True, '')
    assert gen.state == 'unknown'


@pytest.mark.parametrize('pair', [True], indirect=True)
def test_wait_ready_for_check_needs_only_the_services(pair):
    _, client, _, _ = pair
    assert client.wait_ready(10.0, need_state=False) == (True, '')
    ok, message = client.request('check', omega=2.26, **SMALL)
    assert ok, message


@pytest.mark.parametrize('argv, needle', [
    (['--timeout', '-1'], '--timeout: got -1.0; accepted: a finite number of seconds >= 0'),
    (['--timeout', 'nan'], '--timeout: got nan'),
    (['--ns', 'a b'], "--ns: got 'a b'; accepted: a namespace such as /cspr"),
    (['--ns', '/9lives'], "--ns: got '/9lives'"),
    (['--omega', 'inf'], '--omega: got inf; accepted: finite numbers'),
])
def test_call_bad_arguments_give_one_line_and_status_2(capsys, argv, needle):
    assert cli.main(['call', 'stop', *argv]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('cspr-traj call: error: '), lines
    assert needle in lines[0]


def test_call_without_a_generator_gives_up_after_the_timeout(tmp_path):
    proc = live_nodes.run_cli(['call', 'stop', '--timeout', '1'], new_domain_id(), tmp_path)
    assert proc.proc.returncode == 3, proc.logs()
    lines = proc.err.splitlines()
    assert lines == [
        'cspr-traj call: waiting up to 1 s for /cspr/trajectory_generator to have its '
        "services up and the robot's state known; missing now: its services (7 of 7 not up)",
        'cspr-traj call: error: /cspr/trajectory_generator not ready within 1 s: missing '
        'its services (7 of 7 not up)'], proc.logs()
    assert proc.out == ''


def readme_with_ros() -> List[str]:
    """Return the lines of the README's "With ROS" block."""
    text = (live_nodes.ROOT / 'README.md').read_text()
    block = text.split('\nWith ROS', 1)[1].split('```bash\n', 1)[1].split('\n```', 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def shell_commands(line: str) -> List[Tuple[List[str], bool]]:
    """Split a shell line at ';' and '&' into (argv, in the background); drop its comment."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=';&')
    lexer.whitespace_split = True
    lexer.commenters = '#'
    out, argv = [], []
    for token in lexer:
        if token in (';', '&'):
            out.append((argv, token == '&'))
            argv = []
        else:
            argv.append(token)
    return out + ([(argv, False)] if argv else [])


class Shell:
    """Types README lines as a shell runs them: jobs in the background, the rest to their end."""

    PROGRAMS = ('trajectory_generator', 'winch_simulator', 'cspr-traj')

    def __init__(self, domain: int, cwd: Path) -> None:
        self.domain, self.cwd = domain, cwd
        self.jobs: List[live_nodes.Proc] = []
        self.ran: List[Tuple[List[str], live_nodes.Proc]] = []

    def run(self, argv: List[str], background: bool) -> None:
        """Run one command: kill and wait on jobs, or start a program."""
        if argv[0] == 'kill':
            sig = signal.Signals['SIG' + argv[1].lstrip('-')]
            for job in self._jobs(argv[2:]):
                job.proc.send_signal(sig)
            return
        if argv[0] == 'wait':
            for job in self._jobs(argv[1:]):
                assert job.wait(60) == 0, job.logs()
            return
        assert argv[0] in self.PROGRAMS, argv
        name = '_'.join(argv[:2])
        proc = live_nodes.start(name, [live_nodes.console_script(argv[0]), *argv[1:]],
                                child_env(self.domain), self.cwd, cwd=self.cwd)
        self.ran.append((argv, proc))
        if background:
            self.jobs.append(proc)
            return
        assert proc.wait(120) == 0, f'{" ".join(argv)}:\n{proc.logs()}'
        proc.took = time.monotonic() - proc.started

    def _jobs(self, specs: List[str]) -> List[live_nodes.Proc]:
        """Return the jobs of specs such as %1 (all jobs when there are none)."""
        return [self.jobs[int(spec.lstrip('%')) - 1] for spec in specs] or self.jobs

    def finished(self, program: str, verb: str) -> List[live_nodes.Proc]:
        """Return the finished runs of ``program verb``."""
        return [p for argv, p in self.ran if argv[:2] == [program, verb]]


@pytest.mark.slow
def test_the_readme_with_ros_block_typed_as_fast_as_a_script_works(tmp_path):
    """
    Every line of the README's "With ROS" block, each started as soon as the one before ended.

    In a directory of its own (the bag and the plots go there) with the repository's
    config/. Each command must exit with status 0 and print no error or warning.
    """
    (tmp_path / 'config').symlink_to(live_nodes.ROOT / 'config')
    shell = Shell(new_domain_id(), tmp_path)
    lines = readme_with_ros()
    assert [line.split()[0] for line in lines[:2]] == ['trajectory_generator', 'winch_simulator']
    started = time.monotonic()
    try:
        for line in lines:
            for argv, background in shell_commands(line):
                shell.run(argv, background)
    finally:
        live_nodes.stop_all(shell.jobs)
    calls = shell.finished('cspr-traj', 'call')
    for argv, proc in shell.ran[2:]:
        assert live_nodes.bad_lines(proc.out + proc.err) == [], f'{" ".join(argv)}:\n{proc.logs()}'
    verdicts = [c.out.splitlines()[0].split(':')[0] for c in calls]
    assert verdicts == ['feasible', 'accepted start', 'accepted change_frequency',
                        'accepted stop'], verdicts
    # A call that waits says so in one line; one that finds the generator ready says nothing.
    for call in calls:
        assert call.err == '' or (len(call.err.splitlines()) == 1 and call.err.startswith(
            'cspr-traj call: waiting up to 10 s for /cspr/trajectory_generator to have its '
            'services up')), call.err
    status = shell.finished('cspr-traj', 'status')[0].out
    assert '  robot    known: the robot rests where the generator says ([0.0, 0.0, 1.9] m)' \
        in status, status
    replayed = shell.finished('cspr-traj', 'replay')[0].err
    assert re.search(r'published [1-9]\d* messages from run_bag', replayed), replayed
    plots = shell.finished('cspr-traj', 'plot')[0].out.split()
    assert {Path(p).name for p in plots} >= {'tensions.png', 'path3d.png', 'lengths.png'}
    assert all((tmp_path / p).stat().st_size > 0 for p in plots)
    start = calls[1]
    print(f'\nREADME "With ROS" block, {len(lines)} lines: an accepted start '
          f'{start.started + start.took - shell.ran[0][1].started:.1f} s after launching the '
          f'nodes; all done in {time.monotonic() - started:.1f} s; load average '
          f'{os.getloadavg()[0]:.2f}; calls: '
          + ', '.join(f'{c.took:.1f} s' for c in calls))
