"""
What the sections that run node processes share: the lab ellipse, domains, signals.

Each such section runs the generator and the winch simulator as a user starts them
(``processes.node_command``), each run on a DDS domain of its own with localhost discovery
(``processes.environment``), and turns SIGTERM into KeyboardInterrupt while it runs so that
every node process is stopped on the way out.
"""

import importlib
import math
import os
import random
import signal
import sys
from typing import Dict, Tuple

from .harness import SectionSkipped

RATE = 1000.0
# The lab ellipse of config/lab_check.yaml at a mid-range frequency.
ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6], 'omega': 2.26}
REST = ELLIPSE['center']


def domain_id() -> int:
    """Return a domain id within CSPR_TEST_DOMAINS when set (the tests' rule), else 1-101."""
    low, high = (int(x) for x in os.environ.get('CSPR_TEST_DOMAINS', '1-101').split('-'))
    return random.SystemRandom().randint(low, high)


def new_domain_id() -> int:
    """Return a random DDS domain id for one section run (others share this machine)."""
    return random.SystemRandom().randint(1, 101)


def number(values: Dict[str, str], key: str) -> float:
    """Return a diagnostics value as a float (nan if absent or not a number)."""
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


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


def require_ros(*modules: str) -> str:
    """
    Skip the section unless it can run nodes here; return the lab robot's parameter file.

    It needs Linux (``/proc``) and rclpy, and ``modules``, importable. DDS discovery then
    stays on this machine, for this process as for the node processes.
    """
    if not sys.platform.startswith('linux'):
        raise SectionSkipped('needs Linux (/proc for the CPU time of processes)')
    from ..bag.ament_env import ensure_ament_prefix_path
    from ..requests import config_dir
    ensure_ament_prefix_path()
    try:
        for module in ('rclpy', *modules):
            importlib.import_module(module)
    except ImportError as err:
        raise SectionSkipped(f'rclpy cannot be imported ({err})') from None
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return os.path.join(config_dir(), 'lab_robot.yaml')
