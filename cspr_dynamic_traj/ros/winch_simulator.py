"""
Node ``winch_simulator``: cable setpoints in, simulated winches, cables and mass out.

A thin adapter over the ROS-free ``cspr_dynamic_traj.sim.physics.WinchSimulator``.  The
node starts at rest where the first setpoint's three lengths meet (the trilateration
solution below the anchor plane) and then follows the stream with a zero-order hold plus
rate feed-forward, so a stream that is not dynamically feasible shows up as slack cables
and tracking error.  Two clocks:

* wall clock (default): a timer at ``control_rate`` advances the physics by the elapsed
  node-clock time, ``stream_delay`` behind the clock so that each setpoint, even one that
  arrives a little late, takes effect at its stamp;
* lockstep: each setpoint advances the physics by the difference of successive stamps
  (deterministic: what a test or a batch run wants); a stamp that goes backwards or jumps
  by more than 1 s is rejected, and the stream is re-synchronised on the next consistent
  stamp.

A watchdog (node clock, both modes) flags a stream silent for ``watchdog_periods`` control
periods; malformed setpoints are counted, reported and ignored.  Contract:
msg_docs/interfaces.md.
"""

import bisect
import math
import time
from typing import Dict, List, NamedTuple, Optional, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, String
import yaml

from .messages import all_raw, FALLBACK_WARNING, packer
from .params import declare, declare_robot_parameters
from .spin import spin_events
from ..core.dynamics import trilaterate, Trilaterator
from ..core.errors import InvalidInput
from ..core.robot import Robot
from ..sim.physics import CableParams, INTEGRATORS, ServoParams, SlackEvent, WinchSimulator

Vec3 = Tuple[float, float, float]
isfinite = math.isfinite

CABLE_NAMES = ('cable_1', 'cable_2', 'cable_3')
STREAM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# Slack events are rare and each matters: keep more of them for a slow reader.
EVENT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
NS = 1_000_000_000
# Lockstep: a stamp step above this is a jump, not a control period (the contract's 1 s).
MAX_STAMP_STEP_NS = NS
# Wall clock: how long a held setpoint keeps ramping by its rate before its length is
# frozen.  Ramping rides out the 10-30 ms gaps of a Python publisher (error ~ rho_ddot t^2
# / 2, 3 mm after 30 ms on the lab ellipse) where freezing at once would be off by rate x
# t (6 cm); past ~0.5 s the ramp would be the worse of the two.
HOLD_RAMP_S = 0.1
# Wall clock: past the last setpoint in hand, wait this many control periods for the next
# (normally queued long before: stream_delay is 100 periods at 1 kHz), then hold.
WALL_WAIT_PERIODS = 2
# Wall clock: a tick later than this (suspended process, clock jump) is not simulated.
MAX_TICK_S = 1.0
DIAGNOSTICS_PERIOD_S = 0.5
# Bad setpoints may come at the stream rate: report them at most this often.
BAD_REPORT_INTERVAL_S = 0.1
# Stamp-to-receipt latency histogram: 10 us bins up to 10 ms, then one overflow bin.
LATENCY_BIN_NS = 10_000
LATENCY_BINS = 1000
# A slack event closes once the cable has been taut this long (the physics' default).
SLACK_DWELL_S = 2.0e-3
ZERO3 = (0.0, 0.0, 0.0)


class Setpoint(NamedTuple):
    """One validated cable setpoint, in anchor order."""

    stamp_ns: int
    rho: Vec3  # m
    rate: Vec3  # m/s
    tau: Vec3  # N


class BadSetpoint(NamedTuple):
    """Why a setpoint was ignored: a short kind (for counting) and a one-line text."""

    kind: str
    text: str


def to_ns(stamp: Time) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def to_stamp(nanoseconds: int) -> Time:
    """Return integer nanoseconds as a builtin_interfaces/Time."""
    sec, nsec = divmod(int(nanoseconds), NS)
    return Time(sec=sec, nanosec=nsec)


