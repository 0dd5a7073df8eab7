"""
Node ``trajectory_generator``: ellipse and transition requests in, setpoints out.

A thin adapter over ``cspr_dynamic_traj.generator.Generator``: it reads the ``request.*``
parameters at each Trigger call, answers with the generator's verdict, and streams cable
setpoints computed from the plan at the time they are for, on an absolute grid of the
control rate (a late tick skips a point; it never drifts). Contract: msg_docs/interfaces.md.
"""

import math
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PointStamped, TwistStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray
import yaml

from . import messages
from .params import declare_robot_parameters
from ..core.errors import InvalidInput
from ..core.transitions import Options
from ..generator import Generator, KINDS, request_from_values, Verdict

STREAM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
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
        self.core = Generator(self.robot, options, rest, lead=2.0 / self.rate)
        self.origin_ns = self.get_clock().now().nanoseconds
        self.last_index = -1
        self.last_phase = None
        self.published = 0
        self.subscribers_seen = 0
        self._make_interfaces()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.timer = self.create_timer(1.0 / self.rate, self.tick)
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.publish_status()
        self.publish_markers()

    # ------------------------------------------------------------------ set-up

    def _declare_options(self) -> Options:
        mode = self.declare_parameter('duration_mode', 'exact', ParameterDescriptor(
            description='how transition durations are chosen: exact (exact minimum x (1 + '
                        'safety_margin)) or bound (the paper\'s sufficient bound)')).value
        margin = self.declare_parameter('safety_margin', 0.10, ParameterDescriptor(
            description='fraction added to the exact minimum duration, in [0, 10]')).value
        return Options(mode, float(margin))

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
        self.setpoint_pub = self.create_publisher(JointState, 'cable_setpoints', STREAM_QOS)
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
        self.create_service(Trigger, '~/check', self._on_check)
        for kind in KINDS:
            self.create_service(Trigger, f'~/{kind}', self._trigger(kind))

    def _optional_array(self, parameter: str):
        topic = self.get_parameter(parameter).value
        return self.create_publisher(Float64MultiArray, topic, STREAM_QOS) if topic else None

    # ------------------------------------------------------------------ time

    def plan_time(self) -> float:
        """Seconds since the generator started (the plan's timeline)."""
        return (self.get_clock().now().nanoseconds - self.origin_ns) * 1e-9

    def tick(self) -> None:
        """Publish the setpoint of the current control-grid time, once per grid point."""
        index = int(round(self.plan_time() * self.rate))
        if index > self.last_index:
            self.publish_at(index)

    def publish_at(self, index: int) -> None:
        """Publish the setpoint for grid time index / control_rate (also used by tests)."""
        self.last_index = index
        t = index / self.rate
        sample = self.core.sample(t)
        values = (sample.rho[0], sample.rho_dot[0], sample.tau[0])
        if not all(np.all(np.isfinite(v)) for v in values):
            self.get_logger().error(f'non-finite setpoint at t = {t:.6f} s: not published')
            return
        ns = self.origin_ns + int(round(t * 1e9))
        self.setpoint_pub.publish(messages.cable_state(ns, *values, self.frame_id))
        for pub, msg in zip((self.position_pub, self.velocity_pub, self.accel_pub),
                            messages.reference(ns, self.frame_id, sample.p[0], sample.v[0],
                                               sample.a[0])):
            pub.publish(msg)
        if self.length_pub:
            self.length_pub.publish(messages.float_array(sample.rho[0]))
        if self.tension_pub:
            self.tension_pub.publish(messages.float_array(sample.tau[0]))
        self.published += 1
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
            verdict = self._with_request(
                lambda req: self.core.handle(kind, req, self.plan_time()), kind)
            if verdict.success:
                self.publish_status()
                self.publish_markers()
            return self._respond(verdict, response)
        return callback

    def _with_request(self, action, kind: str) -> Verdict:
        values = {k: p.value for k, p in self.get_parameters_by_prefix('request').items()}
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
            if not param.name.startswith('request.'):
                continue
            reason = _bad_request_value(param.name[len('request.'):], param.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ status

    def publish_status(self) -> None:
        """Publish the latched status: phase, active and pending segments."""
        status = self.core.status(max(self.last_index, 0) / self.rate)
        text = yaml.safe_dump(_plain(status), sort_keys=False, default_flow_style=None)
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
        t = max(self.last_index, 0) / self.rate
        status = messages.diagnostic(
            f'{self.get_name()}: generator', self.get_fully_qualified_name(), level, text,
            {'phase': self.core.phase(t), 'plan_time': t, 'setpoints_published':
             self.published, 'subscribers': subscribers, 'control_rate': self.rate})
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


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


def _default_rest(anchors: np.ndarray) -> np.ndarray:
    """Rest 1 m below the anchors' centroid, a point every sane robot can hold."""
    point = anchors.mean(axis=0)
    point[2] = anchors[:, 2].min() - 1.0
    return point


def _plain(value):
    from ..generator import _plain as plain
    return plain(value)


def main(args=None) -> None:
    """Run the node until Ctrl-C (ros2/demos style)."""
    rclpy.init(args=args)
    node = None
    try:
        node = TrajectoryGenerator()
        rclpy.spin(node)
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
