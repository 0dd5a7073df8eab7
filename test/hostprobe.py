"""
An observer that runs inside one test host and prints what it sees as JSON lines.

``python test/hostprobe.py [--diag] [--status] [--drive] [--joints]`` (inside ``ip netns
exec``):

* ``--diag``: every /diagnostics status: ``{"ev": "diag", "arrival", "stamp", "name",
  "level", "message", "values"}``.
* ``--status``: the generator's latched ``~/status`` (``{"ev": "status", "data"}``).
* ``--drive``: what the drive host sees of the robot, in 50 ms bins (``{"ev": "bin", "t",
  "setpoints", "track", "tension_min", "p", "p_stamp"}``: setpoints received, the largest
  tracking error, the smallest measured tension, the last end-effector position), every
  break in the setpoint stamps longer than 1.5 control periods (``{"ev": "sp_gap", "last",
  "next", "arrival"}``), the same for the joint states (``js_gap``) and every slack-events
  message (``{"ev": "slack", "events"}``), and every ``cable_trajectory`` that arrives
  (``{"ev": "tr", "stamp", "arrival"}``: read raw, its header stamp only).
* ``--joints``: breaks in the joint_states stamps only (``js_gap``), as a host away from the
  drive sees them.

Times are ``time.time_ns()``: the hosts share one kernel clock, so they compare directly with
the test's. At SIGINT it prints ``{"ev": "exit", "setpoints", "sp_first", "sp_last"}``.
"""

import argparse
import json
import struct
import time

NS = 1_000_000_000
BIN_S = 0.05


def say(**data) -> None:
    """Print one JSON line at once (the test reads them as they come)."""
    print(json.dumps(data), flush=True)


class DriveView:
    """Setpoint arrivals and the robot's state, summed up per bin."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.count = 0
        self.first = self.last = self.joints_last = None
        self._reset()

    def _reset(self) -> None:
        self.bin_count, self.track, self.tension_min = 0, 0.0, float('inf')
        self.p, self.p_stamp = None, None

    def setpoint(self, data: bytes) -> None:
        """Count one raw setpoint; report a break in the stamps."""
        sec, nanosec = struct.unpack_from('<iI', data, 4)
        stamp = sec * NS + nanosec
        if self.last is not None and stamp - self.last > 1.5 * self.period_ns:
            say(ev='sp_gap', last=self.last, next=stamp, arrival=time.time_ns())
        self.first = stamp if self.first is None else self.first
        self.last = stamp
        self.count += 1
        self.bin_count += 1

    def joints(self, msg) -> None:
        """Take one joint state: the smallest tension, and breaks in its stamps."""
        stamp = _stamp(msg)
        if self.joints_last is not None and stamp - self.joints_last > 1.5 * self.period_ns:
            say(ev='js_gap', last=self.joints_last, next=stamp, arrival=time.time_ns())
        self.joints_last = stamp
        if len(msg.effort) == 3:
            self.tension_min = min(self.tension_min, *msg.effort)

    def flush(self) -> None:
        """Print the bin and start the next."""
        say(ev='bin', t=time.time_ns(), setpoints=self.bin_count, track=self.track,
            tension_min=None if self.tension_min == float('inf') else self.tension_min,
            p=self.p, p_stamp=self.p_stamp)
        self._reset()


def _stamp(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def _reliable(depth: int = 1000):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def _trajectory(data: bytes) -> None:
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    say(ev='tr', stamp=sec * NS + nanosec, arrival=time.time_ns())


def _subscribe_joints(node, view: DriveView) -> None:
    from sensor_msgs.msg import JointState
    node.create_subscription(JointState, '/cspr/joint_states', view.joints, _reliable())


def _subscribe_drive(node, view: DriveView) -> None:
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    from trajectory_msgs.msg import JointTrajectory
    import yaml
    qos = _reliable()

    def on_error(msg) -> None:
        if msg.data and msg.data[0] == msg.data[0]:
            view.track = max(view.track, float(msg.data[0]))

    def on_point(msg) -> None:
        view.p, view.p_stamp = [msg.point.x, msg.point.y, msg.point.z], _stamp(msg)

    node.create_subscription(JointState, '/cspr/cable_setpoints', view.setpoint, qos, raw=True)
    node.create_subscription(JointTrajectory, '/cspr/cable_trajectory', _trajectory, qos,
                             raw=True)
    _subscribe_joints(node, view)
    node.create_subscription(Float64MultiArray, '/cspr/winch_simulator/tracking_error',
                             on_error, qos)
    node.create_subscription(PointStamped, '/cspr/winch_simulator/end_effector', on_point, qos)
    node.create_subscription(
        String, '/cspr/winch_simulator/slack_events',
        lambda m: say(ev='slack', arrival=time.time_ns(), events=yaml.safe_load(m.data)), 100)
    node.create_timer(BIN_S, view.flush)


def _subscribe_diag(node) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    def on_diag(msg) -> None:
        now = time.time_ns()
        for s in msg.status:
            level = s.level[0] if isinstance(s.level, (bytes, bytearray)) else int(s.level)
            say(ev='diag', arrival=now, stamp=_stamp(msg), name=s.name, level=level,
                message=s.message, values={kv.key: kv.value for kv in s.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)


def _subscribe_status(node) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(String, '/cspr/trajectory_generator/status',
                             lambda m: say(ev='status', arrival=time.time_ns(), data=m.data),
                             latched)


def main() -> None:
    """Subscribe as asked, spin until SIGINT, print the totals."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--diag', action='store_true')
    parser.add_argument('--status', action='store_true')
    parser.add_argument('--drive', action='store_true')
    parser.add_argument('--joints', action='store_true')
    parser.add_argument('--rate', type=float, default=500.0, help='control rate [Hz]')
    args = parser.parse_args()
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    rclpy.init()
    node = rclpy.create_node('host_probe', start_parameter_services=False)
    view = DriveView(int(round(NS / args.rate)))
    if args.drive:
        _subscribe_drive(node, view)
    elif args.joints:
        _subscribe_joints(node, view)
    if args.diag:
        _subscribe_diag(node)
    if args.status:
        _subscribe_status(node)
    executor = EventsExecutor()
    executor.add_node(node)
    say(ev='up', t=time.time_ns())
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    say(ev='exit', setpoints=view.count, sp_first=view.first, sp_last=view.last)


if __name__ == '__main__':
    main()
