"""
Node winch_simulator on cable_trajectory: look-ahead trajectories in, a robot that stays safe.

At rest from its first moment; following trajectories, refusing bad ones, reporting a
second publisher, exiting cleanly.

Each test has its own rclpy.Context on a domain from conftest.new_domain_id (LOCALHOST
discovery), drives one executor with spin_once loops bounded by deadlines, and publishes
JointTrajectory CDR bytes built from the analytic core's plan (``trajectories.py``), as the
generator will.  Run with ``-s`` to see the figures.
"""

from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Callable, List

from conftest import child_env, new_domain_id, spin_until
from cspr_dynamic_traj.core.errors import InvalidInput
from cspr_dynamic_traj.ros.qos import STREAM_QOS
from cspr_dynamic_traj.ros.winch_simulator import WinchSimulatorNode
from cspr_dynamic_traj.wire import stamp_ns as to_ns
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectories import encode, lab_plan, message, NS, plan_points
from trajectory_msgs.msg import JointTrajectory
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAB_PARAMS = str(ROOT / 'config' / 'lab_robot.yaml')
REST = [0.0, 0.0, 1.5]  # the lab ellipse's centre, where its plan starts and ends
PERIOD_S = 0.05  # the generator's trajectory rate, 20 Hz


class Harness:
    """A private context and domain, one simulator, a test node and one executor."""

    def __init__(self, *overrides: Parameter, publisher_node: str = 'trajectory_test',
                 topic: str = 'cable_trajectory') -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=new_domain_id())
        self.sim = WinchSimulatorNode(
            context=self.context, cli_args=['--ros-args', '--params-file', LAB_PARAMS],
            parameter_overrides=[Parameter('initial_position', value=REST), *overrides])
        self.node = rclpy.create_node(publisher_node, namespace='cspr', context=self.context,
                                      start_parameter_services=False)
        kind = JointTrajectory if topic == 'cable_trajectory' else JointState
        self.pub = self.node.create_publisher(kind, topic, STREAM_QOS)
        self.joints: List[tuple] = []
        self.slack: List[dict] = []
        self.diagnostics: List[tuple] = []
        self.node.create_subscription(JointState, 'joint_states', self._on_joints, 1000)
        self.node.create_subscription(String, 'winch_simulator/slack_events',
                                      lambda m: self.slack.extend(yaml.safe_load(m.data)), 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.sim)
        self.executor.add_node(self.node)
        self.clock = self.node.get_clock()
        assert self.spin_until(lambda: self.sim.count_publishers('/cspr/' + topic) >= 1 and
                               self.sim.count_subscribers('/cspr/joint_states') >= 1, 10.0)

    def _on_joints(self, msg: JointState) -> None:
        self.joints.append((to_ns(msg.header.stamp), list(msg.position), list(msg.velocity),
                            list(msg.effort)))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if 'winch_simulator' in status.name:
                self.diagnostics.append((status.level, status.message,
                                         {kv.key: kv.value for kv in status.values}))

    def now(self) -> int:
        return self.clock.now().nanoseconds

    def spin_until(self, condition: Callable[[], bool], timeout: float = 5.0) -> bool:
        """Spin until condition() or the deadline; return condition()."""
        return spin_until(self.executor, condition, timeout, step=0.005)

    def send(self, data: bytes) -> None:
        """Publish one trajectory's bytes and spin until the simulator has handled it."""
        count = self.sim.commands_received + 1
        self.pub.publish(data)
        assert self.spin_until(lambda: self.sim.commands_received >= count)

    def diagnosed(self, condition: Callable[[tuple], bool]) -> bool:
        """Ask for a report and spin until one meets the condition."""
        self.sim.publish_diagnostics()
        return self.spin_until(lambda: any(condition(d) for d in self.diagnostics), 3.0)

    def close(self) -> None:
        self.executor.shutdown()
        self.sim.destroy_node()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def make():
    """Build harnesses; close them all at the end of the test."""
    made: List[Harness] = []

    def build(*overrides: Parameter, **kwargs) -> Harness:
        made.append(Harness(*overrides, **kwargs))
        return made[-1]

    yield build
    for harness in made:
        harness.close()


