"""
Node winch_simulator: tracking a feasible stream, slack, watchdog, bad input, speed.

Every test has its own rclpy.Context on a random domain id (LOCALHOST discovery comes from
conftest.py), drives its executor with spin_once loops bounded by a condition and a
deadline, and feeds setpoints computed by direct inverse dynamics from the analytic core.
Run with ``-s`` to see the measured figures.
"""

import math
from pathlib import Path
import subprocess
import sys
import time
from typing import Callable, List, Optional

from conftest import child_env, new_domain_id, spin_for, spin_until
from cspr_dynamic_traj.core import plan as core_plan
from cspr_dynamic_traj.core.dynamics import cable_lengths, cable_rates, tensions
from cspr_dynamic_traj.core.errors import InvalidInput
from cspr_dynamic_traj.core.periodic import check_periodic
from cspr_dynamic_traj.requests import load_request
from cspr_dynamic_traj.ros.messages import stamp as to_stamp
from cspr_dynamic_traj.ros.qos import STREAM_QOS
from cspr_dynamic_traj.ros.winch_simulator import WinchSimulatorNode
from cspr_dynamic_traj.wire import stamp_ns as to_ns
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAB_PARAMS = str(ROOT / 'config' / 'lab_robot.yaml')
LAB_CHECK = str(ROOT / 'config' / 'lab_check.yaml')
NAMES = ['cable_1', 'cable_2', 'cable_3']
NS = 1_000_000_000
BASE_NS = 1000 * NS  # streams start at t = 1000 s: far from an unset (zero) stamp
REST = np.array([0.0, 0.0, 1.5])  # the lab ellipse centre, inside the static workspace
# Lockstep runs go faster than real time and a loaded machine can pause the feeder; a
# watchdog trip would not change the physics, only add noise to the diagnostics.
QUIET_WATCHDOG = Parameter('watchdog_periods', value=1e5)
LOCKSTEP = Parameter('lockstep', value=True)
# These tests are about the setpoint path; the node starts at rest where the streams start.
SETPOINT_PATH = [Parameter('command_topic', value='cable_setpoints'),
                 Parameter('initial_position', value=REST.tolist())]
SPEEDUP = 1.5  # the too-fast stream: omega 2.6 -> 3.9 rad/s, omega_max 3.19 rad/s


def setpoint(stamp_ns: int, rho, rate=(0.0, 0.0, 0.0), tau=(), names=None) -> JointState:
    """Return a cable setpoint message (tau empty = no tension given)."""
    msg = JointState(name=list(NAMES if names is None else names))
    msg.header.stamp = to_stamp(stamp_ns)
    msg.position = [float(x) for x in rho]
    msg.velocity = [float(x) for x in rate]
    msg.effort = [float(x) for x in tau]
    return msg


def reference(stamp_ns: int, p) -> PointStamped:
    """Return a reference position message."""
    msg = PointStamped()
    msg.header.stamp = to_stamp(stamp_ns)
    msg.header.frame_id = 'world'
    msg.point.x, msg.point.y, msg.point.z = (float(x) for x in p)
    return msg


