"""
Node ``winch_simulator``: cable commands in, simulated winches, cables and mass out.

A thin adapter over the ROS-free simulated drive (``cspr_dynamic_traj.sim``): the drive is
at rest at ``initial_position`` from its first moment and publishes its outputs from then
on; it follows ``command_topic``:

* ``cable_trajectory`` (the default): ``trajectory_msgs/JointTrajectory`` messages with
  look-ahead that end at rest, held and interpolated by time with joint_trajectory_controller
  semantics (``sim/follower.py``); a timer at ``control_rate`` advances the physics to the
  node clock's now one control period at a time.  A stream that stops leaves the robot on
  the trajectory in force, which ends at rest.
* ``cable_setpoints``: one ``sensor_msgs/JointState`` per control period, on the wall clock
  behind a jitter buffer (``sim/setpoint_scheduler.py``) or in lockstep, stepped by the
  stamps (``sim/lockstep.py``; a setpoint mode only).

A watchdog (node clock) flags a silent stream, bad commands are counted, reported and
ignored, commands off the node clock by more than ``stamp_tolerance`` are refused, and
``/diagnostics`` names the command topic's publishers when there is more than one.
Contract: msg_docs/interfaces.md.
"""

import math
import time
from typing import List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, String
from trajectory_msgs.msg import JointTrajectory
import yaml

from .messages import all_raw, FALLBACK_WARNING, packer
from .node_main import run_node
from .params import declare, declare_robot_parameters
from .qos import EVENT_QOS, JOINT_STATES_QOS, STREAM_QOS, stream_qos, TRAJECTORY_QOS
from .trajectory_cdr import header_stamp_ns
from ..core.errors import InvalidInput
from ..core.robot import default_rest_position, Robot
from ..sim.commands import BadCommand, BadCommands, off_clock
from ..sim.drive import Drive
from ..sim.follower import Follower, HOLDING, take
from ..sim.latency import LatencyHistogram
from ..sim.lockstep import Lockstep
from ..sim.physics import CableParams, INTEGRATORS, ServoParams, SlackEvent
from ..sim.setpoint_scheduler import SetpointScheduler
from ..sim.setpoints import parse_setpoint, Setpoint
from ..sim.watchdog import Watchdog
from ..wire import CABLE_NAMES, NS

Vec3 = Tuple[float, float, float]

TRAJECTORY, SETPOINTS = 'cable_trajectory', 'cable_setpoints'
# Wall clock: how long a held setpoint keeps ramping by its rate before its length is
# frozen.  Ramping rides out the 10-30 ms gaps of a Python publisher (error ~ rho_ddot t^2
# / 2, 3 mm after 30 ms on the lab ellipse) where freezing at once would be off by rate x
# t (6 cm); past ~0.5 s the ramp would be the worse of the two.
HOLD_RAMP_S = 0.1
# Wall clock: past the last setpoint in hand, wait this many control periods for the next
# (normally queued long before: stream_delay is 100 periods at 1 kHz), then hold.
WALL_WAIT_PERIODS = 2
# Wall clock: a physics further behind the clock than this (a suspended process, a clock
# jump) is not simulated (cable_trajectory: only where the trajectory in force is at rest,
# Drive.follow); a trajectory tick catches up at most CATCH_UP_S per tick.
MAX_TICK_S = 1.0
CATCH_UP_S = 0.1
DIAGNOSTICS_PERIOD_S = 0.5
# Bad commands may come at the stream rate: report them at most this often.
BAD_REPORT_INTERVAL_S = 0.1
# Far above what synchronised clocks (chrony or PTP: below 1 ms) and the network add
# (msg_docs/deployment.md, section 2.5, measured), far below a replayed bag's or an unset
# clock's offset. A trajectory stamped more than the horizon behind but within it is safe: the
# drive is then already on its stop tail and comes to rest.
STAMP_TOLERANCE = 1.0  # s


def event_dict(event: SlackEvent, origin_ns: int) -> dict:
    """Return a slack event as plain data, t_start on the simulated-time stamp scale."""
    return {'cable': event.cable, 't_start': round(origin_ns * 1e-9 + event.t_start, 9),
            'duration': round(event.duration, 9), 'ongoing': event.ongoing}


