"""
Faults (issue 6 section 2): nodes killed and restarted, racing clients, a 5-minute load run.

Each node runs in a process of its own, started like ``python -m <node>`` from the lab
robot's parameter file; a small probe around the node's own ``main()`` prints its counters
as JSON lines on stdout (the watchdog's trips, the setpoints it published or received).
The test watches over DDS from rclpy contexts of its own, on a domain id of its own,
localhost only, and spins them in bounded ``spin_once`` loops; processes are polled with
deadlines. Every measured figure is printed (``pytest -s``); msg_docs/reliability.md
collects them.
"""

from contextlib import contextmanager
import math
import os
from pathlib import Path
import random
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Callable, List, NamedTuple, Optional

from conftest import child_env, new_domain_id, spin_until
from cspr_dynamic_traj.bag.reader import deserialize, open_bag
from cspr_dynamic_traj.bag.repair import repair_bag
from cspr_dynamic_traj.bag.yamlio import load as yaml_load
from cspr_dynamic_traj.client import GeneratorClient
from cspr_dynamic_traj.demo import TOPICS as DEMO_TOPICS
from cspr_dynamic_traj.generator import request_from_values
from cspr_dynamic_traj.processes import die_with_parent
from cspr_dynamic_traj.requests import robot_from_file
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
import live_nodes
from live_nodes import Proc
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
import yaml

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FILE = str(ROOT / 'config' / 'lab_robot.yaml')
SHORT_LEASE = str(ROOT / 'config' / 'fastdds_short_lease.xml')
NS = 1_000_000_000
OMEGA = 2.26
# Inside the static workspace all the way round: a robot stopped anywhere on it can rest.
SMALL = {'center': [0.0, 0.0, 1.5], 'amplitude': [0.3, 0.3, 0.1],
         'phase': [0.0, math.pi / 2, 0.6]}
# The demo's ellipse: its -x side leaves the static workspace.
LAB = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
       'phase': [0.0, math.pi / 2, 0.6]}
REST = ['-p', 'rest_position:=[0.0, 0.0, 1.5]']
SETPOINTS = '/cspr/cable_setpoints'

# On SIGUSR1 a process holds its GIL, as a starved callback would be held. The DDS threads go
# on receiving meanwhile, so its reader queues grow to a backlog on purpose.
HOLD_S = 0.5  # half the 1 s that the 1 kHz queues (depth 1000) hold: nothing is dropped
HOLD = rf"""
import signal
import sys
import time


def hold(signum, frame):
    end = time.monotonic() + {HOLD_S}
    while time.monotonic() < end:
        pass


signal.signal(signal.SIGUSR1, hold)
"""

# Runs a node's main() and reports its counters; argv: kind, then the node's ROS arguments.
PROBE = HOLD + r'''
import atexit, json, sys, time
from array import array
kind = sys.argv[1]
nodes = []


def say(**data):
    print(json.dumps(data), flush=True)


class Runs:
    """Published grid indices as runs (first, count), in arrays: 16 bytes a skip."""

    def __init__(self):
        self.first, self.count, self.last = array('q'), array('q'), None

    def add(self, index):
        if self.last is not None and index == self.last + 1:
            self.count[-1] += 1
        else:
            self.first.append(index)
            self.count.append(1)
        self.last = index


class Seen:
    """Received setpoints: how many, first and last stamp (constant memory)."""

    def __init__(self):
        self.count, self.first, self.last = 0, None, None

    def add(self, stamp):
        self.count += 1
        self.first = stamp if self.first is None else self.first
        self.last = stamp


if kind == 'simulator':
    from cspr_dynamic_traj.ros import winch_simulator as module
    cls = module.WinchSimulatorNode
    change, take = cls._on_watchdog_change, cls._on_setpoint

    def on_change(self, what):
        dog = self._watchdog
        say(event='watchdog', tripped=dog.tripped, last_feed_ns=dog.last_feed_ns,
            tripped_at_ns=dog.tripped_at_ns, period_ns=self._period_ns)
        change(self, what)

    def on_setpoint(self, msg):
        self._probe_seen.add(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        take(self, msg)
    cls._on_watchdog_change, cls._on_setpoint = on_change, on_setpoint
    tick = cls._tick_setpoints

    def on_tick(self):
        # A tick 50 ms after the one before: the simulator itself did not run (starved, or
        # its own publish blocked); the physics was at sim_ns when it stopped.
        now = time.monotonic_ns()
        last, self._probe_tick = getattr(self, '_probe_tick', None), now
        if last is not None and now - last > 50_000_000:
            say(event='stall', gap_ns=now - last, sim_ns=self.drive.sim_time_ns,
                back_ns=time.time_ns())
        tick(self)
    cls._tick_setpoints = on_tick

    def final(node):
        seen = node._probe_seen
        return {'received': seen.count, 'first_stamp': seen.first, 'last_stamp': seen.last,
                'accepted': node.commands_accepted, 'watchdog_trips': node.watchdog_trips}
else:
    from cspr_dynamic_traj.ros import trajectory_generator as module
    cls = module.TrajectoryGenerator
    send = cls.setpoint

    def setpoint(self, index, row):
        # Stream.step hands every grid point it sends to the node's setpoint().
        self._probe_runs.add(index)
        send(self, index, row)
    cls.setpoint = setpoint

    def final(node):
        runs = node._probe_runs
        return {'published': node.published, 'origin_ns': node.origin_ns, 'rate': node.rate,
                'skip_events': node.late, 'run_first': list(runs.first),
                'run_count': list(runs.count), **node.stream.lateness.to_dict()}
init = cls.__init__


def probe_init(self, *args, **kwargs):
    # Before __init__: the stream thread may publish, a callback may run, before it returns.
    self._probe_runs, self._probe_seen = Runs(), Seen()
    init(self, *args, **kwargs)
    nodes.append(self)
    say(event='up')


cls.__init__ = probe_init
atexit.register(lambda: nodes and say(event='exit', **final(nodes[0])))
sys.exit(module.main(sys.argv[1:]))
'''

