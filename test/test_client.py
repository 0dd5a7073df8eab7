"""
GeneratorClient.wait_ready and ``cspr-traj call``: wait until the generator can take a request.

In-process tests drive one executor with spin_once (the generator streams nothing:
``stream_mode`` manual); the real-process tests start the node pair as a user does and
type the README's calls at once, without waiting.
"""

import math
import time

from conftest import new_domain_id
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


LAB = ['--center', '0', '0', '1.5', '--amplitude', '1.1', '0.9', '0.25',
       '--phase', '0', '1.5708', '0.6']
README = [['check', *LAB, '--omega', '2.6'], ['start', *LAB, '--omega', '2.26'],
          ['change_frequency', '--omega', '2.6'], ['stop']]


@pytest.mark.slow
def test_readme_calls_typed_right_after_starting_the_nodes_succeed(tmp_path):
    """The README's "With ROS" calls, each started as soon as the previous one ended."""
    domain = new_domain_id()
    procs = []
    try:
        procs = live_nodes.start_pair(domain, tmp_path)
        started = time.monotonic()
        calls = []
        for args in README:
            calls.append(live_nodes.run_cli(['call', *args], domain, tmp_path))
            assert calls[-1].proc.returncode == 0, calls[-1].logs()
            verdict = calls[-1].out.splitlines()[0]
            assert verdict.startswith('feasible' if args[0] == 'check' else 'accepted'), \
                verdict
        first = calls[1]  # the first call that needs the robot's state
        took = ', '.join(f'{args[0]} {c.took:.1f} s' for args, c in zip(README, calls))
        print(f'\nREADME calls after a cold start of both nodes: {took}; all done '
              f'{time.monotonic() - started:.1f} s after the nodes were started; start said: '
              f'{first.err.strip()!r}')
        # A call that waits says so in one line; one that finds the generator ready (the
        # pair is ready at once now) says nothing.
        assert all(len(c.err.splitlines()) == 1 and 'waiting up to 10 s for '
                   '/cspr/trajectory_generator' in c.err for c in calls if c.err)
        assert all(live_nodes.bad_lines(c.out + c.err) == [] for c in calls)
    finally:
        live_nodes.stop_all(procs)
