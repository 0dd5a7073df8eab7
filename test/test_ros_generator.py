"""Node trajectory_generator: services, parameters, setpoint stream, latched status."""

import math
import time

from conftest import child_env, spin_until
from cspr_dynamic_traj.client import GeneratorClient
from cspr_dynamic_traj.core.errors import InvalidInput
from cspr_dynamic_traj.ros.trajectory_generator import TrajectoryGenerator
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PointStamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
import yaml

LAB = [Parameter('anchors', value=[1.6, 0.0, 3.0, -0.8, 1.4, 2.9, -0.8, -1.4, 3.1]),
       Parameter('mass', value=2.0), Parameter('tension_min', value=2.0),
       Parameter('tension_max', value=200.0), Parameter('cable_speed_max', value=4.0),
       Parameter('rest_position', value=[0.0, 0.0, 1.5]),
       Parameter('require_state', value=False)]
ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6]}
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def ros():
    """Yield a private context with a generator, a client node and one executor."""
    context = rclpy.Context()
    rclpy.init(context=context)
    extra = [Parameter('length_command_topic', value='/cspr/lengths'),
             Parameter('tension_command_topic', value='/cspr/tensions')]
    gen = TrajectoryGenerator(context=context, parameter_overrides=LAB + extra)
    node = rclpy.create_node('test_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(gen)
    executor.add_node(node)
    client = GeneratorClient(node, executor=executor)
    assert client.wait(10.0)
    yield gen, node, executor, client
    executor.shutdown()
    gen.destroy_node()
    node.destroy_node()
    rclpy.shutdown(context=context)


def test_check_start_stop_round_trip(ros):
    """Check is feasible and never moves; start moves; stop returns to rest."""
    gen, _, _, client = ros
    before = list(gen.core.plan.segments)
    ok, message = client.request('check', omega=2.6, **ELLIPSE)
    assert ok and message.startswith('feasible: range [1.2743, 3.1890] rad/s')
    report = yaml.safe_load(message.split('\n', 1)[1])
    assert report['omega_n'] == pytest.approx(2.5573, abs=1e-4)
    assert gen.core.plan.segments == before
    ok, message = client.request('start', omega=2.6, **ELLIPSE)
    assert ok, message
    assert 'bound' in message.splitlines()[0] and 'exact' in message.splitlines()[0]
    assert [s.kind for s in gen.core.plan.segments][-2:] == ['start', 'hold']
    ok, message = client.request('stop')
    assert ok, message


def test_rejections_say_why_and_change_nothing(ros):
    """Wrong phase, no ellipse, infeasible omega: success false, motion unchanged."""
    gen, _, _, client = ros
    ok, message = client.request('change_frequency', omega=2.2)
    assert not ok and 'at rest' in message
    ok, message = client.request('start', omega=2.6)
    assert not ok and 'no ellipse' in message
    ok, message = client.request('start', omega=3.5, **ELLIPSE)
    assert not ok and 'outside the admissible range' in message
    assert [s.kind for s in gen.core.plan.segments] == ['rest']
    ok, message = client.request('check', omega=3.5, **ELLIPSE)
    assert not ok and message.startswith('infeasible')


def test_parameter_callback_refuses_bad_values(ros):
    """NaN, wrong sizes and wrong types are refused before any trigger sees them."""
    gen, _, _, client = ros
    for values in ({'center': [0.0, float('nan'), 1.0]}, {'omega': float('inf')}):
        ok, reason = client.set_request(**values)
        assert not ok and 'finite' in reason
    result = gen.set_parameters([Parameter('request.center', value=[1.0, 2.0])])
    assert not result[0].successful and '3 numbers' in result[0].reason
    result = gen.set_parameters([Parameter('request.omega', value='fast')])
    assert not result[0].successful
    result = gen.set_parameters([Parameter('mass', value=3.0)])
    assert not result[0].successful


def test_setpoint_stream_on_the_grid(ros):
    """Setpoints: cable_1..3, finite, stamped on the control grid; ros2_control arrays too."""
    gen, node, executor, _ = ros
    got, lengths, tensions = [], [], []
    node.create_subscription(JointState, '/cspr/cable_setpoints', got.append, 10)
    node.create_subscription(Float64MultiArray, '/cspr/lengths', lengths.append, 10)
    node.create_subscription(Float64MultiArray, '/cspr/tensions', tensions.append, 10)
    assert spin_until(executor, lambda: len(got) >= 20 and tensions and lengths)
    for msg in got:
        assert list(msg.name) == ['cable_1', 'cable_2', 'cable_3']
        assert np.all(np.isfinite(msg.position)) and np.all(np.isfinite(msg.effort))
        t = msg.header.stamp.sec * 1e9 + msg.header.stamp.nanosec - gen.origin_ns
        assert abs(t * gen.rate / 1e9 - round(t * gen.rate / 1e9)) < 1e-3
    stamps = [m.header.stamp.sec * 1e9 + m.header.stamp.nanosec for m in got]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert len(lengths[-1].data) == 3 and len(tensions[-1].data) == 3
    static = gen.robot.static_tensions([0.0, 0.0, 1.5])
    np.testing.assert_allclose(got[-1].effort, static, rtol=1e-9)


def test_status_is_latched(ros):
    """A late subscriber to ~/status gets the phase; it changes after start."""
    gen, node, executor, client = ros
    status = []
    node.create_subscription(String, '/cspr/trajectory_generator/status', status.append,
                             LATCHED)
    assert spin_until(executor, lambda: status)
    assert yaml.safe_load(status[-1].data)['phase'] == 'REST'
    ok, _ = client.request('start', omega=2.6, **ELLIPSE)
    assert ok
    assert spin_until(executor, lambda: yaml.safe_load(status[-1].data)['pending'])


def test_bad_robot_parameters_refuse_to_start():
    """Collinear anchors or a negative mass: the node does not start, naming the parameter."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        collinear = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
        for params, needle in (([Parameter('anchors', value=collinear)], 'collinear'),
                               ([Parameter('mass', value=-1.0)], 'mass')):
            with pytest.raises(InvalidInput, match=needle):
                TrajectoryGenerator(context=context, parameter_overrides=params)
    finally:
        rclpy.shutdown(context=context)


def _robot_joint_state(node, robot, point, rates=(0.0, 0.0, 0.0)):
    from cspr_dynamic_traj.core.dynamics import cable_lengths
    from cspr_dynamic_traj.ros import messages
    return messages.cable_state(node.get_clock().now().nanoseconds,
                                cable_lengths(robot, point), rates, [5.0, 5.0, 5.0])


@pytest.mark.parametrize('rates, adopted, kind', [
    ((0.0, 0.0, 0.0), True, 'wait_set'), ((0.2, -0.1, 0.0), False, 'wait_set'),
    ((0.0, 0.0, 0.0), True, 'events')])
def test_restart_adopts_a_robot_at_rest_and_refuses_a_moving_one(rates, adopted, kind):
    """A generator started while the robot already reports its state (a restart)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    gen = TrajectoryGenerator(context=context, parameter_overrides=LAB[:-1] + [
        Parameter('stream_mode', value='manual')])
    node = rclpy.create_node('robot_driver', context=context)
    pub = node.create_publisher(JointState, '/cspr/joint_states', 10)
    # main() spins the generator with the EventsExecutor: the same adoption must work there,
    # down to dropping the joint_states subscription from a timer once the state is known.
    executor = (EventsExecutor if kind == 'events' else SingleThreadedExecutor)(context=context)
    executor.add_node(gen)
    executor.add_node(node)
    try:
        client = GeneratorClient(node, executor=executor)
        assert client.wait(10.0)
        ok, message = client.request('start', omega=2.6, **ELLIPSE)
        assert not ok and 'state is not known' in message
        assert not gen.may_stream() or gen.state == 'unknown'
        elsewhere = np.array([0.1, -0.1, 1.4])
        target = 'known' if adopted else 'unsafe'
        assert spin_until(executor, lambda: (pub.publish(_robot_joint_state(
            node, gen.robot, elsewhere, rates)) or gen.state == target))
        if adopted:
            np.testing.assert_allclose(gen.core.plan.segments[0].center0, elsewhere, atol=1e-9)
            assert gen.may_stream()
            assert spin_until(executor, lambda: gen._state_sub is None)
            assert not [s for s in gen.subscriptions if s.topic_name == '/cspr/joint_states']
            # The follow watch reads them from then on, polled: the newest one, on request.
            pub.publish(_robot_joint_state(node, gen.robot, elsewhere))
            assert spin_until(executor, lambda: gen.measurement() is not None)
            lengths = _robot_joint_state(node, gen.robot, elsewhere).position
            np.testing.assert_allclose(gen.measurement().rho, lengths)
            moved = {**ELLIPSE, 'center': elsewhere.tolist()}
            ok, message = client.request('start', omega=2.4, **moved)
            assert ok, message
        else:
            assert not gen.may_stream()
            assert 'moves' in gen.state_detail
            ok, message = client.request('start', omega=2.6, **ELLIPSE)
            assert not ok
    finally:
        executor.shutdown()
        gen.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)


