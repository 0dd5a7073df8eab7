"""
Test-wide set-up and helpers: DDS stays on this machine, each test on a domain of its own.

The helpers the test modules share (``from conftest import ...``): ``new_domain_id``,
``child_env`` (the environment of a child process on its own domain), ``spin_until`` /
``spin_for`` (an executor spun with bounded spin_once calls) and ``cli_in_process``.
"""

import contextlib
import io
import os
from pathlib import Path
import random
import subprocess
import sys
import time
from typing import Callable, Dict, Optional

from cspr_dynamic_traj.processes import environment, poll, ProcessError

# CSPR_TEST_DOMAINS='lo-hi' confines every domain id the tests pick to that range, so that
# test runs side by side on one machine (two checkouts, a developer and CI) never meet.
DOMAIN_RANGE = tuple(int(x) for x in os.environ.get('CSPR_TEST_DOMAINS', '1-100').split('-'))


def _worker_range(lo: int, hi: int) -> tuple:
    """Return this pytest-xdist worker's share of [lo, hi] (all of it without xdist)."""
    worker, count = os.environ.get('PYTEST_XDIST_WORKER', ''), os.environ.get(
        'PYTEST_XDIST_WORKER_COUNT', '')
    if not worker.startswith('gw') or not count.isdigit():
        return lo, hi
    index, count = int(worker[2:]), int(count)
    size = (hi - lo + 1) // count
    if size < 1:
        raise RuntimeError(f'CSPR_TEST_DOMAINS {lo}-{hi}: fewer domain ids than the '
                           f'{count} workers (accepted: at least one id a worker)')
    return lo + index * size, lo + (index + 1) * size - 1


# Parallel workers (pytest -n N) pick from disjoint shares: their nodes never meet.
DOMAIN_RANGE = _worker_range(*DOMAIN_RANGE)


def new_domain_id() -> int:
    """Return a random ROS domain id within CSPR_TEST_DOMAINS (default 1-100)."""
    return random.SystemRandom().randint(*DOMAIN_RANGE)


os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if os.environ.get('PYTEST_XDIST_WORKER') or 'ROS_DOMAIN_ID' not in os.environ:
    os.environ['ROS_DOMAIN_ID'] = str(new_domain_id())
# A venv install of the ROS 2 wheels keeps its ament index under sys.prefix.
if not os.environ.get('AMENT_PREFIX_PATH'):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix


def child_env(domain: Optional[int] = None, **extra: str) -> Dict[str, str]:
    """
    Return the environment of a test's child process on ``domain`` (default a new one).

    Localhost discovery, this package on PYTHONPATH, AMENT_PREFIX_PATH as set above and
    unbuffered output (``processes.environment``); ``extra`` is added last.
    """
    return environment(new_domain_id() if domain is None else domain, **extra)


def spin_until(executor, condition: Callable[[], bool], timeout: float = 5.0,
               what: Optional[str] = None, step: float = 0.01,
               check: Optional[Callable[[], None]] = None) -> bool:
    """
    Spin ``executor`` (spin_once of ``step`` s) until ``condition()`` holds; return it.

    Past ``timeout`` seconds return False, or with ``what`` fail naming it. ``check`` runs
    before each try (it raises when something it watches died, e.g. a process).
    """
    def spun() -> bool:
        if condition():
            return True
        executor.spin_once(timeout_sec=step)
        return False
    try:
        poll(spun, timeout, what or 'condition', check=check, interval=0.0)
    except ProcessError as err:
        if what is not None:
            raise AssertionError(str(err)) from None
        return bool(condition())
    return True


def spin_for(executor, seconds: float, step: float = 0.005) -> None:
    """Spin ``executor`` for a fixed wall time (when the passing of time is the scenario)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=step)


def cli_in_process(*args: str) -> subprocess.CompletedProcess:
    """
    Run ``cspr-traj ARGS`` in this process from the package root, as its process would run.

    Return what a process would: the status (main()'s, or SystemExit's: argparse exits 2),
    stdout and stderr. For tests of many cases (no interpreter start-up per case); each
    such test runs one of its cases as a real process too.
    """
    from cspr_dynamic_traj import cli
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(Path(__file__).resolve().parents[1]), \
            contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main(list(args))
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else int(exit_.code is not None)
    return subprocess.CompletedProcess(['cspr-traj', *args], status, out.getvalue(),
                                       err.getvalue())