def parse_setpoint(msg: JointState, max_tension: float = math.inf) -> 'Setpoint | BadSetpoint':
    """
    Validate a JointState setpoint and return it in anchor order, or why it is bad.

    Names must be cable_1..3 (any order); position must hold 3 lengths > 0; velocity and
    effort hold 3 values each, or none (rate 0, tension 0: no stretch compensation); every
    tension is below ``max_tension`` in magnitude (the node passes the cable's EA: a tension
    of EA is a strain of 100 %, and 1e308 N overflowed the interpolated feed-forward).
    """
    names = list(msg.name)
    if len(names) != 3:
        return BadSetpoint('sizes', f'3 cables needed, got {len(names)} names {names}')
    if names == list(CABLE_NAMES):
        order = (0, 1, 2)
    elif sorted(names) == list(CABLE_NAMES):
        order = tuple(names.index(name) for name in CABLE_NAMES)
    else:
        return BadSetpoint('names', f'names must be cable_1..3, got {names}')
    fields = []
    for label, values, optional in (('position', msg.position, False),
                                    ('velocity', msg.velocity, True),
                                    ('effort', msg.effort, True)):
        if optional and len(values) == 0:
            fields.append(ZERO3)
            continue
        if len(values) != 3:
            need = '3 values or none' if optional else '3 values'
            return BadSetpoint('sizes', f'{label} needs {need}, got {len(values)}')
        # rclpy gives the arrays as array('d'): their items are floats already.
        a, b, c = float(values[order[0]]), float(values[order[1]]), float(values[order[2]])
        if not (isfinite(a) and isfinite(b) and isfinite(c)):
            return BadSetpoint('non-finite', f'{label} is not finite: {[a, b, c]}')
        fields.append((a, b, c))
    if min(fields[0]) <= 0.0:
        return BadSetpoint('lengths', f'lengths must be > 0 m, got {list(fields[0])}')
    if max(abs(x) for x in fields[2]) >= max_tension:
        return BadSetpoint('tensions', f'tensions must be within +-{max_tension:g} N (the '
                                       f'cable EA), got {list(fields[2])}')
    return Setpoint(to_ns(msg.header.stamp), *fields)


class StampGate:
    """Lockstep time base: admit successive stamps, reject steps back or jumps."""

    def __init__(self, max_step_ns: int = MAX_STAMP_STEP_NS) -> None:
        """Start without a time base; ``reset`` sets it."""
        self.max_step_ns = max_step_ns
        self.last_ns: Optional[int] = None
        self._candidate_ns: Optional[int] = None  # a rejected stamp the stream may follow

    def reset(self, stamp_ns: int) -> None:
        """Take ``stamp_ns`` as the current time."""
        self.last_ns = stamp_ns
        self._candidate_ns = None

    def admit(self, stamp_ns: int) -> Tuple[Optional[int], int, str]:
        """
        Return (step, skipped, '') for an admissible stamp, (None, 0, why) for a rejected one.

        A stamp consistent with the last admitted one is admitted with ``skipped`` 0.  A
        rejected stamp is remembered: if the next one follows it consistently, the stream
        has moved to a new time base (a restarted or paused publisher) and the gate
        re-synchronises on it; ``step`` is then counted from the rejected stamp and
        ``skipped`` is the jump that was not simulated (negative for a step back).  All in ns.
        """
        step = self._step(self.last_ns, stamp_ns)
        skipped = 0
        if step is None:
            step = self._step(self._candidate_ns, stamp_ns)
            if step is not None:
                skipped = self._candidate_ns - self.last_ns
        if step is not None:
            self.reset(stamp_ns)
            return step, skipped, ''
        why = self._why(stamp_ns - self.last_ns)
        self._candidate_ns = stamp_ns
        return None, 0, why

    def _step(self, base: Optional[int], stamp_ns: int) -> Optional[int]:
        if base is None:
            return None
        step = stamp_ns - base
        return step if 0 <= step <= self.max_step_ns else None

    def _why(self, step: int) -> str:
        if step < 0:
            return f'stamp went back by {-step * 1e-9:.6g} s'
        return f'stamp jumped by {step * 1e-9:.6g} s (more than {self.max_step_ns * 1e-9:g} s)'


class Watchdog:
    """Flags a stream silent for longer than a timeout (times in ns of any one clock)."""

    def __init__(self, timeout_ns: int) -> None:
        """Start disarmed: nothing is lost before the first feed."""
        self.timeout_ns = timeout_ns
        self.last_feed_ns: Optional[int] = None
        self.tripped = False
        self.trips = 0
        self.tripped_at_ns: Optional[int] = None

    def feed(self, now_ns: int) -> bool:
        """Note an arrival; return True if this clears a tripped watchdog."""
        self.last_feed_ns = now_ns
        cleared = self.tripped
        self.tripped = False
        return cleared

    def check(self, now_ns: int) -> bool:
        """Return True if the watchdog trips now (False when already tripped)."""
        if self.tripped or self.last_feed_ns is None:
            return False
        if now_ns - self.last_feed_ns <= self.timeout_ns:
            return False
        self.tripped = True
        self.trips += 1
        self.tripped_at_ns = now_ns
        return True

    @property
    def state(self) -> str:
        """Return 'not armed', 'ok' or 'tripped'."""
        if self.last_feed_ns is None:
            return 'not armed'
        return 'tripped' if self.tripped else 'ok'