class Harness:
    """A private context and domain, one simulator, a test node and one executor."""

    def __init__(self, overrides: List[Parameter], executor: str = 'single',
                 listen: bool = True) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=new_domain_id())
        self.sim = WinchSimulatorNode(context=self.context,
                                      cli_args=['--ros-args', '--params-file', LAB_PARAMS],
                                      parameter_overrides=SETPOINT_PATH + overrides)
        self.node = rclpy.create_node('winch_test', namespace='cspr', context=self.context,
                                      start_parameter_services=False)
        self.setpoints = self.node.create_publisher(JointState, 'cable_setpoints', STREAM_QOS)
        self.references = self.node.create_publisher(PointStamped, 'reference/position',
                                                     STREAM_QOS)
        self.joints: List[tuple] = []
        self.errors: List[list] = []
        self.slack: List[dict] = []
        self.diagnostics: List[tuple] = []
        self.listening = listen
        if listen:
            self._listen()
        self.executor = _executor(executor, self.context)
        self.executor.add_node(self.sim)
        self.executor.add_node(self.node)
        assert self.spin_until(self._connected, 10.0), 'discovery did not complete'

    def _listen(self) -> None:
        sim = '/cspr/winch_simulator/'
        self.node.create_subscription(JointState, 'joint_states', self._on_joints, 1000)
        self.node.create_subscription(Float64MultiArray, sim + 'tracking_error',
                                      lambda m: self.errors.append(list(m.data)), 1000)
        self.node.create_subscription(String, sim + 'slack_events',
                                      lambda m: self.slack.extend(yaml.safe_load(m.data)), 1000)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)

    def _on_joints(self, msg: JointState) -> None:
        self.joints.append((to_ns(msg.header.stamp), list(msg.position), list(msg.velocity),
                            list(msg.effort)))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if 'winch_simulator' in status.name:
                values = {kv.key: kv.value for kv in status.values}
                self.diagnostics.append((status.level, status.message, values,
                                         time.monotonic()))

    def _connected(self) -> bool:
        pubs = self.sim.count_publishers('/cspr/cable_setpoints') >= 1
        refs = self.sim.count_publishers('/cspr/reference/position') >= 1
        listening = not self.listening or self.sim.count_subscribers('/cspr/joint_states') >= 1
        return pubs and refs and listening

    def spin_until(self, condition: Callable[[], bool], timeout: float = 5.0) -> bool:
        """Spin until condition() or the deadline; return condition()."""
        return spin_until(self.executor, condition, timeout)

    def spin_for(self, seconds: float) -> None:
        """Spin for a fixed wall time (the thing under test is the passing of time)."""
        spin_for(self.executor, seconds)

    def send(self, msg: JointState) -> None:
        """Publish one setpoint and spin until the simulator has handled it."""
        count = self.sim.commands_received + 1
        self.setpoints.publish(msg)
        assert self.spin_until(lambda: self.sim.commands_received >= count)

    def feed(self, messages: List[JointState], refs: Optional[List[PointStamped]] = None,
             window: int = 5) -> tuple:
        """
        Stream setpoints as fast as the simulator takes them; return (wall s, CPU s).

        At most ``window`` setpoints are in flight, well inside the depth-10 queue, so none
        is dropped and lockstep stays deterministic.
        """
        start = self.sim.commands_received
        wall, cpu = time.monotonic(), time.process_time()
        for k, msg in enumerate(messages):
            if refs is not None:
                self.references.publish(refs[k])
            self.setpoints.publish(msg)
            target = start + k + 1 - window
            assert self.spin_until(lambda: self.sim.commands_received >= target, 10.0)
        total = start + len(messages)
        assert self.spin_until(lambda: self.sim.commands_received >= total, 10.0)
        return time.monotonic() - wall, time.process_time() - cpu

    def close(self) -> None:
        self.executor.shutdown()
        self.sim.destroy_node()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _executor(kind: str, context: rclpy.Context):
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor  # in rclpy since Jazzy
    return EventsExecutor(context=context)


@pytest.fixture
def make():
    """Build harnesses; close them all at the end of the test."""
    made: List[Harness] = []

    def build(*overrides: Parameter, **kwargs) -> Harness:
        harness = Harness(list(overrides), **kwargs)
        made.append(harness)
        return harness

    yield build
    for harness in made:
        harness.close()


@pytest.fixture(scope='module')
def lab():
    """Return the lab robot, the lab ellipse (outside the static workspace) and its plan."""
    request = load_request(LAB_CHECK)
    robot, ellipse, omega = request['robot'], request['ellipse'], request['omega']
    plan = core_plan.plan_sequence(robot, ellipse, omega,
                                   [{'start': {}}, {'hold': {'periods': 2}}, {'stop': {}}])
    return robot, ellipse, omega, plan


