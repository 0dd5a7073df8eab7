"""Node trajectory_generator: services, parameters, setpoint stream, latched status."""

import time

from cspr_dynamic_traj.client import GeneratorClient
from cspr_dynamic_traj.core.errors import InvalidInput
from cspr_dynamic_traj.ros.trajectory_generator import TrajectoryGenerator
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


def _spin_until(executor, condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return condition()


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
    assert _spin_until(executor, lambda: len(got) >= 20 and tensions and lengths)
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
    assert _spin_until(executor, lambda: status)
    assert yaml.safe_load(status[-1].data)['phase'] == 'REST'
    ok, _ = client.request('start', omega=2.6, **ELLIPSE)
    assert ok
    assert _spin_until(executor, lambda: yaml.safe_load(status[-1].data)['pending'])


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
        assert _spin_until(executor, lambda: (pub.publish(_robot_joint_state(
            node, gen.robot, elsewhere, rates)) or gen.state == target))
        if adopted:
            np.testing.assert_allclose(gen.core.plan.segments[0].center0, elsewhere, atol=1e-9)
            assert gen.may_stream()
            assert _spin_until(executor, lambda: gen._state_sub is None)
            assert not [s for s in gen.subscriptions if s.topic_name == '/cspr/joint_states']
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
        assert _spin_until(executor, lambda: gen.setpoint_pub.get_subscription_count() > 0
                           and gen.length_pub.get_subscription_count() > 0)
        start = int(gen.core.plan.segments[1].t_start * gen.rate) + 100
        for index in range(start, start + 5):
            gen.publish_at(index)
        assert _spin_until(executor, lambda: all(len(x) >= 5 for x in got.values()))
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
        assert _spin_until(executor, lambda: gen.setpoint_pub.get_subscription_count() > 0)
        gen._buffer = type(gen._buffer)(poisoned, gen.rate)
        start = gen.last_index + 1
        for index in range(start, start + 6):
            gen.publish_at(index)
        assert gen.published == 5
        assert _spin_until(executor, lambda: len(got) >= 5)
        stamps = [(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec - gen.origin_ns)
                  * gen.rate / 1e9 for m in got]
        assert [round(k) for k in stamps] == [start, start + 1, start + 2, start + 4, start + 5]
        assert all(np.all(np.isfinite(m.effort)) for m in got)
    finally:
        executor.shutdown()
        gen.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)