class LatencyHistogram:
    """
    Stamp-to-receipt latencies [ns] in a bounded histogram: 10 us bins, then an overflow.

    Only latencies within 1 s either way are counted: a stamp further off is on another
    clock (sim time, a test's base), not late.  A negative latency (a stamp a little ahead
    of the node clock) counts in the first bin.  A percentile is the upper edge of its bin
    (at most 10 us pessimistic), or the largest latency seen when it falls in the overflow.
    """

    def __init__(self) -> None:
        """Start empty."""
        self.counts = [0] * (LATENCY_BINS + 1)
        self.count = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        """Count one latency (well under a microsecond: this runs for every setpoint)."""
        if not -NS <= latency_ns <= NS:
            return
        index = latency_ns // LATENCY_BIN_NS
        if index < 0:
            index = 0
        elif index > LATENCY_BINS:
            index = LATENCY_BINS
        self.counts[index] += 1
        self.count += 1
        if latency_ns > self.max_ns:
            self.max_ns = latency_ns

    def percentile_ms(self, q: float) -> float:
        """Return the q-th percentile (0 < q <= 100) in ms; nan before any latency."""
        if not self.count:
            return math.nan
        rank = q / 100.0 * self.count
        total = 0
        for index, n in enumerate(self.counts):
            total += n
            if n and total >= rank:
                if index == LATENCY_BINS:
                    break
                return (index + 1) * LATENCY_BIN_NS * 1e-6
        return self.max_ns * 1e-6

    def to_dict(self) -> dict:
        """Return p50 and p99 [ms] (the keys of stats() and of the diagnostics)."""
        return {'latency_p50_ms': self.percentile_ms(50.0),
                'latency_p99_ms': self.percentile_ms(99.0)}


def event_dict(event: SlackEvent, origin_ns: int) -> dict:
    """Return a slack event as plain data, t_start on the simulated-time stamp scale."""
    return {'cable': event.cable, 't_start': round(origin_ns * 1e-9 + event.t_start, 9),
            'duration': round(event.duration, 9), 'ongoing': event.ongoing}