# A second subscriber of cable_setpoints, as a monitoring tool would be (default depth 10).
LISTENER = r"""
import json
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('setpoint_listener')
seen = {'received': 0, 'first_stamp': None, 'last_stamp': None}


def on_setpoint(msg):
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    seen['received'] += 1
    if seen['first_stamp'] is None:
        seen['first_stamp'] = stamp
    seen['last_stamp'] = stamp


node.create_subscription(JointState, '/cspr/cable_setpoints', on_setpoint,
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
# A second subscriber as a user would write one, on the executor the package's nodes spin.
executor = EventsExecutor()
executor.add_node(node)
print(json.dumps({'event': 'up'}), flush=True)
try:
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print(json.dumps({'event': 'exit', **seen}), flush=True)
"""

# The recorder core at full speed with small chunks: a kill lands anywhere in the cycle.
CORE_RECORDER = live_nodes.core_recorder(0.02)

TOPICS = DEMO_TOPICS  # the demo's recording: the load test records what a run records

# `cspr-traj record` that holds its GIL on SIGUSR1 (HOLD, as PROBE does for the nodes).
HELD_RECORDER = HOLD + r"""
from cspr_dynamic_traj import cli
sys.exit(cli.main(sys.argv[1:]))
"""


def _domain() -> int:
    return new_domain_id()


def _env(domain: int, short_lease: bool = False) -> dict:
    if short_lease:
        return child_env(domain, FASTRTPS_DEFAULT_PROFILES_FILE=SHORT_LEASE)
    return child_env(domain)


def _start(name: str, args: List[str], env: dict, log_dir: Path) -> Proc:
    """Start a process: JSON events from its stdout (a reader thread), stderr into a log."""
    return live_nodes.start(name, args, env, log_dir, stdout='lines')


def _node(kind: str, domain: int, log_dir: Path, *ros_args: str,
          short_lease: bool = False) -> Proc:
    if kind == 'simulator':
        # These faults are the setpoint stream's; the simulator rests where REST says.
        ros_args = ('-p', 'command_topic:=cable_setpoints',
                    '-p', 'initial_position:=[0.0, 0.0, 1.5]', *ros_args)
    args = [sys.executable, '-c', PROBE, kind, '--ros-args', '--params-file', ROBOT_FILE,
            *ros_args]
    proc = _start(kind, args, _env(domain, short_lease), log_dir)
    proc.wait_for(lambda: proc.event('up'), 60, 'node start-up')
    return proc


class Status(NamedTuple):
    """One DiagnosticStatus as received: arrival and stamp [ns], who, level, text, values."""

    arrival_ns: int
    stamp_ns: int
    name: str
    level: int
    message: str
    values: dict


class Observer:
    """The test's own participant: /diagnostics and ad-hoc subscriptions, bounded spinning."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('fault_observer', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.statuses: List[Status] = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.time_ns()
        stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        for s in msg.status:
            level = s.level[0] if isinstance(s.level, (bytes, bytearray)) else int(s.level)
            self.statuses.append(Status(now, stamp, s.name, level, s.message,
                                        {kv.key: kv.value for kv in s.values}))

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``condition`` holds or ``timeout`` seconds passed; return it."""
        return spin_until(self.executor, condition, timeout, step=0.02)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds``."""
        self.spin_until(lambda: False, seconds)

    def find(self, who: str, test: Callable[[Status], bool] = lambda s: True,
             since_ns: int = 0) -> List[Status]:
        """Return the statuses of ``who`` (part of the name) stamped after ``since_ns``."""
        return [s for s in self.statuses if who in s.name and s.stamp_ns >= since_ns and test(s)]

    def latest(self, who: str, since_ns: int = 0) -> Optional[Status]:
        """Return the last status of ``who`` stamped after ``since_ns``."""
        found = self.find(who, since_ns=since_ns)
        return found[-1] if found else None

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@contextmanager
def operator(domain: int):
    """Yield a client on a fresh participant (as ``cspr-traj call`` is): no stale peers."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('fault_operator', context=context)
    try:
        client = GeneratorClient(node)
        assert client.wait(30.0), "the generator's services did not come up within 30 s"
        yield client
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def _stop_all(*procs: Optional[Proc]) -> None:
    for proc in procs:
        if proc is not None:
            proc.stop()


# ---------------------------------------------------------------------------------- fault 1

def _adopted_point(detail: str) -> np.ndarray:
    numbers = re.search(r'\[([^\]]+)\]', detail).group(1)
    return np.array([float(x) for x in numbers.split(',')])


