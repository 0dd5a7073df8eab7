"""
Node ``trajectory_generator``: ellipse and transition requests in, setpoints out.

A thin adapter over ``cspr_dynamic_traj.generator.Generator``: it reads the ``request.*``
parameters at each Trigger call, answers with the generator's verdict, and streams cable
setpoints computed from the plan at the time they are for, on an absolute grid of the
control rate (a late tick skips a point; it never drifts). Contract: msg_docs/interfaces.md.
"""

import math
import os
import sys
import threading
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PointStamped, TwistStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray
import yaml

from . import messages
from .params import declare_robot_parameters
from .spin import spin_events
from ..core.dynamics import position_from_lengths
from ..core.errors import InvalidInput
from ..core.transitions import Options
from ..generator import Generator, KINDS, plain_data, request_from_values, Verdict

STREAM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATE_SPEED_TOL = 5e-3   # m/s: below this the robot counts as at rest
STATE_POSITION_TOL = 0.01   # m: how far the measured rest may be from the commanded one
STATE_REST_DWELL = 0.5   # s: a robot is adopted only after it stayed at rest this long
REQUEST_KEYS = ('center', 'amplitude', 'phase', 'semi_axes', 'normal', 'major_axis', 'omega',
                'factor', 'duration')
REQUEST_SIZES = {'center': 3, 'amplitude': 3, 'phase': 3, 'semi_axes': 2, 'normal': 3,
                 'major_axis': 3}


