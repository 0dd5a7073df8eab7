"""
``cspr-traj demo``: the paper's experiment (Sec. 7) end to end on the simulated lab robot.

The trajectory generator, the winch simulator and the run recorder run as three processes
(``python -m ...``, the same entry points a user starts), and this process is the client
that calls the generator's services. Separate processes, because in one Python process the
three nodes share one GIL: at 500 Hz the recorder's callbacks and the simulator's physics
starved the setpoint stream (a first single-process version lost setpoints and went slack).
Each node gets the robot file and the control rate; the recorder starts first so it sees the
latched status; every process is stopped with SIGINT (then SIGTERM, SIGKILL) even on failure.
The simulator runs in lockstep, driven by the setpoint stamps, and the generator sends late
points instead of skipping them (``catch_up`` 1 s), so the physics is the same however loaded
the machine is. DDS stays on localhost, on a domain id of the demo's own.

``--hosts`` runs the same sequence split over the three test hosts (``hosts.py``; root only),
the way a real split deployment runs: the simulator on its own clock following
``cable_trajectory``, the fail-safe stream. Lockstep there would make the drive's physics
wait on the network, which no drive does, and the per-period setpoints do not survive a
link that drops; the look-ahead trajectory makes the result independent of the link's and
the machine's delays as lockstep does on one machine.

Sequence: rest, ramp-up to an ellipse that leaves the static workspace, periodic motion,
frequency up, frequency down, back to the middle, a centre shift, ramp-down to rest. Then a
table (duration used, bound, exact minimum, planned and simulated minimum tension, slack
events, tracking error per segment), the bag and the plots. Exit status 1 if any step was
rejected or any cable went slack, 2 on bad input.
"""

import argparse
from contextlib import contextmanager
import math
import os
from pathlib import Path
import random
import sys
import time
from typing import Iterator, List, Optional

import numpy as np

from .core.errors import InvalidInput
from .core.transitions import periodic_range
from .requests import config_dir, load_yaml, parse_request, resolve_path

TOPICS = [
    '/cspr/cable_setpoints:sensor_msgs/msg/JointState',
    '/cspr/reference/position:geometry_msgs/msg/PointStamped',
    '/cspr/reference/velocity:geometry_msgs/msg/TwistStamped',
    '/cspr/reference/acceleration:geometry_msgs/msg/AccelStamped',
    '/cspr/trajectory_generator/status:std_msgs/msg/String',
    '/cspr/trajectory_generator/markers:visualization_msgs/msg/MarkerArray',
    '/cspr/joint_states:sensor_msgs/msg/JointState',
    '/cspr/winch_simulator/end_effector:geometry_msgs/msg/PointStamped',
    '/cspr/winch_simulator/tracking_error:std_msgs/msg/Float64MultiArray',
    '/cspr/winch_simulator/slack_events:std_msgs/msg/String',
    '/diagnostics:diagnostic_msgs/msg/DiagnosticArray',
    # Last, so that the lists other tools take a prefix of (TOPICS[:5]) stay as they were.
    '/cspr/cable_trajectory:trajectory_msgs/msg/JointTrajectory',
]
# --hosts: where each process runs (this process, the client, is the operator in planner).
HOST_OF = {'recorder': 'logger', 'simulator': 'drive', 'generator': 'planner'}
DEMO_KEYS = {'robot', 'ellipse', 'omega_med', 'omega_sup', 'omega_inf', 'shift_center',
             'hold_periods'}


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add the demo subcommand."""
    parser = sub.add_parser('demo', help="run the paper's experiment on the simulated robot")
    parser.add_argument('--out', default='demo_output', help='folder for the bag and plots')
    parser.add_argument('--config', default=None, help='demo YAML (default config/lab_demo.yaml)')
    parser.add_argument('--short', action='store_true', help='hold half a period per step')
    parser.add_argument('--control-rate', type=float, default=500.0, help='setpoint rate [Hz]')
    parser.add_argument('--hosts', action='store_true',
                        help='run across three test hosts (network namespaces; root only)')
    parser.add_argument('--faults', action='store_true',
                        help='wall clock on cable_trajectory, with generator pauses and a kill')
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the demo; return 0 when every step was accepted and no cable went slack."""
    on_hosts = bool(getattr(args, 'hosts', False))
    if on_hosts:
        _check_hosts()
    out = _prepare_out(args.out)
    config = _load_config(args.config)
    _localhost_only()
    robot, ellipse = config['robot'], config['ellipse']
    lo, hi, why = periodic_range(robot, _vectors(ellipse))
    if lo is None:
        raise InvalidInput('ellipse', f'infeasible for this robot: {why}', 'a feasible ellipse')
    omega = {k: lo + config[k] * (hi - lo) for k in ('omega_med', 'omega_sup', 'omega_inf')}
    print(f'demo: ellipse range within the robot limits [{lo:.3f}, {hi:.3f}] rad/s; '
          f'{100 * _outside_fraction(robot, ellipse):.0f} % of it lies outside the static '
          'workspace')
    hold = 0.5 if args.short else float(config['hold_periods'])
    steps = [
        ('start', {'omega': omega['omega_med'], **ellipse.to_dict()}),
        ('change_frequency', {'omega': omega['omega_sup']}),
        ('change_frequency', {'omega': omega['omega_inf']}),
        ('change_frequency', {'omega': omega['omega_med']}),
        ('move_center', {'center': list(config['shift_center'])}),
        ('stop', {}),
    ]
    faults = bool(getattr(args, 'faults', False))
    with _test_hosts(on_hosts) as hosts:
        # Across hosts the drive runs on its own clock, following cable_trajectory (above).
        session = Session(config['robot_file'], out / 'bag', args.control_rate,
                          list(ellipse.center), out, hosts, wall_clock=faults or on_hosts)
        try:
            if faults:
                from .demo_faults import run_with_faults
                failures, outcomes = run_with_faults(session, steps, hold)
            else:
                failures, outcomes = session.run(steps, hold), None
        finally:
            session.close()
    return _report(session, out, failures, outcomes)


