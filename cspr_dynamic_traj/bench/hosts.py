"""
The ``hosts`` bench section: latency of the command stream across test hosts and on one.

The generator streams the lab ellipse (control grid 1000 Hz, ``cable_trajectory`` at 20 Hz)
to a wall-clock winch simulator following ``cable_trajectory``; a probe next to the
simulator takes every stamped command topic it finds published (``COMMAND_TOPICS``:
``cable_trajectory`` and ``cable_setpoints``) raw, and notes receipt time less header
stamp. A setpoint is stamped with the grid time it is for and sent at it; a trajectory with
its first point, the grid point at or before the time it is built, so its figure includes
building, serialising and sending the ~550 points (75 kB, two UDP fragments; the bench's
trajectory section times the building alone). The same run is made three ways:
on this machine as the stream section runs (root namespace, Fast DDS's default transports,
localhost discovery), inside one test host (UDP over its loopback, the hosts profile), and
across hosts (generator in planner, simulator and probe in drive: UDP over the veth link).
The difference between the last two is the link; between the first two the transport. The
probe's own Python callback delay is in every figure alike. The section ends with a table of
p50 / p99 per topic, one column per run, so the cross-host figures stand beside the
localhost ones.

Needs root for the test hosts (cspr_dynamic_traj/hosts.py); without, the section is
skipped with the reason. Latencies are information, not targets: on this shared 2-core VM
the tail is the machine's scheduling, so the load average is printed with each run.
"""

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

from .common import domain_id, ELLIPSE, RATE
from .harness import SectionSkipped
from ..processes import cli_command, die_with_parent, environment

NS = 1_000_000_000
COMMAND_TOPICS = {
    '/cspr/cable_trajectory': 'trajectory_msgs/msg/JointTrajectory',
    '/cspr/cable_setpoints': 'sensor_msgs/msg/JointState',
}
# (label, generator host, simulator and probe host, use the hosts profile); None: this host.
RUNS = (('localhost (shm+udp)', None, None),
        ('one host (udp)', 'drive', 'drive'),
        ('across hosts (udp, veth)', 'planner', 'drive'))
START_TIMEOUT_S = 60.0
SETTLE_S = 1.0

# Subscribes raw to every candidate topic (a header first: stamp at byte 4); at SIGINT
# writes {topic: [[arrival_ns, latency_ns], ...]} and the publisher counts to argv[2].
PROBE = r"""
import json, struct, sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from cspr_dynamic_traj.bag.reader import get_message_class
topics, out = json.loads(sys.argv[1]), sys.argv[2]
rclpy.init()
node = rclpy.create_node('cspr_latency_probe', start_parameter_services=False)
samples = {t: [] for t in topics}


def taker(topic):
    store = samples[topic]

    def take(data):
        now = time.time_ns()
        sec, nanosec = struct.unpack_from('<iI', data, 4)
        store.append((now, now - (sec * 1000000000 + nanosec)))
    return take


qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
for topic, type_name in topics.items():
    node.create_subscription(get_message_class(type_name), topic, taker(topic), qos, raw=True)
executor = EventsExecutor()
executor.add_node(node)
publishers = dict.fromkeys(topics, 0)  # counted while running: not after the shutdown
print('up', flush=True)
try:
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
        for topic in topics:
            publishers[topic] = max(publishers[topic], node.count_publishers(topic))
except (KeyboardInterrupt, ExternalShutdownException):
    pass
with open(out, 'w') as stream:
    json.dump({'samples': samples, 'publishers': publishers}, stream)
"""


def percentiles(latencies_ns: List[int]) -> dict:
    """Return count, p50, p99 and max [ms] of a list of latencies."""
    if not latencies_ns:
        return {'count': 0, 'p50_ms': math.nan, 'p99_ms': math.nan, 'max_ms': math.nan}
    ordered = sorted(latencies_ns)

    def at(q: float) -> float:
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1e-6
    return {'count': len(ordered), 'p50_ms': at(0.5), 'p99_ms': at(0.99),
            'max_ms': ordered[-1] * 1e-6}