@pytest.fixture(scope='module')
def lab():
    """Return the lab robot and the plan start, stop on the lab ellipse (ends at rest)."""
    return lab_plan()


def rest_message(robot, plan, stamp_ns: int, seconds: float = 1.0) -> bytes:
    """Return a trajectory holding the plan's initial rest for ``seconds`` from stamp_ns."""
    return encode(stamp_ns, plan_points(robot, plan, np.zeros(int(seconds / 0.01) + 1)) |
                  {'t': np.arange(int(seconds / 0.01) + 1) * 0.01})


# ----------------------------------------------------------------------- start-up
def test_the_robot_is_at_rest_at_initial_position_before_any_command(make, lab):
    """joint_states from the first moment; OK diagnostics; nothing armed, nothing refused."""
    robot, plan = lab
    h = make()
    assert h.spin_until(lambda: len(h.joints) >= 50)
    rho = np.linalg.norm(robot.anchors - np.array(REST), axis=1)
    for _, position, velocity, effort in h.joints:
        assert np.allclose(position, rho, atol=1e-9) and np.allclose(velocity, 0.0, atol=1e-9)
        assert np.allclose(effort, robot.static_tensions(REST), rtol=1e-6)
    stamps = np.array([j[0] for j in h.joints])
    assert np.all(np.diff(stamps) > 0) and abs(stamps[-1] - h.now()) < 0.1 * NS
    # The 2 Hz report names the command topic's publishers.
    assert h.spin_until(lambda: any(d[2].get('command publishers') == '/cspr/trajectory_test'
                                    for d in h.diagnostics), 3.0)
    level, message_text, values = h.diagnostics[-1]
    assert values['follower'] == 'holding the initial rest'
    assert level == DiagnosticStatus.OK, message_text
    assert message_text == 'at rest, waiting for the first command'
    assert values['watchdog'] == 'not armed' and values['bad commands'] == '0'
    assert values['command topic'] == '/cspr/cable_trajectory'


# ---------------------------------------------------------------------- following
def _stream(h: Harness, robot, plan, origin_ns: int, last_start: float, settle: float) -> int:
    """
    Publish what the generator would, every 50 ms up to ``last_start``, then nothing.

    Each message holds the 1 kHz grid over 0.5 s from its plan time, then a 20 ms tail to the
    plan's end at rest.  After the last (the generator killed) spin until the plan's end plus
    ``settle``; return how many were sent.
    """
    starts = np.arange(0.0, last_start + 1e-9, PERIOD_S)
    messages = [message(robot, plan, origin_ns + round(t * NS), t) for t in starts]
    h.pub.publish(messages[0])  # ahead of its stamp: in force from its first point
    sent, end = 1, origin_ns + round((plan.end_time + settle) * NS)
    while h.now() < end:
        if sent < len(messages) and h.now() >= origin_ns + round(starts[sent] * NS):
            h.pub.publish(messages[sent])
            sent += 1
        h.executor.spin_once(timeout_sec=0.002)
    return sent