def _check_hosts() -> None:
    """Raise InvalidInput (one line, exit 2) where network namespaces cannot be made."""
    from .hosts import namespaces_supported
    ok, why = namespaces_supported()
    if not ok:
        raise InvalidInput('--hosts', why, 'run as root on Linux (ip from iproute2)')


@contextmanager
def _test_hosts(wanted: bool) -> Iterator[Optional[object]]:
    """Yield the three test hosts with this process on planner, or None (one machine)."""
    if not wanted:
        yield None
        return
    from .hosts import as_process_on, made_hosts
    with made_hosts() as hosts, as_process_on(hosts, 'planner', int(os.environ['ROS_DOMAIN_ID'])):
        print(f'demo: on test hosts {hosts.prefix}-*: generator and this client in planner, '
              'simulator in drive (its own clock, following cable_trajectory), recorder in '
              'logger (network namespaces joined by veth links; discovery LOCALHOST + '
              'ROS_STATIC_PEERS, config/fastdds_hosts.xml)', flush=True)
        yield hosts


class Session:
    """The generator, simulator and recorder processes, and the demo's client (a FaultWatch)."""

    def __init__(self, robot_file: str, bag_dir: Path, rate: float, rest: List[float],
                 log_dir: Path, hosts=None, wall_clock: bool = False) -> None:
        """
        Start the recorder, the simulator and the generator, and join their domain.

        Lockstep by default (the simulator stepped by the setpoint stamps); ``wall_clock``:
        the simulator on the wall clock following cable_trajectory (``--faults``, ``--hosts``).
        """
        from .fault_watch import FaultWatch
        from .processes import node_command, Processes
        from .requests import robot_from_file
        self.hosts = hosts
        self.wall_clock = wall_clock
        self.rest = list(rest)
        self.log_dir = log_dir
        self.procs = Processes(str(log_dir))
        self.running: List[str] = []
        rate_arg = ('-p', f'control_rate:={rate}')
        center = ', '.join(f'{float(x):.9f}' for x in rest)
        # The recorder first, so it sees the latched status and the whole stream.
        self._launch('recorder', [sys.executable, '-m', 'cspr_dynamic_traj.cli', 'record',
                                  str(bag_dir), '--topics', *TOPICS])
        # The simulator rests where the generator starts from its first moment. Lockstep
        # follows cable_setpoints by the stamps, and the generator then sends late points
        # instead of skipping them; on the wall clock the drive follows cable_trajectory.
        follow = ('-p', 'command_topic:=cable_trajectory') if wall_clock else \
            ('-p', 'lockstep:=true', '-p', 'command_topic:=cable_setpoints')
        self._launch('simulator', node_command('winch_simulator', robot_file, *rate_arg,
                                               *follow, '-p', f'initial_position:=[{center}]'))
        late = () if wall_clock else ('-p', 'catch_up:=1.0')
        self.generator_command = node_command('trajectory_generator', robot_file, *rate_arg,
                                              '-p', f'rest_position:=[{center}]', *late)
        self._launch('generator', self.generator_command)
        self.watch = FaultWatch(int(os.environ['ROS_DOMAIN_ID']), robot_from_file(robot_file),
                                robot_outputs=wall_clock, trajectories=wall_clock)
        self.node, self.client = self.watch.node, self.watch.client
        self.verdicts: List[tuple] = []

    def _launch(self, name: str, command: List[str]) -> None:
        """Start one process (inside its test host with --hosts)."""
        from .processes import environment
        prefix, env = (), environment()
        if self.hosts is not None:
            host = HOST_OF[name]
            prefix = self.hosts.exec_prefix(host)
            env = self.hosts.env(host, int(os.environ['ROS_DOMAIN_ID']))
        self.procs.start(name, command, env, prefix=prefix)
        if name not in self.running:
            self.running.append(name)

    @property
    def generator(self):
        """Return the generator's process (the last one started)."""
        return self.procs['generator']

    def check_alive(self) -> None:
        """Raise if a node process that should run has died, naming it and its log."""
        self.procs.check_alive(*self.running)

    def run(self, steps: list, hold_periods: float) -> int:
        """Call each step, wait for it to finish plus hold_periods; return the rejections."""
        self.wait_ready()
        failures = 0
        for kind, values in steps:
            if not self.step(kind, values, hold_periods):
                failures += 1
                break
        self.watch.for_seconds(0.5, self.check_alive)
        return failures

    def wait_ready(self) -> None:
        """Wait for the generator's services and its knowing the robot at rest."""
        if not self.client.wait(30.0):
            self.check_alive()
            raise RuntimeError('the generator did not come up within 30 s')
        self._wait_for_simulator()
        self.watch.for_seconds(0.5, self.check_alive)

    def step(self, kind: str, values: dict, hold_periods: float) -> bool:
        """Make one request; on acceptance wait until it ends plus hold_periods periods."""
        self.check_alive()
        ok, message = self.client.request(kind, 60.0, **values)
        summary = message.splitlines()[0] if message else '(no answer)'
        print(f'demo: {kind}: {summary}', flush=True)
        self.verdicts.append((kind, ok, summary))
        if ok:
            self.watch.for_seconds(_busy_seconds(message, hold_periods), self.check_alive)
        return ok

    def _wait_for_simulator(self) -> None:
        """Wait for the simulator's joint_states and for the generator to know the robot."""
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        # The simulator publishes its rest from its first moment; the generator adopts it
        # after a short dwell, and until then refuses to move.
        seen, known = [], []

        def on_diagnostics(msg: DiagnosticArray) -> None:
            known.extend(s for s in msg.status if 'generator' in s.name and any(
                v.key == 'robot_state' and v.value == 'known' for v in s.values))

        subs = [self.node.create_subscription(JointState, '/cspr/joint_states', seen.append,
                                              10),
                self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics,
                                              10)]
        deadline = time.monotonic() + 30.0
        while not (seen and known) and time.monotonic() < deadline:
            self.check_alive()
            self.client.executor.spin_once(timeout_sec=0.1)
        for sub in subs:
            self.node.destroy_subscription(sub)
        if not seen:
            raise RuntimeError('the winch simulator published no joint_states within 30 s')
        if not known:
            raise RuntimeError('the generator did not learn the robot state within 30 s')

    def close(self) -> None:
        """Stop the generator and simulator, then the recorder (it finishes the bag)."""
        try:
            self.procs.stop('generator', 'simulator', 'recorder')
        finally:
            self.watch.close()