@pytest.mark.slow
@pytest.mark.parametrize('case', ['settles', 'swings'])
def test_generator_killed_mid_motion_restarts_at_rest(tmp_path, case):
    """
    SIGKILL the generator mid-motion next to a wall-clock simulator, then restart it.

    The simulator's watchdog flags the silent stream; the restarted generator streams
    nothing and refuses start until the robot's state is known: it adopts the robot once
    it rests (settles: killed on a small ellipse) or reports 'unsafe' while it still
    swings (swings: killed where the lab ellipse leaves the static workspace).
    """
    domain = _domain()
    robot = robot_from_file(ROBOT_FILE)
    observer = Observer(domain)
    sim = gen = None
    try:
        sim = _node('simulator', domain, tmp_path)
        gen = _node('generator', domain, tmp_path, *REST)
        assert observer.spin_until(lambda: observer.find(
            'winch_simulator', lambda s: s.values.get('state') == 'running'), 40), \
            f'the simulator never started; {sim.log_tail()}'
        ellipse = SMALL if case == 'settles' else LAB
        references = []
        sub = observer.node.create_subscription(
            PointStamped, '/cspr/reference/position',
            lambda m: references.append((m.point.x, m.point.y, m.point.z)), 10)
        started_ns = time.time_ns()
        with operator(domain) as client:
            ok, message = client.request('start', omega=OMEGA, **ellipse)
        assert ok, message
        # Past the ramp-up (0.74 s): the generator reports the periodic motion, on the ellipse.
        assert observer.spin_until(lambda: references and observer.find(
            'trajectory_generator', lambda s: s.values.get('phase') == 'PERIODIC',
            started_ns), 30), f'the generator never reached PERIODIC; {gen.log_tail()}'
        if case == 'swings':
            assert observer.spin_until(lambda: references and not bool(
                robot.in_static_workspace(np.array(references[-1]))), 10)
        observer.node.destroy_subscription(sub)
        killed_ns = gen.kill()
        killed_at = np.round(references[-1], 3).tolist()

        # The watchdog: the simulator's own record of the trip, and /diagnostics.
        assert observer.spin_until(lambda: observer.find(
            'winch_simulator', lambda s: s.values.get('watchdog') == 'tripped', killed_ns), 5)
        error = observer.find('winch_simulator',
                              lambda s: s.values.get('watchdog') == 'tripped', killed_ns)[0]
        assert error.level == 2 and error.message == 'setpoint stream lost'
        # The probe's line is printed before the ERROR, but read by a thread: wait for it.
        assert observer.spin_until(lambda: any(e['tripped'] for e in sim.event('watchdog')),
                                   5), f'no watchdog trip on stdout; {sim.log_tail()}'
        trip = [e for e in sim.event('watchdog') if e['tripped']][-1]
        period = trip['period_ns']
        detect_ms = (trip['tripped_at_ns'] - killed_ns) * 1e-6
        after_last = (trip['tripped_at_ns'] - trip['last_feed_ns']) / period
        print(f'\nfault 1 ({case}): generator killed at {killed_at} m (reference); watchdog '
              f'tripped {detect_ms:.1f} ms = {detect_ms * 1e6 / period:.1f} periods after the '
              f'kill, {after_last:.1f} periods after the last setpoint it processed '
              f'({(trip["last_feed_ns"] - killed_ns) * 1e-6:+.1f} ms from the kill); ERROR on '
              f'/diagnostics stamped {(error.stamp_ns - killed_ns) * 1e-6:.1f} ms, received '
              f'{(error.arrival_ns - killed_ns) * 1e-6:.1f} ms after the kill; '
              f'load {os.getloadavg()[0]:.1f}')
        # The contract: watchdog_periods (5) after the last setpoint, at the next tick, one
        # tick later if that tick was itself late; 50 ms for this busy VM's scheduling. A
        # drive that was not running cannot trip: then at its first tick back (the kill of
        # the generator held the simulator's joint_states publish 0.35-1.0 s now and then).
        due = trip['last_feed_ns'] + 5 * period  # when the watchdog was due on the physics
        stalls = [e for e in sim.event('stall')
                  if e['sim_ns'] <= due <= e['sim_ns'] + e['gap_ns']]
        if stalls:
            back = (trip['tripped_at_ns'] - stalls[-1]['sim_ns'] - stalls[-1]['gap_ns']) / period
            print(f'fault 1 ({case}): the simulator itself did not run for '
                  f'{stalls[-1]["gap_ns"] * 1e-9:.3f} s when its watchdog was due; it tripped '
                  f'{back:+.1f} periods from its first tick back')
            assert back <= 2 + 50e6 / period
            # ... and its ERROR from that tick on, not within 1 s of the kill.
            assert (error.stamp_ns - stalls[-1]['back_ns']) * 1e-9 < 0.2
        else:
            assert after_last <= 5 + 2 + 50e6 / period
            assert (error.stamp_ns - killed_ns) * 1e-9 < 1.0

        # Restart, as an operator would: same parameters. A start at once is refused.
        restart_ns = time.time_ns()
        gen = _node('generator', domain, tmp_path, *REST)
        positions = []
        observer.node.create_subscription(
            PointStamped, '/cspr/winch_simulator/end_effector', lambda m: positions.append(
                (m.header.stamp.sec * NS + m.header.stamp.nanosec, m.point.x, m.point.y,
                 m.point.z)), 100)
        with operator(domain) as client:
            up_s = (time.time_ns() - restart_ns) * 1e-9
            ok, early = client.request('start', omega=OMEGA, **SMALL)
            early_s = (time.time_ns() - restart_ns) * 1e-9
            assert not ok and 'refusing to move' in early, early
            print(f'fault 1 ({case}): restarted generator up after {up_s:.1f} s; start at '
                  f'{early_s:.1f} s refused: {early.splitlines()[0]}')

            def known() -> bool:
                return bool(observer.find('trajectory_generator',
                                          lambda s: s.values.get('robot_state') == 'known',
                                          restart_ns))
            observer.spin_until(known, 30.0 if case == 'settles' else 15.0)
            states = observer.find('trajectory_generator', since_ns=restart_ns)
            assert states, 'no diagnostics from the restarted generator'
            waiting = [s for s in states if s.values['robot_state'] != 'known']
            # Nothing went out while the state was not known: the watchdog stayed tripped.
            assert all(s.values['setpoints_published'] == '0' for s in waiting), waiting[-1]
            resumed = [e for e in sim.event('watchdog') if not e['tripped'] and
                       e['last_feed_ns'] > killed_ns]
            seen = [(round((s.stamp_ns - restart_ns) * 1e-9, 1), s.values['robot_state'],
                     s.values['robot_state_detail'][:60]) for s in waiting[::3]]
            print(f'fault 1 ({case}): states while waiting (every 3rd report): {seen}')
            if case == 'swings':
                assert any(s.values['robot_state'] == 'unsafe' and 'moves' in
                           s.values['robot_state_detail'] for s in waiting)
            if not known():
                last = states[-1]
                assert case == 'swings' and last.values['robot_state'] == 'unsafe'
                assert not resumed
                ok, again = client.request('start', omega=OMEGA, **SMALL)
                assert not ok and 'unsafe' in again and 'refusing to move' in again, again
                print(f'fault 1 ({case}): still unsafe after '
                      f'{(last.stamp_ns - restart_ns) * 1e-9:.1f} s, streamed nothing; start '
                      f'refused again: {again.splitlines()[0]}')
                return
            adopted = observer.find('trajectory_generator',
                                    lambda s: s.values.get('robot_state') == 'known',
                                    restart_ns)[0]
            detail = adopted.values['robot_state_detail']
            assert detail.startswith('adopted the robot at rest'), detail
            point = _adopted_point(detail)
            # Held where it rested: no jump when the new generator's setpoints take over.
            assert observer.spin_until(lambda: positions and positions[-1][0] >=
                                       adopted.stamp_ns + 1.0 * NS, 10), \
                'no end-effector position 1 s after the adoption'
            around = np.array([p[1:] for p in positions
                               if abs(p[0] - adopted.stamp_ns) < 1.0 * NS])
            drift = float(np.max(np.linalg.norm(around - point, axis=1)))
            print(f'fault 1 ({case}): adopted at {point.tolist()} m '
                  f'{(adopted.stamp_ns - restart_ns) * 1e-9:.1f} s after the restart; end '
                  f'effector within {1e3 * drift:.1f} mm of it for +-1 s')
            assert drift < 0.015
            ok, message = client.request('start', omega=OMEGA, **{**SMALL,
                                                                  'center': point.tolist()})
            if 'below tension_min' in detail:
                # It swung to rest where a cable holds less than the preload: held there,
                # and every start refused, saying why (seen once: cable 3 at 1.40 N).
                assert any('[WARN]' in line and 'below tension_min' in line
                           for line in gen.log_text().splitlines()), gen.log_tail()
                assert not ok and 'below tension_min' in message, message
                print(f'fault 1 ({case}): {detail}; start refused: {message.splitlines()[0]}')
            else:
                assert ok, message
            assert observer.spin_until(lambda: observer.find(
                'winch_simulator', lambda s: s.values.get('watchdog') == 'ok',
                adopted.stamp_ns), 5), "the simulator's watchdog did not clear"
    finally:
        _stop_all(gen, sim)
        observer.close()


