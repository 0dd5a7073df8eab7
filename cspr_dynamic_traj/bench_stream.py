"""
Machinery of the ``stream`` bench section: 1000 Hz setpoints between two node processes.

The generator and the winch simulator (wall clock) run as real processes, started as the
demo starts them (``sys.executable -m ... --ros-args --params-file config/lab_robot.yaml``),
on a DDS domain of their own and localhost discovery only. This process watches them from
outside: their ``/diagnostics`` key-values, their CPU time in ``/proc/<pid>/stat`` and the
machine's in ``/proc/stat``; it adds no subscriber to the stream itself. With ``moving`` it
calls the generator's ``start`` (``GeneratorClient``) on the lab ellipse, so the stream
carries a real motion. The lockstep real-time factor is measured in this process, as
``test/test_ros_winch_simulator.py`` does: setpoints at the 1000 Hz stamp spacing fed as
fast as the simulator node takes them.

Every node process is stopped on the way out (SIGINT, then SIGKILL), also on an error or
Ctrl-C, and dies with this process if that is killed outright (PR_SET_PDEATHSIG).
"""

import ctypes
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict, List, NamedTuple, Optional, Tuple

RATE = 1000.0
# The lab ellipse of config/lab_check.yaml at a mid-range frequency.
ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6], 'omega': 2.26}
REST = ELLIPSE['center']
STARTUP_TIMEOUT_S = 60.0
SETTLE_S = 1.0  # after both nodes are up, before the window opens
STOP_WAIT_S = 5.0
PACKAGE_PARENT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PR_SET_PDEATHSIG = 1
SCHED_FIFO = 1


class Snapshot(NamedTuple):
    """One diagnostics status as received, with the CPU counters read at that moment."""

    wall: float  # time.monotonic() at receipt
    values: Dict[str, str]
    level: int
    message: str
    cpu: Dict[str, float]  # process CPU seconds by name, 'machine_busy'/'machine_total', 'self'


# ---------------------------------------------------------------- /proc counters

def clock_ticks() -> float:
    """Return the kernel's clock ticks per second (the unit of /proc/<pid>/stat times)."""
    return float(os.sysconf('SC_CLK_TCK')) if hasattr(os, 'sysconf') else 100.0


def _stat_fields(path: str) -> List[str]:
    """Fields of a /proc/.../stat line after the command name; [0] is field 3 (state)."""
    with open(path, encoding='ascii', errors='replace') as stream:
        data = stream.read()
    return data[data.rindex(')') + 2:].split()


def process_cpu_s(pid: int) -> float:
    """Return utime + stime of a process, all threads, in seconds (nan once it is gone)."""
    try:
        fields = _stat_fields(f'/proc/{pid}/stat')
    except (OSError, ValueError):
        return math.nan
    return (int(fields[11]) + int(fields[12])) / clock_ticks()


def runnable_threads() -> float:
    """Return how many threads are runnable on the machine now (procs_running), or nan."""
    try:
        with open('/proc/stat', encoding='ascii') as stream:
            for line in stream:
                if line.startswith('procs_running '):
                    return float(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return math.nan


def fifo_threads(pid: int) -> List[int]:
    """Return the SCHED_FIFO priorities of a process's threads (empty: none is real-time)."""
    out = []
    try:
        tasks = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return out
    for task in tasks:
        try:
            fields = _stat_fields(f'/proc/{pid}/task/{task}/stat')
        except (OSError, ValueError):
            continue
        if len(fields) > 38 and int(fields[38]) == SCHED_FIFO:
            out.append(int(fields[37]))
    return out


# ------------------------------------------------------------------ the processes

def _parent_death_signal() -> Optional[Callable[[], None]]:
    """Return a preexec function that kills the child when this process dies, if possible."""
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None

    def arm() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))
    return arm


