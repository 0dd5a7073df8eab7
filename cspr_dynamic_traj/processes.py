"""
Node and CLI processes started as a user starts them, watched with deadlines, then stopped.

One launcher for the demo, the bench and the tests. A ``Process`` is one child:

* its command is what a user types (``node_command``: ``python -m
  cspr_dynamic_traj.ros.<node> --ros-args ...``; ``cli_command``: ``cspr-traj ...``), with an
  optional prefix (``ip netns exec NAME`` for a test host) and an environment of its own
  (``environment``: a domain id, localhost discovery, this very package on PYTHONPATH);
* it dies with this process (PR_SET_PDEATHSIG), so no node outlives a killed run;
* its output goes to a log file (``stdout='log'``, stdout and stderr together), or its
  stdout is read line by line by a thread (``'lines'``: JSON lines are parsed into
  ``events``; what a probe around a node prints), or it goes to a file of its own
  (``'file'``, ``<name>.out``: what a CLI prints on stdout kept apart from its errors);
  in the last two the log holds stderr;
* every wait is a poll with a deadline (``poll``, ``Process.wait_for``) that fails naming what
  it waited for and the end of the log, at once if the process died meanwhile;
* ``stop`` sends SIGINT, then SIGTERM, then SIGKILL, each after a deadline (a suspended
  process is continued first: a stopped process cannot act on SIGINT); ``suspend``,
  ``resume`` and ``kill`` are the faults a test inflicts.

``Processes`` is a set of them, stopped in reverse start order. ROS-free: the children run
rclpy, this module does not.
"""

import ctypes
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

PACKAGE_PARENT = str(Path(__file__).resolve().parents[1])
PR_SET_PDEATHSIG = 1
# SIGINT first (a node finishes cleanly: a recorder closes its bag), then harder.
STOP_SEQUENCE: Tuple[Tuple[int, float], ...] = (
    (signal.SIGINT, 10.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0))
POLL_INTERVAL_S = 0.02
STDOUT_MODES = ('log', 'lines', 'file')


class ProcessError(RuntimeError):
    """A process exited when it should run, or a wait ran past its deadline."""