# ---------------------------------------------------------------------------------- fault 2

def _complete_chunk_messages(mcap_file: Path) -> int:
    """Count the messages of the complete chunks with mcap's own stream reader."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    count = 0
    with open(mcap_file, 'rb') as stream:
        try:
            # A chunk's messages come out only once the whole chunk record was read.
            for record in StreamReader(stream, skip_magic=False).records:
                count += isinstance(record, Message)
        except Exception:  # the cut: the record the kill interrupted
            pass
    return count


def _metadata(directory: Path) -> dict:
    info = yaml_load((directory / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {'total': int(info['message_count']),
            'topics': {t['topic_metadata']['name']: int(t['message_count'])
                       for t in info['topics_with_message_count']}}


def _metadata_total(directory: Path) -> int:
    try:
        return _metadata(directory)['total']
    except (OSError, KeyError, TypeError, ValueError):
        return -1  # not written yet


def _rosbags_counts(directory: Path) -> dict:
    from rosbags.rosbag2 import Reader
    with Reader(directory) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


@pytest.mark.slow
def test_recorder_sigkill_at_random_moments_then_sigint(tmp_path):
    """
    SIGKILL the recorder at 24 seeded random moments, SIGINT it at 8 more.

    Killed: the bag reads back (our reader) exactly up to its last complete chunk, every
    message in order, metadata.yaml valid and counting no more than that; repair_bag makes
    a bag rosbags reads. Interrupted: a finished bag, rosbags counts equal metadata.yaml's.
    """
    rng = random.Random(20250602)
    env = _env(_domain())
    started = time.monotonic()
    read_back, lost = [], []
    for k in range(24):
        out = tmp_path / f'killed_{k}'
        proc = subprocess.Popen([sys.executable, '-c', CORE_RECORDER, str(out)], env=env,
                                preexec_fn=die_with_parent,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip() == 'ready', proc.stderr.read()
            time.sleep(rng.uniform(0.0, 0.5))  # a random moment of the recording
        finally:
            proc.kill()
            proc.communicate(timeout=10)
        assert proc.returncode == -signal.SIGKILL
        complete = _complete_chunk_messages(next(out.glob('*.mcap')))
        in_metadata = _metadata(out)['total']
        with open_bag(out) as bag:
            positions = [deserialize(m.type, m.data).position[0] for m in bag.messages()]
            assert not bag.indexed
        assert len(positions) == complete >= in_metadata >= 0
        assert positions == [float(i) for i in range(len(positions))]
        repaired = tmp_path / f'repaired_{k}'
        assert repair_bag(out, repaired) == complete
        assert sum(_rosbags_counts(repaired).values()) == complete
        read_back.append(complete)
        lost.append(complete - in_metadata)
    kill_s = time.monotonic() - started
    print(f'\nfault 2: 24 SIGKILLs in {kill_s:.1f} s: read back {min(read_back)}-'
          f"{max(read_back)} messages per bag (all of each bag's complete chunks, in order); "
          f'metadata.yaml behind the complete chunks by {max(lost)} messages at most '
          f'(a kill between chunk and metadata rewrite); 24/24 repaired bags open in rosbags')
    finished = []
    for k in range(8):
        out = tmp_path / f'stopped_{k}'
        proc = subprocess.Popen([sys.executable, '-c', CORE_RECORDER, str(out)], env=env,
                                preexec_fn=die_with_parent,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == 'ready'
        time.sleep(rng.uniform(0.0, 0.5))
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=20)
        assert proc.returncode == 0, stderr
        written = int(stdout.split()[-1])
        meta = _metadata(out)
        assert meta['total'] == written == sum(_rosbags_counts(out).values())
        assert _rosbags_counts(out) == meta['topics']
        with open_bag(out) as bag:
            assert bag.indexed and not bag.truncated and bag.message_count == written
        finished.append(written)
    print(f'fault 2: 8 SIGINTs: every bag finished, rosbags counts = metadata.yaml '
          f'({min(finished)}-{max(finished)} messages); all in {time.monotonic() - started:.1f} s')


@pytest.mark.slow
def test_run_recorder_node_sigkill_and_sigint_on_a_live_stream(tmp_path):
    """The ROS recorder node on a live 500 Hz generator: 4 SIGKILLs and 2 SIGINTs, seeded."""
    rng = random.Random(6)
    domain = _domain()
    env = _env(domain)
    gen = _node('generator', domain, tmp_path, *REST, '-p', 'require_state:=false')
    try:
        for k in range(6):
            out = tmp_path / f'ros_{k}'
            rec = _start('recorder', [sys.executable, '-m', 'cspr_dynamic_traj.cli',
                                      'record', str(out), '--topics', *TOPICS[:5]],
                         env, tmp_path)
            # Data flows: the first chunk (1 s) is in; then a random moment of the next ones.
            rec.wait_for(lambda: _metadata_total(out) > 0, 30, 'a first complete chunk')
            time.sleep(rng.uniform(0.0, 2.0))
            if k < 4:
                rec.kill()
                rec.stop()
                complete = _complete_chunk_messages(next(out.glob('*.mcap')))
                with open_bag(out) as bag:
                    counts = {t: i.count for t, i in bag.topics.items()}
                    stamps = [struct.unpack_from('<iI', m.data, 4) for m in bag.messages()
                              if m.topic == SETPOINTS]
                assert sum(counts.values()) == complete >= _metadata(out)['total']
                assert stamps == sorted(stamps)
                repaired = tmp_path / f'ros_repaired_{k}'
                assert repair_bag(out, repaired) == complete
                assert _rosbags_counts(repaired) == counts
                print(f'fault 2 (node): SIGKILL {k + 1}: {complete} messages in complete '
                      f'chunks read back and repaired ({counts.get(SETPOINTS, 0)} setpoints)')
            else:
                assert rec.stop(signal.SIGINT) == 0, rec.log_tail()
                meta = _metadata(out)
                assert _rosbags_counts(out) == meta['topics'], (_rosbags_counts(out), meta)
                assert sum(meta['topics'].values()) == meta['total']
                print(f'fault 2 (node): SIGINT: finished bag, {meta["total"]} messages, '
                      'rosbags counts = metadata.yaml')
    finally:
        _stop_all(gen)


# ---------------------------------------------------------------------------------- fault 3

@pytest.mark.slow
def test_simulator_killed_generator_warns_then_clears(tmp_path):
    """SIGKILL the simulator: the generator's WARN within ~2 s; a new simulator clears it."""
    domain = _domain()
    observer = Observer(domain)
    sim = gen = None
    try:
        # Every node with the 1 s DDS lease (config/fastdds_short_lease.xml): the default
        # 20 s lease keeps a killed subscriber matched for 20 s.
        sim = _node('simulator', domain, tmp_path, short_lease=True)
        gen = _node('generator', domain, tmp_path, *REST, short_lease=True)

        def streaming(since_ns: int = 0) -> bool:
            return bool(observer.find('trajectory_generator', lambda s: s.level == 0 and
                                      s.values['subscribers'] == '1', since_ns))
        assert observer.spin_until(streaming, 40)
        killed_ns = sim.kill()
        warned = observer.spin_until(lambda: observer.find(
            'trajectory_generator', lambda s: s.level == 1, killed_ns), 25)
        assert warned, 'the generator never said it lost its subscriber'
        warn = observer.find('trajectory_generator', lambda s: s.level == 1, killed_ns)[0]
        assert warn.message == 'cable_setpoints lost its subscriber'
        assert warn.values['subscribers'] == '0'
        warn_s = (warn.stamp_ns - killed_ns) * 1e-9
        restart_ns = time.time_ns()
        sim = _node('simulator', domain, tmp_path, short_lease=True)
        assert observer.spin_until(lambda: streaming(restart_ns), 20)
        clear = observer.find('trajectory_generator', lambda s: s.level == 0, restart_ns)[0]
        print(f"\nfault 3: generator WARN '{warn.message}' stamped {warn_s:.2f} s after the "
              f'SIGKILL (received {(warn.arrival_ns - killed_ns) * 1e-9:.2f} s); OK again '
              f'{(clear.stamp_ns - restart_ns) * 1e-9:.2f} s after the new simulator was '
              'started')
        assert warn_s < 3.0
    finally:
        _stop_all(gen, sim)
        observer.close()


