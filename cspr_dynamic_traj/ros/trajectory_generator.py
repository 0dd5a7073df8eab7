"""
Node ``trajectory_generator``: ellipse and transition requests in, cable commands out.

A thin adapter: ``generator.Generator`` plans (ROS-free), ``stream.Stream`` decides what to
send when (the control grid, look-ahead trajectories with their stop tails, the lapse rule),
``state_watch.RobotStateWatch`` decides when the robot's state allows streaming and
``follow_watch.FollowWatch`` whether the drive follows what was sent. This node declares the
parameters, reads ``request.*`` at each Trigger call, subscribes to ``joint_states`` and
publishes. Contract: msg_docs/interfaces.md.
"""

import math
import os
import sys
import threading
import time
import traceback
from typing import List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PointStamped, TwistStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray
import yaml

from . import messages
from .node_main import run_node
from .params import declare, declare_robot_parameters
from .qos import FOLLOW_QOS, LATCHED_QOS, STREAM_QOS, stream_qos, TRAJECTORY_QOS
from .. import wire
from ..core.durations import Options
from ..core.dynamics import position_from_lengths
from ..core.errors import InvalidInput
from ..core.plain import plain_data
from ..core.robot import default_rest_position
from ..follow_watch import FOLLOWING, FollowWatch, Measurement, OFF_PLAN_STATE, \
    SILENT_STATE
from ..generator import Generator, KINDS, Request, request_from_values, Verdict
from ..request_params import bad_value, REQUEST_PARAMETERS
from ..state_watch import Change, RobotStateWatch
from ..stream import Lapse, SetpointBuffer, Stream, Trajectory
from ..wire import NS

HORIZON_MAX = 10.0  # s
TRAJECTORY_RATE_RANGE = (1.0, 200.0)  # Hz
STAMP_OFFSET_MAX = 3600.0  # s