def stream(robot, plan, rate: float, speedup: float = 1.0,
           duration: Optional[float] = None) -> dict:
    """
    Sample the plan at ``rate`` Hz, ``speedup`` times faster, by direct inverse dynamics.

    p(t) = p_plan(k t) so v = k v_plan, a = k^2 a_plan; the tensions come from Newton's
    law at that acceleration, clamped at 0 (a driver cannot command a push).
    """
    end = plan.end_time / speedup + 0.2 if duration is None else duration
    t = np.arange(0.0, end, 1.0 / rate)
    s = plan.sample(t * speedup)
    p, v, a = s.p, s.v * speedup, s.a * speedup ** 2
    tau = tensions(robot, p, a)
    out = {'t': t, 'p': p, 'rho': cable_lengths(robot, p), 'rho_dot': cable_rates(robot, p, v),
           'tau_planned': tau, 'tau': np.maximum(tau, 0.0)}
    out['stamps'] = [BASE_NS + int(round(x * NS)) for x in t]
    out['setpoints'] = [setpoint(out['stamps'][k], out['rho'][k], out['rho_dot'][k],
                                 out['tau'][k]) for k in range(t.size)]
    out['refs'] = [reference(out['stamps'][k], p[k]) for k in range(t.size)]
    return out


def rest_setpoint(robot, stamp_ns: int, p=REST) -> JointState:
    """Return the setpoint holding the mass at rest at p."""
    return setpoint(stamp_ns, cable_lengths(robot, p), tau=robot.static_tensions(p))


# ------------------------------------------------------------------------ tracking
def test_lockstep_follows_a_feasible_ellipse_outside_the_static_workspace(make, lab):
    """No slack, tensions within 10 % of planned, sub-millimetre tracking error."""
    robot, ellipse, omega, plan = lab
    check = check_periodic(robot, ellipse, omega)
    assert not check.reasons and check.omega_min < omega < check.omega_max
    data = stream(robot, plan, 500.0)
    outside = ~robot.in_static_workspace(data['p'])
    assert outside.mean() > 0.2, 'the stream must leave the static workspace'
    assert data['tau_planned'].min() > 0.0
    h = make(LOCKSTEP, QUIET_WATCHDOG)
    wall, cpu = h.feed(data['setpoints'], data['refs'])
    n = len(data['setpoints'])

    # Before its first setpoint the node publishes its rest on the node clock (far from the
    # stream's stamps, which start at 1000 s; its tracking errors there are 0).
    def streamed() -> list:
        return [j for j in h.joints if BASE_NS <= j[0] <= data['stamps'][-1]]

    assert h.spin_until(lambda: len(streamed()) >= n and len(h.errors) >= n)
    assert h.sim.commands_accepted == n and h.sim.bad.count == 0
    stats = h.sim.stats()
    # Lockstep at the control rate: one state per setpoint, stamped with its time.
    joints = streamed()
    assert [j[0] for j in joints] == data['stamps']
    effort = np.array([j[3] for j in joints])
    rel = np.abs(effort - data['tau']) / data['tau']
    position_errors = np.array([e[0] for e in h.errors])
    length_errors = np.array([e[1:] for e in h.errors])
    print(f'\nfeasible ellipse, {stats["sim_time"]:.2f} s simulated: tension error max '
          f'{rel.max():.1%} ({np.abs(effort - data["tau"]).max():.3f} N), position error '
          f'max {stats["max_position_error"] * 1e3:.3f} mm rms '
          f'{stats["rms_position_error"] * 1e3:.3f} mm, length error max '
          f'{max(stats["max_length_error"]) * 1e3:.3f} mm; RTF {stats["sim_time"] / wall:.1f} '
          f'(CPU {stats["sim_time"] / cpu:.1f})')
    assert rel.max() < 0.10
    assert stats['slack_event_count'] == 0 and h.slack == []
    assert stats['max_position_error'] < 1e-3
    assert max(stats['max_length_error']) < 1e-3
    # The reference position is where the setpoint's lengths meet: known at every sample.
    assert np.all(np.isfinite(position_errors)) and position_errors.max() < 1e-3
    assert length_errors.max() < 1e-3
    assert min(stats['min_tension']) > 0.0
    h.sim.publish_diagnostics()
    assert h.spin_until(lambda: h.diagnostics and h.diagnostics[-1][2].get('sim time [s]')
                        == f'{stats["sim_time"]:.6g}')
    level, message, values, _ = h.diagnostics[-1]
    assert level == DiagnosticStatus.OK and message == 'running'
    assert values['slack events'] == '0' and values['bad commands'] == '0'