def test_a_stream_that_stops_mid_motion_leaves_the_robot_at_rest_taut(make, lab):
    """
    Trajectories at 20 Hz until plan time 2.4 s, then none: the robot ends at rest, taut.

    It goes on along the last one's tail, out of the static workspace and back, to rest at
    the centre with no slack.  Meanwhile ERROR 'trajectory stream lost', then WARN at rest.
    """
    robot, plan = lab
    h = make()
    origin = h.now() + round(0.2 * NS)  # ahead, within the drive's stamp_tolerance
    sent = _stream(h, robot, plan, origin, 2.4, settle=0.6)
    stats = h.sim.stats()
    assert sent == 49 and h.sim.commands_accepted == 49, h.sim.bad.last
    levels = [(d[0], d[1]) for d in h.diagnostics]
    print(f'\nstream stopped at 2.4 s: {stats["slack_event_count"]} slack events, min tension '
          f'{min(stats["min_tension"]):.3f} N, max tracking error '
          f'{stats["max_position_error"] * 1e3:.3f} mm, watchdog trips '
          f'{stats["watchdog_trips"]}, final speed {np.linalg.norm(h.sim.sim.velocity):.2e} m/s')
    assert stats['slack_event_count'] == 0 and h.slack == []
    assert min(stats['min_tension']) > 1.0
    assert stats['max_position_error'] < 1e-3
    assert np.linalg.norm(h.sim.sim.position - np.array(REST)) < 1e-4
    assert np.linalg.norm(h.sim.sim.velocity) < 1e-3
    # At least the trip after the last message (a loaded machine may delay this test's own
    # 20 Hz loop past the 0.25 s timeout too).
    assert stats['follower'] == 'holding the last point' and stats['watchdog_trips'] >= 1
    assert (DiagnosticStatus.ERROR, 'trajectory stream lost') in levels
    at_rest = (DiagnosticStatus.WARN, 'trajectory stream lost; at rest on the last point')
    assert at_rest in levels and levels.index(at_rest) > levels.index(
        (DiagnosticStatus.ERROR, 'trajectory stream lost'))
    assert h.diagnosed(lambda d: d[2].get('follower') == 'holding the last point' and
                       d[2].get('watchdog') == 'tripped')


def test_a_new_trajectory_replaces_the_old_at_its_first_point(make, lab):
    """A rest in force; a motion stamped 0.2 s ahead: at rest until then, on the plan after."""
    robot, plan = lab
    h = make()
    now = h.now()
    h.send(rest_message(robot, plan, now, 2.0))
    t0 = now + round(0.2 * NS)  # ahead, within the drive's stamp_tolerance (1 s)
    h.send(message(robot, plan, t0, 0.0, horizon=1.0, tail_step=0.02))
    assert h.sim.commands_accepted == 2 and h.sim.bad.count == 0
    assert h.spin_until(lambda: h.sim.sim_time_ns > t0 + round(1.0 * NS), 5.0)
    joints = [(t, p) for t, p, _, _ in h.joints if now <= t]
    before = [p for t, p in joints if t <= t0]
    after = [(t, p) for t, p in joints if t >= t0 + round(0.8 * NS)]
    rest = np.linalg.norm(robot.anchors - np.array(REST), axis=1)
    assert before and np.max(np.abs(np.array(before) - rest)) < 1e-6
    planned = plan_points(robot, plan, [(t - t0) / NS for t, _ in after])['rho']
    moved = np.max(np.abs(np.array([p for _, p in after]) - rest))
    err = np.max(np.abs(np.array([p for _, p in after]) - planned))
    print(f'\nreplaced at its first point: moved {moved * 1e3:.1f} mm by 1 s, length error '
          f'{err * 1e3:.3f} mm')
    assert moved > 0.01 and err < 1e-3


# ------------------------------------------------------------------- bad messages
@pytest.mark.parametrize('offset_s, taken', [(0.9, True), (-0.9, True), (1.1, False),
                                             (-1.1, False)])
def test_the_default_stamp_tolerance_is_one_second(make, lab, offset_s, taken):
    """0.9 s off the drive clock either way is taken; 1.1 s is another clock, and says so."""
    robot, plan = lab
    h = make()
    h.send(rest_message(robot, plan, h.now() + round(offset_s * NS), 2.0))
    assert h.sim.stamp_tolerance == 1.0
    assert (h.sim.commands_accepted == 1) == taken, h.sim.bad.last
    if not taken:
        side = 'ahead of' if offset_s > 0 else 'behind'
        assert h.sim.bad.kinds == {'stamp': 1}
        assert f'{side} the drive clock (more than stamp_tolerance 1 s' in h.sim.bad.last


