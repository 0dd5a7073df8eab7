"""
Cost of the fail-safe stream: one stop tail, one cable_trajectory, the generator's CPU.

Two measurements, for ``cspr-traj bench`` to call (or ``python -m
cspr_dynamic_traj.bench.trajectory [--window S] [--json]``):

* ``costs(robot_file)``, in this process: accepting the lab ellipse (its start and the 37
  verified stops), planning one stop (``core.transitions.stop_segments``, what acceptance
  pays per stop phase), one stop tail (``Generator.stop_tail``, what a message pays: the
  verified stop looked up), building one message (horizon and tail sampled, tail spacing
  checked), its CDR bytes, and one ``publish`` of them to a subscribed topic; with the
  points per message, the tail spacing chosen and the interpolation error it leaves,
  measured apart on a 1 ms grid. Medians over repetitions (the machine is shared).
* ``generator_cpu(robot_file, window_s)``: the generator as a real process at 1 kHz
  (thread mode, lab ellipse started through its service), both ``cable_setpoints`` and
  ``cable_trajectory`` subscribed raw by this process; the generator's CPU over the window
  from ``/proc/<pid>/stat``, with the messages received, the largest gap between
  trajectories as received here and the generator's own count of stream lapses.
"""

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from typing import Callable, Dict, Optional

import numpy as np

from .common import ELLIPSE, new_domain_id, RATE
from .procfs import process_cpu_s
from ..core.transitions import end_state, Options, stop_segments
from ..generator import Generator, request_from_values
from ..interpolation import between
from ..processes import environment, node_command, Process
from ..requests import robot_from_file
from ..stream import TrajectoryStream

HORIZON = 0.5
CPU_TARGET_PERCENT = 30.0


def _median_ms(action: Callable[[int], object], repeats: int) -> float:
    """Return the median wall time of action(k) over repeats calls [ms]."""
    times = []
    for k in range(repeats):
        t0 = time.perf_counter()
        action(k)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _lab_generator(robot_file: str) -> tuple:
    """Return the lab generator running the bench ellipse, and the seconds accepting took."""
    robot = robot_from_file(robot_file)
    gen = Generator(robot, Options(frequency_law='quintic'), ELLIPSE['center'], lead=0.004)
    request = request_from_values(dict(ELLIPSE))
    t0 = time.perf_counter()
    verdict = gen.handle('start', request, 0.0)
    accept_s = time.perf_counter() - t0
    if not verdict.success:
        raise RuntimeError(f'the lab ellipse was refused: {verdict.summary}')
    return gen, accept_s


def costs(robot_file: str, repeats: int = 100,
          domain_id: Optional[int] = None) -> Dict[str, float]:
    """Return the per-tail and per-message costs [ms] and the message figures."""
    gen, accept_s = _lab_generator(robot_file)
    hold = gen.plan.segments[-1]
    period = 2 * math.pi / hold.omega0
    rng = np.random.default_rng(10)
    phases = hold.t_start + 2.0 + rng.uniform(0.0, 5 * period, repeats)
    stream = TrajectoryStream(gen, RATE, HORIZON)
    out = {'accept_start_ms': 1e3 * accept_s}
    out['stop_planning_ms'] = _median_ms(lambda k: stop_segments(
        gen.robot, end_state(hold.with_duration(phases[k] - hold.t_start)), gen.options),
        repeats)
    out['tail_ms'] = _median_ms(lambda k: gen.stop_tail(phases[k]), repeats)
    built = []
    out['build_ms'] = _median_ms(lambda k: built.append(stream.build(phases[k])), repeats)
    encoded = []
    out['encode_ms'] = _median_ms(lambda k: encoded.append(_encode(built[k])), repeats)
    out['publish_ms'] = _publish_ms(encoded, repeats, domain_id or new_domain_id())
    out['message_ms'] = out['build_ms'] + out['encode_ms'] + out['publish_ms']
    points = [m.t.size for m in built]
    out['points_median'] = float(statistics.median(points))
    out['points_max'] = float(max(points))
    out['tail_points_median'] = float(statistics.median(m.t.size - m.tail_from for m in built))
    out['message_bytes_median'] = float(statistics.median(len(b) for b in encoded))
    out['tail_spacing_ms'] = sorted({round(1e3 * m.spacing, 3) for m in built})
    length, tension = zip(*(_interpolation_error(m) for m in built[:20]))
    out['worst_length_error_um'] = 1e6 * max(length)
    out['worst_tension_error_percent'] = 100.0 * max(tension)
    return out


def _encode(m) -> bytes:
    """Return a trajectory's CDR bytes as the node makes them."""
    from ..ros import messages
    t_ns = np.round(m.t * 1e9).astype(np.int64)
    return messages.cable_trajectory(1_700_000_000_000_000_000 + int(t_ns[0]), 'world',
                                     t_ns - t_ns[0], m.rho, m.rho_dot, m.rho_ddot, m.tau)


