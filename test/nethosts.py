"""
Test helpers for the three test hosts (cspr_dynamic_traj.hosts): fixture, node processes.

``hosts_or_skip()`` is the fixture's body: it skips (with the reason) only where this
machine cannot make network namespaces, sweeps what an earlier killed run left, makes the
hosts, yields them and, also on failure, kills every process inside, deletes them and fails
if ``ip`` still shows a namespace or a root-namespace veth of theirs. ``host_process``
starts one process inside a host (``live_nodes.Proc``: its JSON lines read by a thread,
its stderr in a log file). The ``start_*`` helpers start the package's entry points as a
user would, from config/lab_robot.yaml, with the deployment recipe's environment
(``Hosts.env``).
"""

from contextlib import contextmanager
from pathlib import Path
import subprocess
import sys
from typing import Callable, Iterator, List, Optional, Sequence, Tuple

from cspr_dynamic_traj import hosts as nethosts
from cspr_dynamic_traj.demo import TOPICS
import live_nodes
from live_nodes import Proc
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FILE = str(ROOT / 'config' / 'lab_robot.yaml')
PROBE = str(ROOT / 'test' / 'hostprobe.py')
REST = ['-p', 'rest_position:=[0.0, 0.0, 1.5]']
# The simulator starts at rest where the generator does (it follows cable_trajectory).
INITIAL = ['-p', 'initial_position:=[0.0, 0.0, 1.5]']
TRAJECTORY_TOPIC = '/cspr/cable_trajectory:trajectory_msgs/msg/JointTrajectory'

NS = 1_000_000_000


@contextmanager
def hosts_or_skip() -> Iterator[nethosts.Hosts]:
    """Yield fresh test hosts; skip only where namespaces cannot be made here."""
    ok, why = nethosts.namespaces_supported()
    if not ok:
        pytest.skip(f'test hosts need network namespaces: {why}')
    swept = nethosts.sweep_leftovers()
    if swept:
        print(f'\ntest hosts: swept leftovers of a killed run: {swept}')
    with nethosts.made_hosts() as hosts:
        yield hosts
    assert not hosts.remains(), hosts.remains()
    assert not [n for n in nethosts.namespace_names() if n.startswith(hosts.prefix)]


def host_process(hosts: nethosts.Hosts, host: str, name: str, args: List[str], env: dict,
                 log_dir: Path) -> Proc:
    """Start ``args`` inside ``host`` (``ip netns exec``): JSON lines read from stdout."""
    proc = live_nodes.start(f'{host}_{name}', args, env, log_dir, stdout='lines',
                            prefix=hosts.exec_prefix(host))
    hosts.procs.append(proc.popen)  # Hosts.destroy kills what a failed test left running
    return proc


def start_node(hosts: nethosts.Hosts, host: str, kind: str, domain: int, log_dir: Path,
               *ros_args: str, peers=None) -> Proc:
    """Start ``generator`` or ``simulator`` from the lab robot file inside ``host``."""
    module = {'generator': 'trajectory_generator', 'simulator': 'winch_simulator'}[kind]
    args = [sys.executable, '-m', f'cspr_dynamic_traj.ros.{module}', '--ros-args',
            '--params-file', ROBOT_FILE, *ros_args]
    return host_process(hosts, host, kind, args, hosts.env(host, domain, peers=peers), log_dir)


def start_recorder(hosts: nethosts.Hosts, host: str, domain: int, bag: Path,
                   log_dir: Path, peers=None, topics: Sequence[str] = TOPICS) -> Proc:
    """Start ``cspr-traj record`` of ``topics`` inside ``host``; wait until it records."""
    args = [sys.executable, '-m', 'cspr_dynamic_traj.cli', 'record', str(bag), '--topics',
            *topics]
    rec = host_process(hosts, host, 'recorder', args, hosts.env(host, domain, peers=peers),
                       log_dir)
    rec.wait_for(lambda: 'recording to' in rec.log_text(), 60, 'recorder start-up')
    return rec


def start_probe(hosts: nethosts.Hosts, host: str, domain: int, log_dir: Path,
                *flags: str, peers=None) -> Proc:
    """Start test/hostprobe.py inside ``host`` with ``flags`` (--diag, --status, --drive)."""
    probe = host_process(hosts, host, 'probe', [sys.executable, PROBE, *flags],
                         hosts.env(host, domain, peers=peers), log_dir)
    probe.wait_for(lambda: probe.of('up'), 60, 'probe start-up')
    return probe


def call(hosts: nethosts.Hosts, host: str, domain: int, service: str,
         timeout: float = 60.0, peers=None, **values) -> Tuple[int, str]:
    """Run the operator's ``cspr-traj call SERVICE ...`` inside ``host``: (exit code, output)."""
    args = [sys.executable, '-m', 'cspr_dynamic_traj.cli', 'call', service]
    for key, value in values.items():
        numbers = value if isinstance(value, (list, tuple)) else [value]
        args += [f'--{key.replace("_", "-")}', *(repr(float(x)) for x in numbers)]
    proc = hosts.popen(host, args, hosts.env(host, domain, peers=peers),
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        output, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        output, _ = proc.communicate()
    return proc.returncode, output


def plan_end_s(output: str) -> float:
    """From an accepted verdict: seconds from the call until its last segment ends."""
    report = yaml.safe_load(output.split('\n', 1)[1])
    last = [s for s in report['segments'] if s.get('duration')][-1]
    return last['t_start'] + last['duration'] - report['requested_at']


def diag(probe: Proc, who: str, test: Callable[[dict], bool] = lambda d: True,
         since_ns: int = 0) -> List[dict]:
    """Return the diagnostics a probe saw from ``who`` (part of the name), stamped since."""
    return [d for d in probe.of('diag') if who in d['name'] and d['stamp'] >= since_ns and
            test(d)]


def stop_all(*procs: Optional[Proc]) -> None:
    """Stop each process (SIGINT, then SIGKILL after the deadline)."""
    for proc in procs:
        if proc is not None:
            proc.stop()