# ---------------------------------------------------------------------------------- fault 4

CLIENT_A = {'center': [0.0, 0.0, 1.5], 'amplitude': [0.3, 0.3, 0.1],
            'phase': [0.0, math.pi / 2, 0.6], 'omega': 2.26}
CLIENT_B = {'center': [0.05, -0.05, 1.45], 'amplitude': [0.25, 0.2, 0.05],
            'phase': [0.3, 1.2, 0.0], 'omega': 2.0}


def test_two_clients_race_request_and_trigger():
    """
    Two clients, each its own participant and thread, set request.* and trigger at once.

    60 rounds: 40 of check, 20 of start (then stop). Every verdict must be computed from
    one client's full request, never from a mix of the two.
    """
    from cspr_dynamic_traj.ros.trajectory_generator import TrajectoryGenerator
    from rclpy.parameter import Parameter
    domain = _domain()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    robot_params = yaml.safe_load(open(ROBOT_FILE))['/**']['ros__parameters']
    overrides = [Parameter(k, value=v) for k, v in robot_params.items()
                 if k not in ('cable_ea', 'cable_damping')]
    gen = TrajectoryGenerator(context=context, parameter_overrides=overrides + [
        Parameter('stream_mode', value='manual'), Parameter('require_state', value=False),
        Parameter('rest_position', value=[0.0, 0.0, 1.5])])
    node = rclpy.create_node('race_referee', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(gen)
    executor.add_node(node)
    referee = GeneratorClient(node, executor=executor)
    rng = random.Random(4)
    kinds = ['check'] * 40 + ['start'] * 20
    rng.shuffle(kinds)
    requests = {'A': CLIENT_A, 'B': CLIENT_B}
    mixes = {'A ellipse, B omega': {**CLIENT_A, 'omega': CLIENT_B['omega']},
             'B ellipse, A omega': {**CLIENT_B, 'omega': CLIENT_A['omega']}}
    checks = {name: gen.core.check(request_from_values(v)).message
              for name, v in {**requests, **mixes}.items()}
    assert len(set(checks.values())) == 4, 'the mixes must be told apart from A and B'
    barrier = threading.Barrier(3)
    results: dict = {}
    failures: List[str] = []

    def racer(name: str) -> None:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        racer_node = rclpy.create_node(f'racer_{name}', context=ctx)
        try:
            client = GeneratorClient(racer_node)
            if not client.wait(30.0):
                failures.append(f'{name}: no generator')
            for k, kind in enumerate(kinds):
                barrier.wait(60)
                time.sleep(rng.uniform(0.0, 0.002))
                ok, reason = client.set_request(**requests[name])
                results[(k, name)] = client.trigger(kind) if ok else (False, reason)
        except Exception as err:  # reported by the main thread
            failures.append(f'{name}: {err!r}')
            barrier.abort()
        finally:
            racer_node.destroy_node()
            rclpy.shutdown(context=ctx)

    threads = [threading.Thread(target=racer, args=(n,), daemon=True) for n in requests]
    own = other = 0
    try:
        for t in threads:
            t.start()
        for k, kind in enumerate(kinds):
            barrier.wait(60)
            done = spin_until(executor, lambda: all((k, n) in results for n in requests), 30)
            assert done, failures
            verdicts = {n: results[(k, n)] for n in requests}
            if kind == 'check':
                for name, (ok, message) in verdicts.items():
                    match = [m for m, text in checks.items() if text == message]
                    assert match and match[0] in requests, (kind, name, message[:300])
                    own, other = own + (match[0] == name), other + (match[0] != name)
                continue
            accepted = [(n, m) for n, (ok, m) in verdicts.items() if ok]
            assert len(accepted) == 1, verdicts
            name, message = accepted[0]
            report = yaml.safe_load(message.split('\n', 1)[1])
            start = [s for s in report['segments'] if s['kind'] == 'start'][0]
            matches = [n for n, v in requests.items() if _plans(start, v)]
            assert len(matches) == 1, (start, message[:300])
            own, other = own + (matches[0] == name), other + (matches[0] != name)
            rejected = [m for n, (ok, m) in verdicts.items() if not ok][0]
            assert 'already moving' in rejected or 'pending' in rejected, rejected
            _fast_forward(gen)
            ok, message = referee.request('stop')
            assert ok, message
            _fast_forward(gen)
        for t in threads:
            t.join(30)
    finally:
        barrier.abort()
        executor.shutdown()
        gen.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert not failures, failures
    print(f'\nfault 4: {len(kinds)} rounds x 2 clients ({kinds.count("check")} check, '
          f'{kinds.count("start")} start): every verdict from one full request, none mixed; '
          f"{own} on the caller's own request, {other} on the other client's (it set "
          "request.* between the caller's set and trigger)")


def _plans(segment: dict, values: dict) -> bool:
    ellipse = request_from_values(values).ellipse
    return (abs(segment['omega'][1] - values['omega']) < 1e-12 and
            np.allclose(segment['center'][1], values['center'], atol=1e-12) and
            np.allclose(segment['p_dc'], ellipse.p_dc, atol=1e-12) and
            np.allclose(segment['p_ds'], ellipse.p_ds, atol=1e-12))


def _fast_forward(gen) -> None:
    """Manual stream: jump the plan time past the end of every finite segment."""
    end = gen.core.plan.end_time
    gen.publish_at(max(gen.last_index + 1, int(math.ceil((end + 0.05) * gen.rate))))


# ---------------------------------------------------------------------------------- fault 5

def _rss_mib(pid: int) -> float:
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise AssertionError(f'no VmRSS for {pid}')


def _cpu_s(pid: int) -> float:
    """Return the user + system CPU time of a process so far [s]."""
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Published:
    """The generator's published grid indices, as runs (first index, count)."""

    def __init__(self, first: list, count: list) -> None:
        self.first, self.count = np.array(first), np.array(count)
        self.last = self.first + self.count - 1

    def between(self, lo: int, hi: int) -> int:
        """Return how many indices in [lo, hi] were published."""
        overlap = np.minimum(self.last, hi) - np.maximum(self.first, lo) + 1
        return int(np.clip(overlap, 0, None).sum())


def _theil_sen(x: np.ndarray, y: np.ndarray) -> float:
    """Return the median of the slopes between every two points (robust to a few steps)."""
    i, j = np.triu_indices(len(x), 1)
    return float(np.median((y[j] - y[i]) / (x[j] - x[i])))


@pytest.mark.slow
def test_load_1000hz_stream_five_minutes_memory_flat_losses_measured(tmp_path):
    """
    The 1000 Hz stream on the lab ellipse for 5 minutes, recorded, with a second subscriber.

    Every setpoint published reaches the simulator (grid points the generator skipped to
    catch up are counted apart); the listener and the bag lose at most 5 %; no process
    grows: RSS sampled every 10 s, slope and growth judged after the first minute.

    A process's RSS keeps the high-water mark of its reader queues (Fast DDS pools the
    samples, malloc keeps the pages), so a loaded machine's longest stall shows as a step.
    The recorder and the simulator, the 1 kHz subscribers, are driven to a deep backlog in
    the first minute (GIL held for HOLD_S, twice each), and the slope is Theil-Sen's (the
    median of all pairwise slopes): a leak is a trend, one longer stall later is one step.
    """
    seconds = 300.0
    domain = _domain()
    env = _env(domain)
    observer = Observer(domain)
    rate = ['-p', 'control_rate:=1000.0']
    procs: dict = {}
    try:
        procs['simulator'] = _node('simulator', domain, tmp_path, *rate)
        procs['listener'] = _start('listener', [sys.executable, '-c', LISTENER], env,
                                   tmp_path)
        rec = procs['recorder'] = _start(
            'recorder', [sys.executable, '-c', HELD_RECORDER, 'record',
                         str(tmp_path / 'load_bag'), '--topics', *TOPICS], env, tmp_path)
        procs['listener'].wait_for(lambda: procs['listener'].event('up'), 60, 'start-up')
        rec.wait_for(lambda: 'recording to' in rec.log_path.read_text(), 60, 'start-up')
        procs['generator'] = _node('generator', domain, tmp_path, *rate, *REST)
        assert observer.spin_until(lambda: observer.find(
            'winch_simulator', lambda s: s.values.get('state') == 'running'), 40)
        with operator(domain) as client:
            ok, message = client.request('start', omega=OMEGA, **SMALL)
        assert ok, message
        samples = {name: [] for name in procs}
        started = time.monotonic()
        for k in range(int(seconds // 10) + 1):
            observer.spin_until(lambda: time.monotonic() >= started + 10 * k, 11)
            for name, proc in procs.items():
                assert proc.proc.poll() is None, f'{name} died: {proc.log_tail()}'
                samples[name].append((time.monotonic() - started, _rss_mib(proc.pid),
                                      _cpu_s(proc.pid)))
            if k in (1, 2, 3, 4):  # one at a time: two held GILs would starve the machine
                procs['recorder' if k % 2 else 'simulator'].proc.send_signal(signal.SIGUSR1)
        gen_diag = observer.latest('trajectory_generator')
        sim_diag = observer.latest('winch_simulator')
        assert procs['generator'].stop() == 0, procs['generator'].log_tail()
        observer.spin_for(1.0)  # what is in flight arrives
        for name in ('listener', 'simulator', 'recorder'):
            assert procs[name].stop() == 0, procs[name].log_tail()
    finally:
        _stop_all(*procs.values())
        observer.close()

    out = procs['generator'].event('exit')[0]
    origin, hz = out['origin_ns'], out['rate']
    runs = Published(out['run_first'], out['run_count'])
    published = int(runs.count.sum())
    start, end = int(runs.first[0]), int(runs.last[-1])
    skipped = end - start + 1 - published
    seen = {name: procs[name].event('exit')[0] for name in ('simulator', 'listener')}
    with open_bag(tmp_path / 'load_bag') as bag:
        assert bag.indexed and not bag.truncated
        stamps = [s * NS + n for s, n in (struct.unpack_from('<iI', m.data, 4)
                                          for m in bag.messages([SETPOINTS]))]
        bag_counts = {t: i.count for t, i in bag.topics.items()}
    seen['bag'] = {'received': len(stamps), 'first_stamp': stamps[0], 'last_stamp': stamps[-1]}
    meta = _metadata(tmp_path / 'load_bag')
    assert _rosbags_counts(tmp_path / 'load_bag') == meta['topics'] == bag_counts
    lost, late_start, in_flight = {}, {}, {}
    for name, got in seen.items():
        lo, hi = (int(round((got[k] - origin) * hz / NS)) for k in ('first_stamp', 'last_stamp'))
        # Between its first and last setpoint, a consumer must have every published one;
        # before: it was not matched yet; after: in flight when the generator shut down.
        lost[name] = runs.between(lo, hi) - got['received']
        late_start[name] = runs.between(start, lo - 1)
        in_flight[name] = runs.between(hi + 1, end)
    print(f'\nfault 5: {published} setpoints published at {hz:g} Hz over '
          f'{(end - start + 1) / hz:.1f} s; {skipped} grid points skipped by the catch-up '
          f'({out["skip_events"]} skips; {100 * out["on_time_fraction"]:.1f} % on time within '
          f'0.5 ms, worst {out["worst_lateness_ms"]:.1f} ms late); received: '
          f'{ {n: g["received"] for n, g in seen.items()} }; lost {lost}; missed before '
          f'matching {late_start}; in flight at shutdown {in_flight}; bag '
          f'{meta["total"]} messages on {len(meta["topics"])} topics; load average '
          f'{os.getloadavg()[0]:.1f}')
    print(f'fault 5: last diagnostics: generator {gen_diag.message!r}, skipped_ahead '
          f'{gen_diag.values.get("skipped_ahead")}; simulator {sim_diag.message!r}, watchdog '
          f'trips {sim_diag.values.get("watchdog trips")}, slack events '
          f'{sim_diag.values.get("slack events")}, real-time factor '
          f'{sim_diag.values.get("real-time factor")}')
    growth = {}
    for name, points in samples.items():
        t, rss, cpu = np.array(points).T
        slope = _theil_sen(t / 60.0, rss)
        warm = t >= min(60.0, t[-2])  # after the first minute's warm-up
        settled = _theil_sen(t[warm] / 60.0, rss[warm])
        growth[name] = (rss[warm][0], rss[-1], settled)
        busy = 100 * (cpu[-1] - cpu[0]) / (t[-1] - t[0])
        print(f'fault 5: {name}: RSS start {rss[0]:.1f} MiB, at 1 min {rss[warm][0]:.1f} MiB, '
              f'end {rss[-1]:.1f} MiB, max {rss.max():.1f} MiB, Theil-Sen slope {slope:+.3f} '
              f'MiB/min ({settled:+.3f} after the first minute; {len(rss)} samples); CPU '
              f'{busy:.0f} % of a core')
    print(f'fault 5: setpoints lost by the simulator: {lost["simulator"]} of {published} '
          f'published')
    # Issue 6: no setpoint lost in the simulator.  The listener (depth 10, as a user's
    # subscriber would be) and the bag must lose little on a machine this loaded.
    assert lost['simulator'] == 0, (lost, published)
    for name in seen:
        assert lost[name] <= 0.05 * published, (name, lost, published)
    # 0.5 MiB/min is 1.4 bytes a message recorded; the queues' high-water mark
    # (7 topics at 1 kHz, 1000 samples each) is a few MiB, reached once.
    for name, (warm, last, settled) in growth.items():
        series = ' '.join(f'{rss:.1f}' for _, rss, _ in samples[name])
        assert settled < 0.5 and last - warm < 4.0, (name, growth[name], f'RSS [MiB]: {series}')