def die_with_parent() -> None:
    """In the child, before exec: SIGKILL when the parent dies (PR_SET_PDEATHSIG)."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))


def environment(domain_id: Optional[int] = None, base: Optional[Dict[str, str]] = None,
                localhost: bool = True, **extra: str) -> Dict[str, str]:
    """
    Return a child's environment: ``base`` (default this one), the domain, this package.

    With ``localhost`` DDS discovery stays on this machine (``ROS_STATIC_PEERS`` dropped:
    LOCALHOST discovery would still contact them). ``extra`` is added last.
    """
    env = dict(os.environ if base is None else base)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    if localhost:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    # The children run the very package this process imported (a source tree or an install).
    path = [PACKAGE_PARENT] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep)
                               if p and p != PACKAGE_PARENT]
    env['PYTHONPATH'] = os.pathsep.join(path)
    env.update(extra)
    return env


def node_command(node: str, params_file: Optional[str] = None, *ros_args: str) -> List[str]:
    """Return the command of node ``trajectory_generator`` or ``winch_simulator``."""
    args = [sys.executable, '-m', f'cspr_dynamic_traj.ros.{node}', '--ros-args']
    if params_file:
        args += ['--params-file', params_file]
    return args + list(ros_args)


def cli_command(*args: str) -> List[str]:
    """Return the command of ``cspr-traj ARGS``."""
    return [sys.executable, '-m', 'cspr_dynamic_traj.cli', *args]


def poll(condition: Callable[[], bool], timeout: float, what: str,
         check: Optional[Callable[[], None]] = None,
         interval: float = POLL_INTERVAL_S) -> float:
    """
    Call ``condition`` until it holds; return the seconds it took.

    ``check`` runs before each try (it raises when something it watches died); past the
    deadline ProcessError names ``what``. ``interval`` is the sleep between tries (a caller
    that spins an executor instead passes a ``condition`` that spins, and 0).
    """
    start = time.monotonic()
    deadline = start + timeout
    while True:
        if check is not None:
            check()
        if condition():
            return time.monotonic() - start
        if time.monotonic() >= deadline:
            raise ProcessError(f'no {what} within {timeout:g} s')
        if interval > 0.0:
            time.sleep(interval)


class Process:
    """One child process: started at once, logged, watched, stopped (module docstring)."""

    def __init__(self, name: str, command: Sequence[str], env: Optional[Dict[str, str]] = None,
                 log_dir: Optional[str] = None, prefix: Sequence[str] = (),
                 stdout: str = 'log', cwd: Optional[str] = None) -> None:
        """Start ``prefix + command``; log to ``log_dir/<name>.log`` (a temporary folder)."""
        if stdout not in STDOUT_MODES:
            raise ValueError(f'stdout {stdout!r}: accepted {", ".join(STDOUT_MODES)}')
        self.name = name
        self.command = list(prefix) + list(command)
        folder = Path(log_dir or tempfile.mkdtemp(prefix='cspr_process_'))
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f'{name}.log'
        if path.exists():  # a restarted node keeps the log of the one before it
            path = folder / f'{name}_{time.monotonic_ns()}.log'
        self.log_path = path
        self._log = open(path, 'w', encoding='utf-8')
        self.out_path = path.with_suffix('.out') if stdout == 'file' else None
        out = open(self.out_path, 'w', encoding='utf-8') if self.out_path else None
        lines = stdout == 'lines'
        self.lines: List[str] = []
        self.events: List[dict] = []
        self.suspended = False
        self.started = time.monotonic()
        self._proc = subprocess.Popen(
            self.command, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if lines else (out or self._log),
            stderr=subprocess.STDOUT if stdout == 'log' else self._log,
            text=lines, preexec_fn=die_with_parent)
        if out is not None:
            out.close()  # the child has its own descriptor
        self._reader = None
        if lines:
            self._reader = threading.Thread(target=self._read, daemon=True,
                                            name=f'{name}_stdout')
            self._reader.start()

    def _read(self) -> None:
        for line in self._proc.stdout:
            line = line.rstrip('\n')
            self.lines.append(line)
            if line.startswith('{'):
                try:
                    self.events.append(json.loads(line))
                except ValueError:
                    pass

    # ---------------------------------------------------------------- read-out
    @property
    def pid(self) -> int:
        """Return the process id (with an ``ip netns exec`` prefix: the command's own)."""
        return self._proc.pid

    @property
    def popen(self) -> subprocess.Popen:
        """Return the underlying Popen."""
        return self._proc

    @property
    def returncode(self) -> Optional[int]:
        """Return the exit status, or None while it runs."""
        return self._proc.poll()

    def alive(self) -> bool:
        """Return whether the process still runs."""
        return self._proc.poll() is None

    def log_text(self) -> str:
        """Return the log so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def out_text(self) -> str:
        """Return what the process printed on stdout so far ('lines' or 'file')."""
        if self.out_path is not None:
            return self.out_path.read_text(errors='replace')
        return '\n'.join(self.lines)

    def log_tail(self, count: int = 15) -> str:
        """Return the last ``count`` lines of the log (and of stdout when read by lines)."""
        tail = self.log_text().splitlines()[-count:]
        if self._reader is not None:
            tail = self.lines[-count:] + ['--- stderr'] + tail
        return '\n'.join(tail)

    def check_alive(self) -> None:
        """Raise ProcessError, naming the log, if the process has exited."""
        if self._proc.poll() is not None:
            raise ProcessError(f'{self.name} exited with status {self._proc.returncode}; '
                               f'log {self.log_path}:\n{self.log_tail()}')

    # ------------------------------------------------------------------ waits
    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> float:
        """Poll ``condition`` while the process runs; return the seconds it took."""
        try:
            return poll(condition, timeout, what, check=self.check_alive)
        except ProcessError as err:
            if self.alive():
                raise ProcessError(f'{self.name}: {err}; log {self.log_path}:\n'
                                   f'{self.log_tail()}') from None
            raise

    def wait(self, timeout: float) -> int:
        """Wait for the exit with a deadline; past it SIGKILL and raise ProcessError."""
        try:
            code = self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(10)
            self._close()
            raise ProcessError(f'{self.name} still running after {timeout:g} s; log '
                               f'{self.log_path}:\n{self.log_tail()}') from None
        self._close()
        return code

    # ----------------------------------------------------------------- faults
    def suspend(self) -> int:
        """SIGSTOP the process; return the time of the signal [time.time_ns()]."""
        at_ns = time.time_ns()
        self._proc.send_signal(signal.SIGSTOP)
        self.suspended = True
        return at_ns

    def resume(self) -> int:
        """SIGCONT the process; return the time of the signal [time.time_ns()]."""
        at_ns = time.time_ns()
        self._proc.send_signal(signal.SIGCONT)
        self.suspended = False
        return at_ns

    def kill(self) -> int:
        """SIGKILL the process and reap it; return the time of the signal [time.time_ns()]."""
        at_ns = time.time_ns()
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait(10)
        self._close()
        return at_ns

    def stop(self, sequence: Sequence[Tuple[int, float]] = STOP_SEQUENCE) -> Optional[int]:
        """SIGINT, SIGTERM, SIGKILL, each until its deadline; return the exit status."""
        if self.suspended and self._proc.poll() is None:
            self.resume()
        for sig, wait in sequence:
            if self._proc.poll() is not None:
                break
            try:
                self._proc.send_signal(sig)
                self._proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
            except ProcessLookupError:
                break
        self._close()
        return self._proc.poll()

    def _close(self) -> None:
        """Close the log and stdout (here, not by the collector: no ResourceWarning later)."""
        if self._reader is not None and self._proc.poll() is not None:
            self._reader.join(5)
            if self._proc.stdout is not None:
                self._proc.stdout.close()
        if not self._log.closed:
            self._log.close()


class Processes:
    """Processes started together and stopped together, the last started first."""

    def __init__(self, log_dir: Optional[str] = None) -> None:
        """Log into ``log_dir`` (default a temporary folder)."""
        self.log_dir = str(log_dir or tempfile.mkdtemp(prefix='cspr_processes_'))
        self.started: Dict[str, Process] = {}

    def start(self, name: str, command: Sequence[str], env: Optional[Dict[str, str]] = None,
              **kwargs) -> Process:
        """Start a process (``Process`` arguments); a name already running is an error."""
        old = self.started.get(name)
        if old is not None and old.alive():
            raise ProcessError(f'{name} is already running (pid {old.pid})')
        proc = Process(name, command, env, self.log_dir, **kwargs)
        self.started[name] = proc
        return proc

    def __getitem__(self, name: str) -> Process:
        """Return the process started last under ``name``."""
        return self.started[name]

    def check_alive(self, *names: str) -> None:
        """Raise ProcessError if one of ``names`` (default all) has exited."""
        for name in names or list(self.started):
            self.started[name].check_alive()

    def stop(self, *names: str) -> Dict[str, Optional[int]]:
        """Stop ``names`` (default all, last started first); return their exit statuses."""
        chosen = names or list(reversed(list(self.started)))
        return {name: self.started[name].stop() for name in chosen}

    def __enter__(self) -> 'Processes':
        """Return self; every process is stopped at the end of the block."""
        return self

    def __exit__(self, *exc) -> None:
        """Stop every process, also on an error."""
        self.stop()