class TrajectoryGenerator(Node):
    """Plans ellipse requests with the analytic core and streams cable commands."""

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
        self.stream = self._declare_stream()
        self.stream.follow = FollowWatch()
        self._measurement: Optional[Measurement] = None
        self._follow_warned = False
        self.last_phase = None
        self.published = 0
        self.trajectories_published = 0
        self.last_trajectory: Optional[Trajectory] = None
        self.lapses: List[Lapse] = []
        self.on_tail = False  # the plan in force is a tail adopted after a lapse
        self.subscribers_seen = {'cable_setpoints': 0, 'cable_trajectory': 0}
        self._manual_now = 0.0
        # The stream may run in its own thread: plan swaps, lapses and block refills share a
        # lock; while a request is planned the stream commits nothing beyond its start.
        self._cond = threading.Condition()
        self._out = StreamMessages(self.frame_id)
        if not self._out.raw:
            self.get_logger().warning(messages.FALLBACK_WARNING)
        self.watch = self._declare_state_watch(rest)
        self._logged_state = self.watch.state
        self._make_interfaces()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.stream_mode = self._declare_stream_mode()
        self._log_start_up()
        self._start_stream()
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.publish_status()
        self.publish_markers()

    def _start_stream(self) -> None:
        """Start the stream thread or timer (manual mode: neither)."""
        self._streaming = False
        self._thread = None
        self.failure = ''  # why the node failed (its stream thread died), once it has
        if self.stream_mode == 'timer':
            self.timer = self.create_timer(1.0 / self.rate, self.tick)
        elif self.stream_mode == 'thread':
            self._streaming = True
            self._thread = threading.Thread(target=self._stream_loop, daemon=True,
                                            name='cspr_setpoint_stream')
            self._thread.start()

    def destroy_node(self) -> None:
        """Stop the stream thread before the node goes (its follow reader with it)."""
        self._streaming = False
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if getattr(self, '_follow_node', None) is not None:
            self._follow_node.destroy_node()
        super().destroy_node()

    # ------------------------------------------------------------------ set-up

    def _declare_options(self) -> Options:
        """Declare how durations are chosen (msg_docs/interfaces.md) and return the Options."""
        from ..core.laws import DEFAULT_FREQUENCY_LAW, DEFAULT_LAW
        from ..core.durations import DEFAULT_DURATION_TOLERANCE, DEFAULT_TENSION_MARGIN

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
        for param in REQUEST_PARAMETERS:
            self.declare_parameter(f'request.{param.key}', None, ParameterDescriptor(
                description=param.description, dynamic_typing=True))
        self.declare_parameter('length_command_topic', '', ParameterDescriptor(
            description='Float64MultiArray topic for cable lengths [m]; empty = off',
            read_only=True))
        self.declare_parameter('tension_command_topic', '', ParameterDescriptor(
            description='Float64MultiArray topic for tensions [N]; empty = off',
            read_only=True))

    def _declare_stream(self) -> Stream:
        """Declare catch_up, horizon, trajectory_rate and stamp_offset; return the stream."""
        catch_up = float(self.declare_parameter('catch_up', 0.02, ParameterDescriptor(
            description='a stream this late [s] still sends every missed grid point (a burst); '
                        'later points are skipped as stale. Raise it for consumers that go '
                        'by the stamps (a lockstep simulator): late is harmless, lost is not',
            read_only=True)).value)
        self.catch_up_periods = max(1, int(round(catch_up * self.rate)))
        rate = declare(self, 'trajectory_rate', 20.0, 'cable_trajectory messages per second',
                       'Hz', *TRAJECTORY_RATE_RANGE, read_only=True)
        horizon = declare(self, 'horizon', 0.5, 'plan time each cable_trajectory covers on '
                          'the control grid before its stop tail', 's', 0.0, HORIZON_MAX,
                          read_only=True, constraints='at least 2 trajectory periods')
        if horizon < 2.0 / rate:
            raise InvalidInput('parameter horizon', f'got {horizon:g} s, shorter than 2 '
                               f'trajectory periods (2 / trajectory_rate = {2.0 / rate:g} s)',
                               f'a value in [{2.0 / rate:g}, {HORIZON_MAX:g}] [s]')
        offset = declare(self, 'stamp_offset', 0.0, 'test hook: added to the stamps of '
                         'everything streamed (an off-clock generator)', 's',
                         -STAMP_OFFSET_MAX, STAMP_OFFSET_MAX, read_only=True)
        self.offset_ns = int(round(offset * NS))
        return Stream(self.core, self.rate, self.catch_up_periods, horizon, rate)

    def _declare_state_watch(self, rest: np.ndarray) -> RobotStateWatch:
        require = ParameterDescriptor(
            description='refuse motion until joint_states show the robot; a generator '
                        'started while the robot rests elsewhere adopts that rest point, and '
                        'streams nothing while the robot moves without a plan', read_only=True)
        required = bool(self.declare_parameter('require_state', True, require).value)
        timeout = ParameterDescriptor(
            description='seconds to listen for joint_states, counted from the last time a '
                        'stream subscriber or joint_states publisher appeared, before '
                        'assuming a fresh robot at rest_position [s]', read_only=True)
        seconds = float(self.declare_parameter('state_timeout', 3.0, timeout).value)
        return RobotStateWatch(self.robot, rest, required, seconds, self._clock_s())

    def _declare_stream_mode(self) -> str:
        mode = self.declare_parameter('stream_mode', 'thread', ParameterDescriptor(
            description='thread: a dedicated thread publishes on the control grid; timer: an '
                        'executor timer does (used with use_sim_time); manual: only '
                        'publish_at() / publish_trajectory() calls do (deterministic tests)',
            read_only=True)).value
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
        default = default_rest_position(self.robot.anchors)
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
        # The writer keeps a burst's worth of samples, so a burst is not overwritten.
        burst_qos = stream_qos(max(10, self.catch_up_periods + 10))
        self.trajectory_pub = self.create_publisher(JointTrajectory, 'cable_trajectory',
                                                    TRAJECTORY_QOS)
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
        self._make_follow_reader()
        self.create_service(Trigger, '~/check', self._on_check)
        for kind in KINDS:
            self.create_service(Trigger, f'~/{kind}', self._trigger(kind))

    def _make_follow_reader(self) -> None:
        """Make the joint_states reader of the follow watch: polled, never called back."""
        # The watch needs the newest joint state once a trajectory period. Each message
        # through a callback (the drive's rate, 1 kHz) cost 13-15 % of a core; this reader
        # costs about 3 % (A/B against the dropped subscription, 1 kHz, load 3): a node
        # outside the executor keeps it out of the wait set, depth 1 keeps only the newest
        # in DDS, best effort spares the acknowledgements. measurement() takes it.
        self._follow_node = rclpy.create_node(
            f'{self.get_name()}_follow', namespace=self.get_namespace(), context=self.context,
            start_parameter_services=False, enable_rosout=False)
        self._follow_sub = self._follow_node.create_subscription(
            JointState, 'joint_states', _never_called, FOLLOW_QOS, raw=True)

    def _optional_array(self, parameter: str):
        topic = self.get_parameter(parameter).value
        return self.create_publisher(Float64MultiArray, topic, STREAM_QOS) if topic else None

    def _log_start_up(self) -> None:
        """Say in one line that the node is up: its rates, its robot, its topics."""
        r = self.robot.to_dict()
        units = {'tension_min': 'N', 'tension_max': 'N', 'cable_speed_max': 'm/s',
                 'accel_max': 'm/s^2'}
        limits = ', '.join(f'{k} {"none" if r[k] is None else f"{r[k]:g} {unit}"}'
                           for k, unit in units.items())
        outputs = [self.trajectory_pub, self.setpoint_pub, self.position_pub,
                   self.velocity_pub, self.accel_pub, self.length_pub, self.tension_pub,
                   self.status_pub, self.marker_pub, self.diag_pub]
        name, state = self.get_fully_qualified_name(), self._state_sub.topic_name
        waits = (f'robot state unknown until {state} shows it (state_timeout '
                 f'{self.watch.timeout:g} s)' if self.watch.require else
                 'require_state false: motion allowed before the robot is seen')
        self.get_logger().info(
            f'up: {name} at {self.rate:g} Hz (cable_trajectory '
            f'{1.0 / self.stream.trajectory_period:g} Hz, horizon '
            f'{self.stream.trajectories.horizon:g} s, stream {self.stream_mode}); robot: '
            f'anchors {np.round(self.robot.anchors, 4).tolist()} m, mass {r["mass"]:g} kg, '
            f'gravity {r["gravity"]:g} m/s^2, {limits}, rest at '
            f'{np.round(self.watch.rest, 4).tolist()} m; topics: publishing '
            f'{", ".join(p.topic_name for p in outputs if p)}, subscribed to {state}, '
            f'services {name}/{{{",".join(("check",) + KINDS)}}}; {waits}')

    def log_shutdown(self, reason: str) -> None:
        """Say that the node shuts down, why, and where the plan is (before the context goes)."""
        t = self.plan_time()
        phase = self.core.phase(t)
        robot = ('' if phase == 'REST' else
                 ": the robot stops on the last cable_trajectory's stop tail")
        self.get_logger().info(f'shutting down ({reason}) at t = {t:.3f} s in phase {phase}, '
                               f'after {self.trajectories_published} trajectories and '
                               f'{self.published} setpoints{robot}')

    # ------------------------------------------------------------------ robot state

    @property
    def state(self) -> str:
        """Return the robot state: unknown, known or unsafe."""
        return self.watch.state

    @property
    def state_detail(self) -> str:
        """Return why the robot state is what it is."""
        return self.watch.detail

    def may_stream(self) -> bool:
        """Whether anything may go out: the robot's state is known, or no robot spoke up."""
        def peers() -> tuple:
            subscribers = self.setpoint_pub.get_subscription_count() + \
                self.trajectory_pub.get_subscription_count()
            publishers = self._state_sub.get_publisher_count() if self._state_sub else 0
            return subscribers, publishers
        allowed, change = self.watch.may_stream(self._clock_s(), peers)
        if change is not None:
            self._state_changed(change)
        return allowed

    def _on_joint_states(self, msg: JointState) -> None:
        """Learn the robot's state from measured lengths and rates (cable_1..3)."""
        if self.watch.known:
            return
        measured = _measured(msg)
        if measured is None:
            return
        lengths, rates = measured
        try:
            point = position_from_lengths(self.robot, lengths)
        except ValueError:
            point = None
        speed = float(np.max(np.abs(rates)))
        with self._cond:
            change = self.watch.observe(point, speed, self._clock_s())
            if change is not None:
                self._state_changed(change)

    def _state_changed(self, change: Change) -> None:
        """Log a new robot state, adopt a rest point, republish the status."""
        log = self.get_logger()
        if change.adopt is not None:
            self.core.rest_at(change.adopt)
            self.stream.buffer.invalidate()
        text = f'robot state {change.state}: {change.detail}'
        if change.state == 'known':
            # From here on joint_states would only take the GIL from the stream (1 kHz); the
            # follow watch polls its own reader.
            self._drop_timer = self.create_timer(0.0, self._drop_state_watch)
        if change.level == 'info':
            log.info(text)
        elif change.level == 'warn':
            log.warning(text)
        elif change.state != self._logged_state:
            log.error(text)
        else:
            # The detail carries live numbers that change with every joint_states message.
            log.error(text, throttle_duration_sec=1.0)
        if change.state != self._logged_state or change.level != 'error':
            self._logged_state = change.state
            self.publish_status()

    def _drop_state_watch(self) -> None:
        """Unsubscribe joint_states once the state is known (outside its own callback)."""
        self.destroy_timer(self._drop_timer)
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
            self._state_sub = None

    # ------------------------------------------------------------------ time

    def _clock_s(self) -> float:
        """Return the node clock's time in seconds (the state watch's clock)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def plan_time(self) -> float:
        """
        Seconds since the generator started (the plan's timeline).

        In manual mode the stream's own time rules: the next grid point to be published,
        or the time of the last publish_trajectory() call if later.
        """
        if self.stream_mode == 'manual':
            return max((self.last_index + 1) / self.rate, self._manual_now)
        return (self.get_clock().now().nanoseconds - self.origin_ns) * 1e-9

    def stamp_ns(self, t: float) -> int:
        """Return the stamp of plan time t [s]: the stamp clock's ns, stamp_offset added."""
        return self.origin_ns + self.offset_ns + int(round(t * NS))

    @property
    def last_index(self) -> int:
        """Return the last control-grid index sent (a test may move it to skip points)."""
        return self.stream.last_index

    @last_index.setter
    def last_index(self, index: int) -> None:
        self.stream.last_index = index

    @property
    def _buffer(self) -> SetpointBuffer:
        return self.stream.buffer

    @_buffer.setter
    def _buffer(self, buffer: SetpointBuffer) -> None:
        self.stream.buffer = buffer

    @property
    def late(self) -> int:
        """Return how many times the setpoint stream skipped ahead (stale points)."""
        return self.stream.skipped

    def tick(self) -> None:
        """Send what is due now (timer mode: a timer a little early still sends its point)."""
        with self._cond:
            self.stream.step(self.plan_time(), self, early=0.5 / self.rate)

    def _stream_loop(self) -> None:
        """Run the stream; a failure in it is FATAL and ends the node (main returns 1)."""
        try:
            self._stream_periods()
        except Exception as err:  # whatever it is, the stream is gone
            # A generator whose stream died must not look alive: it ends, and a drive
            # following cable_trajectory runs the last tail it received to rest.
            self.get_logger().fatal(f'the stream thread failed, shutting down: '
                                    f'{type(err).__name__}: {err}\n{traceback.format_exc()}')
            self.failure = 'the stream failed'

    def _stream_periods(self) -> None:
        """Send each grid point at its time and each trajectory at its; a late stream skips."""
        _realtime(self.get_parameter('stream_priority').value, self.get_logger())
        # The thread runs only without sim time (the parameter callback keeps it so): the
        # node clock is then the system clock, read here without building a Time each call.
        origin, now_ns = self.origin_ns, time.time_ns
        context = self.context
        while self._streaming:
            with self._cond:
                if not self._streaming or not context.ok():
                    break
                try:
                    wake = self.stream.step((now_ns() - origin) * 1e-9, self)
                except RuntimeError:  # rclpy's RCLError
                    if context.ok():
                        raise
                    break  # the context went down under us (Ctrl-C): stop quietly
            delay = wake - (now_ns() - origin) * 1e-9
            if delay > 0.0:
                time.sleep(delay)

    def publish_at(self, index: int) -> None:
        """Publish the setpoint for grid time index / control_rate (manual mode, tests)."""
        with self._cond:
            self.stream.send_setpoint(index, index / self.rate, self)

    def publish_trajectory(self, now: Optional[float] = None) -> Optional[Trajectory]:
        """Publish the trajectory of plan time now (default plan_time(); manual mode, tests)."""
        with self._cond:
            t = self.plan_time() if now is None else now
            self._manual_now = max(self._manual_now, t)
            return self.stream.send_trajectory(t, self)

    # ------------------------------------------------------------------ stream outbox

    def allowed(self) -> bool:
        """Return whether the stream may send (the robot's state allows it)."""
        # Asked every control period: once streaming, no clock read, no graph query.
        return self.watch.known or self.watch.streamed or self.may_stream()

    def setpoint(self, index: int, row: Optional[tuple]) -> None:
        """Publish grid point index: cable setpoints, references, ros2_control arrays."""
        t = index / self.rate
        if row is None:
            self.get_logger().error(f'non-finite setpoint at t = {t:.6f} s: not published')
            return
        p, v, a, rho, rho_dot, tau = row
        ns = self.stamp_ns(t)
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
        self.watch.streamed = True
        phase = self.core.phase(t)
        if phase != self.last_phase:
            if self.last_phase is not None:
                self.get_logger().info(f'phase {self.last_phase} -> {phase} at t = {t:.3f} s')
            self.last_phase = phase
            self.publish_status()

    def trajectory(self, trajectory: Trajectory) -> bool:
        """Publish one cable_trajectory as CDR bytes; return False if a value is not finite."""
        arrays = (trajectory.rho, trajectory.rho_dot, trajectory.rho_ddot, trajectory.tau)
        if not all(np.isfinite(x).all() for x in arrays):
            self.get_logger().error(f'non-finite trajectory at t = {trajectory.t[0]:.6f} s: '
                                    'not published', throttle_duration_sec=1.0)
            return False
        t_ns = np.round(trajectory.t * NS).astype(np.int64)
        stamp = self.stamp_ns(0.0) + int(t_ns[0])
        self.trajectory_pub.publish(messages.cable_trajectory(
            stamp, self.frame_id, t_ns - t_ns[0], *arrays))
        self.trajectories_published += 1
        self.last_trajectory = trajectory
        self.watch.streamed = True
        return True

    def lapsed(self, lapse: Lapse) -> None:
        """Report a lapse: the robot stops on the last tail, and so does the plan."""
        self.lapses.append(lapse)
        self.on_tail = True
        self.get_logger().warning(_lapse_text(lapse, self.stream.trajectories.horizon))
        self.publish_status()
        self.publish_diagnostics()

    def trajectory_failed(self, reason: str) -> None:
        """Log that no trajectory could be built (the follower stays on the last tail)."""
        self.get_logger().error(f'cable_trajectory not published: {reason}',
                                throttle_duration_sec=1.0)

    def measurement(self) -> Optional[Measurement]:
        """Return the newest joint state on the plan's timeline (taken from the reader)."""
        newest, handle = None, self._follow_sub.handle
        with handle:
            while (taken := handle.take_message(JointState, True)) is not None:
                newest = taken[0]
        if newest is not None:
            msg = deserialize_message(newest, JointState)
            measured = _measured(msg)
            if measured is not None:
                # The drive's stamp on the plan's timeline, as this generator's stamps map.
                stamp = wire.stamp_ns(msg.header.stamp)
                t = (stamp - self.origin_ns - self.offset_ns) / NS
                self._measurement = Measurement(t, measured[0], self.plan_time())
        return self._measurement

    def follow_changed(self) -> None:
        """Report what the drive's joint_states show when it changes; log what matters."""
        follow = self.stream.follow
        # A normal run logs nothing here (the drive follows from its first joint state, and
        # a drive silent while the plan rests is no fault): a WARN when it is off the plan
        # or silent while the plan moves, an INFO when it follows again after one.
        if self._follow_alarm():
            self.get_logger().warning(f'drive {follow.state}: {follow.detail}')
            self._follow_warned = True
        elif follow.state == FOLLOWING and self._follow_warned:
            self.get_logger().info(f'drive following again: {follow.detail}')
            self._follow_warned = False
        self.publish_status()
        self.publish_diagnostics()

    def _follow_alarm(self) -> bool:
        """Whether what the drive's joint_states show is a WARN: off plan, or silent moving."""
        # A silent drive matters while the plan moves: it may be on its stop tail by now.
        state = self.stream.follow.state
        return state == OFF_PLAN_STATE or (state == SILENT_STATE and
                                           self.core.phase(self._status_time()) != 'REST')

    # ------------------------------------------------------------------ services

    def _on_check(self, request: Trigger.Request, response: Trigger.Response):
        verdict = self._with_request(lambda req: self.core.check(req), 'check')
        return self._respond(verdict, response)

    def _trigger(self, kind: str):
        def callback(request: Trigger.Request, response: Trigger.Response):
            verdict = self._with_request(lambda req: self._plan_request(kind, req), kind)
            if verdict.success:
                self.publish_status()
                self.publish_markers()
            return self._respond(verdict, response)
        return callback

    def _plan_request(self, kind: str, request: Request) -> Verdict:
        """Plan a request while the stream goes on, then commit it unless the stream lapsed."""
        stream = self.stream
        try:
            with self._cond:
                now = self.plan_time()
                stream.check_lapse(now, self)
                earliest = stream.trajectories.committed
                start, stream.barrier_step = self.core.waiting(max(now + self.core.lead,
                                                                   earliest))
                stream.barrier = planned = start
            proposal = self.core.propose(kind, request, now, earliest)
            with self._cond:
                # Planning took long, or the process stalled: if the robot went onto the
                # last tail meanwhile, that tail is the plan now and the commit is refused.
                stream.check_lapse(self.plan_time(), self)
                # Planning outlasted the barrier, which moved on: start that much later.
                moved = self.core.delayed(proposal, stream.barrier - planned)
                verdict = self._commit(kind, proposal if moved is None else moved)
        finally:
            with self._cond:
                stream.barrier, stream.barrier_step = math.inf, None
                self._cond.notify_all()
        return verdict

    def _commit(self, kind: str, proposal) -> Verdict:
        """Commit a proposal whose start a trajectory can still announce; else refuse it."""
        ahead = self.plan_time() + self.stream.trajectory_period
        if proposal.plan is not None and proposal.base is self.core.plan and \
                proposal.start < ahead:
            reason = (f'planning took too long: the request would start at t = '
                      f'{proposal.start:.3f} s, before the next trajectory could announce it '
                      f'(t = {ahead:.3f} s); nothing changed: call again')
            return Verdict(False, f'rejected {kind}: {reason}', {'request': kind,
                                                                 'reason': reason})
        verdict = self.core.commit(proposal)
        if verdict.success:
            self.stream.buffer.invalidate()
            self.on_tail = False
        return verdict

    def _with_request(self, action, kind: str) -> Verdict:
        if kind != 'check' and not self.watch.known:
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
            reason = bad_value(param.name[len('request.'):], param.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ status

    def _status_time(self) -> float:
        return max(self.last_index, 0) / self.rate

    def stream_status(self) -> dict:
        """Return the stream's part of the status: horizon, rates and the last lapse."""
        trajectories = self.stream.trajectories
        out = {'horizon': trajectories.horizon,
               'trajectory_rate': 1.0 / self.stream.trajectory_period,
               'stamp_offset': self.offset_ns / NS, 'lapsed': self.on_tail,
               'lapses': len(self.lapses), 'last_lapse': None,
               'follow_state': self.stream.follow.state,
               'follow_detail': self.stream.follow.detail}
        if self.lapses:
            lapse = self.lapses[-1]
            out['last_lapse'] = {
                'message': _lapse_text(lapse, trajectories.horizon),
                'detected_by': lapse.detected_by, 'sent_at': lapse.sent_at,
                'tail_from': lapse.horizon_end,
                'tail_from_stamp_ns': self.stamp_ns(lapse.horizon_end),
                'detected_at': lapse.detected_at,
                'detected_stamp_ns': self.stamp_ns(lapse.detected_at),
                'stop_at': lapse.stop_at if math.isfinite(lapse.stop_at) else None,
                'rest_at': lapse.rest_at}
        return out

    def publish_status(self) -> None:
        """Publish the latched status: phase, segments, robot state, stream and lapses."""
        status = self.core.status(self._status_time())
        # Plan time 0 on the stamp clock: lets a reader align plan times and stamps exactly.
        status['origin_stamp_ns'] = self.stamp_ns(0.0)
        status['robot_state'] = self.watch.state
        status['robot_state_detail'] = self.watch.detail
        status['stream'] = self.stream_status()
        text = yaml.safe_dump(plain_data(status), sort_keys=False, default_flow_style=None)
        self.status_pub.publish(String(data=text))

    def publish_markers(self) -> None:
        """Publish anchors, cables and the planned path (latched)."""
        plan = self.core.plan
        t0 = self._status_time()
        t1 = max(plan.end_time, t0) + (2 * math.pi / 1.0 if plan.open_ended else 0.0)
        sample = self.core.sample(np.linspace(t0, t1, 400))
        ns = self.get_clock().now().nanoseconds
        self.marker_pub.publish(messages.markers(self.frame_id, ns, self.robot.anchors,
                                                 sample.p[0], sample.p))

    def publish_diagnostics(self) -> None:
        """Publish generator health: lapses, lost subscribers, the robot state."""
        counts = {'cable_setpoints': self.setpoint_pub.get_subscription_count(),
                  'cable_trajectory': self.trajectory_pub.get_subscription_count()}
        level, text = DiagnosticStatus.OK, 'streaming'
        for topic, count in counts.items():
            self.subscribers_seen[topic] = max(self.subscribers_seen[topic], count)
            if count == 0 and self.subscribers_seen[topic]:
                level, text = DiagnosticStatus.WARN, f'{topic} lost its subscriber'
        follow = self.stream.follow
        t = self._status_time()
        if self._follow_alarm():
            level, text = DiagnosticStatus.WARN, f'drive {follow.state}: {follow.detail}'
        if self.on_tail:
            level = DiagnosticStatus.WARN
            text = _lapse_text(self.lapses[-1], self.stream.trajectories.horizon)
        if self.watch.require and self.watch.state == 'unsafe':
            level, text = DiagnosticStatus.ERROR, f'robot state unsafe: {self.watch.detail}'
        last = self.last_trajectory
        lapse = self.lapses[-1] if self.lapses else None
        status = messages.diagnostic(
            f'{self.get_name()}: generator', self.get_fully_qualified_name(), level, text,
            {'phase': self.core.phase(t), 'plan_time': t, 'setpoints_published':
             self.published, 'subscribers': counts['cable_setpoints'],
             'trajectory_subscribers': counts['cable_trajectory'],
             'control_rate': self.rate, 'skipped_ahead': self.late,
             'robot_state': self.watch.state, 'robot_state_detail': self.watch.detail,
             'follow_state': follow.state, 'follow_detail': follow.detail,
             'trajectories_published': self.trajectories_published,
             'trajectory_points': 0 if last is None else last.t.size,
             'tail_spacing_ms': 0.0 if last is None else 1e3 * last.spacing,
             'stream_lapsed': self.on_tail, 'stream_lapses': len(self.lapses),
             'last_lapse_time': math.nan if lapse is None else lapse.horizon_end,
             'last_lapse_stamp_ns': 0 if lapse is None else self.stamp_ns(lapse.horizon_end),
             **self.stream.lateness.to_dict()})
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def _lapse_text(lapse: Lapse, horizon: float) -> str:
    """Say what a lapse did: when, for how long, and where the robot stops."""
    stop = (f'its ramp-down from t = {lapse.stop_at:.3f} s' if math.isfinite(lapse.stop_at)
            else 'the stop it was already on')
    if lapse.detected_by == 'joint_states':
        return _missed_text(lapse, stop)
    return (f'the stream lapsed: nothing went out from t = {lapse.sent_at:.3f} s to '
            f'{lapse.detected_at:.3f} s, longer than the horizon ({horizon:g} s); the robot '
            f'stops on the last tail ({stop}, at rest from t = {lapse.rest_at:.3f} s), which is '
            'now the plan: nothing moves until a new request')


def _missed_text(lapse: Lapse, stop: str) -> str:
    """Say what the drive's joint_states showed: the stream lapsed at the drive."""
    found, sent = lapse.found, f'the trajectory sent at t = {lapse.sent_at:.3f} s'
    if not found.at_rest:
        where = f'on the stop tail of {sent} ({stop})'
    elif found.sent.tail.moving:
        where = (f'at rest at the end of the stop tail of {sent} (one of {found.matches} '
                 'sent tails that end there)')
    else:
        where = f'at rest where {sent} holds it (nothing sent after it moved the robot)'
    return (f'the stream lapsed at the drive: its joint_states put the robot {where}, '
            f'{found.off_plan:.3g} m off the plan from t = {found.at:.3f} s (the messages after '
            'it did not reach the drive, or it refused them: see its diagnostics); that is now '
            f'the plan (at rest from t = {lapse.rest_at:.3f} s): nothing moves until a new '
            'request')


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


def _never_called(data: bytes) -> None:
    """Stand in for the callback of a reader that is polled (measurement())."""


def _realtime(priority: int, logger) -> None:
    """Give the calling thread SCHED_FIFO priority, if asked and allowed."""
    if priority <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(int(priority), 99)))
    except (AttributeError, PermissionError, OSError) as err:
        logger.warning(f'stream_priority {priority} not applied ({err}); normal scheduling')


def main(args: Optional[List[str]] = None) -> int:
    """Run the node until Ctrl-C, SIGTERM or shutdown; return 1 if its parameters are refused."""
    # The stream thread must get the GIL back quickly while a request is being planned (a
    # start or change plans for 0.1-0.3 s in Python, its stops included; the default 5 ms
    # interval would make the stream wait up to 5 ms at a time). Uncontended, it costs nothing.
    sys.setswitchinterval(2e-4)
    # A signal ends the spin; the node logs, stops its stream and is destroyed while the
    # context is valid (ros/node_main.py).
    return run_node(TrajectoryGenerator, 'trajectory_generator', args)


if __name__ == '__main__':
    raise SystemExit(main())