def malformed_parameter_survives(spin=None) -> str:
    """Return '' if a SetParameters with an unknown value type leaves the node answering."""
    import threading

    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from cspr_dynamic_traj.ros.spin import spin_events

    context = rclpy.Context()
    rclpy.init(context=context)
    gen = TrajectoryGenerator(context=context, parameter_overrides=LAB)
    spinner = threading.Thread(target=spin or spin_events, args=(gen,), daemon=True)
    spinner.start()
    node = rclpy.create_node('bad_parameter_client', context=context)
    try:
        client = GeneratorClient(node)
        assert client.wait(10.0)
        raw = node.create_client(SetParameters, '/cspr/trajectory_generator/set_parameters')
        assert raw.wait_for_service(timeout_sec=10.0)
        bad = ParameterMsg(name='request.omega', value=ParameterValue(type=99))
        raw.call_async(SetParameters.Request(parameters=[bad]))
        client.executor.spin_once(timeout_sec=0.5)
        ok, message = client.request('check', omega=2.6, **ELLIPSE)
        if not ok or not spinner.is_alive():
            return f'after a ParameterValue of type 99 the node no longer answers: {message}'
        return ''
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        spinner.join(timeout=5.0)
        gen.destroy_node()


@pytest.mark.parametrize('spinner', ['events', 'wait_set'])
def test_malformed_parameter_message_does_not_end_the_node(spinner):
    """A node spun as main() does (or by spin.py) survives a parameter service exception."""
    from cspr_dynamic_traj.ros.spin import spin_until_shutdown
    spin = None if spinner == 'events' else spin_until_shutdown
    assert malformed_parameter_survives(spin) == ''


