"""
The lockstep real-time factor of the ``stream`` section, measured in this process.

As ``test/test_ros_winch_simulator.py`` does: setpoints at the 1000 Hz stamp spacing fed as
fast as a lockstep simulator node takes them, spun by the executor the node processes use.
"""

import math
import os
import time
from typing import Callable

from .common import ELLIPSE, RATE, REST


def lockstep_setpoints(seconds: float) -> list:
    """
    Setpoints of the lab ellipse from rest at the 1000 Hz stamp spacing (direct dynamics).

    As in test/test_ros_winch_simulator.py: the plan (start, hold) sampled at the rate,
    tensions from Newton's law clamped at 0, stamps from t = 1000 s; each one serialised
    JointState (CDR bytes, what the generator publishes).
    """
    import numpy as np
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from ..core import plan as core_plan
    from ..core.dynamics import cable_lengths, cable_rates, tensions
    from ..requests import config_dir, load_request
    from ..ros.messages import stamp
    request = load_request(os.path.join(config_dir(), 'lab_check.yaml'))
    robot, ellipse = request['robot'], request['ellipse']
    plan = core_plan.plan_sequence(robot, ellipse, ELLIPSE['omega'],
                                   [{'start': {}}, {'hold': {'periods': 20}}])
    t = np.arange(0.0, seconds, 1.0 / RATE)
    s = plan.sample(t)
    rho, rate = cable_lengths(robot, s.p), cable_rates(robot, s.p, s.v)
    tau = np.maximum(tensions(robot, s.p, s.a), 0.0)
    out = []
    for k in range(t.size):
        msg = JointState(name=['cable_1', 'cable_2', 'cable_3'])
        msg.header.stamp = stamp(1000 * 10 ** 9 + int(round(t[k] * 1e9)))
        msg.position, msg.velocity, msg.effort = rho[k].tolist(), rate[k].tolist(), \
            tau[k].tolist()
        # Serialised here, as the generator publishes them (CDR bytes): the feeder's own
        # Python-to-C conversion is not the simulator's cost.
        out.append(serialize_message(msg))
    return out


def node_executor_kind() -> str:
    """Return the executor the node processes spin: 'events' if rclpy has it, else 'single'."""
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError:
        return 'single'
    return 'events'


def lockstep_rtf(params_file: str, setpoints: list, executor_kind: str, domain_id: int,
                 window: int = 5) -> dict:
    """
    Return simulated s / wall s of a lockstep simulator fed in this process at full speed.

    At most ``window`` setpoints are in flight (the depth-10 queue drops none). The
    simulator has the stream run's parameters (lab robot, control_rate 1000) plus
    lockstep and a quiet watchdog.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from ..ros.qos import STREAM_QOS
    from ..ros.winch_simulator import WinchSimulatorNode
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    sim = node = executor = None
    # Its start-up lines would interleave with the report.
    rclpy.logging.set_logger_level('cspr.winch_simulator', rclpy.logging.LoggingSeverity.WARN)
    try:
        sim = WinchSimulatorNode(
            context=context, cli_args=['--ros-args', '--params-file', params_file],
            parameter_overrides=[Parameter('lockstep', value=True),
                                 Parameter('initial_position', value=list(REST)),
                                 Parameter('watchdog_periods', value=1e5),
                                 Parameter('control_rate', value=RATE)])
        node = rclpy.create_node('cspr_bench_feeder', namespace='cspr', context=context,
                                 start_parameter_services=False)
        pub = node.create_publisher(JointState, 'cable_setpoints', STREAM_QOS)
        if executor_kind == 'events':
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor(context=context)
        else:
            executor = SingleThreadedExecutor(context=context)
        executor.add_node(sim)
        executor.add_node(node)

        def spin_until(condition: Callable[[], bool], timeout: float) -> None:
            deadline = time.monotonic() + timeout
            while not condition():
                if time.monotonic() > deadline:
                    raise RuntimeError('lockstep simulator: no progress within '
                                       f'{timeout:g} s')
                executor.spin_once(timeout_sec=0.01)

        spin_until(lambda: sim.count_publishers('/cspr/cable_setpoints') >= 1 and
                   pub.get_subscription_count() >= 1, 10.0)
        start = sim.commands_received
        wall, cpu = time.monotonic(), time.process_time()
        for k, msg in enumerate(setpoints):
            pub.publish(msg)
            target = start + k + 1 - window
            if sim.commands_received < target:
                spin_until(lambda: sim.commands_received >= target, 10.0)
        spin_until(lambda: sim.commands_received >= start + len(setpoints), 10.0)
        wall, cpu = time.monotonic() - wall, time.process_time() - cpu
        stats = sim.stats()
        return {'executor': executor_kind, 'sim_time_s': stats['sim_time'], 'wall_s': wall,
                'cpu_s': cpu, 'rtf': stats['sim_time'] / wall,
                'rtf_per_cpu_s': stats['sim_time'] / cpu if cpu > 0 else math.nan,
                'physics_rtf': stats['physics_real_time_factor'],
                'setpoints': stats['commands'],
                'slack_events': stats['slack_event_count']}
    finally:
        if executor is not None:
            executor.shutdown()
        for item in (sim, node):
            if item is not None:
                item.destroy_node()
        rclpy.try_shutdown(context=context)
        rclpy.logging.set_logger_level('cspr.winch_simulator',
                                       rclpy.logging.LoggingSeverity.UNSET)