class _Placed:
    """Start processes on a test host or on this one, and stop them all."""

    def __init__(self, hosts, domain: int, log_dir: str) -> None:
        self.hosts, self.domain, self.log_dir = hosts, domain, log_dir
        self.procs: List[subprocess.Popen] = []

    def env(self, host: Optional[str]) -> Dict[str, str]:
        if host is None:
            return environment(self.domain)
        return self.hosts.env(host, self.domain, environment(self.domain))

    def start(self, host: Optional[str], name: str, args: List[str], **kwargs
              ) -> subprocess.Popen:
        log = open(os.path.join(self.log_dir, f'{name}.log'), 'w', encoding='utf-8')
        kwargs.setdefault('stdout', log)
        if host is None:
            proc = subprocess.Popen(args, env=self.env(None), stderr=log,
                                    preexec_fn=die_with_parent, **kwargs)
        else:
            proc = self.hosts.popen(host, args, self.env(host), stderr=log, **kwargs)
        self.procs.append(proc)
        return proc

    def call(self, host: Optional[str], service: str, **values) -> tuple:
        """Run ``cspr-traj call`` on ``host``: (exit code, output)."""
        args = cli_command('call', service)
        for key, value in values.items():
            numbers = value if isinstance(value, (list, tuple)) else [value]
            args += [f'--{key}', *(repr(float(x)) for x in numbers)]
        proc = self.start(host, f'call_{service}_{time.monotonic_ns()}', args,
                          stdout=subprocess.PIPE, text=True)
        output, _ = proc.communicate(timeout=60)
        return proc.returncode, output

    def stop(self) -> None:
        """SIGINT every process, then SIGKILL what is left after its deadline."""
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(2)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)


def latency_run(label: str, gen_host: Optional[str], sim_host: Optional[str], hosts,
                params: str, window_s: float) -> dict:
    """Stream the lab ellipse, probe beside the simulator; return the window's figures."""
    domain = domain_id()
    rest = ', '.join(f'{x:.1f}' for x in ELLIPSE['center'])
    ros = ['--ros-args', '--params-file', params, '-p', f'control_rate:={RATE}']
    at_rest = ['-p', f'initial_position:=[{rest}]']  # where the generator starts
    with tempfile.TemporaryDirectory(prefix='cspr_bench_hosts_') as tmp:
        placed = _Placed(hosts, domain, tmp)
        out = os.path.join(tmp, 'latency.json')
        try:
            probe = placed.start(sim_host, 'probe', [sys.executable, '-c', PROBE,
                                                     json.dumps(COMMAND_TOPICS), out],
                                 stdout=subprocess.PIPE, text=True)
            assert probe.stdout.readline().strip() == 'up', 'the latency probe did not start'
            placed.start(sim_host, 'simulator', [sys.executable, '-m',
                                                 'cspr_dynamic_traj.ros.winch_simulator', *ros,
                                                 *at_rest])
            placed.start(gen_host, 'generator', [
                sys.executable, '-m', 'cspr_dynamic_traj.ros.trajectory_generator', *ros,
                '-p', f'rest_position:=[{rest}]'])
            before = hosts.all_counters() if hosts and gen_host != sim_host else None
            accepted = _start(placed, gen_host, ELLIPSE)
            window = (accepted + int(SETTLE_S * NS), accepted + int((SETTLE_S + window_s) * NS))
            while time.time_ns() < window[1]:
                time.sleep(0.05)  # the measurement window itself
            after = hosts.all_counters() if before is not None else None
        finally:
            placed.stop()
        with open(out, encoding='utf-8') as stream:
            found = json.load(stream)
    topics = {}
    for topic, pairs in found['samples'].items():
        if found['publishers'].get(topic):
            topics[topic] = percentiles([lat for at, lat in pairs if window[0] <= at <= window[1]])
    return {'run': label, 'generator_host': gen_host or 'this machine',
            'simulator_host': sim_host or 'this machine', 'window_s': window_s,
            'topics': topics, 'not_published': sorted(set(COMMAND_TOPICS) - set(topics)),
            'veth_bytes_planner_to_drive': (after['planner>drive']['tx_bytes'] -
                                            before['planner>drive']['tx_bytes'])
            if before is not None else None,
            'loadavg_1min': os.getloadavg()[0]}