class NodeProcess:
    """One node process, its log in a file; ``stop`` sends SIGINT, then SIGKILL."""

    def __init__(self, name: str, module: str, ros_args: List[str], env: Dict[str, str],
                 log_dir: str) -> None:
        """Start ``python -m module --ros-args ...``."""
        self.name = name
        self.log_path = os.path.join(log_dir, f'{name}.log')
        self._log = open(self.log_path, 'w', encoding='utf-8')
        self.command = [sys.executable, '-m', module, '--ros-args', *ros_args]
        self.proc = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, env=env,
                                     preexec_fn=_parent_death_signal())
        self.pid = self.proc.pid

    def alive(self) -> bool:
        """Return True while the process runs."""
        return self.proc.poll() is None

    def log_tail(self, lines: int = 15) -> str:
        """Return the last lines of the log."""
        self._log.flush()
        try:
            with open(self.log_path, encoding='utf-8', errors='replace') as stream:
                return ''.join(stream.readlines()[-lines:])
        except OSError:
            return ''

    def stop(self) -> Optional[int]:
        """SIGINT, wait; SIGKILL if it is still there; return the exit status."""
        for sig in (signal.SIGINT, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            try:
                self.proc.send_signal(sig)
                self.proc.wait(STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                continue
            except ProcessLookupError:
                break
        try:
            self.proc.wait(STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            pass
        self._log.close()
        return self.proc.returncode


def child_environment(domain_id: int) -> Dict[str, str]:
    """Return the node processes' environment: own domain, localhost only, this package."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    # The children run the very package this bench imported (a source tree or an install).
    path = [PACKAGE_PARENT] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    env['PYTHONPATH'] = os.pathsep.join(path)
    return env


def new_domain_id() -> int:
    """Return a random DDS domain id for one section run (others share this machine)."""
    return random.SystemRandom().randint(1, 101)


# -------------------------------------------------------------------- the observer

class Observer:
    """This process's node: /diagnostics of both nodes, and a client of the generator."""

    def __init__(self, domain_id: int, pids: Dict[str, int]) -> None:
        """Join the domain; ``pids`` names the processes whose CPU each snapshot reads."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        from .client import GeneratorClient
        self.pids = pids
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('cspr_bench_stream', namespace='cspr',
                                      context=self.context, start_parameter_services=False)
        self.client = GeneratorClient(self.node)
        self.executor = self.client.executor
        self.generator: List[Snapshot] = []
        self.simulator: List[Snapshot] = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def close(self) -> None:
        """Leave the domain."""
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def counters(self) -> Dict[str, float]:
        """CPU seconds of the watched processes, of the machine and of this process, now."""
        from .bench import machine_ticks
        out = {name: process_cpu_s(pid) for name, pid in self.pids.items()}
        ticks = machine_ticks()
        out['machine_busy'], out['machine_total'] = ticks if ticks else (math.nan, math.nan)
        out['self'] = time.process_time()
        out['runnable'] = runnable_threads()
        return out

    def _on_diag(self, msg) -> None:
        now = time.monotonic()
        for status in msg.status:
            if status.name.endswith(': generator'):
                store = self.generator
            elif status.name.endswith(': simulated cable drive'):
                store = self.simulator
            else:
                continue
            values = {kv.key: kv.value for kv in status.values}
            level = status.level if isinstance(status.level, int) else ord(status.level)
            store.append(Snapshot(now, values, level, status.message, self.counters()))

    def spin_until(self, condition: Callable[[], bool], timeout: float,
                   check: Callable[[], None]) -> bool:
        """Spin until condition() or the deadline, calling check() (raises if a node died)."""
        deadline = time.monotonic() + timeout
        while not condition():
            check()
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def next_generator(self, timeout: float, check: Callable[[], None]) -> Snapshot:
        """Wait for the next generator diagnostics (published once a second)."""
        count = len(self.generator)
        if not self.spin_until(lambda: len(self.generator) > count, timeout, check):
            raise RuntimeError(f'no generator diagnostics within {timeout:g} s')
        return self.generator[-1]

    def next_simulator(self, timeout: float, check: Callable[[], None]) -> Snapshot:
        """Wait for the next simulator diagnostics (2 Hz)."""
        count = len(self.simulator)
        if not self.spin_until(lambda: len(self.simulator) > count, timeout, check):
            raise RuntimeError(f'no simulator diagnostics within {timeout:g} s')
        return self.simulator[-1]


# ----------------------------------------------------------------------- one run

def _number(values: Dict[str, str], key: str) -> float:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def stream_run(params_file: str, priority: int, moving: bool, window_s: float,
               domain_id: int) -> dict:
    """
    Run both nodes at 1000 Hz, watch one window, stop them; return the window's figures.

    Generator figures are differences between the diagnostics that open and close the
    window (counts since its start), so start-up is left out; ``worst_lateness_ms`` has no
    such difference and is since the generator started. The simulator's latency
    percentiles are since it started (start-up and the settle second included).
    """
    common = [f'control_rate:={RATE}']
    rest = ', '.join(f'{x:.1f}' for x in REST)
    env = child_environment(domain_id)
    procs: List[NodeProcess] = []
    observer: Optional[Observer] = None
    with tempfile.TemporaryDirectory(prefix='cspr_bench_stream_') as log_dir:
        try:
            # cable_setpoints: this section measures the setpoint stream; the simulator
            # rests where the generator starts.
            procs.append(NodeProcess('simulator', 'cspr_dynamic_traj.ros.winch_simulator',
                                     ['--params-file', params_file, '-p', common[0],
                                      '-p', 'command_topic:=cable_setpoints',
                                      '-p', f'initial_position:=[{rest}]'], env, log_dir))
            procs.append(NodeProcess('generator', 'cspr_dynamic_traj.ros.trajectory_generator',
                                     ['--params-file', params_file, '-p', common[0],
                                      '-p', f'rest_position:=[{rest}]',
                                      '-p', f'stream_priority:={int(priority)}'], env,
                                     log_dir))
            observer = Observer(domain_id, {p.name: p.pid for p in procs})
            return _watch(observer, procs, priority, moving, window_s)
        finally:
            # The generator first: the simulator then sees its stream end, not the reverse.
            for proc in reversed(procs):
                proc.stop()
            if observer is not None:
                observer.close()


def _watch(observer: Observer, procs: List[NodeProcess], priority: int, moving: bool,
           window_s: float) -> dict:
    by_name = {p.name: p for p in procs}

    def check() -> None:
        for proc in procs:
            if not proc.alive():
                raise RuntimeError(f'the {proc.name} process exited with status '
                                   f'{proc.proc.returncode}:\n{proc.log_tail()}')

    def ready() -> bool:
        gen = observer.generator[-1].values if observer.generator else {}
        sim = observer.simulator[-1].values if observer.simulator else {}
        return gen.get('robot_state', 'known') == 'known' and \
            _number(gen, 'published') > 0 and sim.get('state') == 'running'

    began = time.monotonic()
    if not observer.spin_until(ready, STARTUP_TIMEOUT_S, check):
        logs = '\n'.join(f'--- {p.name}\n{p.log_tail()}' for p in procs)
        raise RuntimeError(f'the nodes were not streaming within {STARTUP_TIMEOUT_S:g} s:\n'
                           f'{logs}')
    startup_s = time.monotonic() - began
    observer.spin_until(lambda: time.monotonic() - began > startup_s + SETTLE_S,
                        SETTLE_S + 1.0, check)
    g0 = observer.next_generator(5.0, check)
    s0 = observer.simulator[-1]
    verdict = None
    if moving:
        ok, message = observer.client.request('start', 30.0, **ELLIPSE)
        verdict = {'success': ok, 'message': message.splitlines()[0] if message else ''}
        if not ok:
            raise RuntimeError(f'the generator refused start: {verdict["message"]}')
    observer.spin_until(lambda: time.monotonic() >= g0.wall + window_s, window_s + 30.0,
                        check)
    fifo = fifo_threads(by_name['generator'].pid)
    g1 = observer.next_generator(5.0, check)
    s1 = observer.next_simulator(5.0, check)
    inside = [snap for snap in observer.generator + observer.simulator
              if g0.wall <= snap.wall <= g1.wall]
    out = _figures(g0, g1, s0, s1, priority, moving, window_s, startup_s, fifo, verdict,
                   by_name['generator'].log_tail(40), inside)
    # Another run on the same random domain would mix its stream into this one.
    topic = '/cspr/cable_setpoints'
    out['stream_endpoints'] = [observer.node.count_publishers(topic),
                               observer.node.count_subscribers(topic)]
    return out


def _figures(g0: Snapshot, g1: Snapshot, s0: Snapshot, s1: Snapshot, priority: int,
             moving: bool, window_s: float, startup_s: float, fifo: List[int],
             verdict: Optional[dict], generator_log: str,
             window_snapshots: List[Snapshot]) -> dict:
    """Return the window's figures from the diagnostics and counters that bound it."""
    wall = g1.wall - g0.wall
    periods = int(round((_number(g1.values, 'plan_time')
                         - _number(g0.values, 'plan_time')) * RATE))
    published = int(_number(g1.values, 'published') - _number(g0.values, 'published'))

    def on_time(values: Dict[str, str]) -> int:
        return int(round(_number(values, 'on_time_fraction') * _number(values, 'published')))

    on = on_time(g1.values) - on_time(g0.values)
    cpu = {name: 100.0 * (g1.cpu[name] - g0.cpu[name]) / wall
           for name in ('generator', 'simulator')}
    machine = g1.cpu['machine_total'] - g0.cpu['machine_total']
    own = sum(g1.cpu[k] - g0.cpu[k] for k in ('generator', 'simulator', 'self'))
    cpus = os.cpu_count() or 1
    others = max(0.0, (g1.cpu['machine_busy'] - g0.cpu['machine_busy'] - own) / machine
                 * cpus) if machine > 0 else math.nan
    sim = s1.values
    # Threads runnable at each diagnostics receipt inside the window (this process's one
    # included): above the CPU count, runnable threads wait for a CPU.
    runnable = [snap.cpu['runnable'] for snap in window_snapshots]
    load = os.getloadavg() if hasattr(os, 'getloadavg') else (math.nan,)
    return {
        'priority': priority, 'moving': moving, 'window_s': wall, 'asked_window_s': window_s,
        'startup_s': startup_s,
        'periods': periods, 'published': published, 'on_time': on,
        'on_time_percent': 100.0 * on / periods if periods > 0 else math.nan,
        'published_percent': 100.0 * published / periods if periods > 0 else math.nan,
        'skipped_ahead': int(_number(g1.values, 'skipped_ahead')
                             - _number(g0.values, 'skipped_ahead')),
        'worst_lateness_ms_since_start': _number(g1.values, 'worst_lateness_ms'),
        'latency_p50_ms': _number(sim, 'latency_p50_ms'),
        'latency_p99_ms': _number(sim, 'latency_p99_ms'),
        'cpu_percent': cpu, 'others_busy_cpus': others,
        'runnable_median': float(statistics.median(runnable)) if runnable else math.nan,
        'runnable_max': max(runnable) if runnable else math.nan, 'loadavg_1min_end': load[0],
        'stream_thread_fifo': fifo,
        'priority_warning': 'not applied' in generator_log,
        'simulator': {
            'watchdog_trips': int(_number(sim, 'watchdog trips')
                                  - _number(s0.values, 'watchdog trips')),
            'slack_events': int(_number(sim, 'slack events')),
            'bad_setpoints': int(_number(sim, 'bad commands')),
            'max_tracking_error_m': _number(sim, 'max tracking error [m]'),
            'level': s1.level, 'message': s1.message},
        'generator_level': g1.level, 'generator_message': g1.message,
        'start': verdict,
    }


# ----------------------------------------------------------- lockstep in-process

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

    from .core import plan as core_plan
    from .core.dynamics import cable_lengths, cable_rates, tensions
    from .requests import config_dir, load_request
    from .ros.winch_simulator import to_stamp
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
        msg.header.stamp = to_stamp(1000 * 10 ** 9 + int(round(t[k] * 1e9)))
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

    from .ros.winch_simulator import STREAM_QOS, WinchSimulatorNode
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


# ------------------------------------------------------------ the machine's own floor

SLEEP_LOOP = r"""
import json, os, sys, time
priority, seconds, period = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
if priority > 0:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError):
        priority = 0
count = int(seconds * 1e9 / period)
t0, late, worst = time.monotonic_ns(), 0, 0
for k in range(1, count + 1):
    target = t0 + k * period
    delay = target - time.monotonic_ns()
    if delay > 0:
        time.sleep(delay * 1e-9)
    lateness = time.monotonic_ns() - target
    late += lateness > 500_000
    worst = max(worst, lateness)
print(json.dumps({'priority': priority, 'periods': count,
                  'on_time_percent': 100.0 * (count - late) / count,
                  'worst_ms': worst * 1e-6}))
"""


def sleep_loop_floor(priority: int, seconds: float) -> dict:
    """
    Return how a bare 1 kHz sleep loop keeps time here: % of periods within 0.5 ms, worst.

    A process that does nothing but sleep to an absolute 1 ms grid, with no ROS, no DDS and
    no GIL contention: the machine's own floor for the on-time target.
    """
    period = int(round(1e9 / RATE))
    out = subprocess.run([sys.executable, '-c', SLEEP_LOOP, str(int(priority)), str(seconds),
                          str(period)], capture_output=True, text=True, check=True,
                         timeout=seconds + 30.0)
    return json.loads(out.stdout)


def terminate_as_interrupt() -> Tuple[bool, object]:
    """Turn SIGTERM into KeyboardInterrupt (so cleanup runs); return what to restore."""
    import threading
    if threading.current_thread() is not threading.main_thread():
        return False, None

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f'signal {signum}')
    return True, signal.signal(signal.SIGTERM, interrupt)


def restore_terminate(saved: Tuple[bool, object]) -> None:
    """Put back the SIGTERM handler that terminate_as_interrupt replaced."""
    if saved[0]:
        signal.signal(signal.SIGTERM, saved[1])