def _busy_seconds(message: str, hold_periods: float) -> float:
    """From an accepted verdict: seconds until its segments end, plus hold_periods periods."""
    import yaml
    report = yaml.safe_load(message.split('\n', 1)[1]) if '\n' in message else {}
    segments = [s for s in report.get('segments', []) if s.get('duration')]
    if not segments:
        return 0.5
    last = segments[-1]
    end = last['t_start'] + last['duration']
    omega = last['omega'][1]
    extra = hold_periods * 2 * math.pi / omega if omega > 0 else 0.5
    return max(end - report['requested_at'], 0.0) + extra


def _report(session: Session, out: Path, failures: int, outcomes=None) -> int:
    from .fault_watch import outcome_table
    from .plots import plot_bag, read_run
    bag = out / 'bag'
    run = read_run(bag)
    events = slack_events(bag)
    rows = segment_table(run, events)
    print()
    print(_table(rows))
    tracking = [r['tracking'] for r in rows if r['tracking'] is not None]
    print(f'\nslack events: {len(events)}; max tracking error '
          f'{1e3 * max(tracking, default=0.0):.2f} mm')
    if outcomes is not None:
        print('\nfaults (wall clock, the drive on cable_trajectory):')
        print(outcome_table(outcomes))
    written = plot_bag(bag, out / 'plots')
    print(f'bag: {bag}')
    for path in written:
        print(f'plot: {path}')
    print(f'logs: {", ".join(str(p.log_path) for p in session.procs.started.values())}')
    if failures or events:
        print(f'demo: FAILED ({failures} rejected step(s), {len(events)} slack event(s))')
        return 1
    print('demo: OK: every step accepted, no cable went slack')
    return 0