class TrajectoryGenerator(Node):
    """Plans ellipse requests with the analytic core and streams cable setpoints."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault('namespace', 'cspr')
        super().__init__('trajectory_generator', **kwargs)
        self.robot = declare_robot_parameters(self)
        self.frame_id = self.get_parameter('frame_id').value
        self.rate = float(self.get_parameter('control_rate').value)
        options = self._declare_options()
        self._declare_requests()
        rest = self._declare_rest_position()
        lead = self.declare_parameter('request_lead', 0.1, ParameterDescriptor(
            description='a request starts at least this long after its call [s], time '
                        'for planning while the stream goes on', read_only=True)).value
        self.core = Generator(self.robot, options, rest, lead=max(float(lead), 2.0 / self.rate))
        self.origin_ns = self.get_clock().now().nanoseconds
        self.last_index = -1
        self.last_phase = None
        self.published = 0
        self.late = 0
        self.lateness = LatenessStats()
        self.subscribers_seen = 0
        # The stream may run in its own thread: plan swaps and block refills share a lock,
        # and while a request is planned the stream may not pass the request's start time.
        self._cond = threading.Condition()
        self._barrier = math.inf
        self._buffer = SetpointBuffer(self.core.sample, self.rate)
        self._out = StreamMessages(self.frame_id)
        if not self._out.raw:
            self.get_logger().warning(messages.FALLBACK_WARNING)
        self._declare_state_watch()
        self._make_interfaces()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.stream_mode = self._declare_stream_mode()
        self._streaming = False
        self._thread = None
        if self.stream_mode == 'timer':
            self.timer = self.create_timer(1.0 / self.rate, self.tick)
        elif self.stream_mode == 'thread':
            self._streaming = True
            self._thread = threading.Thread(target=self._stream_loop, daemon=True,
                                            name='cspr_setpoint_stream')
            self._thread.start()
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.publish_status()
        self.publish_markers()

    def destroy_node(self) -> None:
        """Stop the stream thread before the node goes."""
        self._streaming = False
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        super().destroy_node()

    # ------------------------------------------------------------------ set-up

    def _declare_options(self) -> Options:
        """Declare how durations are chosen (msg_docs/interfaces.md) and return the Options."""
        from ..core.laws import DEFAULT_FREQUENCY_LAW, DEFAULT_LAW
        from ..core.transitions import DEFAULT_DURATION_TOLERANCE, DEFAULT_TENSION_MARGIN

        mode = self.declare_parameter('duration_mode', 'exact', ParameterDescriptor(
            description='how transition durations are chosen: exact (the shortest duration '
                        'T keeping tension_margin over [T, T (1 + duration_tolerance)]) or '
                        "bound (the paper's sufficient bound)", read_only=True)).value
        margin = self.declare_parameter('tension_margin', DEFAULT_TENSION_MARGIN, (
            ParameterDescriptor(description='how far above tension_min every tension stays '
                                'during a transition [N], >= 0', read_only=True))).value
        tolerance = self.declare_parameter('duration_tolerance', DEFAULT_DURATION_TOLERANCE, (
            ParameterDescriptor(description='relative slow-down every chosen duration '
                                'tolerates, in [0, 1]: [T, T (1 + tolerance)] keeps the margin',
                                read_only=True))).value
        law = self.declare_parameter('motion_law', DEFAULT_LAW, ParameterDescriptor(
            description='law of ramps, rescales and centre shifts: quintic (C2) or septic '
                        '(C3, smoother jerk)', read_only=True)).value
        frequency_law = self.declare_parameter('frequency_law', DEFAULT_FREQUENCY_LAW, (
            ParameterDescriptor(description='law of frequency changes: quintic (default; its '
                                'continuous jerk does not ring an elastic cable), septic, or '
                                "lspb (the paper's linear with parabolic blends)",
                                read_only=True))).value
        try:
            # No transition is shorter than one control period of this node.
            return Options(mode, margin, tolerance, law, frequency_law, 1.0 / self.rate)
        except InvalidInput as err:
            raise InvalidInput(f'parameter {err.field}', err.problem, err.accepted) from None

    def _declare_requests(self) -> None:
        units = {'center': 'm', 'amplitude': 'm', 'phase': 'rad', 'semi_axes': 'm',
                 'normal': '', 'major_axis': '', 'omega': 'rad/s', 'factor': '',
                 'duration': 's (0 = chosen by duration_mode)'}
        for key in REQUEST_KEYS:
            size = REQUEST_SIZES.get(key)
            what = f'{size} numbers' if size else 'a number'
            self.declare_parameter(f'request.{key}', None, ParameterDescriptor(
                description=f'request {key} [{units[key]}]: {what}, read at each trigger',
                dynamic_typing=True))
        self.declare_parameter('length_command_topic', '', ParameterDescriptor(
            description='Float64MultiArray topic for cable lengths [m]; empty = off',
            read_only=True))
        self.declare_parameter('tension_command_topic', '', ParameterDescriptor(
            description='Float64MultiArray topic for tensions [N]; empty = off',
            read_only=True))

    def _declare_state_watch(self) -> None:
        require = ParameterDescriptor(
            description='refuse motion until joint_states show the robot; a generator '
                        'started while the robot rests elsewhere adopts that rest point, and '
                        'streams nothing while the robot moves without a plan', read_only=True)
        self.require_state = bool(self.declare_parameter('require_state', True, require).value)
        timeout = ParameterDescriptor(
            description='seconds to listen for joint_states, counted from the last time a '
                        'cable_setpoints subscriber or joint_states publisher appeared, before '
                        'assuming a fresh robot at rest_position [s]', read_only=True)
        self.state_timeout = float(self.declare_parameter('state_timeout', 3.0, timeout).value)
        self.state = 'unknown'
        self.state_detail = 'no joint_states received yet'
        self.streamed = False
        self._heard = False  # a usable joint_states message came in
        self._peers = (0, 0)  # cable_setpoints subscribers, joint_states publishers
        self._silent_since_ns = self.get_clock().now().nanoseconds
        self._rest_since_ns = None
        self._rest_point = None

    def may_stream(self) -> bool:
        """
        Whether setpoints may go out: the robot's state is known, or no robot spoke up.

        No robot spoke up: someone subscribes to cable_setpoints, no usable joint_states
        came in, and for state_timeout no subscriber or joint_states publisher appeared.
        Discovery on a loaded machine can take seconds; a running robot found late must not
        get the rest setpoints meant for a fresh one (the first one would yank it there).
        """
        if not self.require_state or self.state == 'known' or self.streamed:
            return True
        if self.state != 'unknown' or self._heard:
            return False
        now = self.get_clock().now().nanoseconds
        peers = (self.setpoint_pub.get_subscription_count(), self._state_sub.get_publisher_count())
        if peers != self._peers:
            self._peers, self._silent_since_ns = peers, now
        return peers[0] > 0 and now - self._silent_since_ns > self.state_timeout * 1e9

    def _on_joint_states(self, msg: JointState) -> None:
        """Learn the robot's state from measured lengths and rates (cable_1..3)."""
        if self.state == 'known' or not self.require_state:
            return
        measured = _measured(msg)
        if measured is None:
            return
        lengths, rates = measured
        try:
            point = position_from_lengths(self.robot, lengths)
        except ValueError:
            return
        self._heard = True
        speed = float(np.max(np.abs(rates)))
        with self._cond:
            self._learn_state(point, speed, self.get_clock().now().nanoseconds)

    def _learn_state(self, point: np.ndarray, speed: float, now_ns: int) -> None:
        rest = self.core.plan.segments[0].center0
        if self.streamed:
            # Our own rest setpoints went out first: the robot must be where they say.
            if np.linalg.norm(point - rest) <= STATE_POSITION_TOL:
                self._set_state('known', 'the robot rests where the generator says')
            else:
                self._set_state('unsafe', f'the robot is at {np.round(point, 4).tolist()} m, '
                                f'not at the commanded rest {np.round(rest, 4).tolist()} m')
            return
        if speed > STATE_SPEED_TOL:
            self._rest_since_ns = None
            self._set_state('unsafe', f'the robot moves (cable speed {speed:.3g} m/s) with no '
                            'plan: streaming nothing until it is at rest')
        elif not bool(self.robot.in_static_workspace(point)):
            self._rest_since_ns = None
            self._set_state('unsafe', f'the robot rests at {np.round(point, 4).tolist()} m, '
                            'outside the static workspace')
        else:
            # One slow sample is no rest: a swinging robot passes a turning point.
            if self._rest_since_ns is None or \
                    np.linalg.norm(point - self._rest_point) > STATE_POSITION_TOL:
                self._rest_since_ns, self._rest_point = now_ns, point
            if now_ns - self._rest_since_ns < STATE_REST_DWELL * 1e9:
                return
            self.core = Generator(self.robot, self.core.options, point, self.core.lead)
            self._buffer = SetpointBuffer(self.core.sample, self.rate)
            self._set_state('known', f'adopted the robot at rest at '
                            f'{np.round(point, 4).tolist()} m')

    def _set_state(self, state: str, detail: str) -> None:
        if (state, detail) == (self.state, self.state_detail):
            return
        changed = state != self.state
        self.state, self.state_detail = state, detail
        if changed:
            # Clients (cspr-traj call, status) wait on the latched status for a known state.
            self.publish_status()
        if state == 'known':
            self.get_logger().info(f'robot state known: {detail}')
            # From here on joint_states would only take the GIL from the stream (1 kHz).
            self._drop_timer = self.create_timer(0.0, self._drop_state_watch)
        elif changed:
            self.get_logger().error(f'robot state {state}: {detail}')
        else:
            # The detail carries live numbers that change with every joint_states message.
            self.get_logger().error(f'robot state {state}: {detail}', throttle_duration_sec=1.0)

    def _drop_state_watch(self) -> None:
        """Unsubscribe joint_states once the state is known (outside its own callback)."""
        self.destroy_timer(self._drop_timer)
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
            self._state_sub = None

    def _declare_stream_mode(self) -> str:
        mode = self.declare_parameter('stream_mode', 'thread', ParameterDescriptor(
            description='thread: a dedicated thread publishes on the control grid; timer: an '
                        'executor timer does (used with use_sim_time); manual: only '
                        'publish_at() calls do (deterministic tests)', read_only=True)).value
        self.declare_parameter('stream_priority', 0, ParameterDescriptor(
            description='SCHED_FIFO priority of the stream thread (1-99; 0 = normal '
                        'scheduling); needs CAP_SYS_NICE, falls back with a warning',
            read_only=True))
        if self.get_parameter('use_sim_time').value and mode == 'thread':
            mode = 'timer'
        if mode not in ('thread', 'timer', 'manual'):
            raise InvalidInput('parameter stream_mode', f'got {mode!r}', 'thread, timer, manual')
        return mode

    def _declare_rest_position(self) -> np.ndarray:
        default = _default_rest(self.robot.anchors)
        value = self.declare_parameter('rest_position', default.tolist(), ParameterDescriptor(
            description='where the end effector rests at start-up [m] (x, y, z)',
            read_only=True)).value
        rest = np.asarray(value, dtype=float)
        if rest.shape != (3,) or not np.all(np.isfinite(rest)) or \
                not bool(self.robot.in_static_workspace(rest)):
            raise InvalidInput('rest_position', f'got {list(value)}',
                               'a point [x, y, z] in the static workspace')
        return rest

    def _make_interfaces(self) -> None:
        catch_up = float(self.declare_parameter('catch_up', 0.02, ParameterDescriptor(
            description='a stream this late [s] still sends every missed grid point (a burst); '
                        'later points are skipped as stale. Raise it for consumers that go '
                        'by the stamps (a lockstep simulator): late is harmless, lost is not',
            read_only=True)).value)
        self.catch_up_periods = max(1, int(round(catch_up * self.rate)))
        # The writer keeps a burst's worth of samples, so a burst is not overwritten.
        burst_qos = QoSProfile(depth=max(10, self.catch_up_periods + 10),
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)
        self.setpoint_pub = self.create_publisher(JointState, 'cable_setpoints', burst_qos)
        self.position_pub = self.create_publisher(PointStamped, 'reference/position',
                                                  STREAM_QOS)
        self.velocity_pub = self.create_publisher(TwistStamped, 'reference/velocity',
                                                  STREAM_QOS)
        self.accel_pub = self.create_publisher(AccelStamped, 'reference/acceleration',
                                               STREAM_QOS)
        self.status_pub = self.create_publisher(String, '~/status', LATCHED_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, '~/markers', LATCHED_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.length_pub = self._optional_array('length_command_topic')
        self.tension_pub = self._optional_array('tension_command_topic')
        self._state_sub = self.create_subscription(JointState, 'joint_states',
                                                   self._on_joint_states, STREAM_QOS)
        self.create_service(Trigger, '~/check', self._on_check)
        for kind in KINDS:
            self.create_service(Trigger, f'~/{kind}', self._trigger(kind))

    def _optional_array(self, parameter: str):
        topic = self.get_parameter(parameter).value
        return self.create_publisher(Float64MultiArray, topic, STREAM_QOS) if topic else None

    # ------------------------------------------------------------------ time

    def plan_time(self) -> float:
        """
        Seconds since the generator started (the plan's timeline).

        In manual mode the stream's own time rules: the next grid point to be published.
        """
        if self.stream_mode == 'manual':
            return (self.last_index + 1) / self.rate
        return (self.get_clock().now().nanoseconds - self.origin_ns) * 1e-9

    def tick(self) -> None:
        """Publish the setpoint of the current control-grid time, once per grid point."""
        index = int(round(self.plan_time() * self.rate))
        if index > self.last_index and self.may_stream():
            with self._cond:
                self.publish_at(index)

    def _stream_loop(self) -> None:
        """Publish each grid point at its time; a late stream skips ahead, never floods."""
        _realtime(self.get_parameter('stream_priority').value, self.get_logger())
        period_ns = 1e9 / self.rate
        # The thread runs only without sim time (the parameter callback keeps it so): the
        # node clock is then the system clock, read here without building a Time each call.
        now_ns = time.time_ns
        context = self.context
        while self._streaming:
            index = self.last_index + 1
            now = now_ns()
            # Behind by up to catch_up: send the missed points at once (a consumer that
            # goes by the stamps loses nothing); further behind, they are stale: skip them.
            if now - self.origin_ns > (index + self.catch_up_periods) * period_ns:
                index = int((now - self.origin_ns) / period_ns)
                self.late += 1
            target = self.origin_ns + index * period_ns
            delay = (target - now) * 1e-9
            if delay > 0.0:
                time.sleep(delay)
            if not self.may_stream():
                # Nothing goes out until the robot's state allows; the plan rests meanwhile.
                time.sleep(0.01)
                self.last_index = int((now_ns() - self.origin_ns) / period_ns)
                continue
            with self._cond:
                while self._streaming and index / self.rate >= self._barrier:
                    self._cond.wait(0.05)
                if not self._streaming or not context.ok():
                    break
                self.lateness.add(now_ns() - target)
                try:
                    self.publish_at(index)
                except RuntimeError:  # rclpy's RCLError
                    if context.ok():
                        raise
                    break  # the context went down under us (Ctrl-C): stop quietly
                # The next block is evaluated now, in this period's slack, not at the next
                # grid time: evaluating 50 points takes 0.2-1 ms on a loaded machine.
                self._buffer.prefetch(index + 1)

    def publish_at(self, index: int) -> None:
        """Publish the setpoint for grid time index / control_rate (also used by tests)."""
        self.last_index = index
        t = index / self.rate
        row = self._buffer.get(index)
        if row is None:
            self.get_logger().error(f'non-finite setpoint at t = {t:.6f} s: not published')
            return
        p, v, a, rho, rho_dot, tau = row
        ns = self.origin_ns + int(round(t * 1e9))
        out = self._out
        self.setpoint_pub.publish(out.setpoint.pack(ns, rho, rho_dot, tau))
        self.position_pub.publish(out.position.pack(ns, p))
        self.velocity_pub.publish(out.velocity.pack(ns, v))
        self.accel_pub.publish(out.accel.pack(ns, a))
        if self.length_pub:
            self.length_pub.publish(out.array.pack(0, rho))
        if self.tension_pub:
            self.tension_pub.publish(out.array.pack(0, tau))
        self.published += 1
        self.streamed = True
        phase = self.core.phase(t)
        if phase != self.last_phase:
            self.last_phase = phase
            self.publish_status()

    # ------------------------------------------------------------------ services

    def _on_check(self, request: Trigger.Request, response: Trigger.Response):
        verdict = self._with_request(lambda req: self.core.check(req), 'check')
        return self._respond(verdict, response)

    def _trigger(self, kind: str):
        def callback(request: Trigger.Request, response: Trigger.Response):
            with self._cond:
                self._barrier = self.plan_time() + self.core.lead
            try:
                verdict = self._with_request(
                    lambda req: self.core.handle(kind, req, self.plan_time()), kind)
            finally:
                with self._cond:
                    self._buffer.invalidate()
                    self._barrier = math.inf
                    self._cond.notify_all()
            if verdict.success:
                self.publish_status()
                self.publish_markers()
            return self._respond(verdict, response)
        return callback

    def _with_request(self, action, kind: str) -> Verdict:
        if kind != 'check' and self.require_state and self.state != 'known':
            return Verdict(False, f"rejected {kind}: the robot's state is not known "
                           f'({self.state}: {self.state_detail}); refusing to move',
                           {'request': kind, 'state': self.state})
        values = {k: p.value for k, p in self.get_parameters_by_prefix('request').items()}
        if kind == 'stop':
            # Stop is always allowed: a malformed leftover ellipse must not block it.
            values = {'duration': values.get('duration')}
        try:
            request = request_from_values(values)
        except InvalidInput as err:
            return Verdict(False, f'rejected {kind}: {err}', {'request': kind,
                                                              'reason': str(err)})
        return action(request)

    def _respond(self, verdict: Verdict, response: Trigger.Response) -> Trigger.Response:
        response.success = verdict.success
        response.message = verdict.message
        if verdict.success:
            self.get_logger().info(verdict.summary)
        else:
            self.get_logger().warning(verdict.summary)
        return response

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        """Refuse request values of the wrong type, size or with non-finite numbers."""
        for param in params:
            if param.name == 'use_sim_time' and getattr(self, 'stream_mode', None) == 'thread' \
                    and bool(param.value):
                return SetParametersResult(successful=False, reason=(
                    'use_sim_time: the stream thread runs on the system clock; start the node '
                    'with use_sim_time:=true to stream on sim time (stream_mode timer)'))
            if not param.name.startswith('request.'):
                continue
            if param.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False, reason=(
                    f'{param.name}: cannot be undeclared; accepted: [] or 0.0 to clear it'))
            reason = _bad_request_value(param.name[len('request.'):], param.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ status

    def publish_status(self) -> None:
        """Publish the latched status: phase, active and pending segments."""
        status = self.core.status(max(self.last_index, 0) / self.rate)
        # Plan time 0 on the stamp clock: lets a reader align plan times and stamps exactly.
        status['origin_stamp_ns'] = self.origin_ns
        status['robot_state'] = self.state
        status['robot_state_detail'] = self.state_detail
        text = yaml.safe_dump(plain_data(status), sort_keys=False, default_flow_style=None)
        self.status_pub.publish(String(data=text))

    def publish_markers(self) -> None:
        """Publish anchors, cables and the planned path (latched)."""
        plan = self.core.plan
        t0 = max(self.last_index, 0) / self.rate
        t1 = max(plan.end_time, t0) + (2 * math.pi / 1.0 if plan.open_ended else 0.0)
        sample = self.core.sample(np.linspace(t0, t1, 400))
        ns = self.get_clock().now().nanoseconds
        self.marker_pub.publish(messages.markers(self.frame_id, ns, self.robot.anchors,
                                                 sample.p[0], sample.p))

    def publish_diagnostics(self) -> None:
        """Publish generator health; warn when the setpoint stream lost its subscriber."""
        subscribers = self.setpoint_pub.get_subscription_count()
        self.subscribers_seen = max(self.subscribers_seen, subscribers)
        level, text = DiagnosticStatus.OK, 'streaming'
        if subscribers == 0 and self.subscribers_seen:
            level, text = DiagnosticStatus.WARN, 'cable_setpoints lost its subscriber'
        if self.require_state and self.state == 'unsafe':
            level, text = DiagnosticStatus.ERROR, f'robot state unsafe: {self.state_detail}'
        t = max(self.last_index, 0) / self.rate
        status = messages.diagnostic(
            f'{self.get_name()}: generator', self.get_fully_qualified_name(), level, text,
            {'phase': self.core.phase(t), 'plan_time': t, 'setpoints_published':
             self.published, 'subscribers': subscribers, 'control_rate': self.rate,
             'skipped_ahead': self.late, 'robot_state': self.state,
             'robot_state_detail': self.state_detail, **self.lateness.to_dict()})
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


class LatenessStats:
    """Publish lateness against the grid time [ns]: counts within 0.5 ms, worst case."""

    def __init__(self) -> None:
        self.count = 0
        self.on_time = 0
        self.worst = 0

    def add(self, late_ns: float) -> None:
        """Record one publish."""
        self.count += 1
        self.on_time += late_ns <= 500_000
        self.worst = max(self.worst, late_ns)

    def to_dict(self) -> dict:
        """Plain numbers for diagnostics."""
        fraction = self.on_time / self.count if self.count else 1.0
        return {'published': self.count, 'on_time_fraction': fraction,
                'worst_lateness_ms': self.worst * 1e-6}


class StreamMessages:
    """
    The stream's messages, one packer each (``messages.packer``), made once.

    With ``raw`` (the default) each is a RawPacker where one can be made: its CDR bytes are
    re-packed and published as they are. Otherwise the message object is refilled in place
    (rclpy serialises at publish, so one object serves every period).
    """

    def __init__(self, frame_id: str, raw: bool = True) -> None:
        zeros = [0.0, 0.0, 0.0]

        def reference(k: int):
            return lambda: _own_header(messages.reference(0, frame_id, zeros, zeros, zeros)[k])
        self.setpoint = messages.packer(
            lambda: messages.cable_state(0, zeros, zeros, zeros, frame_id),
            ('position', 'velocity', 'effort'), raw)
        self.position = messages.packer(reference(0), ('point',), raw)
        self.velocity = messages.packer(reference(1), ('twist.linear',), raw)
        self.accel = messages.packer(reference(2), ('accel.linear',), raw)
        # Lengths and tensions alike: published one after the other from the same packer.
        self.array = messages.packer(lambda: messages.float_array(zeros), ('data',), raw)

    @property
    def raw(self) -> bool:
        """Return True if every message goes out as re-packed CDR bytes."""
        return messages.all_raw(self.setpoint, self.position, self.velocity, self.accel,
                                self.array)


def _own_header(msg):
    """Give a message a header of its own (reference() shares one among three)."""
    msg.header = messages.header(0, msg.header.frame_id)
    return msg


class SetpointBuffer:
    """
    Setpoints of the control grid evaluated a block at a time (numpy pays per call).

    Each block becomes plain Python lists once, and its finiteness is checked once: get()
    then costs a list index per period. A row with a non-finite number is None.
    """

    BLOCK = 50

    def __init__(self, sample, rate: float) -> None:
        self._sample = sample
        self._rate = rate
        self._start = 0
        self._rows = None

    def invalidate(self) -> None:
        """Forget the block: the plan changed."""
        self._rows = None

    def prefetch(self, index: int) -> None:
        """Evaluate the block that starts at grid index now if get(index) would."""
        if self._rows is None or not 0 <= index - self._start < self.BLOCK:
            self._fill(index)

    def get(self, index: int) -> Optional[tuple]:
        """Return p, v, a, rho, rho_dot, tau (lists) at grid index, or None if non-finite."""
        k = index - self._start
        if self._rows is None or not 0 <= k < self.BLOCK:
            self._fill(index)
            k = 0
        return self._rows[k]

    def _fill(self, index: int) -> None:
        t = (index + np.arange(self.BLOCK)) / self._rate
        s = self._sample(t)
        arrays = (s.p, s.v, s.a, s.rho, s.rho_dot, s.tau)
        rows = list(zip(*(x.tolist() for x in arrays)))
        if not all(np.isfinite(x).all() for x in arrays):
            finite = np.logical_and.reduce([np.isfinite(x).all(axis=1) for x in arrays])
            rows = [row if ok else None for row, ok in zip(rows, finite.tolist())]
        self._rows = rows
        self._start = index


def _measured(msg: JointState) -> Optional[tuple]:
    """Lengths and rates of cable_1..3 from a JointState, or None if it is not that."""
    names = list(msg.name)
    if sorted(names) != list(messages.CABLE_NAMES) or len(msg.position) != 3 or \
            len(msg.velocity) != 3:
        return None
    order = [names.index(n) for n in messages.CABLE_NAMES]
    lengths = np.array([msg.position[k] for k in order])
    rates = np.array([msg.velocity[k] for k in order])
    if not (np.all(np.isfinite(lengths)) and np.all(np.isfinite(rates))):
        return None
    return lengths, rates


def _bad_request_value(key: str, value) -> Optional[str]:
    """Return why a request value is unacceptable, or None."""
    if value is None:
        return None
    if key in REQUEST_SIZES:
        size = REQUEST_SIZES[key]
        if isinstance(value, (str, bytes, bool)) or not hasattr(value, '__len__'):
            return f'request.{key}: got {value!r}; accepted: {size} numbers or []'
        if len(value) not in (0, size):
            return f'request.{key}: got {len(value)} numbers; accepted: {size} numbers or []'
        numbers = list(value)
    else:
        numbers = [value]
    for x in numbers:
        if isinstance(x, (bool, str, bytes)) or not isinstance(x, (int, float)):
            return f'request.{key}: got {value!r}; accepted: finite numbers'
        if not math.isfinite(x):
            return f'request.{key}: got {value!r}; accepted: finite numbers'
    return None


def _realtime(priority: int, logger) -> None:
    """Give the calling thread SCHED_FIFO priority, if asked and allowed."""
    if priority <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(int(priority), 99)))
    except (AttributeError, PermissionError, OSError) as err:
        logger.warning(f'stream_priority {priority} not applied ({err}); normal scheduling')


def _default_rest(anchors: np.ndarray) -> np.ndarray:
    """Rest 1 m below the anchors' centroid, a point every sane robot can hold."""
    point = anchors.mean(axis=0)
    point[2] = anchors[:, 2].min() - 1.0
    return point


def main(args=None) -> None:
    """Run the node until Ctrl-C (ros2/demos style)."""
    # The stream thread must get the GIL back quickly while a request is being planned (a
    # start or change plans for 20-60 ms in Python; the default 5 ms interval would make
    # the stream wait up to 5 ms at a time). Uncontended, the interval costs nothing.
    sys.setswitchinterval(2e-4)
    rclpy.init(args=args)
    node = None
    try:
        node = TrajectoryGenerator()
        spin_events(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except InvalidInput as err:
        print(f'trajectory_generator: refusing to start: {err}')
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