def _publish_ms(encoded: list, repeats: int, domain_id: int) -> float:
    """Return the median cost of publishing the bytes to a subscribed topic [ms]."""
    import rclpy
    from trajectory_msgs.msg import JointTrajectory

    from ..ros.qos import TRAJECTORY_QOS
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('bench_trajectory', context=context)
    try:
        pub = node.create_publisher(JointTrajectory, 'cable_trajectory', TRAJECTORY_QOS)
        node.create_subscription(JointTrajectory, 'cable_trajectory', lambda data: None,
                                 TRAJECTORY_QOS, raw=True)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        return _median_ms(lambda k: pub.publish(encoded[k % len(encoded)]), repeats)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _interpolation_error(m) -> tuple:
    """Return the worst tail length [m] and relative tension error on a 1 ms grid."""
    tail = slice(m.tail_from - 1, None)
    knots = m.t[tail]
    dense = np.union1d(np.arange(knots[0], knots[-1], 1e-3), knots)
    truth = m.tail.plan.sample(dense)
    got = between(dense, knots, m.rho[tail], m.rho_dot[tail], m.rho_ddot[tail], m.tau[tail])
    return (float(np.max(np.abs(got.position - truth.rho))),
            float(np.max(np.abs(got.effort - truth.tau) / truth.tau)))


def generator_cpu(robot_file: str, window_s: float = 20.0,
                  domain_id: Optional[int] = None) -> Dict[str, float]:
    """Return the generator's CPU [% of a core] at 1 kHz with both topics subscribed."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory
    import yaml

    from ..client import GeneratorClient
    from ..ros.qos import LATCHED_QOS, TRAJECTORY_QOS
    domain = domain_id or new_domain_id()
    rest = ', '.join(f'{x:.1f}' for x in ELLIPSE['center'])
    with tempfile.TemporaryDirectory(prefix='cspr_bench_trajectory_') as log_dir:
        proc = Process('generator', node_command(
            'trajectory_generator', robot_file, '-p', f'control_rate:={RATE}',
            '-p', f'rest_position:=[{rest}]', '-p', 'require_state:=false'),
            environment(domain), log_dir)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        node = rclpy.create_node('bench_trajectory_listener', context=context)
        try:
            arrivals = {'setpoints': [], 'trajectories': []}
            node.create_subscription(JointState, '/cspr/cable_setpoints',
                                     lambda d: arrivals['setpoints'].append(0), 1000, raw=True)
            node.create_subscription(JointTrajectory, '/cspr/cable_trajectory',
                                     lambda d: arrivals['trajectories'].append(
                                         time.monotonic()), TRAJECTORY_QOS, raw=True)
            status = []
            node.create_subscription(String, '/cspr/trajectory_generator/status',
                                     status.append, LATCHED_QOS)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            client = GeneratorClient(node, executor=executor)
            if not client.wait(60.0):
                raise RuntimeError(f'the generator did not come up:\n{proc.log_tail()}')
            ok, message = client.request('start', 30.0, **ELLIPSE)
            if not ok:
                raise RuntimeError(f'the generator refused start: {message.splitlines()[0]}')
            _spin(executor, 3.0)  # into the periodic hold
            for values in arrivals.values():
                values.clear()
            cpu0, wall0 = process_cpu_s(proc.pid), time.monotonic()
            _spin(executor, window_s)
            cpu1, wall1 = process_cpu_s(proc.pid), time.monotonic()
            gaps = np.diff(arrivals['trajectories'])
            stream = yaml.safe_load(status[-1].data)['stream'] if status else {}
            return {'lapses': stream.get('lapses', math.nan),
                    'cpu_percent': 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
                    'window_s': wall1 - wall0, 'setpoints_per_s':
                    len(arrivals['setpoints']) / (wall1 - wall0),
                    'trajectories_per_s': len(arrivals['trajectories']) / (wall1 - wall0),
                    'worst_trajectory_gap_ms': 1e3 * float(gaps.max()) if gaps.size else
                    math.nan, 'target_percent': CPU_TARGET_PERCENT}
        finally:
            proc.stop()
            node.destroy_node()
            rclpy.try_shutdown(context=context)


def _spin(executor, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


def main(argv=None) -> int:
    """Print both measurements; exit 1 if the generator's CPU misses its target."""
    from ..requests import config_dir
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--window', type=float, default=20.0, help='CPU window [s]')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    robot_file = os.path.join(config_dir(), 'lab_robot.yaml')
    report = {'costs': costs(robot_file), 'cpu': generator_cpu(robot_file, args.window)}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for part, figures in report.items():
            for key, value in figures.items():
                text = f'{value:.3f}' if isinstance(value, float) else str(value)
                print(f'{part}.{key}: {text}')
    return 0 if report['cpu']['cpu_percent'] <= CPU_TARGET_PERCENT else 1


if __name__ == '__main__':
    raise SystemExit(main())