def slack_events(bag: Path) -> List[dict]:
    """Every slack event the simulator reported, from the bag, t_start in plan time."""
    import yaml
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from .bag.reader import open_bag
    events: dict = {}
    origin = 0.0
    topics = ['/cspr/winch_simulator/slack_events', '/cspr/trajectory_generator/status']
    with open_bag(bag) as recorded:
        for record in recorded.messages(topics):
            data = yaml.safe_load(deserialize_message(record.data, String).data) or []
            if record.topic == topics[1]:
                origin = data.get('origin_stamp_ns', 0) * 1e-9 if isinstance(data, dict) else 0
                continue
            for event in data if isinstance(data, list) else [data]:
                if isinstance(event, dict):
                    events[(event.get('cable'), event.get('t_start'))] = event
    for event in events.values():
        event['t_start'] = float(event.get('t_start', 0.0)) - origin
    return list(events.values())


def segment_table(run, events: List[dict]) -> List[dict]:
    """Per segment: durations, planned and simulated minimum tension, slack, tracking error."""
    measured = run.streams.get('measured')
    reference, actual = run.streams.get('reference'), run.streams.get('actual')
    rows = []
    for seg in run.segments:
        t0 = seg['t_start']
        t1 = t0 + (seg['duration'] if seg.get('duration') else 1.0)
        row = {'kind': seg['kind'], 't_start': t0, 'duration': seg.get('duration'),
               'bound': seg.get('bound'), 'paper': seg.get('bound_paper'),
               'exact': seg.get('exact'),
               'planned_min': seg.get('min_tension'), 'simulated_min': None,
               'slack': sum(1 for e in events if t0 <= e.get('t_start', -1) < t1),
               'tracking': None}
        if measured is not None and 'effort' in measured.values:
            mask = (measured.t >= t0) & (measured.t < t1)
            if np.any(mask):
                row['simulated_min'] = float(np.nanmin(measured.values['effort'][mask]))
        if reference is not None and actual is not None:
            row['tracking'] = _tracking(reference, actual, t0, t1)
        rows.append(row)
    return rows


def _tracking(reference, actual, t0: float, t1: float) -> Optional[float]:
    """Return the largest |actual - reference| in [t0, t1) where there is a reference."""
    mask = (actual.t >= t0) & (actual.t < t1) & _covered(reference.t, actual.t)
    if not np.any(mask):
        return None
    ref = np.column_stack([np.interp(actual.t[mask], reference.t,
                                     reference.values['position'][:, k]) for k in range(3)])
    act = actual.values['position'][mask]
    return float(np.max(np.linalg.norm(act - ref, axis=1)))