def _start(placed: _Placed, host: Optional[str], ellipse: dict) -> int:
    """Call start until accepted (the generator waits for the robot's state): time [ns]."""
    values = dict(ellipse)
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        code, output = placed.call(host, 'start', **values)
        if code == 0:
            return time.time_ns()
        if time.monotonic() > deadline or 'refusing to move' not in output:
            raise RuntimeError(f'start was not accepted: {output.strip()[:300]}')
        time.sleep(0.5)  # the generator re-evaluates the robot's state at its own pace


def run(ctx) -> dict:
    """Run the ``hosts`` section: the command topics' latency on one host and across hosts."""
    from .. import hosts as nethosts
    from ..requests import config_dir
    if not sys.platform.startswith('linux'):
        raise SectionSkipped('needs Linux network namespaces')
    ok, why = nethosts.namespaces_supported()
    if not ok:
        raise SectionSkipped(f'test hosts unavailable: {why}')
    params = os.path.join(config_dir(), 'lab_robot.yaml')
    window = 3.0 if ctx.quick else 10.0
    ctx.say(f'hosts: stamp-to-receipt latency of the command topics at {RATE:g} Hz, lab '
            f'ellipse, probe beside the wall-clock simulator, {window:g} s per run; test '
            f'hosts are network namespaces joined by veth links (information, no target)')
    ctx.say(f'  {"run":26s} {"topic":24s} {"count":>7s} {"p50 ms":>8s} {"p99 ms":>8s} '
            f'{"max ms":>8s}  notes')
    results = []
    with nethosts.made_hosts() as hosts:
        for label, gen_host, sim_host in RUNS:
            run = latency_run(label, gen_host, sim_host, hosts, params, window)
            results.append(run)
            _say_run(ctx, run)
    missing = sorted(set.intersection(*(set(r['not_published']) for r in results)))
    if missing:
        ctx.say(f'  not published by this generator, so not measured: {", ".join(missing)}')
    _say_beside(ctx, results)
    return {'rate_hz': RATE, 'window_s': window, 'runs': results}


def _say_beside(ctx, results: List[dict]) -> None:
    """Print p50 / p99 [ms] per topic, one column per run (localhost first)."""
    ctx.say(f'  {"p50 / p99 ms":24s} ' + ' '.join(f'{r["run"]:>26s}' for r in results))
    for topic in COMMAND_TOPICS:
        cells = []
        for run in results:
            fig = run['topics'].get(topic)
            cells.append('not published' if fig is None else
                         f'{fig["p50_ms"]:.2f} / {fig["p99_ms"]:.2f}')
        ctx.say(f'  {topic.rsplit("/", 1)[1]:24s} ' + ' '.join(f'{c:>26s}' for c in cells))


def _say_run(ctx, run: dict) -> None:
    notes = [f'load {run["loadavg_1min"]:.1f}']
    if run['veth_bytes_planner_to_drive'] is not None:
        notes.append(f'{run["veth_bytes_planner_to_drive"] / 1e6:.1f} MB over the veth')
    for topic, fig in run['topics'].items():
        ctx.say(f'  {run["run"]:26s} {topic.rsplit("/", 1)[1]:24s} {fig["count"]:7d} '
                f'{fig["p50_ms"]:8.2f} {fig["p99_ms"]:8.2f} {fig["max_ms"]:8.1f}  '
                f'{", ".join(notes)}')