def test_a_stream_above_omega_max_makes_a_cable_go_slack(make, lab):
    """The same ellipse at 1.5 x omega: planned tensions go negative, slack events follow."""
    robot, ellipse, omega, plan = lab
    assert omega * SPEEDUP > 1.2 * check_periodic(robot, ellipse).omega_max
    data = stream(robot, plan, 500.0, speedup=SPEEDUP)
    assert data['tau_planned'].min() < 0.0
    h = make(LOCKSTEP, QUIET_WATCHDOG)
    h.feed(data['setpoints'], data['refs'])
    stats = h.sim.stats()
    count = stats['slack_event_count']
    assert h.spin_until(lambda: len({(e['cable'], e['t_start']) for e in h.slack}) >= count)
    print(f'\nomega {omega * SPEEDUP:.2f} rad/s: {count} slack events, slack time per cable '
          f'{np.round(stats["slack_time"], 3).tolist()} s, max position error '
          f'{stats["max_position_error"]:.3f} m')
    assert count >= 1
    assert {(e['cable'], e['t_start']) for e in h.slack} == \
        {(e['cable'], e['t_start']) for e in stats['slack_events']}
    assert any(e['ongoing'] for e in h.slack) and any(not e['ongoing'] for e in h.slack)
    first = h.slack[0]
    assert first['cable'] in (1, 2, 3) and first['t_start'] >= BASE_NS / NS
    assert any(level == DiagnosticStatus.WARN and 'slack' in message
               for level, message, _, _ in h.diagnostics)


def test_wall_clock_bridges_holes_in_a_moving_stream(make, lab):
    """Wall clock, 100 Hz: a ramp-up with 30 ms holes is followed without slack."""
    robot, _, _, plan = lab
    rate = 100.0
    data = stream(robot, plan, rate, duration=2.5)
    # A long jitter buffer: the test is about the holes, not about this machine's load.
    h = make(Parameter('control_rate', value=rate), Parameter('stream_delay', value=0.5),
             QUIET_WATCHDOG)
    clock = h.node.get_clock()
    origin = clock.now().nanoseconds + int(0.01 * NS)
    sent = 0
    for k in range(len(data['t'])):
        if k % 10 in (5, 6, 7):
            continue  # a 40 ms gap every 100 ms: the periods a late generator skips
        stamp = origin + int(round(data['t'][k] * NS))
        while clock.now().nanoseconds < stamp:
            h.executor.spin_once(timeout_sec=0.001)
        h.setpoints.publish(setpoint(stamp, data['rho'][k], data['rho_dot'][k],
                                     data['tau'][k]))
        sent += 1
    # Up to the last setpoint: past it the command is held, as a lost stream is.
    assert h.spin_until(lambda: h.sim.sim_time_ns >= stamp, 5.0)
    stats = h.sim.stats()
    assert h.sim.late_setpoints == 0, 'setpoints arrived after their stamp: machine overloaded'
    times = np.array([(j[0] - origin) * 1e-9 for j in h.joints])
    effort = np.array([j[3] for j in h.joints])
    inside = (times > 0.0) & (times <= data['t'][-1])
    planned = np.array([np.interp(times[inside], data['t'], data['tau'][:, i])
                        for i in range(3)]).T
    error = np.abs(effort[inside] - planned) / planned
    print(f'\nwall clock with 40 ms gaps: {sent} setpoints, worst tension error '
          f'{error.max():.1%}, max tracking error {stats["max_position_error"] * 1e3:.2f} mm')
    assert stats['slack_event_count'] == 0 and min(stats['min_tension']) > 0.0
    assert error.max() < 0.10
    assert stats['max_position_error'] < 1e-3


