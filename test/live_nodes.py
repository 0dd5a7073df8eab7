"""
Real processes for the operator-tool tests: the node pair, ``cspr-traj`` commands, a watcher.

Each process runs as a user starts it (``python -m ...`` with the lab robot's parameter
file), on the test's own domain id, localhost only, through the package's one launcher
(``cspr_dynamic_traj.processes``): ``Proc`` adds the read-outs the tests use, and the other
test modules that start processes (nethosts, test_faults) use it too. Its stdout and
stderr go to files; every wait is a poll with a deadline; every process is stopped (SIGINT,
SIGKILL after a deadline) and dies with the test process.
"""

from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Callable, List, Optional

from conftest import child_env, spin_until
from cspr_dynamic_traj.processes import cli_command, node_command, Process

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


class Proc(Process):
    """
    A test's child process (``processes.Process``) with the read-outs the tests use.

    ``proc`` is its Popen, ``out`` what it printed on stdout (``stdout='file'`` or
    ``'lines'``), ``err`` its log (stderr there), ``of``/``event`` its JSON lines by kind.
    """

    @property
    def proc(self) -> subprocess.Popen:
        """Return the underlying Popen."""
        return self.popen

    @property
    def out(self) -> str:
        """Return what the process printed on stdout so far."""
        return self.out_text()

    @property
    def err(self) -> str:
        """Return what the process printed on stderr so far (with stdout='log' both)."""
        return self.log_text()

    def of(self, kind: str, key: str = 'ev') -> List[dict]:
        """Return the JSON lines whose ``key`` is ``kind`` so far."""
        return [e for e in list(self.events) if e.get(key) == kind]

    def event(self, name: str) -> List[dict]:
        """Return the JSON lines whose ``event`` is ``name`` so far."""
        return self.of(name, 'event')

    def logs(self, lines: int = 30) -> str:
        """Return the ends of stdout and stderr, for failure messages."""
        def tail(text: str) -> str:
            return '\n'.join(text.splitlines()[-lines:])
        return f'--- stdout\n{tail(self.out)}\n--- stderr\n{tail(self.err)}'

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> Optional[int]:
        """Send ``sig``, wait with a deadline (SIGKILL after it); return the exit status."""
        return super().stop(((sig, timeout), (signal.SIGKILL, 10.0)))


def start(name: str, command: List[str], env: dict, log_dir: Path, cwd: Path = ROOT,
          stdout: str = 'file', **kwargs) -> Proc:
    """Start ``command`` in ``cwd``, logged in ``log_dir`` (``Process`` arguments)."""
    return Proc(name, command, env, str(log_dir), cwd=str(cwd), stdout=stdout, **kwargs)


def core_recorder(flush_interval_s: float) -> str:
    """
    Return a script: the recorder core writing JointStates to ``argv[1]`` at full speed.

    Message i has position[0] == i (a read-back tells that none is missing or reordered), in
    chunks of 4 KiB flushed every ``flush_interval_s``: a kill lands anywhere in the cycle. It
    prints ``ready`` once recording, and on SIGINT or SIGTERM the count it wrote.
    """
    return f"""
import sys
from cspr_dynamic_traj.bag.memcheck import joint_state_cdr
from cspr_dynamic_traj.bag.recorder import Recorder
recorder = Recorder(sys.argv[1], chunk_size=4096, flush_interval_s={flush_interval_s!r})
recorder.add_topic('/cspr/cable_setpoints', 'sensor_msgs/msg/JointState', '')
with recorder.handle_signals():
    print('ready', flush=True)
    i = 0
    while not recorder.stop_requested.is_set():
        stamp = 1_000_000_000 + i * 1_000_000
        recorder.record('/cspr/cable_setpoints', joint_state_cdr(stamp, (i, 0.0, 0.0)), stamp)
        i += 1
print(i, flush=True)
"""


def bad_lines(text: str) -> List[str]:
    """Return the lines of a log that a clean run must not have."""
    return [line for line in text.splitlines() if BAD_LINE.search(line)]


def cli(name: str, args: List[str], domain: int, log_dir: Path) -> Proc:
    """Start ``cspr-traj ARGS`` (as ``python -m cspr_dynamic_traj.cli``)."""
    return start(name, cli_command(*args), child_env(domain), log_dir)


def node(kind: str, domain: int, log_dir: Path, *ros_args: str) -> Proc:
    """Start ``trajectory_generator`` or ``winch_simulator`` on the lab robot."""
    module = {'generator': 'trajectory_generator', 'simulator': 'winch_simulator'}[kind]
    return start(kind, node_command(module, ROBOT_FILE, *ros_args), child_env(domain), log_dir)


def console_script(name: str) -> str:
    """Return the path of an installed console script (beside this Python, as pip puts it)."""
    path = Path(sys.executable).parent / name
    assert path.exists(), f'{name} is not installed beside {sys.executable}: pip install -e .'
    return str(path)


def user_node(kind: str, domain: int, log_dir: Path, *ros_args: str) -> Proc:
    """Start a node as the README does: its console script with config/lab_robot.yaml."""
    script = {'generator': 'trajectory_generator', 'simulator': 'winch_simulator'}[kind]
    return start(kind, [console_script(script), '--ros-args', '--params-file', ROBOT_FILE,
                        *ros_args], child_env(domain), log_dir)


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
        if proc is not None:
            proc.stop()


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
        spin_until(self.executor, condition, timeout, what, step=0.02)

    def spin_while(self, proc: Proc, timeout: float) -> int:
        """Spin until ``proc`` exits (with a deadline); return its exit status."""
        if not spin_until(self.executor, lambda: not proc.alive(), timeout, step=0.02):
            raise AssertionError(f'{proc.name} still running:\n{proc.logs()}')
        return proc.returncode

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