def test_stale_off_clock_and_bad_trajectories_are_refused_and_reported(make, lab):
    """Each is counted by kind and reported; the robot stays on the trajectory in force."""
    robot, plan = lab
    h = make()
    now = h.now()
    h.send(rest_message(robot, plan, now, 3.0))
    end = h.sim.follower.end_ns
    early = plan_points(robot, plan, np.zeros(41)) | {'t': np.arange(41) * 0.01}
    # on the clock (0.2 s behind, within stamp_tolerance) but every point past
    past = plan_points(robot, plan, np.zeros(11)) | {'t': np.arange(11) * 0.01}
    cases = [('stamp', message(robot, plan, now - 5 * NS, 0.0)),
             ('stamp', message(robot, plan, now + 3 * NS, 0.0)),
             ('stale', encode(h.now() - round(0.2 * NS), past)),
             ('not at rest', message(robot, plan, h.now(), 0.5, tail_step=None)),
             ('jump', message(robot, plan, h.now(), 2.0)),
             ('names', encode(h.now(), early, ('cable_1', 'cable_2', 'winch_3'))),
             ('decode', message(robot, plan, h.now(), 0.0)[:12] + b'garbage')]
    for kind, data in cases:
        h.send(data)
        assert h.sim.bad.last and h.sim.bad.kinds.get(kind), (kind, h.sim.bad.kinds)
    assert h.sim.bad.kinds == {'stamp': 2, 'stale': 1, 'not at rest': 1, 'jump': 1,
                               'names': 1, 'decode': 1}
    assert h.sim.commands_accepted == 1 and h.sim.follower.end_ns == end
    assert h.diagnosed(lambda d: d[2].get('bad commands') == '7' and d[2].get(
        'bad commands by kind') == 'decode: 1, jump: 1, names: 1, not at rest: 1, stale: 1, '
        'stamp: 2')
    assert any(d[0] == DiagnosticStatus.WARN and d[1].startswith('bad command ignored')
               for d in h.diagnostics)
    rest = np.linalg.norm(robot.anchors - np.array(REST), axis=1)
    assert np.max(np.abs(h.sim.sim.lengths - rest)) < 1e-6


def test_a_first_trajectory_away_from_the_rest_is_refused_with_a_warn(make, lab):
    """The robot rests at initial_position: a first trajectory elsewhere is not a jump to it."""
    robot, plan = lab
    h = make(Parameter('initial_position', value=[0.1, 0.0, 1.5]))
    h.send(message(robot, plan, h.now(), 0.0))
    assert not h.sim.running and h.sim.bad.kinds == {'jump': 1}
    assert h.diagnosed(lambda d: d[0] == DiagnosticStatus.WARN and d[1].startswith(
        'initial command refused') and d[2]['state'] ==
        'at rest, waiting for a valid initial command')


# ------------------------------------------------------------------ two publishers
@pytest.mark.parametrize('topic', ['cable_trajectory', 'cable_setpoints'])
def test_a_second_publisher_on_the_command_topic_is_named(make, topic):
    """A replay next to the generator: WARN naming both; the second one marked as a replay."""
    h = make(Parameter('command_topic', value=topic), topic=topic)
    kind = JointTrajectory if topic == 'cable_trajectory' else JointState
    replay = rclpy.create_node('cspr_replay_42', context=h.context,
                               start_parameter_services=False)
    try:
        replay.create_publisher(kind, f'/cspr/{topic}', STREAM_QOS)
        text = (f'2 publishers on /cspr/{topic}: /cspr/trajectory_test, /cspr_replay_42 '
                '(a replay)')
        # Within a report period (2 Hz) of the graph showing the second publisher.
        assert h.spin_until(lambda: any(d[1] == text for d in h.diagnostics), 10.0)
        level, _, values = next(d for d in h.diagnostics if d[1] == text)
        assert level == DiagnosticStatus.WARN
        assert values['command publishers'] == '/cspr/trajectory_test, /cspr_replay_42'
    finally:
        replay.destroy_node()
    count = len(h.diagnostics)
    assert h.spin_until(lambda: any(d[0] == DiagnosticStatus.OK and d[2][
        'command publishers'] == '/cspr/trajectory_test' for d in h.diagnostics[count:]), 10.0)