# ------------------------------------------------------------------------ watchdog
def test_watchdog_trips_when_the_stream_stops_and_clears_when_it_resumes(make, lab):
    """
    Wall clock at 20 Hz: ERROR 'setpoint stream lost' once the physics is 5 periods past it.

    The watchdog of the wall-clock setpoint path runs on the physics' timeline, which is
    stream_delay behind the clock (arrivals that jitter within the jitter buffer are not a
    loss): it trips stream_delay + 5 periods (+ the physics' 2-period wait for a setpoint,
    + a tick) after the last setpoint's stamp.
    """
    robot = lab[0]
    rate, periods = 20.0, 5.0
    h = make(Parameter('control_rate', value=rate), Parameter('watchdog_periods',
                                                              value=periods))
    period_ns = int(NS / rate)
    clock = h.node.get_clock()

    def stream_for(seconds: float) -> int:
        """Publish rest setpoints once a period on the node clock; return the last time."""
        end, next_ns, last = clock.now().nanoseconds + int(seconds * NS), 0, 0
        while clock.now().nanoseconds < end:
            now = clock.now().nanoseconds
            if now >= next_ns:
                h.setpoints.publish(rest_setpoint(robot, now))
                last, next_ns = now, now + period_ns
            h.executor.spin_once(timeout_sec=0.005)
        return last

    last = stream_for(0.6)
    assert h.sim.running and not h.sim.watchdog_tripped
    # The physics runs stream_delay behind the node clock (a jitter buffer for setpoints).
    lag = (clock.now().nanoseconds - h.sim.sim_time_ns) * 1e-9
    assert h.sim.stream_delay - 1e-3 <= lag <= h.sim.stream_delay + 3.0 / rate
    sim_before = h.sim.sim_time_ns
    assert h.spin_until(lambda: h.sim.watchdog_tripped, 3.0)
    latency = (clock.now().nanoseconds - last) / period_ns
    seen = time.monotonic()
    assert h.spin_until(lambda: any(d[0] == DiagnosticStatus.ERROR for d in h.diagnostics))
    level, message, values, when = next(d for d in h.diagnostics
                                        if d[0] == DiagnosticStatus.ERROR)
    behind = h.sim.stream_delay * rate
    print(f'\nwatchdog tripped {latency:.2f} control periods after the last setpoint '
          f'(threshold {periods:g} past it on the physics timeline, {behind:g} periods behind '
          f'the clock); ERROR received {(when - seen) * 1e3:.1f} ms later')
    assert periods + behind <= latency <= periods + behind + 2.0 + 2.0
    assert when - seen <= periods / rate
    assert message == 'setpoint stream lost' and values['watchdog'] == 'tripped'
    # The physics goes on with the held command: time passes, the mass stays at rest.
    h.spin_for(0.3)
    assert (h.sim.sim_time_ns - sim_before) * 1e-9 > 0.25
    assert np.linalg.norm(h.sim.sim.position - REST) < 1e-3
    count = len(h.diagnostics)
    stream_for(0.3)
    assert not h.sim.watchdog_tripped and h.sim.watchdog_trips == 1
    assert h.spin_until(lambda: any(d[0] == DiagnosticStatus.OK for d in h.diagnostics[count:]))


# ----------------------------------------------------------------- bad setpoints
def test_bad_setpoints_are_ignored_counted_and_reported(make, lab):
    """Wrong names, 2 entries, NaN, negative lengths, a step back: state unchanged."""
    robot = lab[0]
    h = make(LOCKSTEP, QUIET_WATCHDOG)
    period_ns = NS // 500
    for k in range(3):
        h.send(rest_setpoint(robot, BASE_NS + k * period_ns))
    t_sim, position = h.sim.sim_time_ns, h.sim.sim.position
    rho = cable_lengths(robot, REST)
    stamp = BASE_NS + 3 * period_ns
    bad = [setpoint(stamp, rho, names=['a', 'b', 'c']),
           setpoint(stamp, rho[:2], names=NAMES[:2]),
           setpoint(stamp, [rho[0], math.nan, rho[2]]),
           setpoint(stamp, [rho[0], -rho[1], rho[2]]),
           setpoint(stamp, rho, rate=[0.0, 0.0]),
           setpoint(BASE_NS, rho)]  # lockstep: a stamp going back
    for msg in bad:
        h.send(msg)
    assert h.sim.bad.count == 6
    assert h.sim.bad.kinds == {'names': 1, 'sizes': 2, 'non-finite': 1, 'lengths': 1,
                               'stamp': 1}
    assert h.sim.sim_time_ns == t_sim
    assert np.array_equal(h.sim.sim.position, position)
    assert h.spin_until(lambda: any(d[2].get('bad commands') == '6' for d in h.diagnostics),
                        3.0)
    last = next(d for d in h.diagnostics if d[2].get('bad commands') == '6')
    assert 'stamp went back' in last[2]['last bad command']
    assert any(d[0] == DiagnosticStatus.WARN and d[1].startswith('bad command ignored')
               for d in h.diagnostics)
    h.send(rest_setpoint(robot, stamp))
    assert h.sim.sim_time_ns == t_sim + period_ns
    assert h.sim.stats()['commands'] == 4


