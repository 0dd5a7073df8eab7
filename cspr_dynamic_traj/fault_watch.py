"""
What a fault run sees of the robot, the drive and the generator, from outside the nodes.

``FaultWatch`` is this process's node on the run's domain: it subscribes to what a user's
tools would (the simulator's ``~/end_effector``, ``~/tracking_error`` and ``~/slack_events``,
``/diagnostics``, the generator's latched ``~/status`` and, raw, ``cable_trajectory``), keeps
it with receipt times, and answers the questions of a fault: is the robot mid-ellipse
(PERIODIC and outside the static workspace), how fast does it move, where did it come to rest,
how many slack events, how large the tracking error over a window, when did the drive's
watchdog trip, what did the generator say about a lapse. It spins only in bounded
``spin_once`` calls (``until``: a poll with a deadline). The stream fault tests, ``cspr-traj
demo --faults`` and the ``faults`` bench section share it.

The faults themselves (``pause``, ``kill``: SIGSTOP/SIGCONT or SIGKILL of the generator's
process right after a trajectory arrived) and the row of the fault table they leave
(``outcome``) are here too.

Times: ``*_ns`` are the wall clock (``time.time_ns()``, the nodes' clock on this machine):
the stamps of the robot's outputs, and the receipt time of what has no stamp.
"""

import math
import os
import time
from typing import Callable, Dict, List, NamedTuple, Optional, Sequence

import numpy as np

NS = 1_000_000_000
SPEED_WINDOW_NS = 50_000_000  # speed: displacement over this window [ns]
REST_SPEED = 1.0e-3  # m/s: a robot slower than this is at rest


class TrajectorySeen(NamedTuple):
    """One cable_trajectory as received: receipt, first and last point times [ns]."""

    received_ns: int
    stamp_ns: int
    end_ns: int
    points: int
    moving: bool  # its points are not all one rest


class DiagnosticSeen(NamedTuple):
    """One DiagnosticStatus as received."""

    stamp_ns: int
    level: int
    message: str
    values: Dict[str, str]


def plan_positions(segments: Sequence[dict], t: np.ndarray) -> np.ndarray:
    """Return the planned end-effector positions (n, 3) at plan times t, from status segments."""
    from .core.segments import Segment
    built = [Segment.from_dict(s) for s in segments]
    out = np.full((t.size, 3), np.nan)
    for k, seg in enumerate(built):
        end = built[k + 1].t_start if k + 1 < len(built) else seg.t_end
        mask = (t >= seg.t_start) & (t < end)
        if np.any(mask):
            out[mask] = seg.at(t[mask]).p
    return out