# --------------------------------------------------------------------- parameters
@pytest.mark.parametrize('overrides, words', [
    ([Parameter('lockstep', value=True), Parameter('command_topic', value='cable_trajectory')],
     ['parameter command_topic', 'lockstep']),
    ([Parameter('command_topic', value='cable_setpoint')], ['parameter command_topic']),
    ([Parameter('initial_position', value=[2.5, 0.0, 1.5])], ['parameter initial_position']),
    ([Parameter('initial_position', value=[0.0, 0.0])], ['parameter initial_position']),
])
def test_bad_command_parameters_refuse_the_node(overrides, words):
    """Lockstep on trajectories, an unknown topic, a rest the cables cannot hold: refused."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain_id())
    try:
        with pytest.raises(InvalidInput) as err:
            WinchSimulatorNode(context=context, parameter_overrides=overrides,
                               cli_args=['--ros-args', '--params-file', LAB_PARAMS])
        text = str(err.value)
        assert '\n' not in text and all(w in text for w in words), text
    finally:
        rclpy.shutdown(context=context)


def test_lockstep_defaults_to_cable_setpoints():
    """With lockstep true alone the topic is cable_setpoints: the demo's command line holds."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain_id())
    try:
        node = WinchSimulatorNode(context=context,
                                  parameter_overrides=[Parameter('lockstep', value=True)])
        assert node.command_topic == 'cable_setpoints'
        assert node.get_parameter('command_topic').value == 'cable_setpoints'
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


# ---------------------------------------------------------------------- processes
def _launch(module: str, log: Path, env: dict, *args: str) -> subprocess.Popen:
    with open(log, 'w') as out:
        return subprocess.Popen([sys.executable, '-m', module, '--ros-args', '--params-file',
                                 LAB_PARAMS, *args], env=env, cwd=log.parent, stdout=out,
                                stderr=subprocess.STDOUT)


def _wait_for(log: Path, text: str, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while text not in log.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)


def _noisy(text: str) -> list:
    return [line for line in text.splitlines() if any(
        w in line for w in ('WARN', 'ERROR', 'FATAL', 'Traceback', 'Failed'))]


@pytest.mark.slow
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_the_process_starts_and_exits_without_a_warning(tmp_path, sig):
    """A normal start logs no WARN or ERROR; SIGINT and SIGTERM end it with status 0, silently."""
    log = tmp_path / 'sim.log'
    proc = _launch('cspr_dynamic_traj.ros.winch_simulator', log, child_env())
    try:
        _wait_for(log, 'at rest at', proc)
        time.sleep(1.5)  # the first second: where the old node logged ERROR
        proc.send_signal(sig)
        code = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = log.read_text()
    print(f'\n{text}')
    assert code == 0, text
    assert 'at rest at [-0.0, -0.0, 1.9] m' in text or 'at rest at [0.0, 0.0, 1.9] m' in text
    assert _noisy(text) == []


@pytest.mark.slow
def test_a_normal_start_beside_the_generator_logs_no_warning(tmp_path):
    """
    Generator and simulator started together: the robot is known at once, no WARN or ERROR.

    On cable_setpoints (this tree's generator streams setpoints).  The simulator used to log
    ``ERROR setpoint stream lost`` within its first second: it had no state before its first
    setpoint, so the generator streamed after its state_timeout and then, on the first
    joint_states, stalled its stream ~22 ms (its state watch holds the stream lock), past
    the simulator's 10 ms watchdog.  Now the robot is known before anything streams.
    """
    env = child_env()
    sim_log, gen_log = tmp_path / 'sim.log', tmp_path / 'gen.log'
    sim = _launch('cspr_dynamic_traj.ros.winch_simulator', sim_log, env,
                  '-p', 'command_topic:=cable_setpoints')
    gen = _launch('cspr_dynamic_traj.ros.trajectory_generator', gen_log, env)
    started = time.monotonic()
    try:
        _wait_for(sim_log, 'following /cspr/cable_setpoints', sim)
        known = time.monotonic() - started
        time.sleep(2.0)
        for proc in (sim, gen):
            proc.send_signal(signal.SIGINT)
        codes = [proc.wait(timeout=20) for proc in (sim, gen)]
    finally:
        for proc in (sim, gen):
            if proc.poll() is None:
                proc.kill()
    text = sim_log.read_text()
    print(f'\nfollowing {known:.2f} s after the start\n{text}{gen_log.read_text()}')
    assert 'robot state known' in gen_log.read_text()
    assert codes[0] == 0 and _noisy(text) == []