def _covered(ref_t: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Return which times t lie between two reference samples at most 3 periods apart."""
    if ref_t.size < 2:
        return np.zeros(t.shape, dtype=bool)
    # A stalled generator (demo --faults) leaves a gap in the reference: across it an
    # interpolated reference is no reference at all.
    period = float(np.median(np.diff(ref_t)))
    k = np.clip(np.searchsorted(ref_t, t), 1, ref_t.size - 1)
    return (t >= ref_t[0]) & (t <= ref_t[-1]) & (ref_t[k] - ref_t[k - 1] <= 3.0 * period)


def _table(rows: List[dict]) -> str:
    def f(x, digits=3):
        return '-' if x is None else f'{x:.{digits}f}'
    head = (f'{"segment":<17}{"t_start":>8}{"used [s]":>10}{"bound":>8}{"paper":>8}{"exact":>8}'
            f'{"plan min N":>12}{"sim min N":>11}{"slack":>7}{"track mm":>10}')
    lines = [head, '-' * len(head)]
    for r in rows:
        lines.append(f'{r["kind"]:<17}{r["t_start"]:>8.2f}{f(r["duration"]):>10}'
                     f'{f(r["bound"]):>8}{f(r["paper"]):>8}{f(r["exact"]):>8}'
                     f'{f(r["planned_min"], 2):>12}'
                     f'{f(r["simulated_min"], 2):>11}{r["slack"]:>7}'
                     f'{f(None if r["tracking"] is None else 1e3 * r["tracking"], 2):>10}')
    return '\n'.join(lines)


def _prepare_out(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / '.cspr_write_test'
        probe.write_text('ok')
        probe.unlink()
    except OSError as err:
        raise InvalidInput('--out', f'cannot write {path} ({err.strerror})',
                           'a writable folder') from None
    if (out / 'bag').exists():
        raise InvalidInput('--out', f'{out / "bag"} exists already',
                           'a folder without an earlier demo bag (remove it, or pick --out)')
    return out


def _load_config(path: Optional[str]) -> dict:
    path = path or os.path.join(config_dir(), 'lab_demo.yaml')
    data = load_yaml(path)
    if not isinstance(data, dict):
        raise InvalidInput(path, 'top level is not a mapping', 'see config/lab_demo.yaml')
    unknown = sorted(set(data) - DEMO_KEYS)
    if unknown:
        raise InvalidInput(unknown[0], 'unknown key', ', '.join(sorted(DEMO_KEYS)))
    base = os.path.dirname(os.path.abspath(path))
    request = parse_request({'robot': data['robot'], 'ellipse': data['ellipse']}, base)
    config = dict(data)
    config.update(robot=request['robot'], ellipse=request['ellipse'],
                  robot_file=resolve_path(data['robot'], base))
    for key in ('omega_med', 'omega_sup', 'omega_inf'):
        value = float(config[key])
        if not 0.0 < value < 1.0:
            raise InvalidInput(key, f'got {value}', 'a fraction of the range in (0, 1)')
    return config


def _vectors(ellipse):
    from .core.coefficients import EllipseVectors
    return EllipseVectors(tuple(ellipse.center), tuple(ellipse.p_dc), tuple(ellipse.p_ds))


def _outside_fraction(robot, ellipse) -> float:
    points = ellipse.position(np.linspace(0.0, 2 * math.pi, 720, endpoint=False))
    return float(np.mean(~robot.in_static_workspace(points)))


def _localhost_only() -> None:
    """DDS stays on this machine, on a domain of the demo's own unless one is set."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    # LOCALHOST still contacts ROS_STATIC_PEERS (other machines): not for the demo.
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))


def main(argv: Optional[List[str]] = None) -> int:
    """Run as ``python -m cspr_dynamic_traj.demo``: ``cspr-traj demo ARGV``."""
    from .command_line import subcommand_main
    return subcommand_main(register_cli, 'demo', argv)


if __name__ == '__main__':
    sys.exit(main())