def test_refill_packers_give_what_the_builders_build():
    """The in-place refills (the raw packers' fallback) give the builders' messages."""
    from cspr_dynamic_traj.ros import messages
    ns, rho, rate, tau = 1_700_000_123_456_789, [2.1, 2.2, 2.3], [0.1, -0.2, 0.3], [5.0, 6, 7]
    p, v, a = [0.1, 0.2, 1.5], [-1.0, 0.5, 0.0], [3.0, -2.0, 0.25]
    zeros = [0.0] * 3
    refill = messages.packer(lambda: messages.cable_state(0, zeros, zeros, zeros, 'world'),
                             ('position', 'velocity', 'effort'), raw=False)
    assert isinstance(refill, messages.RefillPacker)
    assert refill.pack(ns, rho, rate, tau) == messages.cable_state(ns, rho, rate, tau, 'world')
    assert refill.pack(ns, rate, rho, tau) != messages.cable_state(ns, rho, rate, tau, 'world')
    for k, path in enumerate(('point', 'twist.linear', 'accel.linear')):
        refill = messages.RefillPacker(messages.reference(0, 'world', zeros, zeros, zeros)[k],
                                       (path,))
        assert refill.pack(ns, (p, v, a)[k]) == messages.reference(ns, 'world', p, v, a)[k]
    refill = messages.RefillPacker(messages.float_array(zeros), ('data',))
    assert refill.pack(0, tau) == messages.float_array(tau)


def _padding(data: bytes, message_type) -> list:
    """Return the offsets of the bytes deserialisation ignores (alignment padding)."""
    from rclpy.serialization import deserialize_message
    want, out = deserialize_message(data, message_type), []
    for i in range(4, len(data)):
        trial = data[:i] + bytes([data[i] ^ 0xA5]) + data[i + 1:]
        try:
            if deserialize_message(trial, message_type) == want:
                out.append(i)
        except RuntimeError:  # a changed length
            pass
    return out


def _same_but_padding(got: bytes, want) -> bool:
    """Whether ``got`` is rclpy's serialisation of ``want``, byte for byte outside padding."""
    from rclpy.serialization import serialize_message
    ref = serialize_message(want)
    skip = set(_padding(ref, type(want)))
    return len(got) == len(ref) and all(
        g == r for i, (g, r) in enumerate(zip(got, ref)) if i not in skip)


def _scrambling_serialiser(monkeypatch):
    """Make every rclpy serialisation fill its padding with a new value, as reused buffers do."""
    import itertools

    import rclpy.serialization
    real, calls = rclpy.serialization.serialize_message, itertools.count(1)

    def serialize(msg):
        data = bytearray(real(msg))
        fill = next(calls) & 0xFF
        for i in _padding(bytes(data), type(msg)):
            data[i] = fill
        return bytes(data)
    monkeypatch.setattr(rclpy.serialization, 'serialize_message', serialize)


def test_raw_packers_write_what_rclpy_would_deliver(monkeypatch):
    """Raw bytes deserialise to the builders' messages, whatever the padding bytes hold."""
    from cspr_dynamic_traj.ros import messages
    from rclpy.serialization import deserialize_message, serialize_message
    assert len(_padding(serialize_message(messages.cable_state(0, [1.0] * 3, [1.0] * 3, [1.0] * 3,
                                                               'world')), JointState)) >= 6
    _scrambling_serialiser(monkeypatch)  # the names imported above stay rclpy's own
    ns, rho, rate, tau = 1_700_000_123_456_789, [2.1, 2.2, 2.3], [0.1, -0.2, 0.3], [5.0, 6, 7]
    p, v, a = [0.1, 0.2, 1.5], [-1.0, 0.5, 0.0], [3.0, -2.0, 0.25]
    packer = messages.RawPacker.make(messages.cable_state(0, p, p, p, 'world'),
                                     ('position', 'velocity', 'effort'))
    assert packer is not None  # CI saw padding differ between two serialisations
    want = messages.cable_state(ns, rho, rate, tau, 'world')
    got = packer.pack(ns, rho, rate, tau)
    assert deserialize_message(got, JointState) == want
    assert _same_but_padding(got, want)
    assert not _same_but_padding(packer.pack(ns, rate, rho, tau), want)
    for k, path in enumerate(('point', 'twist.linear', 'accel.linear')):
        proto = messages.reference(0, 'a_longer_frame', p, p, p)[k]
        proto.header = messages.header(0, 'a_longer_frame')
        got = messages.RawPacker.make(proto, (path,)).pack(ns, (p, v, a)[k])
        want = messages.reference(ns, 'a_longer_frame', p, v, a)[k]
        assert deserialize_message(got, type(want)) == want and _same_but_padding(got, want)
    packer = messages.RawPacker.make(messages.float_array([1.0]), ('data',))
    got, want = packer.pack(0, tau), messages.float_array(tau)
    assert deserialize_message(got, Float64MultiArray) == want and _same_but_padding(got, want)