class WinchSimulatorNode(Node):
    """rclpy node ``winch_simulator``: follows ``cable_trajectory`` or ``cable_setpoints``."""

    def __init__(self, node_name: str = 'winch_simulator', **kwargs) -> None:
        """
        Declare the parameters, build the drive at rest and the interfaces.

        ``kwargs`` go to ``rclpy.node.Node`` (context, parameter_overrides, cli_args...);
        the namespace defaults to ``cspr`` (an ``__ns`` remap still wins).  Raises
        ``InvalidInput`` naming the parameter when a value is bad; the node is then
        destroyed.
        """
        kwargs.setdefault('namespace', 'cspr')
        super().__init__(node_name, **kwargs)
        try:
            self._declare()
            self._init_state()
        except Exception:
            self.destroy_node()
            raise
        self._make_interfaces()
        self._log_start_up()
        self._publish_state(self.drive.rest.rho)

    def _log_start_up(self) -> None:
        """Say in one line that the node is up: its rate and mode, its robot, its topics."""
        if self.trajectory:
            timing = f'trajectory_timeout {self.trajectory_timeout:g} s'
        else:
            timing = f'watchdog {self.watchdog_periods:g} periods'
            timing += '' if self.lockstep else f', stream_delay {self.stream_delay:g} s'
        if not self.lockstep:
            timing += f', stamp_tolerance {self.stamp_tolerance:g} s'
        outputs = (self._joint_pub, self._point_pub, self._error_pub, self._slack_pub,
                   self._diag_pub)
        self.get_logger().info(
            f'up: {self.get_fully_qualified_name()} at {self.control_rate:g} Hz, '
            f'{"lockstep" if self.lockstep else "wall clock"}, commands on '
            f'{self._command_sub.topic_name} ({timing}); robot: anchors '
            f'{np.round(self.robot.anchors, 4).tolist()} m, mass {self.robot.mass:g} kg, '
            f'cable EA {self.cable.ea:g} N, damping {self.cable.damping:g} N s/m, at rest at '
            f'{np.round(self.drive.start_position, 4).tolist()} m, physics substep '
            f'{self.drive.substep * 1e6:.1f} us ({self.integrator}); topics: publishing '
            f'{", ".join(p.topic_name for p in outputs)}')

    def log_shutdown(self, reason: str) -> None:
        """Say that the node shuts down, why, and what it saw (before the context goes)."""
        st = self.drive.sim.stats
        self.get_logger().info(
            f'shutting down ({reason}) at sim time {st.time:.3f} s, {self._state_text()}: '
            f'{self.commands_accepted} commands accepted, {self.bad.count} bad, '
            f'{st.slack_event_count} slack events, {self.watchdog_trips} watchdog trips')

    # ------------------------------------------------------------------ set-up
    def _declare(self) -> None:
        self.robot: Robot = declare_robot_parameters(self)
        self.frame_id = str(self.get_parameter('frame_id').value)
        self.control_rate = float(self.get_parameter('control_rate').value)
        self.period = 1.0 / self.control_rate
        self.cable, self.servo = self._declare_physics()
        self.substeps = int(declare(
            self, 'substeps', 10, 'physics steps per control period, at least (more if the '
            'cable stiffness needs them for the stability of the integrator)', '', 10,
            100000, read_only=True))
        self.integrator = str(declare(
            self, 'integrator', 'verlet', 'physics integrator: verlet (one force evaluation '
            'a substep) or rk4 (four; the accuracy reference)', read_only=True))
        if self.integrator not in INTEGRATORS:
            raise InvalidInput('parameter integrator', f'got {self.integrator!r}; accepted: '
                               f'{", ".join(INTEGRATORS)}')
        self._declare_command()
        self._declare_timing()
        self.initial_position = self._declare_initial_position()

    def _declare_physics(self) -> Tuple[CableParams, ServoParams]:
        ea = declare(self, 'cable_ea', 2.0e5, 'cable axial stiffness EA', 'N', 1.0, 1e12,
                     read_only=True)
        damping = declare(self, 'cable_damping', 50.0, 'cable damping on the stretch rate',
                          'N s/m', 0.0, 1e9, read_only=True)
        bandwidth = declare(self, 'servo_bandwidth', 200.0, 'winch position-loop bandwidth',
                            'rad/s', 0.01, 1e6, read_only=True)
        speed = declare(self, 'servo_speed_max', 5.0, 'winch speed limit', 'm/s', 1e-6, 1e6,
                        read_only=True)
        try:
            return CableParams(float(ea), float(damping)), ServoParams(float(bandwidth),
                                                                       float(speed))
        except ValueError as err:
            raise InvalidInput('parameter cable_ea/cable_damping/servo_*', str(err)) from None

    def _declare_command(self) -> None:
        """Declare lockstep and command_topic (lockstep is a cable_setpoints mode)."""
        self.lockstep = bool(declare(
            self, 'lockstep', False, 'step the physics by setpoint stamps instead of the '
            'wall clock (cable_setpoints only)', read_only=True))
        # Under lockstep the default is the only topic lockstep can follow, so an explicit
        # cable_trajectory is the one way to get the refusal below.
        self.command_topic = str(declare(
            self, 'command_topic', SETPOINTS if self.lockstep else TRAJECTORY,
            'what the drive follows: cable_trajectory (look-ahead trajectories, stall-safe) '
            'or cable_setpoints (one setpoint per control period)', read_only=True,
            constraints='cable_trajectory or cable_setpoints; lockstep needs cable_setpoints'))
        if self.command_topic not in (TRAJECTORY, SETPOINTS):
            raise InvalidInput('parameter command_topic', f'got {self.command_topic!r}',
                               f'{TRAJECTORY} or {SETPOINTS}')
        if self.lockstep and self.command_topic != SETPOINTS:
            raise InvalidInput('parameter command_topic', f'{self.command_topic} with '
                               'lockstep true', f'{SETPOINTS}: lockstep steps by setpoint '
                               'stamps, a trajectory carries its own time')
        self.trajectory = self.command_topic == TRAJECTORY

    def _declare_timing(self) -> None:
        self.watchdog_periods = float(declare(
            self, 'watchdog_periods', 5.0, 'cable_setpoints: a stream silent this many control '
            'periods is flagged', 'control periods', 1.0, 1e6, read_only=True))
        self.trajectory_timeout = float(declare(
            self, 'trajectory_timeout', 0.25, 'cable_trajectory: no new trajectory for this '
            'long is flagged (the robot goes on along the one in force, which ends at rest)',
            's', 0.01, 60.0, read_only=True))
        self.stream_delay = float(declare(
            self, 'stream_delay', 0.1, 'wall clock, cable_setpoints: the physics runs this far '
            'behind the node clock, so a setpoint arriving up to this late still takes effect '
            'at its stamp', 's', 0.0, 1.0, read_only=True))
        self.stamp_tolerance = float(declare(
            self, 'stamp_tolerance', STAMP_TOLERANCE, 'wall clock: a command stamped further '
            'than this from the node clock is refused (another clock: a replay, a host whose '
            'clock is off)', 's', 1e-3, 1e6, read_only=True))
        self.join_tolerance = float(declare(
            self, 'join_tolerance', 1e-4, 'a command that differs from the one in force (at '
            'first: the robot at rest) by more than this cable length where it takes over is '
            'refused', 'm', 0.0, 1.0, read_only=True))

    def _declare_initial_position(self) -> np.ndarray:
        default = default_rest_position(self.robot.anchors)
        value = declare(self, 'initial_position', default.tolist(), 'where the robot rests '
                        'when the node starts (x, y, z); default 1 m below the lowest anchor, '
                        "under the anchors' centroid, as the generator's rest_position", 'm',
                        read_only=True, constraints='3 numbers, in the static workspace')
        point = np.asarray(value, dtype=float)
        if point.shape != (3,) or not np.all(np.isfinite(point)) or \
                not bool(self.robot.in_static_workspace(point)):
            raise InvalidInput('parameter initial_position', f'got {list(value)}',
                               'a point [x, y, z] in the static workspace [m]')
        return point

    def _init_state(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        self._period_ns = int(round(self.period * NS))
        delay_ns = 0 if self.trajectory or self.lockstep else int(round(self.stream_delay * NS))
        self._delay_ns = delay_ns
        try:
            self.drive = Drive(self.robot, self.cable, self.servo, self._period_ns,
                               self.substeps, self.integrator, self.initial_position,
                               now_ns - delay_ns)
        except ValueError as err:
            raise InvalidInput('parameter initial_position', str(err)) from None
        self.drive.on_slack = self._publish_slack
        self.running = False  # a first command has been accepted
        self.commands_received = 0  # every message on the command topic
        self.commands_accepted = 0
        self.bad = BadCommands()
        self._last_bad_report = -math.inf
        self._start_problem = ''
        self.clock_jumps = 0
        self.latency = LatencyHistogram()  # receipt less stamp of accepted commands
        timeout_ns = int(round((self.trajectory_timeout if self.trajectory else
                                self.watchdog_periods * self.period) * NS))
        self._watchdog = Watchdog(timeout_ns, defer_after_ns=2 * self._period_ns)
        # Wall-clock setpoints: the watchdog runs on the physics' timeline, fed with stamps.
        # Arrivals may jitter within stream_delay without harm (the jitter buffer's job);
        # the stream is lost for the drive when the physics runs past the newest setpoint.
        self._on_physics_time = not (self.trajectory or self.lockstep)
        self._lost = ''  # trajectory: '', 'moving' or 'at rest' while the stream is lost
        self.follower = Follower(self.drive.rest.rho, self.drive.rest.tau, now_ns,
                                 self.join_tolerance)
        hold = max(timeout_ns, int(HOLD_RAMP_S * NS))
        self.scheduler = SetpointScheduler(self.drive, delay_ns,
                                           WALL_WAIT_PERIODS * self._period_ns, hold)
        self.lockstepper = Lockstep(self.drive)
        self._last_tick_ns: Optional[int] = now_ns
        self._last_slot = 0
        self._command_publishers: Tuple[str, ...] = ()
        self._anchor_rows = [tuple(row) for row in self.robot.anchors.tolist()]
        self._rtf_mark: Tuple[float, float] = (time.monotonic(), 0.0)

    def _make_interfaces(self) -> None:
        if self.trajectory:
            self._command_sub = self.create_subscription(
                JointTrajectory, TRAJECTORY, self._on_trajectory, TRAJECTORY_QOS, raw=True)
        else:
            # A reader queue of 1 s of stream on the wall clock: a process starved of a CPU
            # for a moment must not lose setpoints (depth 10 is 10 ms at 1 kHz, and a loaded
            # machine starves a process for longer than 0.1 s).  In lockstep every setpoint
            # is physics.
            depth = max(10, int(math.ceil((2.0 if self.lockstep else 1.0) * self.control_rate)))
            self._command_sub = self.create_subscription(
                JointState, SETPOINTS, self._on_setpoint_bytes, stream_qos(depth), raw=True)
        self._joint_pub = self.create_publisher(JointState, 'joint_states', JOINT_STATES_QOS)
        self._point_pub = self.create_publisher(PointStamped, '~/end_effector', STREAM_QOS)
        self._error_pub = self.create_publisher(Float64MultiArray, '~/tracking_error',
                                                STREAM_QOS)
        self._slack_pub = self.create_publisher(String, '~/slack_events', EVENT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # CDR bytes re-packed from a checked template (else the objects, refilled in place).
        self._joint_out = packer(lambda: JointState(name=list(CABLE_NAMES)),
                                 ('position', 'velocity', 'effort'))
        self._point_out = packer(lambda: PointStamped(header=Header(frame_id=self.frame_id)),
                                 ('point',))
        if not all_raw(self._joint_out, self._point_out):
            self.get_logger().warning(FALLBACK_WARNING)
        self._error_msg = Float64MultiArray()
        self._error_msg.layout.dim = [MultiArrayDimension(
            label='position,cable_1,cable_2,cable_3', size=4, stride=4)]
        ticks = {(True, False): self._tick_trajectory, (False, False): self._tick_setpoints}
        self._tick_timer = self.create_timer(
            self.period, ticks.get((self.trajectory, self.lockstep), self._tick_lockstep))
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._on_diagnostics_timer)

    # --------------------------------------------------------------- public API
    @property
    def watchdog_tripped(self) -> bool:
        """Return True while the command stream is flagged as lost."""
        return self._watchdog.tripped

    @property
    def watchdog_trips(self) -> int:
        """Return how many times the watchdog has tripped."""
        return self._watchdog.trips

    @property
    def sim_time_ns(self) -> int:
        """Return the simulated time on the stamp scale (ns)."""
        return self.drive.sim_time_ns

    @property
    def sim(self):
        """Return the physics (``WinchSimulator``), there from the node's first moment."""
        return self.drive.sim

    @property
    def late_setpoints(self) -> int:
        """Return the wall-clock setpoints that arrived after the physics passed their stamp."""
        return self.scheduler.late

    def stats(self) -> dict:
        """Return a plain-data report of the run: slack, tensions, errors, time, speed."""
        st, drive = self.drive.sim.stats, self.drive
        wall = drive.last_step_wall - drive.started_wall
        known = [e for e in (st.max_position_error, *st.max_length_error) if math.isfinite(e)]
        return {
            'running': self.running, 'mode': 'lockstep' if self.lockstep else 'wall clock',
            'command_topic': self.command_topic, 'commands': self.commands_accepted,
            'bad_commands': self.bad.count, 'bad_command_kinds': dict(self.bad.kinds),
            'watchdog_trips': self.watchdog_trips, 'clock_jumps': self.clock_jumps,
            'setpoints_late': self.scheduler.late,
            'follower': self.follower.state(self.sim_time_ns) if self.trajectory else None,
            'starved_periods': self.drive.starved_periods,
            'max_physics_lag_s': self.drive.max_lag_ns * 1e-9,
            **self.latency.to_dict(), 'latency_count': self.latency.count,
            'latency_max_ms': self.latency.max_ns * 1e-6,
            'sim_time': st.time, 'start_position': drive.start_position.tolist(),
            'slack_event_count': st.slack_event_count,
            'slack_events': [event_dict(e, drive.origin_ns) for e in drive.sim.slack_events],
            'slack_time': list(st.slack_time), 'min_tension': list(st.min_tension),
            'max_tension': list(st.max_tension), 'max_position_error': st.max_position_error,
            'rms_position_error': st.rms_position_error,
            'max_length_error': list(st.max_length_error),
            'rms_length_error': list(st.rms_length_error),
            'max_tracking_error': max(known) if known else math.nan,
            'real_time_factor': st.time / wall if wall > 0.0 else math.nan,
            'physics_real_time_factor': (st.time / drive.physics_seconds
                                         if drive.physics_seconds > 0.0 else math.nan)}

    # -------------------------------------------------------- command callbacks
    def _on_trajectory(self, data: bytes) -> None:
        """Decode, validate and offer a cable_trajectory message to the follower."""
        self.commands_received += 1
        now_ns = self.get_clock().now().nanoseconds
        taken = take(self.follower, data, now_ns, int(self.stamp_tolerance * NS),
                     self.cable.ea, self.drive.sim_time_ns)
        if isinstance(taken, BadCommand):
            self._reject(taken, first=taken.kind == 'jump')
            return
        self._accept(now_ns, taken)

    def _on_setpoint_bytes(self, data: bytes) -> None:
        """Refuse a setpoint off the clock by its stamp alone, else read it and take it."""
        self.commands_received += 1
        if not self.lockstep:
            # A replay floods the topic with setpoints of another hour: judged by their
            # first bytes, they cost no deserialisation (2000 a second starved the physics).
            try:
                bad = off_clock(header_stamp_ns(data), self.get_clock().now().nanoseconds,
                                int(self.stamp_tolerance * NS))
            except ValueError as err:
                bad = BadCommand('decode', f'malformed JointState: {err}')
            if bad is not None:
                self._reject(bad)
                return
        try:
            msg = deserialize_message(data, JointState)
        except RuntimeError as err:  # rclpy's deserialisation error
            self._reject(BadCommand('decode', f'malformed JointState: {err}'))
            return
        self._on_setpoint(msg)

    def _on_setpoint(self, msg: JointState) -> None:
        """Validate a cable_setpoints message and put it in force, queue it or step by it."""
        setpoint = parse_setpoint(msg, self.cable.ea)
        if isinstance(setpoint, BadCommand):
            self._reject(setpoint)
            return
        now_ns = self.get_clock().now().nanoseconds
        step = self._admit_setpoint(setpoint, now_ns)
        if isinstance(step, BadCommand):
            self._reject(step, first=step.kind == 'jump')
            return
        self._accept(now_ns, setpoint.stamp_ns)
        if self.lockstep and self.commands_accepted == 1:
            self.lockstepper.start(setpoint)
            self._publish_state(setpoint.rho)
        elif self.lockstep:
            self.lockstepper.advance(setpoint, step)
            self._publish_state(setpoint.rho, force=False)
        else:
            self.scheduler.schedule(setpoint)

    def _admit_setpoint(self, setpoint: Setpoint, now_ns: int) -> 'int | BadCommand':
        """
        Return the lockstep step (0 on the wall clock) a setpoint calls for, or why not.

        The first must agree with the robot at rest.  Lockstep goes by the stamps alone
        (a stream may run faster than real time); on the wall clock a stamp not newer than
        the setpoint in force is refused (one off the clock was, before it was read).
        """
        if self.lockstep and self.running:
            admitted = self.lockstepper.admit(setpoint)
            if isinstance(admitted, BadCommand):
                return admitted
            if admitted[1]:
                self.get_logger().warning(
                    f'setpoint stamps re-synchronised after a jump of {admitted[1] * 1e-9:.6g} '
                    's (not simulated)')
            return admitted[0]
        if self.lockstep:
            return self._agrees(setpoint.rho) or 0
        bad = None if self.running else self._agrees(setpoint.rho)
        if bad is not None:
            return bad
        behind = self.scheduler.stale(setpoint)
        if behind is not None:
            return BadCommand('stamp', f'stamp {behind * 1e-9:.6g} s behind the setpoint in '
                                       'force')
        return 0

    def _agrees(self, rho: Vec3) -> Optional[BadCommand]:
        """Return why a first setpoint does not agree with the robot at rest, or None."""
        off = max(abs(a - b) for a, b in zip(rho, self.drive.rest.rho))
        if off <= self.join_tolerance:
            return None
        return BadCommand('jump', f'lengths {[round(x, 6) for x in rho]} m are {off * 1e3:.4g} '
                                  'mm off the robot at rest at '
                                  f'{np.round(self.drive.start_position, 4).tolist()} m '
                                  f'(join_tolerance {self.join_tolerance * 1e3:g} mm)')

    def _accept(self, now_ns: int, stamp_ns: int) -> None:
        """Count an accepted command, feed the watchdog; the first one starts the run."""
        self.commands_accepted += 1
        self.latency.add(now_ns - stamp_ns)
        if self._watchdog.feed(stamp_ns if self._on_physics_time else now_ns):
            self._on_watchdog_change(f'{self._stream_name} resumed')
        if not self.running:
            self.running = True
            if self._start_problem:
                self._start_problem = ''
                self.publish_diagnostics()
            self.get_logger().info(f'following {self._command_sub.topic_name}')

    @property
    def _stream_name(self) -> str:
        return 'trajectory stream' if self.trajectory else 'setpoint stream'

    # ------------------------------------------------------------------ ticks
    def _tick_trajectory(self) -> None:
        """Advance the physics along the trajectory in force to the node clock's now."""
        now_ns = self.get_clock().now().nanoseconds
        self._check_watchdog(now_ns)
        drive = self.drive
        periods = max(1, int(CATCH_UP_S * self.control_rate))
        steps, skipped = drive.follow(self.follower, now_ns, periods, int(MAX_TICK_S * NS))
        if skipped:
            self._skipped(skipped)
        if steps:
            self._publish_state(self.follower.sample(drive.sim_time_ns).rho)
        self._check_lost(now_ns)

    def _tick_setpoints(self) -> None:
        """Wall clock: advance the physics to the node clock's now less ``stream_delay``."""
        now_ns = self.get_clock().now().nanoseconds
        last, self._last_tick_ns = self._last_tick_ns, now_ns
        if last is None or now_ns <= last:
            return
        if (now_ns - last) * 1e-9 > MAX_TICK_S:
            # Not simulated (a suspended process, a clock jump): keep stamps on the clock.
            self._skip(now_ns - last)
        target, before = now_ns - self._delay_ns, self.drive.sim_time_ns
        if target > before:
            self.scheduler.advance(target)
            if self.drive.sim_time_ns > before:
                self._publish_state(self.scheduler.command_at(self.drive.sim_time_ns)[0])
        self._check_watchdog(self.drive.sim_time_ns)

    def _skip(self, span_ns: int) -> None:
        """Move the simulated time over a span it cannot simulate, and say so once running."""
        self.drive.skip(span_ns)
        self._skipped(span_ns)

    def _skipped(self, span_ns: int) -> None:
        """Count and log a span of the clock the physics did not simulate, once running."""
        if not self.running:
            # Before the first command the robot is held at rest: the span changes nothing,
            # and a process slow to reach its first tick (1-3 s at load 6) is no fault.
            return
        self.clock_jumps += 1
        self.get_logger().warning(f'physics {span_ns * 1e-9:.3f} s behind the clock (a '
                                  'suspended or starved process, or a clock jump): not '
                                  'simulated', throttle_duration_sec=1.0)

    def _tick_lockstep(self) -> None:
        """Lockstep: the watchdog; before the first setpoint, the robot at rest on the clock."""
        now_ns = self.get_clock().now().nanoseconds
        self._check_watchdog(now_ns)
        if not self.running:
            self.drive.rebase(now_ns)  # no stamp scale yet: the node clock's
            self._publish_state(self.drive.rest.rho)

    def _check_watchdog(self, now_ns: int) -> None:
        """Trip the watchdog if the stream has been silent too long (see ``Watchdog``)."""
        if self._watchdog.check(now_ns):
            self._on_watchdog_change(f'{self._stream_name} lost')

    def _check_lost(self, now_ns: int) -> None:
        """Trajectory: log when a lost stream's robot comes to rest on the trajectory in force."""
        if self._lost == 'moving' and not self.follower.moving(now_ns):
            self._lost = 'at rest'
            self.get_logger().warning('trajectory stream lost: the robot came to rest on the '
                                      'last trajectory and holds its last point')
            self.publish_diagnostics()

    def _on_watchdog_change(self, what: str) -> None:
        dog = self._watchdog
        if not dog.tripped:
            self._lost = ''
            self.get_logger().info(what)
        elif self._on_physics_time:
            self.get_logger().error(
                f'{what}: the physics ran {self.watchdog_periods:g} control periods past the '
                'newest setpoint; holding the last command')
        elif not self.trajectory:
            self.get_logger().error(
                f'{what}: no valid setpoint for {self.watchdog_periods:g} control periods; '
                'holding the last command')
        elif self.follower.moving(dog.tripped_at_ns):
            self._lost = 'moving'
            rest = self.follower.rest_from_ns
            self.get_logger().error(
                f'{what}: no valid trajectory for {self.trajectory_timeout:g} s; following the '
                f'one in force to rest ({(rest - dog.tripped_at_ns) * 1e-9:.3f} s from now)')
        else:
            self._lost = 'at rest'
            self.get_logger().warning(f'{what}: no valid trajectory for '
                                      f'{self.trajectory_timeout:g} s; at rest on the last point')
        self.publish_diagnostics()

    # ------------------------------------------------------------- publishing
    def _publish_state(self, rho_ref: Vec3, force: bool = True) -> None:
        """
        Publish joint_states, the end effector and the tracking error at the sim time.

        In lockstep (``force`` False) only once per control period of simulated time: a
        stream faster than ``control_rate`` is followed, its outputs are not multiplied.
        """
        drive = self.drive
        t_ns = drive.sim_time_ns
        if not force:
            slot = (t_ns - drive.origin_ns + self._period_ns // 100) // self._period_ns
            if slot <= self._last_slot:
                return
            self._last_slot = slot
        # Plain floats and reused messages: this runs at the control rate, and numpy calls
        # and message constructors cost as much as the physics step itself.
        p, v, tensions = drive.measured()
        rho, rate = _cable_kinematics(self._anchor_rows, p, v)
        self._joint_pub.publish(self._joint_out.pack(t_ns, rho, rate, tensions))
        self._point_pub.publish(self._point_out.pack(t_ns, p))
        self._error_msg.data = [drive.position_error(p, rho_ref),
                                *(abs(r - q) for r, q in zip(rho, rho_ref))]
        self._error_pub.publish(self._error_msg)

    def _publish_slack(self, events: List[SlackEvent]) -> None:
        """Publish slack events that started or ended during the last step."""
        data = [event_dict(event, self.drive.origin_ns) for event in events]
        self._slack_pub.publish(String(data=yaml.safe_dump(data, sort_keys=False)))
        for item in data:
            what = 'slack' if item['ongoing'] else f'was slack for {item["duration"]:.4f} s'
            self.get_logger().warning(f'cable {item["cable"]} {what} from t = '
                                      f'{item["t_start"]:.4f} s')
        self.publish_diagnostics()

    def _reject(self, bad: BadCommand, first: bool = False) -> None:
        """Count a bad command; a first command refused is the start problem (WARN)."""
        self.bad.add(bad)
        if first and not self.running:
            problem = f'initial command refused: {bad.text}'
            if problem != self._start_problem:
                self._start_problem = problem
                self.get_logger().warning(f'{problem}; waiting for a valid one')
                self.publish_diagnostics()
            return
        now = time.monotonic()
        if now - self._last_bad_report >= BAD_REPORT_INTERVAL_S:
            self._last_bad_report = now
            self.get_logger().warning(f'command ignored ({bad.kind}): {bad.text}',
                                      throttle_duration_sec=1.0)
            # Commands refused by their stamps are what a second source looks like: name
            # it now, not at the next 2 Hz report (a replay may be over by then).
            self._look_at_publishers()
            self.publish_diagnostics()

    def _on_diagnostics_timer(self) -> None:
        """Look at the command topic's publishers, then publish the diagnostics."""
        self._look_at_publishers()
        self.publish_diagnostics()

    def _look_at_publishers(self) -> None:
        """Note who publishes the command topic; say so once when it becomes more than one."""
        infos = self.get_publishers_info_by_topic(self._command_sub.topic_name)
        names = tuple(sorted(_node_name(i.node_namespace, i.node_name) for i in infos))
        if names != self._command_publishers:
            self._command_publishers = names
            if len(names) > 1:
                self.get_logger().warning(self._publishers_text())

    def _publishers_text(self) -> str:
        """Return '<n> publishers on <topic>: <names>', replays marked."""
        names = [f'{n} (a replay)' if 'replay' in n else n for n in self._command_publishers]
        return f'{len(names)} publishers on {self._command_sub.topic_name}: {", ".join(names)}'

    def publish_diagnostics(self) -> None:
        """Publish the node's DiagnosticStatus on /diagnostics (also called by a 2 Hz timer)."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostic_status()]
        self._diag_pub.publish(msg)
        self.bad.reported()

    def diagnostic_status(self) -> DiagnosticStatus:
        """Return the current health: level, a one-line message and the key figures."""
        level, message = self._health()
        values = {'state': self._state_text(),
                  'mode': 'lockstep' if self.lockstep else 'wall clock',
                  'command topic': self._command_sub.topic_name,
                  'command publishers': ', '.join(self._command_publishers) or 'none',
                  'command publisher count': len(self._command_publishers),
                  'watchdog': self._watchdog.state, 'watchdog trips': self.watchdog_trips,
                  'commands accepted': self.commands_accepted,
                  'bad commands': self.bad.count, 'bad commands by kind': self.bad.by_kind(),
                  'last bad command': self.bad.last or 'none',
                  'clock jumps': self.clock_jumps}
        if self.trajectory:
            values.update(self._follower_values())
        else:
            values['setpoints late'] = self.scheduler.late
        values.update(self._run_values())
        values.update(self.latency.to_dict())
        return DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: simulated cable drive',
            message=message, hardware_id='cspr_winch_simulator',
            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])

    def _follower_values(self) -> dict:
        follower, t_ns = self.follower, self.drive.sim_time_ns
        return {'follower': follower.state(t_ns),
                'starved periods': self.drive.starved_periods,
                'max physics lag [s]': self.drive.max_lag_ns * 1e-9,
                'trajectory end [s]': follower.end_ns * 1e-9,
                'at rest from [s]': follower.rest_from_ns * 1e-9}

    def _health(self) -> Tuple[bytes, str]:
        if self._watchdog.tripped:
            if not self.trajectory:
                return DiagnosticStatus.ERROR, 'setpoint stream lost'
            if self.follower.moving(self.drive.sim_time_ns):
                return DiagnosticStatus.ERROR, 'trajectory stream lost'
            return DiagnosticStatus.WARN, 'trajectory stream lost; at rest on the last point'
        if self._start_problem:
            return DiagnosticStatus.WARN, self._start_problem
        if self.drive.sim.any_slack:
            slack = [str(i + 1) for i, s in enumerate(self.drive.sim.is_slack) if s]
            return DiagnosticStatus.WARN, f'cable {", ".join(slack)} slack'
        if len(self._command_publishers) > 1:
            return DiagnosticStatus.WARN, self._publishers_text()
        if self.bad.since_report:
            return DiagnosticStatus.WARN, f'bad command ignored: {self.bad.last}'
        return DiagnosticStatus.OK, self._state_text()

    def _state_text(self) -> str:
        if self.running:
            if self.trajectory and self.follower.state(self.drive.sim_time_ns) == HOLDING:
                return 'running, holding the last point'
            return 'running'
        if self._start_problem:
            return 'at rest, waiting for a valid initial command'
        return 'at rest, waiting for the first command'

    def _run_values(self) -> dict:
        st = self.drive.sim.stats
        now, (mark_wall, mark_sim) = time.monotonic(), self._rtf_mark
        self._rtf_mark = (now, st.time)
        rtf = (st.time - mark_sim) / (now - mark_wall) if now > mark_wall else math.nan
        known = [e for e in (st.max_position_error, *st.max_length_error) if math.isfinite(e)]
        return {'sim time [s]': st.time, 'real-time factor': rtf,
                'slack events': st.slack_event_count,
                'slack cables now': ', '.join(str(i + 1) for i, s in
                                              enumerate(self.drive.sim.is_slack) if s) or 'none',
                'min tension [N]': min(st.min_tension), 'max tension [N]': max(st.max_tension),
                'max position error [m]': st.max_position_error,
                'max length error [m]': max(st.max_length_error),
                'max tracking error [m]': max(known) if known else math.nan}


def _cable_kinematics(anchors: List[Vec3], p: List[float], v: List[float]
                      ) -> Tuple[List[float], List[float]]:
    """Return the cable lengths |a_i - p| and their rates, in plain floats."""
    lengths, rates = [], []
    for ax, ay, az in anchors:
        dx, dy, dz = ax - p[0], ay - p[1], az - p[2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        lengths.append(r)
        rates.append(-(dx * v[0] + dy * v[1] + dz * v[2]) / r)
    return lengths, rates


def _node_name(namespace: str, name: str) -> str:
    return f'{namespace.rstrip("/")}/{name}'


def _text(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def main(args: Optional[List[str]] = None) -> int:
    """Run the node until Ctrl-C, SIGTERM or shutdown; return 1 if its parameters are refused."""
    # A signal ends the spin between callbacks; the node is destroyed before the context
    # goes (ros/node_main.py).
    return run_node(WinchSimulatorNode, 'winch_simulator', args)


if __name__ == '__main__':
    raise SystemExit(main())