class FaultWatch:
    """This process's node on a run's domain; see the module docstring."""

    def __init__(self, domain_id: int, robot, namespace: str = '/cspr',
                 robot_outputs: bool = True, trajectories: bool = True,
                 counted: Sequence[str] = ()) -> None:
        """
        Join the domain; ``robot_outputs``: the 500-1000 Hz topics too (tests, demo).

        ``counted``: command topics (``cable_setpoints``, ``cable_trajectory``) subscribed raw
        and only counted, so that the generator publishes them to a subscriber.
        """
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from .client import GeneratorClient
        self.robot = robot
        self.ns = namespace.rstrip('/')
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('cspr_fault_watch', context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.client = GeneratorClient(self.node, namespace, executor=self.executor)
        self.stamps: List[int] = []
        self.xyz: List[tuple] = []
        self.tracking: List[tuple] = []  # (received_ns, position error, worst length error)
        self.slack: Dict[tuple, dict] = {}
        self.sim: List[DiagnosticSeen] = []
        self.gen: List[DiagnosticSeen] = []
        self.by_name: Dict[str, List[DiagnosticSeen]] = {}  # every status, by its name
        self.status: Optional[dict] = None
        self.statuses: List[tuple] = []  # (received_ns, status)
        self.trajectories: List[TrajectorySeen] = []
        self.counts: Dict[str, int] = {}
        self._subscribe(robot_outputs, trajectories)
        for topic in counted:
            self._count(topic)

    def _subscribe(self, robot_outputs: bool, trajectories: bool) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from std_msgs.msg import Float64MultiArray, String
        from trajectory_msgs.msg import JointTrajectory

        from .ros.qos import TRAJECTORY_QOS
        from .ros.trajectory_generator import LATCHED_QOS
        from .ros.winch_simulator import EVENT_QOS
        node, ns = self.node, self.ns
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        node.create_subscription(String, f'{ns}/trajectory_generator/status', self._on_status,
                                 LATCHED_QOS)
        node.create_subscription(String, f'{ns}/winch_simulator/slack_events', self._on_slack,
                                 EVENT_QOS)
        if robot_outputs:
            node.create_subscription(PointStamped, f'{ns}/winch_simulator/end_effector',
                                     self._on_point, 1000)
            node.create_subscription(Float64MultiArray, f'{ns}/winch_simulator/tracking_error',
                                     self._on_tracking, 1000)
        if trajectories:
            node.create_subscription(JointTrajectory, f'{ns}/cable_trajectory',
                                     self._on_trajectory, TRAJECTORY_QOS, raw=True)

    def _count(self, topic: str) -> None:
        """Subscribe raw to a command topic and count its messages."""
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from .ros.qos import TRAJECTORY_QOS
        kind = {'cable_setpoints': JointState, 'cable_trajectory': JointTrajectory}[topic]
        self.counts[topic] = 0

        def take(data: bytes) -> None:
            self.counts[topic] += 1
        depth = TRAJECTORY_QOS if topic == 'cable_trajectory' else 1000
        self.node.create_subscription(kind, f'{self.ns}/{topic}', take, depth, raw=True)

    # ---------------------------------------------------------------- callbacks
    def _on_point(self, msg) -> None:
        self.stamps.append(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
        self.xyz.append((msg.point.x, msg.point.y, msg.point.z))

    def _on_tracking(self, msg) -> None:
        data = list(msg.data)
        if data:
            self.tracking.append((time.time_ns(), data[0], max(data[1:], default=math.nan)))

    def _on_slack(self, msg) -> None:
        import yaml
        data = yaml.safe_load(msg.data) or []
        for event in data if isinstance(data, list) else []:
            if isinstance(event, dict):
                self.slack[(event.get('cable'), event.get('t_start'))] = event

    def _on_status(self, msg) -> None:
        import yaml
        status = yaml.safe_load(msg.data)
        if isinstance(status, dict):
            self.status = status
            self.statuses.append((time.time_ns(), status))

    def _on_diagnostics(self, msg) -> None:
        stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        for status in msg.status:
            level = status.level if isinstance(status.level, int) else ord(status.level)
            seen = DiagnosticSeen(stamp, level, status.message,
                                  {kv.key: kv.value for kv in status.values})
            self.by_name.setdefault(status.name, []).append(seen)
            # The simulator names itself by its full name, the generator by hardware_id.
            if status.name.startswith(self.ns + '/') and \
                    status.name.endswith(': simulated cable drive'):
                self.sim.append(seen)
            elif status.hardware_id == f'{self.ns}/trajectory_generator':
                self.gen.append(seen)

    def _on_trajectory(self, data: bytes) -> None:
        from .ros import trajectory_cdr
        try:
            traj = trajectory_cdr.decode(data)
        except ValueError:
            return
        times = traj.time_from_start_ns
        rho = traj.positions
        moving = rho is not None and bool(np.max(np.abs(rho - rho[-1])) > 1e-7)
        self.trajectories.append(TrajectorySeen(time.time_ns(), traj.stamp_ns,
                                                traj.stamp_ns + int(times[-1]), len(times),
                                                moving))

    # ------------------------------------------------------------------ spinning
    def spin(self, timeout: float = 0.02) -> None:
        """Take what has arrived (at most ``timeout`` s of waiting)."""
        self.executor.spin_once(timeout_sec=timeout)

    def until(self, condition: Callable[[], bool], timeout: float, what: str,
              check: Optional[Callable[[], None]] = None) -> float:
        """Spin until ``condition`` holds; return the seconds it took (ProcessError late)."""
        from .processes import poll

        def spun() -> bool:
            self.spin()
            return condition()
        return poll(spun, timeout, what, check=check, interval=0.0)

    def for_seconds(self, seconds: float, check: Optional[Callable[[], None]] = None) -> None:
        """Spin for ``seconds`` (``check`` raising if a process died)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if check is not None:
                check()
            self.spin(min(0.02, max(end - time.monotonic(), 0.0)))

    def close(self) -> None:
        """Leave the domain."""
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    # ---------------------------------------------------------------- the robot
    def position(self) -> Optional[np.ndarray]:
        """Return the last end-effector position received, or None."""
        return np.array(self.xyz[-1]) if self.xyz else None

    def outside(self) -> bool:
        """Return whether the robot is outside the static workspace now."""
        p = self.position()
        return p is not None and not bool(self.robot.in_static_workspace(p))

    def window(self, t0_ns: int, t1_ns: Optional[int] = None) -> tuple:
        """Return the stamps (n,) and positions (n, 3) of the robot within [t0, t1]."""
        stamps = np.array(self.stamps, dtype=np.int64)
        lo = int(np.searchsorted(stamps, t0_ns, side='left'))
        hi = stamps.size if t1_ns is None else int(np.searchsorted(stamps, t1_ns, 'right'))
        return stamps[lo:hi], np.array(self.xyz[lo:hi], dtype=float).reshape(-1, 3)

    def speeds(self, t0_ns: int, t1_ns: Optional[int] = None) -> tuple:
        """Return (stamps, speeds [m/s]): displacement over SPEED_WINDOW_NS ending at each."""
        stamps, p = self.window(t0_ns - SPEED_WINDOW_NS, t1_ns)
        if stamps.size < 2:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        back = np.searchsorted(stamps, stamps - SPEED_WINDOW_NS, side='left')
        span = (stamps - stamps[back]) * 1e-9
        ok = (span > 0.5 * SPEED_WINDOW_NS * 1e-9) & (stamps >= t0_ns)
        speed = np.linalg.norm(p - p[back], axis=1)[ok] / span[ok]
        return stamps[ok], speed

    def speed(self) -> float:
        """Return the robot's speed now [m/s] (nan before 50 ms of positions)."""
        if not self.stamps:
            return math.nan
        _, speed = self.speeds(self.stamps[-1])
        return float(speed[-1]) if speed.size else math.nan

    def at_rest(self) -> bool:
        """Return whether the robot moves slower than REST_SPEED now."""
        return self.speed() < REST_SPEED

    def rest_since(self, t0_ns: int, t1_ns: Optional[int] = None) -> Optional[int]:
        """Return the stamp from which the robot stayed below REST_SPEED up to t1, or None."""
        stamps, speed = self.speeds(t0_ns, t1_ns)
        if not speed.size or speed[-1] >= REST_SPEED:
            return None
        moving = np.flatnonzero(speed >= REST_SPEED)
        return int(stamps[moving[-1] + 1] if moving.size else stamps[0])

    def plan_deviation(self, segments: Sequence[dict], origin_ns: int, t0_ns: int,
                       t1_ns: Optional[int] = None) -> float:
        """Return the largest |p - planned p| [m] over [t0, t1], planned by ``segments``."""
        stamps, p = self.window(t0_ns, t1_ns)
        if not stamps.size:
            return math.nan
        planned = plan_positions(segments, (stamps - origin_ns) * 1e-9)
        return float(np.nanmax(np.linalg.norm(p - planned, axis=1)))

    # ------------------------------------------------------------- the drive
    def slack_events(self) -> int:
        """Return the slack events so far: the simulator's count, or the events seen."""
        counted = self.sim_value('slack events')
        return max(len(self.slack), int(counted) if counted is not None else 0)

    def sim_value(self, key: str) -> Optional[str]:
        """Return the last value of a key of the simulator's diagnostics, or None."""
        return self.sim[-1].values.get(key) if self.sim else None

    def max_tracking(self, t0_ns: int, t1_ns: Optional[int] = None) -> float:
        """Return the largest tracking error [m] received within [t0, t1] (nan if none)."""
        values = [max(pos, length) for at, pos, length in self.tracking
                  if at >= t0_ns and (t1_ns is None or at <= t1_ns)]
        finite = [v for v in values if math.isfinite(v)]
        return max(finite) if finite else math.nan

    def watchdog_trip(self, after_ns: int) -> Optional[int]:
        """Return the stamp of the first simulator report after ``after_ns`` with it tripped."""
        for seen in self.sim:
            if seen.stamp_ns >= after_ns and seen.values.get('watchdog') == 'tripped':
                return seen.stamp_ns
        return None

    # ------------------------------------------------------------ the generator
    def phase(self) -> Optional[str]:
        """Return the generator's phase as its latest status says."""
        return None if self.status is None else self.status.get('phase')

    def mid_ellipse(self) -> bool:
        """Return whether the generator holds PERIODIC and the robot is outside the workspace."""
        return self.phase() == 'PERIODIC' and self.outside()

    def stream(self) -> dict:
        """Return the ``stream`` part of the latest status (lapses)."""
        return (self.status or {}).get('stream') or {}

    def segments(self) -> List[dict]:
        """Return the active and pending segments of the latest status."""
        status = self.status or {}
        return [status['active']] + list(status.get('pending') or []) \
            if status.get('active') else []

    def origin_ns(self) -> int:
        """Return the stamp of plan time 0 (the generator's status says it)."""
        return int((self.status or {}).get('origin_stamp_ns', 0))

    def last_trajectory(self, before_ns: Optional[int] = None) -> Optional[TrajectorySeen]:
        """Return the last trajectory received (before ``before_ns``), or None."""
        seen = [t for t in self.trajectories if before_ns is None or t.received_ns < before_ns]
        return seen[-1] if seen else None


# ----------------------------------------------------------------------- faults

class Pause(NamedTuple):
    """One pause of the generator as inflicted, and as the stream saw it."""

    seconds: float
    stop_ns: int
    cont_ns: int
    last: TrajectorySeen  # the last trajectory before the stop
    first: TrajectorySeen  # the first one stamped after it
    segments: list  # the plan in force before the stop (status segments)
    origin_ns: int
    slack0: int
    lapses0: int

    @property
    def gap_ns(self) -> int:
        """Return how far apart the stamps around the stall are: the stall the stream saw."""
        return self.first.stamp_ns - self.last.stamp_ns


def next_trajectory(watch: 'FaultWatch', check: Callable[[], None]) -> TrajectorySeen:
    """Wait for the next cable_trajectory and return it."""
    count = len(watch.trajectories)
    watch.until(lambda: len(watch.trajectories) > count, 5.0, 'cable_trajectory', check)
    return watch.trajectories[-1]


def pause(watch: 'FaultWatch', generator, seconds: float, check: Callable[[], None],
          check_paused: Callable[[], None]) -> Pause:
    """
    SIGSTOP the generator right after a trajectory arrived, SIGCONT it ``seconds`` later.

    Right after one arrived, so that the stall the stream sees is the pause and the delays
    of delivery and wake-up, not up to a trajectory period more. ``check`` runs while the
    generator runs, ``check_paused`` while it is stopped. Returns once a trajectory
    stamped after the stop has arrived.
    """
    segments, origin = watch.segments(), watch.origin_ns()
    slack0, lapses0 = watch.slack_events(), int(watch.stream().get('lapses', 0))
    last = next_trajectory(watch, check)
    stop_ns = generator.suspend()
    try:
        watch.for_seconds(seconds, check_paused)
    finally:
        cont_ns = generator.resume()
    watch.until(lambda: any(t.stamp_ns > stop_ns for t in watch.trajectories), 10.0,
                'a trajectory after SIGCONT', check)
    first = next(t for t in watch.trajectories if t.stamp_ns > stop_ns)
    return Pause(seconds, stop_ns, cont_ns, last, first, segments, origin, slack0, lapses0)


def kill(watch: 'FaultWatch', generator, check: Callable[[], None]) -> tuple:
    """SIGKILL the generator right after a trajectory; return (kill time, that trajectory)."""
    last = next_trajectory(watch, check)
    return generator.kill(), last


def rest_on_tail(watch: 'FaultWatch', after_ns: int, tail_end_ns: int,
                 check: Callable[[], None], timeout: float = 30.0) -> Optional[int]:
    """Wait until the tail's end + 1 s has passed and the robot rests; return since when."""
    deadline = tail_end_ns + NS
    watch.until(lambda: time.time_ns() > deadline + NS // 5 and watch.at_rest(), timeout,
                'the robot at rest after the tail', check)
    return watch.rest_since(after_ns)


# ------------------------------------------------------------------ the fault table

class Outcome(NamedTuple):
    """What one fault did: the table row of the fault tests, the demo and reliability.md."""

    fault: str
    path: str  # the command topic the drive followed
    slack: int  # slack events the fault caused
    tracking_m: float  # largest tracking error from the fault to the end of its window
    ended: str  # where the robot ended
    detect_s: Optional[float]  # the drive's watchdog trip after the fault began
    note: str = ''


def ended_text(watch: 'FaultWatch', center: Sequence[float]) -> str:
    """Say where the robot is now: at rest (how far from the centre), or how fast it moves."""
    p, speed = watch.position(), watch.speed()
    if p is None:
        return 'unknown (no position)'
    off = 1e3 * float(np.linalg.norm(p - np.asarray(center, dtype=float)))
    if speed < REST_SPEED:
        return f'at rest, {off:.2f} mm from the centre'
    where = 'outside' if not bool(watch.robot.in_static_workspace(p)) else 'inside'
    return f'moving at {speed:.2f} m/s, {where} the static workspace'


def outcome(watch: 'FaultWatch', fault: str, path: str, t_ns: int, slack0: int,
            center: Sequence[float], note: str = '') -> Outcome:
    """Return the table row of a fault that began at t_ns, the machine's load noted."""
    trip = watch.watchdog_trip(t_ns)
    stamps, _ = watch.window(t_ns)
    stall = 1e-6 * float(np.max(np.diff(stamps))) if stamps.size > 1 else math.nan
    lag = watch.sim_value('max physics lag [s]')
    sim = f'simulator: {stall:.0f} ms largest output gap' + (
        f', lagged {float(lag):.3f} s at most' if lag is not None else '')
    return Outcome(fault, path, watch.slack_events() - slack0, watch.max_tracking(t_ns),
                   ended_text(watch, center), None if trip is None else (trip - t_ns) / NS,
                   f'load {os.getloadavg()[0]:.1f}; {sim}' + (f'; {note}' if note else ''))


def outcome_table(rows: Sequence[Outcome]) -> str:
    """Return the rows as a fixed-width table."""
    head = (f'{"fault":<32}{"path":<18}{"slack":>6}{"track mm":>11}{"detect s":>10}  '
            f'{"ended":<50}{"note"}')
    lines = [head, '-' * len(head)]
    for r in rows:
        track = f'{1e3 * r.tracking_m:.3f}' if math.isfinite(r.tracking_m) else '-'
        detect = '-' if r.detect_s is None else f'{r.detect_s:.3f}'
        lines.append(f'{r.fault:<32}{r.path:<18}{r.slack:>6}{track:>11}{detect:>10}  '
                     f'{r.ended:<50}{r.note}')
    return '\n'.join(lines)