@pytest.mark.parametrize('raw', [True, False])
def test_raw_and_object_streams_carry_the_same_messages(raw):
    """Both ways of publishing (packed bytes, refilled objects) deliver the same setpoints."""
    from cspr_dynamic_traj.ros.trajectory_generator import StreamMessages
    context = rclpy.Context()
    rclpy.init(context=context)
    extra = [Parameter('stream_mode', value='manual'),
             Parameter('length_command_topic', value='/cspr/lengths')]
    gen = TrajectoryGenerator(context=context, parameter_overrides=LAB + extra)
    gen._out = StreamMessages(gen.frame_id, raw=raw)
    assert gen._out.raw == raw
    node = rclpy.create_node('listener', context=context)
    got = {'setpoints': [], 'position': [], 'acceleration': [], 'lengths': []}
    for key, kind, topic in (('setpoints', JointState, '/cspr/cable_setpoints'),
                             ('position', PointStamped, '/cspr/reference/position'),
                             ('acceleration', AccelStamped, '/cspr/reference/acceleration'),
                             ('lengths', Float64MultiArray, '/cspr/lengths')):
        node.create_subscription(kind, topic, got[key].append, 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(gen)
    executor.add_node(node)
    try:
        client = GeneratorClient(node, executor=executor)
        assert client.wait(10.0)
        assert client.request('start', omega=2.6, **ELLIPSE)[0]
        assert spin_until(executor, lambda: gen.setpoint_pub.get_subscription_count() > 0
                          and gen.length_pub.get_subscription_count() > 0)
        start = int(gen.core.plan.segments[1].t_start * gen.rate) + 100
        for index in range(start, start + 5):
            gen.publish_at(index)
        assert spin_until(executor, lambda: all(len(x) >= 5 for x in got.values()))
        s = gen.core.sample((start + np.arange(5)) / gen.rate)
        for k, msg in enumerate(got['setpoints']):
            ns = gen.origin_ns + int(round((start + k) / gen.rate * 1e9))
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(ns, 10 ** 9)
            assert msg.header.frame_id == gen.frame_id and list(msg.name) == [
                'cable_1', 'cable_2', 'cable_3']
            assert list(msg.position) == s.rho[k].tolist()
            assert list(msg.velocity) == s.rho_dot[k].tolist()
            assert list(msg.effort) == s.tau[k].tolist()
            assert got['position'][k].header.stamp == msg.header.stamp
            point, accel = got['position'][k].point, got['acceleration'][k].accel.linear
            assert [point.x, point.y, point.z] == s.p[k].tolist()
            assert [accel.x, accel.y, accel.z] == s.a[k].tolist()
            assert list(got['lengths'][k].data) == s.rho[k].tolist()
    finally:
        executor.shutdown()
        gen.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_the_stream_thread_refuses_sim_time_at_run_time(ros):
    """The thread streams on the system clock: switching use_sim_time on is refused."""
    gen = ros[0]
    assert gen.stream_mode == 'thread'
    result = gen.set_parameters([Parameter('use_sim_time', value=True)])
    assert not result[0].successful and 'stream_mode timer' in result[0].reason
    assert gen.set_parameters([Parameter('use_sim_time', value=False)])[0].successful


def test_a_non_finite_row_is_never_published():
    """A block with a NaN row: that row is refused with an error, its neighbours go out."""
    context = rclpy.Context()
    rclpy.init(context=context)
    gen = TrajectoryGenerator(context=context, parameter_overrides=LAB + [
        Parameter('stream_mode', value='manual')])
    node = rclpy.create_node('listener', context=context)
    got = []
    node.create_subscription(JointState, '/cspr/cable_setpoints', got.append, 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(gen)
    executor.add_node(node)
    sample = gen.core.sample

    def poisoned(t):
        s = sample(t)
        s.tau[3, 1] = float('nan')  # the block's fourth row
        return s
    try:
        assert spin_until(executor, lambda: gen.setpoint_pub.get_subscription_count() > 0)
        gen._buffer = type(gen._buffer)(poisoned, gen.rate)
        start = gen.last_index + 1
        for index in range(start, start + 6):
            gen.publish_at(index)
        assert gen.published == 5
        assert spin_until(executor, lambda: len(got) >= 5)
        stamps = [(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec - gen.origin_ns)
                  * gen.rate / 1e9 for m in got]
        assert [round(k) for k in stamps] == [start, start + 1, start + 2, start + 4, start + 5]
        assert all(np.all(np.isfinite(m.effort)) for m in got)
    finally:
        executor.shutdown()
        gen.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)


# ------------------------------------------------------------------ cable_trajectory

class ManualRig:
    """A manual-mode generator, a listener for its streams and one executor, spun by hand."""

    def __init__(self, *extra, require_state: bool = False) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from trajectory_msgs.msg import JointTrajectory
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        params = [p for p in LAB if p.name != 'require_state']
        self.gen = TrajectoryGenerator(context=self.context, parameter_overrides=params + [
            Parameter('stream_mode', value='manual'),
            Parameter('require_state', value=require_state), *extra])
        self.node = rclpy.create_node('listener', context=self.context)
        self.got = {'trajectory': [], 'setpoints': [], 'status': [], 'diagnostics': []}
        for key, kind, topic, qos in (
                ('trajectory', JointTrajectory, '/cspr/cable_trajectory', 10),
                ('setpoints', JointState, '/cspr/cable_setpoints', 100),
                ('status', String, '/cspr/trajectory_generator/status', LATCHED),
                ('diagnostics', DiagnosticArray, '/diagnostics', 10)):
            self.node.create_subscription(kind, topic, self.got[key].append, qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.gen)
        self.executor.add_node(self.node)
        self.client = GeneratorClient(self.node, executor=self.executor)
        assert self.client.wait(10.0)
        assert spin_until(self.executor,
                          lambda: self.gen.trajectory_pub.get_subscription_count() > 0)

    def advance(self, t: float) -> None:
        """Publish setpoints up to plan time t, as the stream thread would."""
        for index in range(self.gen.last_index + 1, int(round(t * self.gen.rate)) + 1):
            self.gen.publish_at(index)

    def status(self) -> dict:
        """Return the last ~/status received ({} before the first)."""
        return yaml.safe_load(self.got['status'][-1].data) if self.got['status'] else {}

    def close(self) -> None:
        self.executor.shutdown()
        self.gen.destroy_node()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def manual():
    rig = ManualRig()
    yield rig
    rig.close()


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_cable_trajectory_carries_the_plan_then_the_stop_tail(manual):
    """The message as a subscriber gets it: names, stamps, the plan's values, a tail to rest."""
    gen = manual.gen
    assert manual.client.request('start', omega=2.6, **ELLIPSE)[0]
    hold = gen.core.plan.segments[-1].t_start
    manual.advance(hold + 1.0)
    t0 = (gen.last_index + 1) / gen.rate  # manual mode: the next grid point is now
    sent = gen.publish_trajectory()
    assert spin_until(manual.executor, lambda: manual.got['trajectory'])
    msg = manual.got['trajectory'][-1]
    qos = gen.trajectory_pub.qos_profile
    assert qos.reliability == ReliabilityPolicy.RELIABLE and qos.depth >= 1
    assert qos.durability == DurabilityPolicy.VOLATILE
    assert list(msg.joint_names) == ['cable_1', 'cable_2', 'cable_3']
    assert msg.header.frame_id == 'world'
    assert _stamp(msg) == gen.origin_ns + int(round(t0 * 1e9))
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                      for p in msg.points]) + t0
    assert msg.points[0].time_from_start.sec == msg.points[0].time_from_start.nanosec == 0
    horizon = int(round(gen.stream.trajectories.horizon * gen.rate)) + 1
    assert sent.tail_from == horizon and len(msg.points) > horizon + 10
    np.testing.assert_allclose(np.diff(times[:horizon]), 1.0 / gen.rate, atol=1e-9)
    s = gen.core.sample(times[:horizon])
    for k in (0, 1, horizon // 2, horizon - 1):
        point = msg.points[k]
        np.testing.assert_allclose(point.positions, s.rho[k], atol=1e-12)
        np.testing.assert_allclose(point.velocities, s.rho_dot[k], atol=1e-9)
        np.testing.assert_allclose(point.accelerations, s.rho_ddot[k], atol=1e-9)
        np.testing.assert_allclose(point.effort, s.tau[k], rtol=1e-9)
    tail = sent.tail.plan.sample(times[horizon:])
    np.testing.assert_allclose([p.positions for p in msg.points[horizon:]], tail.rho,
                               atol=1e-9)
    last = msg.points[-1]
    np.testing.assert_allclose(last.velocities, 0.0, atol=1e-12)
    np.testing.assert_allclose(last.effort, gen.robot.static_tensions(ELLIPSE['center']),
                               rtol=1e-9)
    assert min(min(p.effort) for p in msg.points) >= gen.robot.limits.tension_min


def test_a_lapse_adopts_the_last_tail_and_says_so(manual):
    """A stall past the horizon: the plan is the sent tail; status and diagnostics say when."""
    gen = manual.gen
    assert manual.client.request('start', omega=2.6, **ELLIPSE)[0]
    hold = gen.core.plan.segments[-1].t_start
    manual.advance(hold + 1.0)
    sent = gen.publish_trajectory()
    manual.advance(sent.horizon_end)
    assert not gen.lapses
    manual.advance(sent.horizon_end + 1.0)  # the next publish is after a 1 s stall
    assert gen.core.plan is sent.tail.plan and len(gen.lapses) == 1
    assert spin_until(manual.executor, lambda: manual.status().get('stream', {}).get('lapsed'))
    stream = manual.status()['stream']
    lapse = stream['last_lapse']
    assert stream['lapses'] == 1 and lapse['tail_from'] == sent.horizon_end
    assert lapse['tail_from_stamp_ns'] == gen.origin_ns + int(round(sent.horizon_end * 1e9))
    assert lapse['stop_at'] == sent.tail.stop_at and lapse['rest_at'] == sent.tail.plan.end_time
    assert 'the robot stops on the last tail' in lapse['message']
    assert manual.status()['phase'] in ('RAMP_DOWN', 'REST')

    def lapsed_diagnostics():
        for array in manual.got['diagnostics']:
            for status in array.status:
                values = {kv.key: kv.value for kv in status.values}
                if values.get('stream_lapsed') == 'True':
                    return status, values
        return None
    assert spin_until(manual.executor, lapsed_diagnostics)
    status, values = lapsed_diagnostics()
    assert status.level == DiagnosticStatus.WARN and 'stream lapsed' in status.message
    assert values['stream_lapses'] == '1'
    assert float(values['last_lapse_time']) == pytest.approx(sent.horizon_end)
    # nothing moves by itself; a new start is planned after the tail's rest and works
    manual.advance(sent.tail.plan.end_time + 0.5)
    s = gen.core.sample([gen.plan_time()])
    np.testing.assert_allclose(s.p[0], ELLIPSE['center'], atol=1e-12)
    ok, message = manual.client.request('start', omega=2.4, **ELLIPSE)
    assert ok, message
    assert not manual.status()['stream']['lapsed'] or spin_until(
        manual.executor, lambda: not manual.status()['stream']['lapsed'])


def _diagnostic(rig, test):
    """Return (status, values) of the generator's last diagnostics passing test, or None."""
    for array in reversed(rig.got['diagnostics']):
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'trajectory_generator' in status.name and test(status, values):
                return status, values
    return None


def test_joint_states_on_an_old_tail_make_the_generator_adopt_it(manual):
    """A drive cut off mid-ellipse: silent (WARN), then resting at a sent tail's end: adopted."""
    gen = manual.gen
    pub = manual.node.create_publisher(JointState, '/cspr/joint_states', 10)
    assert manual.client.request('start', omega=2.6, **ELLIPSE)[0]
    hold = gen.core.plan.segments[-1].t_start
    manual.advance(hold + 1.0)

    def measured(t: float, rho) -> None:
        pub.publish(messages_state(gen.stamp_ns(t), rho))
        # The generator polls its reader when it sends a trajectory: wait for the sample.
        assert spin_until(manual.executor, lambda: _arrived(gen, t))

    t = hold + 1.0
    for _ in range(10):  # the drive follows: its joint_states are on the plan
        measured(t - 0.002, gen.core.sample([t - 0.002]).rho[0])
        gen.publish_trajectory(t)
        t += 0.05
    assert gen.stream.follow.state == 'following'
    last = gen.publish_trajectory(t)  # the last one the drive gets: the link goes down
    cut = t
    while t < cut + 4.0:  # nothing comes back; the generator streams on
        t += 0.05
        gen.publish_trajectory(t)
    assert not gen.lapses and gen.core.phase(t) == 'PERIODIC'
    assert spin_until(manual.executor, lambda: _diagnostic(
        manual, lambda s, v: v['follow_state'] == 'silent' and s.level == DiagnosticStatus.WARN))
    rest = last.tail.plan.sample([last.tail.plan.end_time]).rho[0]
    for _ in range(4):  # the link is back: the robot rests where that tail ended
        measured(t - 0.002, rest)
        t += 0.05
        gen.publish_trajectory(t)
    assert len(gen.lapses) == 1 and gen.lapses[0].detected_by == 'joint_states'
    assert gen.core.phase(t) == 'REST'
    np.testing.assert_allclose(gen.core.sample([t]).rho[0], rest, atol=1e-9)
    assert spin_until(manual.executor, lambda: manual.status()['stream']['lapsed'])
    lapse = manual.status()['stream']['last_lapse']
    print(f"\nadopted from joint_states: {lapse['message']}")
    assert lapse['detected_by'] == 'joint_states' and lapse['sent_at'] <= cut
    assert 'the stream lapsed at the drive' in lapse['message']
    assert spin_until(manual.executor, lambda: _diagnostic(
        manual, lambda s, v: v['stream_lapsed'] == 'True'))
    status, _ = _diagnostic(manual, lambda s, v: v['stream_lapsed'] == 'True')
    assert status.level == DiagnosticStatus.WARN and 'lapsed at the drive' in status.message
    ok, message = manual.client.request('start', omega=2.4, **ELLIPSE)
    assert ok, message


def _arrived(gen, t: float) -> bool:
    """Whether the generator's newest joint state is the one measured at plan time t."""
    measured = gen.measurement()
    return measured is not None and abs(measured.t - t) < 1e-6


def messages_state(stamp_ns: int, rho):
    """Return a drive's JointState of cable_1..3 at rest with lengths rho."""
    from cspr_dynamic_traj.ros import messages
    return messages.cable_state(stamp_ns, list(rho), [0.0] * 3, [5.0] * 3)


def test_a_request_starts_after_the_horizon_already_sent(manual):
    """A request while a trajectory is out: it changes nothing before that horizon's end."""
    gen = manual.gen
    assert manual.client.request('start', omega=2.6, **ELLIPSE)[0]
    manual.advance(gen.core.plan.segments[-1].t_start + 1.0)
    sent = gen.publish_trajectory()
    ok, message = manual.client.request('change_frequency', omega=2.3)
    assert ok, message
    starts = yaml.safe_load(message.split('\n', 1)[1])['starts_at']
    assert starts >= sent.horizon_end
    before = sent.tail.plan.sample(sent.t[:sent.tail_from])
    after = gen.core.sample(sent.t[:sent.tail_from])
    np.testing.assert_array_equal(after.rho, before.rho)


def test_stamp_offset_moves_every_streamed_stamp():
    """The issue #13 test hook: setpoint and trajectory stamps shifted by stamp_offset."""
    rig = ManualRig(Parameter('stamp_offset', value=-2.5))
    try:
        gen = rig.gen
        rig.advance(0.2)
        first = (gen.last_index + 1) / gen.rate
        gen.publish_trajectory()
        assert spin_until(rig.executor, lambda: rig.got['trajectory'] and rig.got['setpoints']
                          and rig.got['status'])
        setpoint = rig.got['setpoints'][-1]
        t = (_stamp(setpoint) + 2_500_000_000 - gen.origin_ns) * gen.rate / 1e9
        assert abs(t - round(t)) < 1e-6 and round(t) <= gen.last_index
        assert _stamp(rig.got['trajectory'][-1]) == \
            gen.origin_ns - 2_500_000_000 + int(round(first * 1e9))
        status = rig.status()
        assert status['origin_stamp_ns'] == gen.origin_ns - 2_500_000_000
        assert status['stream']['stamp_offset'] == -2.5
    finally:
        rig.close()


def test_a_robot_resting_at_rest_position_is_known_within_a_few_joint_states():
    """require_state: three joint_states at the rest position, and the state is known."""
    rig = ManualRig(require_state=True)
    try:
        gen = rig.gen
        assert gen.state == 'unknown' and not gen.may_stream()
        pub = rig.node.create_publisher(JointState, '/cspr/joint_states', 10)
        assert spin_until(rig.executor, lambda: pub.get_subscription_count() > 0)
        sent = 0

        def known():
            nonlocal sent
            pub.publish(_robot_joint_state(rig.node, gen.robot, [0.0, 0.0, 1.5]))
            sent += 1
            return gen.state == 'known'
        assert spin_until(rig.executor, known)
        assert sent <= 10 and gen.state_detail.startswith('the robot rests where')
        np.testing.assert_allclose(gen.core.plan.segments[0].center0, [0.0, 0.0, 1.5])
        assert spin_until(rig.executor, lambda: rig.status().get('robot_state') == 'known')
        assert rig.status()['robot_state_detail'] == gen.state_detail
        assert gen.may_stream()
    finally:
        rig.close()


# ------------------------------------------------------------------ real processes

def _process_env() -> tuple:
    """Return a generator process's environment (a domain of its own) and its command."""
    import os
    from cspr_dynamic_traj.processes import node_command
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return child_env(), node_command('trajectory_generator',
                                     os.path.join(root, 'config', 'lab_robot.yaml'))


@pytest.mark.parametrize('args, needle', [
    (['horizon:=0.05'], 'parameter horizon: got 0.05 s, shorter than 2 trajectory periods'),
    (['horizon:=0.5', 'trajectory_rate:=2.0'], 'parameter horizon: got 0.5 s, shorter than 2'),
    (['horizon:=11.0'], 'parameter horizon: got 11.0 (accepted: a value in [0, 10] [s])'),
    (['trajectory_rate:=500.0'], 'parameter trajectory_rate: got 500.0 (accepted: a value in '
     '[1, 200] [Hz])'),
    (['stamp_offset:=late'], 'parameter stamp_offset: got late of type STRING (accepted: a '
     'double')])
def test_bad_stream_parameters_refuse_to_start_with_exit_code_1(args, needle):
    """A real process: one FATAL line naming the parameter and what is accepted, exit 1."""
    import subprocess
    env, command = _process_env()
    for arg in args:
        command += ['-p', arg]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=60)
    lines = (done.stdout + done.stderr).splitlines()
    fatal = [line for line in lines if 'FATAL' in line]
    assert done.returncode == 1, lines
    assert len(fatal) == 1 and 'refusing to start: ' + needle in fatal[0], lines


