"""
Real processes for the operator-tool tests: the node pair, ``cspr-traj`` commands, a watcher.

Each process runs as a user starts it (``python -m ...`` with the lab robot's parameter
file), on the test's own domain id, localhost only; its stdout and stderr go to log files.
Every wait is a poll with a deadline; every process is stopped (SIGINT, SIGKILL after a
deadline) and dies with the test process.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Callable, List, Optional

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FILE = str(ROOT / 'config' / 'lab_robot.yaml')
# The small ellipse's centre: the tests that run it rest both nodes there.
REST = [0.0, 0.0, 1.5]
# The lab's small ellipse: inside the static workspace all the way round.
SMALL = ['--center', '0', '0', '1.5', '--amplitude', '0.3', '0.3', '0.1',
         '--phase', '0', '1.5707963267948966', '0.6', '--omega', '2.26']
# What a clean exit must not print: rcl's ERROR/WARN lines, Python warnings, tracebacks,
# and rcl's complaints written without a level (the rosout one had none).
BAD_LINE = re.compile(r'\[(ERROR|WARN|FATAL)\]|Warning:|Traceback|Failed to|error:|'
                      r'exception', re.IGNORECASE)


def _die_with_parent() -> None:
    """In the child: SIGKILL when the test process dies, so no node outlives a killed run."""
    import ctypes
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def env(domain: int) -> dict:
    """Return the environment of a process on ``domain``, localhost only."""
    out = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain))
    out['PYTHONPATH'] = os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p])
    out['PYTHONUNBUFFERED'] = '1'
    return out


class Proc:
    """One process: stdout and stderr to files in ``log_dir``."""

    def __init__(self, name: str, args: List[str], domain: int, log_dir: Path,
                 cwd: Path = ROOT) -> None:
        self.name = name
        stamp = time.monotonic_ns()
        self.out_path = log_dir / f'{name}_{stamp}.out'
        self.err_path = log_dir / f'{name}_{stamp}.err'
        with open(self.out_path, 'w') as out, open(self.err_path, 'w') as err:
            self.proc = subprocess.Popen(args, env=env(domain), cwd=cwd, stdout=out,
                                         stderr=err, stdin=subprocess.DEVNULL,
                                         preexec_fn=_die_with_parent)
        self.started = time.monotonic()

    @property
    def out(self) -> str:
        """Return what the process printed on stdout so far."""
        return self.out_path.read_text(errors='replace')

    @property
    def err(self) -> str:
        """Return what the process printed on stderr so far."""
        return self.err_path.read_text(errors='replace')

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> float:
        """Poll ``condition`` with a deadline; return the seconds since the start."""
        deadline = time.monotonic() + timeout
        while not condition():
            assert self.proc.poll() is None, \
                f'{self.name} exited ({self.proc.returncode}) before {what}:\n{self.logs()}'
            assert time.monotonic() < deadline, \
                f'{self.name}: no {what} within {timeout} s:\n{self.logs()}'
            time.sleep(0.02)
        return time.monotonic() - self.started

    def wait(self, timeout: float) -> int:
        """Wait for the exit with a deadline (SIGKILL after it); return the exit status."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
            raise AssertionError(f'{self.name} still running after {timeout} s:\n'
                                 f'{self.logs()}') from None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> Optional[int]:
        """Send ``sig`` if running and wait for the exit; return the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.wait(timeout)

    def logs(self, lines: int = 30) -> str:
        """Return the ends of stdout and stderr, for failure messages."""
        def tail(text: str) -> str:
            return '\n'.join(text.splitlines()[-lines:])
        return f'--- stdout\n{tail(self.out)}\n--- stderr\n{tail(self.err)}'


def bad_lines(text: str) -> List[str]:
    """Return the lines of a log that a clean run must not have."""
    return [line for line in text.splitlines() if BAD_LINE.search(line)]


def cli(name: str, args: List[str], domain: int, log_dir: Path) -> Proc:
    """Start ``cspr-traj ARGS`` (as ``python -m cspr_dynamic_traj.cli``)."""
    return Proc(name, [sys.executable, '-m', 'cspr_dynamic_traj.cli', *args], domain, log_dir)


def node(kind: str, domain: int, log_dir: Path, *ros_args: str) -> Proc:
    """Start ``trajectory_generator`` or ``winch_simulator`` on the lab robot."""
    module = {'generator': 'trajectory_generator', 'simulator': 'winch_simulator'}[kind]
    return Proc(kind, [sys.executable, '-m', f'cspr_dynamic_traj.ros.{module}', '--ros-args',
                       '--params-file', ROBOT_FILE, *ros_args], domain, log_dir)


def console_script(name: str) -> str:
    """Return the path of an installed console script (beside this Python, as pip puts it)."""
    path = Path(sys.executable).parent / name
    assert path.exists(), f'{name} is not installed beside {sys.executable}: pip install -e .'
    return str(path)


def user_node(kind: str, domain: int, log_dir: Path, *ros_args: str) -> Proc:
    """Start a node as the README does: its console script with config/lab_robot.yaml."""
    script = {'generator': 'trajectory_generator', 'simulator': 'winch_simulator'}[kind]
    return Proc(kind, [console_script(script), '--ros-args', '--params-file', ROBOT_FILE,
                       *ros_args], domain, log_dir)


def start_pair(domain: int, log_dir: Path, *ros_args: str,
               rest: Optional[List[float]] = None) -> List[Proc]:
    """
    Start the generator and the simulator as a user does, on the default command stream.

    The simulator follows ``cable_trajectory`` (its default) and both nodes rest at one
    point: ``rest`` (the generator's ``rest_position`` and the simulator's
    ``initial_position``), or both at their defaults when it is None.
    """
    at = [] if rest is None else ['-p', f'rest_position:={list(map(float, rest))}']
    start = [] if rest is None else ['-p', f'initial_position:={list(map(float, rest))}']
    return [node('generator', domain, log_dir, *at, *ros_args),
            node('simulator', domain, log_dir, *start, *ros_args)]


def stop_all(procs: List[Optional[Proc]]) -> None:
    """Stop every process still running (SIGINT, then SIGKILL after a deadline)."""
    for proc in procs:
        if proc is not None and proc.proc.poll() is None:
            try:
                proc.stop()
            except AssertionError:
                pass


def run_cli(args: List[str], domain: int, log_dir: Path, timeout: float = 60.0) -> Proc:
    """Run ``cspr-traj ARGS`` to its end (with a deadline); return the finished process."""
    proc = cli(args[0], args, domain, log_dir)
    proc.wait(timeout)
    proc.took = time.monotonic() - proc.started
    return proc


class Watcher:
    """The test's own participant on ``domain``: subscriptions spun in bounded spin_once."""

    def __init__(self, domain: int, name: str = 'test_watcher') -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until ``condition`` holds; fail naming ``what`` after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'no {what} within {timeout} s'
            self.executor.spin_once(timeout_sec=0.02)

    def spin_while(self, proc: Proc, timeout: float) -> int:
        """Spin until ``proc`` exits (with a deadline); return its exit status."""
        deadline = time.monotonic() + timeout
        while proc.proc.poll() is None:
            assert time.monotonic() < deadline, f'{proc.name} still running:\n{proc.logs()}'
            self.executor.spin_once(timeout_sec=0.02)
        return proc.proc.returncode

    def publishers(self, topic: str) -> List[str]:
        """Return the nodes publishing ``topic``, as /namespace/name."""
        return sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                      for i in self.node.get_publishers_info_by_topic(topic))

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
