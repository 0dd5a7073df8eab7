"""Closed loop: generator -> winch simulator (lockstep), driven point by point, no sleeping."""

import math

from conftest import spin_until
from cspr_dynamic_traj.client import GeneratorClient
from cspr_dynamic_traj.ros.trajectory_generator import TrajectoryGenerator
from cspr_dynamic_traj.ros.winch_simulator import WinchSimulatorNode
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

RATE = 500.0
ROBOT = [Parameter('anchors', value=[1.6, 0.0, 3.0, -0.8, 1.4, 2.9, -0.8, -1.4, 3.1]),
         Parameter('mass', value=2.0), Parameter('tension_min', value=2.0),
         Parameter('tension_max', value=200.0), Parameter('cable_speed_max', value=4.0),
         Parameter('control_rate', value=RATE)]
# Lockstep follows cable_setpoints; the simulator rests where the generator starts.
SIM = [Parameter('lockstep', value=True), Parameter('cable_ea', value=5.0e4),
       Parameter('cable_damping', value=10.0), Parameter('command_topic', value='cable_setpoints'),
       Parameter('initial_position', value=[0.0, 0.0, 1.5])]
ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6]}


class Loop:
    """Both nodes on one executor; the test publishes each grid point and waits for it."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.gen = TrajectoryGenerator(context=self.context, parameter_overrides=ROBOT + [
            Parameter('stream_mode', value='manual'),
            Parameter('rest_position', value=[0.0, 0.0, 1.5])])
        self.sim = WinchSimulatorNode(context=self.context, parameter_overrides=ROBOT + SIM)
        self.probe = rclpy.create_node('closed_loop_probe', context=self.context)
        self.measured = []
        self.probe.create_subscription(JointState, '/cspr/joint_states', self._measure, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in (self.gen, self.sim, self.probe):
            self.executor.add_node(node)
        self.client = GeneratorClient(self.probe, executor=self.executor)
        assert self.client.wait(10.0)
        self.planned = []

    def _measure(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.measured.append((stamp, np.array(msg.effort)))

    def advance(self, seconds: float) -> None:
        """Publish the next grid points for `seconds` and let the simulator take each one."""
        for _ in range(int(round(seconds * RATE))):
            index = self.gen.last_index + 1
            before = self.sim.commands_accepted
            self.gen.publish_at(index)
            t = index / RATE
            self.planned.append((self.gen.origin_ns + int(round(t * 1e9)),
                                 self.gen.core.sample(t).tau[0]))
            assert spin_until(self.executor, lambda: self.sim.commands_accepted > before), \
                'the simulator took no setpoint'

    def tension_errors(self) -> list:
        """Return, per measured state, the worst relative error of its tensions to the plan."""
        planned = dict(self.planned)
        return [np.max(np.abs(effort - planned[stamp]) / planned[stamp])
                for stamp, effort in self.measured if stamp in planned]

    def settle(self) -> None:
        """Deliver what is in flight to the probe."""
        for _ in range(50):
            self.executor.spin_once(timeout_sec=0.005)

    def close(self) -> None:
        self.executor.shutdown()
        for node in (self.gen, self.sim, self.probe):
            node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def loop():
    """Yield a generator and a lockstep simulator, stepped by the test."""
    run = Loop()
    yield run
    run.close()


def _segment_end(loop: Loop) -> float:
    """Seconds from the next grid point to the end of the last finite segment."""
    return loop.gen.core.plan.end_time - (loop.gen.last_index + 1) / RATE


def test_sequence_keeps_cables_taut_and_tracks(loop):
    """start, hold, change_frequency, move_center, stop: no slack, tensions within 10 %."""
    loop.advance(0.2)
    steps = [('start', {'omega': 2.26, **ELLIPSE}), ('change_frequency', {'omega': 2.6}),
             ('move_center', {'center': [0.1, -0.1, 1.4]}), ('stop', {})]
    for kind, values in steps:
        ok, message = loop.client.request(kind, **values)
        assert ok, message
        loop.advance(_segment_end(loop) + 2 * math.pi / 2.6)
    loop.advance(0.5)
    loop.settle()
    stats = loop.sim.stats()
    assert stats['slack_event_count'] == 0, stats['slack_events']
    errors = loop.tension_errors()
    assert len(errors) > 0.9 * len(loop.planned)
    worst = float(np.max(errors))
    assert worst < 0.10, f'worst relative tension error {worst:.3f}'
    assert stats['max_position_error'] < 0.01, stats['max_position_error']
    print(f'closed loop: {len(errors)} setpoints, worst tension error {100 * worst:.1f} %, '
          f'max tracking error {1e3 * stats["max_position_error"]:.2f} mm')


def test_rejected_request_leaves_the_simulated_motion_unchanged(loop):
    """An infeasible change_frequency mid-motion: rejected, the plan and stream unchanged."""
    loop.advance(0.1)
    ok, _ = loop.client.request('start', omega=2.26, **ELLIPSE)
    assert ok
    loop.advance(1.0)
    before = list(loop.gen.core.plan.segments)
    ok, message = loop.client.request('change_frequency', omega=3.5)
    assert not ok and 'outside the admissible range' in message
    assert loop.gen.core.plan.segments == before


def test_stream_gaps_do_not_upset_the_lockstep_simulator(loop):
    """Grid points lost in bursts of up to 100 ms: still no slack, tensions within 10 %."""
    rng = np.random.default_rng(7)
    loop.advance(0.2)
    ok, message = loop.client.request('start', omega=2.26, **ELLIPSE)
    assert ok, message
    end = loop.gen.core.plan.end_time + 2.0
    while loop.gen.last_index / RATE < end:
        if rng.uniform() < 0.02:
            loop.gen.last_index += int(rng.integers(2, 50))  # a stall: these points never go
        loop.advance(1.0 / RATE)
    loop.settle()
    stats = loop.sim.stats()
    assert stats['slack_event_count'] == 0, stats['slack_events']
    errors = loop.tension_errors()
    assert max(errors) < 0.10, max(errors)