class WinchSimulatorNode(Node):
    """rclpy node ``winch_simulator``: follows ``cable_setpoints`` with physics."""

    def __init__(self, node_name: str = 'winch_simulator', **kwargs) -> None:
        """
        Declare the parameters, build the simulator and the interfaces.

        ``kwargs`` go to ``rclpy.node.Node`` (context, parameter_overrides, cli_args...);
        the namespace defaults to ``cspr`` (an ``__ns`` remap still wins).  Raises
        ``InvalidInput`` naming the parameter when a value is bad; the node is then
        destroyed.
        """
        kwargs.setdefault('namespace', 'cspr')
        super().__init__(node_name, **kwargs)
        try:
            self._declare()
        except Exception:
            self.destroy_node()
            raise
        self._init_state()
        self._make_interfaces()
        self.get_logger().info(
            f'{"lockstep" if self.lockstep else "wall-clock"} mode at '
            f'{self.control_rate:g} Hz; waiting for the first setpoint')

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
        self.watchdog_periods = float(declare(
            self, 'watchdog_periods', 5.0, 'a setpoint stream silent this many control '
            'periods is flagged', 'control periods', 1.0, 1e6, read_only=True))
        self.lockstep = bool(declare(
            self, 'lockstep', False, 'step the physics by setpoint stamps instead of the '
            'wall clock', read_only=True))
        self.stream_delay = float(declare(
            self, 'stream_delay', 0.1, 'wall clock: the physics runs this far behind the '
            'node clock, so a setpoint arriving up to this late still takes effect at its '
            'stamp', 's', 0.0, 1.0, read_only=True))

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

    def _init_state(self) -> None:
        self.sim: Optional[WinchSimulator] = None
        self._origin_ns = 0  # simulated time 0 on the stamp scale
        self._elapsed_ns = 0  # simulated time since the start, exact
        self._command: Optional[Setpoint] = None  # the setpoint in force
        self._pending: List[Setpoint] = []  # wall clock: stamped later than the sim time
        self.restamped_setpoints = 0
        self.late_setpoints = 0  # wall clock: arrived after the physics passed their stamp
        self._last_tick_ns: Optional[int] = None
        self._gate = StampGate()
        self._watchdog = Watchdog(int(round(self.watchdog_periods * self.period * NS)))
        self._last_check_ns: Optional[int] = None
        self._deferred = False
        # The reference position is where the setpoint's three lengths meet: no reference
        # topic to match by stamp, and no second 1 kHz subscription to serve.
        self._reference = Trilaterator(self.robot.anchors, self.robot.gravity_vector)
        self._period_ns = int(round(self.period * NS))
        self._delay_ns = int(round(self.stream_delay * NS))
        self._wait_ns = WALL_WAIT_PERIODS * self._period_ns
        self._last_slot = 0
        self._anchor_rows = [tuple(row) for row in self.robot.anchors.tolist()]
        self._start_problem = ''
        self._start_position: Optional[np.ndarray] = None
        self._substep = math.nan
        self.setpoints_received = 0  # every message on cable_setpoints
        self.setpoints_accepted = 0
        self.bad_setpoints = 0
        self.bad_setpoint_kinds: Dict[str, int] = {}
        self.last_bad_setpoint = ''
        self._bad_since_report = 0
        self._last_bad_report = -math.inf
        self.clock_jumps = 0
        self._physics_seconds = 0.0  # wall time spent inside WinchSimulator.step
        self.latency = LatencyHistogram()  # receipt less stamp of accepted setpoints
        self._wall_start: Optional[float] = None
        self._wall_last_step: Optional[float] = None
        self._rtf_mark: Tuple[float, float] = (time.monotonic(), 0.0)

    def _make_interfaces(self) -> None:
        # A reader queue of 1 s of stream on the wall clock: a process starved of a CPU for
        # a moment must not lose setpoints (depth 10 is 10 ms at 1 kHz; 0.1 s still lost
        # 0.6 % in the 5-minute load test).  In lockstep every setpoint is physics: 2 s.
        depth = max(10, int(math.ceil((2.0 if self.lockstep else 1.0) * self.control_rate)))
        setpoint_qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.VOLATILE)
        self.create_subscription(JointState, 'cable_setpoints', self._on_setpoint, setpoint_qos)
        self._joint_pub = self.create_publisher(JointState, 'joint_states', STREAM_QOS)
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
        # Wall clock: the physics tick also checks the watchdog.  Lockstep: no physics
        # timer, but the watchdog still needs the node clock to move it.
        callback = self._check_watchdog if self.lockstep else self._on_tick
        self._tick_timer = self.create_timer(self.period, callback)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)

    # --------------------------------------------------------------- public API
    @property
    def running(self) -> bool:
        """Return True once the simulator has started at rest at the first setpoint."""
        return self.sim is not None

    @property
    def watchdog_tripped(self) -> bool:
        """Return True while the setpoint stream is flagged as lost."""
        return self._watchdog.tripped

    @property
    def watchdog_trips(self) -> int:
        """Return how many times the watchdog has tripped."""
        return self._watchdog.trips

    @property
    def sim_time_ns(self) -> int:
        """Return the simulated time on the stamp scale (ns); the origin before the start."""
        # Integer nanoseconds summed step by step: the physics' float time, rounded, could
        # fall 1 ns short of a stamp after hours and put the next interval before its start.
        return self._origin_ns + self._elapsed_ns

    def stats(self) -> dict:
        """Return a plain-data report of the run: slack, tensions, errors, time, speed."""
        out = {'running': self.running, 'mode': 'lockstep' if self.lockstep else 'wall clock',
               'setpoints': self.setpoints_accepted, 'bad_setpoints': self.bad_setpoints,
               'bad_setpoint_kinds': dict(self.bad_setpoint_kinds),
               'watchdog_trips': self.watchdog_trips, 'clock_jumps': self.clock_jumps,
               'restamped_setpoints': self.restamped_setpoints,
               **self.latency.to_dict(), 'latency_count': self.latency.count,
               'latency_max_ms': self.latency.max_ns * 1e-6}
        if self.sim is None:
            out.update(sim_time=0.0, slack_event_count=0, slack_events=[])
            return out
        st = self.sim.stats
        wall = (self._wall_last_step or 0.0) - (self._wall_start or 0.0)
        known = [e for e in (st.max_position_error, *st.max_length_error) if math.isfinite(e)]
        out.update(
            sim_time=st.time, start_position=self._start_position.tolist(),
            slack_event_count=st.slack_event_count,
            slack_events=[event_dict(e, self._origin_ns) for e in self.sim.slack_events],
            slack_time=list(st.slack_time), min_tension=list(st.min_tension),
            max_tension=list(st.max_tension), max_position_error=st.max_position_error,
            rms_position_error=st.rms_position_error,
            max_length_error=list(st.max_length_error),
            rms_length_error=list(st.rms_length_error),
            max_tracking_error=max(known) if known else math.nan,
            real_time_factor=st.time / wall if wall > 0.0 else math.nan,
            physics_real_time_factor=(st.time / self._physics_seconds
                                      if self._physics_seconds > 0.0 else math.nan))
        return out

    # -------------------------------------------------------------- callbacks
    def _on_setpoint(self, msg: JointState) -> None:
        self.setpoints_received += 1
        setpoint = parse_setpoint(msg, self.cable.ea)
        if isinstance(setpoint, BadSetpoint):
            self._reject(setpoint)
            return
        now_ns = self.get_clock().now().nanoseconds
        stamp_ns = setpoint.stamp_ns  # as sent: the wall clock may restamp it below
        step_ns = 0
        if self.running and self.lockstep:
            step_ns = self._admit_lockstep(setpoint)
            if step_ns is None:
                return
        elif self.running:
            setpoint = self._admit_wall(setpoint, now_ns)
            if setpoint is None:
                return
        self.setpoints_accepted += 1
        self.latency.add(now_ns - stamp_ns)
        if self._watchdog.feed(now_ns):
            self._on_watchdog_change('setpoint stream resumed')
        if not self.running:
            self._try_start(setpoint if self.lockstep else self._on_node_clock(setpoint, now_ns),
                            now_ns)
        elif self.lockstep:
            self._advance_lockstep(setpoint, step_ns)
        else:
            self._schedule(setpoint)

    def _admit_lockstep(self, setpoint: Setpoint) -> Optional[int]:
        """Return the physics step (ns) this stamp calls for, or None if it is rejected."""
        step_ns, skipped_ns, why = self._gate.admit(setpoint.stamp_ns)
        if step_ns is None:
            self._reject(BadSetpoint('stamp', why))
            return None
        if skipped_ns:
            # Keep simulated time on the stream's stamp scale across the jump.
            self._origin_ns += skipped_ns
            self.get_logger().warning(
                f'setpoint stamps re-synchronised after a jump of {skipped_ns * 1e-9:.6g} s '
                '(not simulated)')
        return step_ns

    def _admit_wall(self, setpoint: Setpoint, now_ns: int) -> Optional[Setpoint]:
        """
        Return the setpoint as it will be scheduled, or None if it is stale.

        A stamp more than 1 s from the node clock is on another clock (sim time, unset):
        such a setpoint takes effect on arrival.  One not newer than the setpoint in force
        would step the command back in time and is rejected.
        """
        setpoint = self._on_node_clock(setpoint, now_ns)
        behind = self._command.stamp_ns - setpoint.stamp_ns
        if behind >= 0:
            self._reject(BadSetpoint('stamp', f'stamp {behind * 1e-9:.6g} s behind the '
                                              'setpoint in force'))
            return None
        return setpoint

    def _on_node_clock(self, setpoint: Setpoint, now_ns: int) -> Setpoint:
        """Wall clock: return the setpoint, restamped with ``now_ns`` if its stamp is off-clock."""
        if abs(setpoint.stamp_ns - now_ns) <= MAX_STAMP_STEP_NS:
            return setpoint
        self.restamped_setpoints += 1
        return setpoint._replace(stamp_ns=now_ns)

    def _on_tick(self) -> None:
        """Wall clock: advance the physics to the node clock's now less ``stream_delay``."""
        now_ns = self.get_clock().now().nanoseconds
        self._check_watchdog(now_ns)
        last, self._last_tick_ns = self._last_tick_ns, now_ns
        if not self.running or last is None or now_ns <= last:
            return
        if (now_ns - last) * 1e-9 > MAX_TICK_S:
            # Not simulated (a suspended process, a clock jump): keep stamps on the clock.
            self.clock_jumps += 1
            self._origin_ns += now_ns - last
        target, before = now_ns - self._delay_ns, self.sim_time_ns
        if target > before:
            self._advance_wall(target)
            if self.sim_time_ns > before:
                self._publish_state(self._command_at(self.sim_time_ns)[0])

    def _check_watchdog(self, now_ns: Optional[int] = None) -> None:
        """
        Trip the watchdog if the stream has been silent too long, unless we were stalled.

        A check that comes more than two periods late means this executor was busy (a
        timer is served before the subscriptions of its node): setpoints may be waiting
        in the queue, so that one check is deferred to the next tick, never two in a row.
        """
        if now_ns is None:
            now_ns = self.get_clock().now().nanoseconds
        last, self._last_check_ns = self._last_check_ns, now_ns
        if last is not None and now_ns - last > 2 * self._period_ns and not self._deferred:
            self._deferred = True
            return
        self._deferred = False
        if self._watchdog.check(now_ns):
            self._on_watchdog_change('setpoint stream lost')

    # ---------------------------------------------------------------- physics
    def _try_start(self, setpoint: Setpoint, now_ns: int) -> None:
        """Start at rest where the setpoint's lengths meet, if that point can be held."""
        try:
            p0 = trilaterate(self.robot.anchors, setpoint.rho, self.robot.gravity_vector)
            self.sim = self._build_simulator(p0)
        except ValueError as err:
            problem = f'initial setpoint refused: {err}'
            if problem != self._start_problem:
                self._start_problem = problem
                self.get_logger().warning(f'{problem}; waiting for a valid one')
                self.publish_diagnostics()
            return
        self._start_problem = ''
        self._start_position = p0
        self._origin_ns, self._elapsed_ns = setpoint.stamp_ns, 0
        self._gate.reset(setpoint.stamp_ns)
        self._command = setpoint
        self._last_tick_ns = now_ns
        self._wall_start = self._wall_last_step = time.monotonic()
        self._rtf_mark = (self._wall_start, 0.0)
        self.get_logger().info(f'started at rest at {np.round(p0, 4).tolist()} m; physics '
                               f'substep {self._substep * 1e6:.1f} us')
        self._publish_state(setpoint.rho)
        self.publish_diagnostics()

    def _build_simulator(self, p0: np.ndarray) -> WinchSimulator:
        """Return a simulator at rest at p0 with the substep of the ``substeps`` parameter."""
        args = (self.robot.anchors, self.robot.mass, self.robot.gravity, self.cable,
                self.servo)
        probe = WinchSimulator(*args, slack_dwell=SLACK_DWELL_S, integrator=self.integrator)
        probe.reset_at_rest(p0)  # ValueError outside the static workspace
        # The physics' automatic step is the integrator's stability bound (>= 10 a period): a
        # larger `substeps` may refine it, never coarsen it.
        self._substep = min(self.period / self.substeps, probe.substep_for(self.period))
        sim = WinchSimulator(*args, substep=self._substep, slack_dwell=SLACK_DWELL_S,
                             integrator=self.integrator)
        sim.reset_at_rest(p0)
        return sim

    def _advance_lockstep(self, setpoint: Setpoint, step_ns: int) -> None:
        """
        Follow the previous setpoint to this one over [its stamp, this stamp), then hold it.

        In lockstep the driver knows both ends of the period, as a drive with one sample of
        look-ahead does: the winch command follows the cubic Hermite curve through both
        ends (``WinchSimulator.step_hermite``), so a stiff cable does not see the
        zero-order-hold error 0.5 rho_ddot dt^2 as tension.
        """
        if step_ns > 0:
            self._step_between(self._command, setpoint._replace(
                stamp_ns=self._command.stamp_ns + step_ns))
        self._command = setpoint
        self._publish_state(setpoint.rho, force=False)

    def _schedule(self, setpoint: Setpoint) -> None:
        """Wall clock: queue a setpoint for its stamp, or put it in force if that is past."""
        if setpoint.stamp_ns <= self.sim_time_ns:
            self.late_setpoints += 1
            self._command = setpoint  # late: in force now, ramped from its stamp
            return
        stamps = [p.stamp_ns for p in self._pending]
        index = bisect.bisect_left(stamps, setpoint.stamp_ns)
        if index < len(stamps) and stamps[index] == setpoint.stamp_ns:
            self._pending[index] = setpoint  # a newer version of the same setpoint
        else:
            self._pending.insert(index, setpoint)

    def _advance_wall(self, end_ns: int) -> None:
        """
        Step towards ``end_ns``, putting each queued setpoint in force at its stamp.

        Towards the next setpoint queued, the winch follows the Hermite curve of the one in
        force and that one, as in lockstep: a hole in the stream up to ``stream_delay``
        long (a generator that skipped stale periods) is bridged smoothly instead of by a
        ramp that misses the curve by rho_ddot t^2 / 2.  The physics advances by whole
        intervals between setpoints, lagging ``end_ns`` by less than one, and within one only
        in a gap over ``WALL_WAIT_PERIODS``; with nothing queued it waits that long for the
        next setpoint, then goes on with the held command (as towards a setpoint after an
        outage longer than ``stream_delay``).
        """
        t_ns = self.sim_time_ns
        while t_ns < end_ns:
            if self._pending and self._pending[0].stamp_ns <= t_ns:
                self._command = self._pending.pop(0)
            elif self._pending:
                upcoming = self._pending[0]
                if upcoming.stamp_ns > end_ns and end_ns - t_ns <= self._wait_ns:
                    break  # whole intervals, one physics call each, unless in a gap
                stop = min(end_ns, upcoming.stamp_ns)
                if upcoming.stamp_ns - self._command.stamp_ns <= max(self._delay_ns,
                                                                     self._wait_ns):
                    self._step_between(self._command, upcoming, t_ns, stop)
                else:
                    self._step_held(t_ns, stop)
                t_ns = stop
            elif end_ns - t_ns > self._wait_ns:
                self._step_held(t_ns, end_ns)
                t_ns = end_ns
            else:
                break
        while self._pending and self._pending[0].stamp_ns <= t_ns:
            self._command = self._pending.pop(0)

    def _step_between(self, start: Setpoint, end: Setpoint, from_ns: Optional[int] = None,
                      to_ns: Optional[int] = None) -> None:
        """Step along the Hermite curve from setpoint ``start`` to ``end`` (or part of it)."""
        began = time.monotonic()
        length_ns = end.stamp_ns - start.stamp_ns
        span = None
        if from_ns is not None:
            span = ((from_ns - start.stamp_ns) * 1e-9, (to_ns - start.stamp_ns) * 1e-9)
        self.sim.step_hermite(length_ns * 1e-9, start[1:], end[1:],
                              self._reference(*start.rho), span)
        self._elapsed_ns += length_ns if span is None else to_ns - from_ns
        self._account(began)

    def _step_held(self, start_ns: int, end_ns: int) -> None:
        """Step with the setpoint in force held (ramped by its rate) from start to end."""
        began = time.monotonic()
        rho, rate = self._command_at(start_ns)
        self.sim.step((end_ns - start_ns) * 1e-9, rho, rate, self._command.tau,
                      self._reference(*rho))
        self._elapsed_ns += end_ns - start_ns
        self._account(began)

    def _command_at(self, at_ns: int) -> Tuple[Vec3, Vec3]:
        """
        Return the wall-clock command at ``at_ns``: the setpoint in force ramped by its rate.

        The ramp runs from the setpoint's stamp for at most ``HOLD_RAMP_S`` (or the
        watchdog timeout if longer); after that the length is frozen, so a lost stream
        leaves the winches holding, not paying out cable for ever.
        """
        cmd = self._command
        age = (at_ns - cmd.stamp_ns) * 1e-9
        limit = max(self._watchdog.timeout_ns * 1e-9, HOLD_RAMP_S)
        rate = cmd.rate if age < limit else ZERO3
        age = min(max(age, -limit), limit)
        return tuple(r + v * age for r, v in zip(cmd.rho, cmd.rate)), rate

    def _account(self, start: float) -> None:
        """Count the physics time since ``start``; publish slack events that changed."""
        self._wall_last_step = time.monotonic()
        self._physics_seconds += self._wall_last_step - start
        if self.sim.slack_changed:
            self._publish_slack(self.sim.take_slack_changes())

    def _publish_slack(self, events: List[SlackEvent]) -> None:
        """Publish slack events that started or ended during the last step."""
        data = [event_dict(event, self._origin_ns) for event in events]
        self._slack_pub.publish(String(data=yaml.safe_dump(data, sort_keys=False)))
        for item in data:
            what = 'slack' if item['ongoing'] else f'was slack for {item["duration"]:.4f} s'
            self.get_logger().warning(f'cable {item["cable"]} {what} from t = '
                                      f'{item["t_start"]:.4f} s')
        self.publish_diagnostics()

    # ------------------------------------------------------------- publishing
    def _publish_state(self, rho_ref: Vec3, force: bool = True) -> None:
        """
        Publish joint_states, the end effector and the tracking error at the sim time.

        In lockstep (``force`` False) only once per control period of simulated time: a
        stream faster than ``control_rate`` is followed, its outputs are not multiplied.
        """
        t_ns = self.sim_time_ns
        if not force:
            slot = (t_ns - self._origin_ns + self._period_ns // 100) // self._period_ns
            if slot <= self._last_slot:
                return
            self._last_slot = slot
        # Plain floats and reused messages: this runs at the stream rate, and numpy calls
        # and message constructors cost as much as the physics step itself.
        p, v, tensions = self.sim.measured()
        rho, rate = _cable_kinematics(self._anchor_rows, p, v)
        self._joint_pub.publish(self._joint_out.pack(t_ns, rho, rate, tensions))
        self._point_pub.publish(self._point_out.pack(t_ns, p))
        p_ref = self._reference(*rho_ref)
        pos_err = math.nan if p_ref is None else math.dist(p, p_ref)
        self._error_msg.data = [pos_err, *(abs(r - q) for r, q in zip(rho, rho_ref))]
        self._error_pub.publish(self._error_msg)

    def _reject(self, bad: BadSetpoint) -> None:
        self.bad_setpoints += 1
        self._bad_since_report += 1
        self.bad_setpoint_kinds[bad.kind] = self.bad_setpoint_kinds.get(bad.kind, 0) + 1
        self.last_bad_setpoint = bad.text
        now = time.monotonic()
        if now - self._last_bad_report >= BAD_REPORT_INTERVAL_S:
            self._last_bad_report = now
            self.get_logger().warning(f'setpoint ignored: {bad.text}', throttle_duration_sec=1.0)
            self.publish_diagnostics()

    def _on_watchdog_change(self, what: str) -> None:
        if self._watchdog.tripped:
            self.get_logger().error(
                f'{what}: no valid setpoint for {self.watchdog_periods:g} control periods; '
                'holding the last command')
        else:
            self.get_logger().info(what)
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """Publish the node's DiagnosticStatus on /diagnostics (also called by a 2 Hz timer)."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostic_status()]
        self._diag_pub.publish(msg)
        self._bad_since_report = 0

    def diagnostic_status(self) -> DiagnosticStatus:
        """Return the current health: level, a one-line message and the key figures."""
        level, message = self._health()
        values = {'state': self._state_text(),
                  'mode': 'lockstep' if self.lockstep else 'wall clock',
                  'watchdog': self._watchdog.state, 'watchdog trips': self.watchdog_trips,
                  'bad setpoints': self.bad_setpoints,
                  'last bad setpoint': self.last_bad_setpoint or 'none',
                  'clock jumps': self.clock_jumps,
                  'setpoints restamped on arrival': self.restamped_setpoints,
                  'setpoints late': self.late_setpoints}
        values.update(self._run_values())
        values.update(self.latency.to_dict())
        return DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: simulated cable drive',
            message=message, hardware_id='cspr_winch_simulator',
            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])

    def _health(self) -> Tuple[bytes, str]:
        if self._watchdog.tripped:
            return DiagnosticStatus.ERROR, 'setpoint stream lost'
        if self._start_problem:
            return DiagnosticStatus.WARN, self._start_problem
        if self.sim is not None and any(self.sim.is_slack):
            slack = [str(i + 1) for i, s in enumerate(self.sim.is_slack) if s]
            return DiagnosticStatus.WARN, f'cable {", ".join(slack)} slack'
        if self._bad_since_report:
            return DiagnosticStatus.WARN, f'bad setpoint ignored: {self.last_bad_setpoint}'
        if self.sim is None:
            return DiagnosticStatus.OK, 'waiting for the first setpoint'
        return DiagnosticStatus.OK, 'running'

    def _state_text(self) -> str:
        if self.sim is not None:
            return 'running'
        return 'waiting for a valid initial setpoint' if self._start_problem else \
            'waiting for the first setpoint'

    def _run_values(self) -> dict:
        if self.sim is None:
            return {'sim time [s]': 0.0}
        st = self.sim.stats
        now, (mark_wall, mark_sim) = time.monotonic(), self._rtf_mark
        self._rtf_mark = (now, st.time)
        rtf = (st.time - mark_sim) / (now - mark_wall) if now > mark_wall else math.nan
        known = [e for e in (st.max_position_error, *st.max_length_error) if math.isfinite(e)]
        return {'sim time [s]': st.time, 'real-time factor': rtf,
                'slack events': st.slack_event_count,
                'slack cables now': ', '.join(str(i + 1) for i, s in
                                              enumerate(self.sim.is_slack) if s) or 'none',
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


def _text(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def main(args: Optional[List[str]] = None) -> int:
    """Run the node until Ctrl-C or shutdown; return 1 if its parameters are refused."""
    rclpy.init(args=args)
    try:
        node = WinchSimulatorNode()
    except InvalidInput as err:
        rclpy.logging.get_logger('winch_simulator').fatal(f'refusing to start: {err}')
        rclpy.try_shutdown()
        return 1
    try:
        spin_events(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