def test_permuted_names_are_reordered(make, lab):
    """cable_3, cable_1, cable_2 is the same setpoint in another order."""
    robot = lab[0]
    h = make(LOCKSTEP, QUIET_WATCHDOG)
    rho = cable_lengths(robot, REST)
    h.send(setpoint(BASE_NS, [rho[2], rho[0], rho[1]],
                    names=['cable_3', 'cable_1', 'cable_2']))
    assert h.sim.running and h.sim.bad.count == 0
    assert np.allclose(h.sim.sim.position, REST, atol=1e-9)


def test_without_cdr_templates_it_warns_and_publishes_the_objects(make, lab, monkeypatch):
    """Where no RawPacker can be made, the outputs are refilled objects and a warning says so."""
    from cspr_dynamic_traj.ros import messages
    from rclpy.impl.rcutils_logger import RcutilsLogger
    warned = []
    warning = RcutilsLogger.warning
    monkeypatch.setattr(messages.RawPacker, 'make', classmethod(lambda cls, msg, v: None))
    monkeypatch.setattr(RcutilsLogger, 'warning',
                        lambda self, text, **kw: warned.append(text) or warning(self, text, **kw))
    robot = lab[0]
    h = make(LOCKSTEP, QUIET_WATCHDOG)
    assert not messages.all_raw(h.sim._joint_out, h.sim._point_out)
    assert messages.FALLBACK_WARNING in warned
    rho, period_ns = cable_lengths(robot, REST), NS // 500
    h.send(rest_setpoint(robot, BASE_NS))
    h.send(rest_setpoint(robot, BASE_NS + period_ns))
    assert h.sim.commands_accepted == 2
    assert h.spin_until(lambda: h.joints and h.joints[-1][0] == BASE_NS + period_ns)
    assert np.allclose(h.joints[-1][1], rho, atol=1e-6)


def test_lockstep_stamp_jump_is_rejected_then_resynchronised(make, lab):
    """A jump > 1 s is refused; a stream that goes on from the new time is followed."""
    robot = lab[0]
    h = make(LOCKSTEP, QUIET_WATCHDOG)
    period_ns = NS // 500
    h.send(rest_setpoint(robot, BASE_NS))
    h.send(rest_setpoint(robot, BASE_NS + period_ns))
    jump = BASE_NS + 5 * NS
    h.send(rest_setpoint(robot, jump))
    assert h.sim.bad.kinds == {'stamp': 1}
    assert 'jumped by' in h.sim.bad.last
    h.send(rest_setpoint(robot, jump + period_ns))
    assert h.sim.commands_accepted == 3
    assert h.sim.sim.time == pytest.approx(2 * period_ns / NS)
    # Simulated time stays on the stream's stamp scale across the skipped jump.
    assert h.sim.sim_time_ns == jump + period_ns
    assert h.spin_until(lambda: h.joints and h.joints[-1][0] == jump + period_ns)


def test_a_first_setpoint_away_from_the_rest_is_refused_and_the_node_waits(make, lab):
    """The node rests at initial_position: a first setpoint elsewhere is a WARN, not a jump."""
    robot = lab[0]
    h = make(LOCKSTEP, QUIET_WATCHDOG)
    outside = np.array([2.5, 0.0, 1.5])
    assert not robot.in_static_workspace(outside)
    h.send(setpoint(BASE_NS, cable_lengths(robot, outside)))
    assert not h.sim.running and h.sim.bad.kinds == {'jump': 1}
    assert h.spin_until(lambda: any(d[0] == DiagnosticStatus.WARN and d[1].startswith(
        'initial command refused') and 'off the robot at rest' in d[1] for d in h.diagnostics))
    assert h.diagnostics[-1][2]['state'] == 'at rest, waiting for a valid initial command'
    assert np.allclose(h.sim.sim.position, REST, atol=1e-12)
    h.send(rest_setpoint(robot, BASE_NS + NS))
    assert h.sim.running and h.sim.sim_time_ns == BASE_NS + NS
    assert np.allclose(h.sim.stats()['start_position'], REST, atol=1e-9)
    assert np.allclose(h.sim.sim.tensions, robot.static_tensions(REST), rtol=1e-6)


