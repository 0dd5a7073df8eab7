"""
The two-process run of the ``stream`` section: generator and simulator watched from outside.

The generator and the winch simulator (wall clock) run as real processes, started as the
demo starts them (``processes.node_command`` with ``config/lab_robot.yaml``), on a DDS
domain of their own and localhost discovery only. This process watches them from outside:
their ``/diagnostics`` key-values, their CPU time in ``/proc/<pid>/stat`` and the machine's
in ``/proc/stat``; it adds no subscriber to the stream itself. With ``moving`` it calls the
generator's ``start`` (``GeneratorClient``) on the lab ellipse, so the stream carries a real
motion. Every node process is stopped on the way out (``processes.Processes``), also on an
error or Ctrl-C, and dies with this process if that is killed outright.
"""

import math
import os
import statistics
import tempfile
import time
from typing import Callable, Dict, List, NamedTuple, Optional

from .common import ELLIPSE, number, RATE, REST
from .procfs import fifo_threads, machine_ticks, process_cpu_s, runnable_threads
from ..processes import environment, node_command, Process, Processes
STARTUP_TIMEOUT_S = 60.0
SETTLE_S = 1.0  # after both nodes are up, before the window opens


class Snapshot(NamedTuple):
    """One diagnostics status as received, with the CPU counters read at that moment."""

    wall: float  # time.monotonic() at receipt
    values: Dict[str, str]
    level: int
    message: str
    cpu: Dict[str, float]  # process CPU seconds by name, 'machine_busy'/'machine_total', 'self'


class Observer:
    """This process's node: /diagnostics of both nodes, and a client of the generator."""

    def __init__(self, domain_id: int, pids: Dict[str, int]) -> None:
        """Join the domain; ``pids`` names the processes whose CPU each snapshot reads."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        from ..client import GeneratorClient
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


def stream_run(params_file: str, priority: int, moving: bool, window_s: float,
               domain_id: int) -> dict:
    """
    Run both nodes at 1000 Hz, watch one window, stop them; return the window's figures.

    Generator figures are differences between the diagnostics that open and close the
    window (counts since its start), so start-up is left out; ``worst_lateness_ms`` has no
    such difference and is since the generator started. The simulator's latency
    percentiles are since it started (start-up and the settle second included).
    """
    rate = ('-p', f'control_rate:={RATE}')
    rest = ', '.join(f'{x:.1f}' for x in REST)
    env = environment(domain_id)
    observer: Optional[Observer] = None
    with tempfile.TemporaryDirectory(prefix='cspr_bench_stream_') as log_dir:
        procs = Processes(log_dir)
        try:
            # cable_setpoints: this section measures the setpoint stream; the simulator
            # rests where the generator starts.
            procs.start('simulator', node_command(
                'winch_simulator', params_file, *rate, '-p', 'command_topic:=cable_setpoints',
                '-p', f'initial_position:=[{rest}]'), env)
            procs.start('generator', node_command(
                'trajectory_generator', params_file, *rate, '-p', f'rest_position:=[{rest}]',
                '-p', f'stream_priority:={int(priority)}'), env)
            started = list(procs.started.values())
            observer = Observer(domain_id, {p.name: p.pid for p in started})
            return _watch(observer, started, priority, moving, window_s)
        finally:
            # The generator first (the last started): the simulator then sees its stream
            # end, not the reverse.
            procs.stop()
            if observer is not None:
                observer.close()


def _watch(observer: Observer, procs: List[Process], priority: int, moving: bool,
           window_s: float) -> dict:
    by_name = {p.name: p for p in procs}

    def check() -> None:
        for proc in procs:
            if not proc.alive():
                raise RuntimeError(f'the {proc.name} process exited with status '
                                   f'{proc.returncode}:\n{proc.log_tail()}')

    def ready() -> bool:
        gen = observer.generator[-1].values if observer.generator else {}
        sim = observer.simulator[-1].values if observer.simulator else {}
        return gen.get('robot_state', 'known') == 'known' and \
            number(gen, 'published') > 0 and sim.get('state') == 'running'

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
    periods = int(round((number(g1.values, 'plan_time')
                         - number(g0.values, 'plan_time')) * RATE))
    published = int(number(g1.values, 'published') - number(g0.values, 'published'))

    def on_time(values: Dict[str, str]) -> int:
        return int(round(number(values, 'on_time_fraction') * number(values, 'published')))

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
        'skipped_ahead': int(number(g1.values, 'skipped_ahead')
                             - number(g0.values, 'skipped_ahead')),
        'worst_lateness_ms_since_start': number(g1.values, 'worst_lateness_ms'),
        'latency_p50_ms': number(sim, 'latency_p50_ms'),
        'latency_p99_ms': number(sim, 'latency_p99_ms'),
        'cpu_percent': cpu, 'others_busy_cpus': others,
        'runnable_median': float(statistics.median(runnable)) if runnable else math.nan,
        'runnable_max': max(runnable) if runnable else math.nan, 'loadavg_1min_end': load[0],
        'stream_thread_fifo': fifo,
        'priority_warning': 'not applied' in generator_log,
        'simulator': {
            'watchdog_trips': int(number(sim, 'watchdog trips')
                                  - number(s0.values, 'watchdog trips')),
            'slack_events': int(number(sim, 'slack events')),
            'bad_setpoints': int(number(sim, 'bad commands')),
            'max_tracking_error_m': number(sim, 'max tracking error [m]'),
            'level': s1.level, 'message': s1.message},
        'generator_level': g1.level, 'generator_message': g1.message,
        'start': verdict,
    }