def test_a_stream_thread_that_fails_ends_the_node_with_exit_code_1(monkeypatch, capfd):
    """The stream dies: one FATAL line with the error, the node ends, main returns 1."""
    from conftest import new_domain_id
    from cspr_dynamic_traj.ros import trajectory_generator

    def fail(self) -> None:
        raise ValueError('injected')

    monkeypatch.setenv('ROS_DOMAIN_ID', str(new_domain_id()))
    monkeypatch.setattr(TrajectoryGenerator, '_stream_periods', fail)
    # Logger levels are per process: another test may have quietened this one.
    rclpy.logging.set_logger_level('cspr.trajectory_generator',
                                   rclpy.logging.LoggingSeverity.INFO)
    started = time.monotonic()
    try:
        code = trajectory_generator.main(['--ros-args', '-p', 'stream_mode:=thread'])
    finally:
        rclpy.logging.set_logger_level('cspr.trajectory_generator',
                                       rclpy.logging.LoggingSeverity.UNSET)
    text = capfd.readouterr().err
    assert code == 1 and time.monotonic() - started < 30.0
    fatal = [line for line in text.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and 'the stream thread failed, shutting down: ValueError: injected' \
        in fatal[0], text
    assert 'shutting down (the stream failed)' in text, text


@pytest.mark.slow
def test_a_normal_start_next_to_a_drive_at_rest_logs_no_warning():
    """A drive at the default rest from its first moment: known at once, INFO lines only."""
    import signal
    import subprocess
    from cspr_dynamic_traj.core.dynamics import cable_lengths
    from cspr_dynamic_traj.core.robot import default_rest_position
    from cspr_dynamic_traj.requests import robot_from_file
    from cspr_dynamic_traj.ros import messages
    env, command = _process_env()
    robot = robot_from_file('config/lab_robot.yaml')
    lengths = cable_lengths(robot, default_rest_position(robot.anchors))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    drive = rclpy.create_node('drive', namespace='cspr', context=context)
    pub = drive.create_publisher(JointState, 'joint_states', 10)
    drive.create_timer(0.002, lambda: pub.publish(messages.cable_state(
        drive.get_clock().now().nanoseconds, lengths, [0.0] * 3, [5.0] * 3)))
    status = []
    drive.create_subscription(String, 'trajectory_generator/status', status.append, LATCHED)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(drive)
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        def state():
            return yaml.safe_load(status[-1].data)['robot_state'] if status else None
        assert spin_until(executor, lambda: state() == 'known' or proc.poll() is not None,
                          60.0), 'the generator never knew the robot'
        assert state() == 'known', proc.poll()
        first = yaml.safe_load(status[0].data)
        detail = yaml.safe_load(status[-1].data)['robot_state_detail']
        assert detail.startswith('the robot rests where the generator says'), detail
        assert first['robot_state'] in ('unknown', 'known')
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
        executor.shutdown()
        drive.destroy_node()
        rclpy.shutdown(context=context)
    lines = out.splitlines()
    loud = [line for line in lines if any(k in line for k in ('WARN', 'ERROR', 'FATAL'))]
    assert not loud, '\n'.join(lines)
    up = [line for line in lines if ']: up: /cspr/trajectory_generator at ' in line]
    assert len(up) == 1 and '; robot: anchors ' in up[0] and '; topics: ' in up[0], lines
    assert any('robot state known: the robot rests where the generator says' in line
               for line in lines), lines
    assert proc.returncode == 0


@pytest.mark.slow
def test_a_stopped_generator_process_adopts_the_tail_it_sent():
    """SIGSTOP 0.2 s: nothing changes; 1.2 s: the lapse, the tail adopted as sent, a restart."""
    import signal
    import subprocess
    from cspr_dynamic_traj.interpolation import between
    from cspr_dynamic_traj.ros import trajectory_cdr
    from trajectory_msgs.msg import JointTrajectory
    env, command = _process_env()
    command += ['-p', 'require_state:=false', '-p', 'rest_position:=[0.0, 0.0, 1.5]']
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('follower', context=context)
    got, status = [], []
    node.create_subscription(JointTrajectory, '/cspr/cable_trajectory',
                             lambda data: got.append(trajectory_cdr.decode(data)), 10,
                             raw=True)
    node.create_subscription(String, '/cspr/trajectory_generator/status', status.append,
                             LATCHED)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)

    def commanded(msgs, t_ns):
        """Return the lengths a follower of these messages commands at stamp t_ns."""
        m = [x for x in msgs if x.stamp_ns <= t_ns][-1]
        times = m.time_from_start_ns * 1e-9
        t = min((t_ns - m.stamp_ns) * 1e-9, times[-1])
        return between(np.array([t]), times, m.positions, m.velocities, m.accelerations,
                       m.effort).position[0]

    def latest():
        return yaml.safe_load(status[-1].data) if status else {}

    try:
        client = GeneratorClient(node, executor=executor)
        assert client.wait(60.0)
        ok, message = client.request('start', omega=2.26, **ELLIPSE)
        assert ok, message
        assert spin_until(executor, lambda: latest().get('phase') == 'PERIODIC', 30.0)
        for pause, lapses in ((0.2, 0), (1.2, 1)):
            spin_until(executor, lambda: False, 1.0)
            before = len(got)
            last = got[-1]
            proc.send_signal(signal.SIGSTOP)
            time.sleep(pause)
            proc.send_signal(signal.SIGCONT)
            assert spin_until(executor, lambda: len(got) > before + 5, 10.0)
            spin_until(executor, lambda: latest()['stream']['lapses'] == lapses, 5.0)
            assert latest()['stream']['lapses'] == lapses, latest()['stream']
            # the first message after the pause agrees with what the follower was on
            first = got[before]
            for k in (0, first.time_from_start_ns.size // 2, -1):
                t_ns = first.stamp_ns + int(first.time_from_start_ns[k])
                if t_ns <= last.stamp_ns + int(last.time_from_start_ns[-1]):
                    np.testing.assert_allclose(commanded([last], t_ns), first.positions[k],
                                               atol=5e-5)
        lapse = latest()['stream']['last_lapse']
        assert latest()['stream']['lapsed'] and 'stops on the last tail' in lapse['message']
        assert lapse['detected_at'] - lapse['tail_from'] > 0.0
        assert spin_until(executor, lambda: latest().get('phase') == 'REST', 15.0)
        ok, message = client.request('start', omega=2.26, **ELLIPSE)
        assert ok, message
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_a_lapse_while_a_request_is_planned_refuses_it(manual, monkeypatch):
    """The clock passes the horizon sent while planning: the tail is the plan, no commit."""
    gen = manual.gen
    assert manual.client.request('start', omega=2.6, **ELLIPSE)[0]
    manual.advance(gen.core.plan.segments[-1].t_start + 1.0)
    sent = gen.publish_trajectory()
    propose = gen.core.propose

    def slow_propose(*args, **kwargs):
        proposal = propose(*args, **kwargs)
        gen._manual_now = sent.horizon_end + 1.0  # the planning outlasted the horizon
        return proposal
    monkeypatch.setattr(gen.core, 'propose', slow_propose)
    ok, message = manual.client.request('change_frequency', omega=2.3)
    assert not ok and 'the stream lapsed' in message, message
    assert gen.core.plan is sent.tail.plan and len(gen.lapses) == 1


def test_planning_that_outlasts_the_horizon_starts_the_request_periods_later(
        manual, monkeypatch):
    """The stream goes on while a request is planned; it starts later, on the same state."""
    gen = manual.gen
    assert manual.client.request('start', omega=2.6, **ELLIPSE)[0]
    manual.advance(gen.core.plan.segments[-1].t_start + 1.0)
    sent = gen.publish_trajectory()
    period = 2 * math.pi / 2.6
    propose = gen.core.propose

    def slow_propose(*args, **kwargs):
        proposal = propose(*args, **kwargs)
        for k in range(1, 41):  # 2 s of the stream thread, 20 Hz
            gen.publish_trajectory(sent.built_at + 0.05 * k)
        return proposal
    monkeypatch.setattr(gen.core, 'propose', slow_propose)
    ok, message = manual.client.request('change_frequency', omega=2.3)
    assert ok, message
    starts = yaml.safe_load(message.split('\n', 1)[1])['starts_at']
    assert starts >= gen.stream.trajectories.committed
    turns = (starts - sent.horizon_end) / period
    assert turns > 0.9 and abs(turns - round(turns)) < 1e-6  # one period is 2.42 s
    assert not gen.lapses