# -------------------------------------------------------------------- parameters
@pytest.mark.parametrize('override, words', [
    (Parameter('anchors', value=[0.0, 0.0, 3.0, 1.0, 0.0, 3.0, 2.0, 0.0, 3.0]),
     ['parameter anchors', 'collinear']),
    (Parameter('mass', value=-1.0), ['parameter mass', 'got -1.0', '> 0']),
    (Parameter('substeps', value=5), ['parameter substeps', 'got 5']),
    (Parameter('cable_ea', value=-2.0), ['parameter cable_ea']),
])
def test_bad_parameters_refuse_the_node(override, words):
    """Collinear anchors, negative mass, too few substeps: InvalidInput naming the field."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain_id())
    try:
        with pytest.raises(InvalidInput) as err:
            WinchSimulatorNode(context=context, parameter_overrides=[override])
        text = str(err.value)
        assert '\n' not in text and all(w in text for w in words), text
    finally:
        rclpy.shutdown(context=context)


def test_main_refuses_to_start_with_one_line(tmp_path):
    """The console script exits 1 with a single FATAL line naming the parameter."""
    env = child_env()
    proc = subprocess.run(
        [sys.executable, '-m', 'cspr_dynamic_traj.ros.winch_simulator', '--ros-args',
         '--params-file', LAB_PARAMS, '-p', 'mass:=-1.0'],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    lines = [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]
    assert proc.returncode == 1, proc.stderr
    assert len(lines) == 1 and 'FATAL' in lines[0], lines
    assert 'refusing to start: parameter mass: got -1.0' in lines[0]


def test_parameters_file_namespace_and_topics(make):
    """lab_robot.yaml loads; /cspr by default, an __ns remap wins; contract topic names."""
    h = make(LOCKSTEP, listen=False)
    sim = h.sim
    assert sim.get_namespace() == '/cspr'
    assert sim.robot.mass == 2.0 and sim.cable.ea == 50000.0 and sim.cable.damping == 10.0
    assert sim.get_parameter('substeps').value == 10
    assert sim.describe_parameter('mass').read_only

    def names() -> set:
        return {name for name, _ in sim.get_publisher_names_and_types_by_node(
            'winch_simulator', '/cspr')}

    expected = {'/cspr/joint_states', '/cspr/winch_simulator/end_effector',
                '/cspr/winch_simulator/tracking_error', '/cspr/winch_simulator/slack_events',
                '/diagnostics'}
    assert h.spin_until(lambda: expected <= names()), names()
    other = WinchSimulatorNode(context=h.context, node_name='winch_simulator_other',
                               cli_args=['--ros-args', '-r', '__ns:=/other'])
    try:
        assert other.get_namespace() == '/other'
    finally:
        other.destroy_node()


# ------------------------------------------------------------------------- speed
@pytest.mark.parametrize('executor', ['single', 'events'])
@pytest.mark.parametrize('rate', [500.0, 1000.0])
def test_lockstep_real_time_factor(make, lab, rate, executor, record_property):
    """Simulated s / wall s with setpoints fed in-process as fast as the node takes them."""
    robot, _, _, plan = lab
    data = stream(robot, plan, rate, duration=5.0)
    h = make(LOCKSTEP, QUIET_WATCHDOG, executor=executor, listen=False)
    wall, cpu = h.feed(data['setpoints'])
    stats = h.sim.stats()
    rtf, rtf_cpu = stats['sim_time'] / wall, stats['sim_time'] / cpu
    record_property('real_time_factor', rtf)
    print(f'\nRTF at {rate:g} Hz, {executor} executor: {rtf:.1f} wall, {rtf_cpu:.1f} per CPU '
          f'second, physics alone {stats["physics_real_time_factor"]:.1f}')
    assert stats['slack_event_count'] == 0
    assert rtf > 1.0  # the target is 5 (see the report); a loaded machine may fall short
