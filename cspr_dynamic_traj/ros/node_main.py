"""
The ``main()`` of a node process: start, spin until a stop, log it, clean up, shut down.

rclpy's own signal handlers shut the context down at once, inside the signal handler and
under whatever callback runs: a stream thread then publishes into a dead context, a clock
read or publish fails with a FATAL line, and the node cannot say that it stops. Here a
signal only asks the spin loop to stop between callbacks (``stop_signals``); the node logs
why it stops and is destroyed while the context is still valid, and rclpy shuts down last.
"""

from typing import Callable, List, Optional

import rclpy
from rclpy.executors import ExternalShutdownException

from . import stop_signals
from .spin import spin_events
from ..core.errors import InvalidInput


def run_node(make_node: Callable[[], object], name: str,
             args: Optional[List[str]] = None) -> int:
    """
    Run ``make_node()`` until Ctrl-C, SIGTERM or shutdown; 1 if it refuses its parameters.

    The node raises ``InvalidInput`` for a parameter it refuses (logged FATAL under
    ``name``); it has ``log_shutdown(reason)``, called while the context is valid. A node
    whose ``failure`` (a reason, if it has one) turns non-empty has failed: the spin ends
    and the exit code is 1. A clean-up still running STOP_DEADLINE_S after the first signal
    ends the process (``stop_signals``).
    """
    with stop_signals.StopSignals(exit_after_s=stop_signals.STOP_DEADLINE_S) as signals:
        stop_signals.init(args)
        try:
            node = make_node()
        except InvalidInput as err:
            rclpy.logging.get_logger(name).fatal(f'refusing to start: {err}')
            rclpy.try_shutdown()
            return 1

        def failure() -> str:
            """Return why the node failed, or ''."""
            return getattr(node, 'failure', '')

        try:
            spin_events(node, stop=lambda: signals.requested.is_set() or bool(failure()))
        except ExternalShutdownException:
            pass
        finally:
            if node.context.ok():
                node.log_shutdown(signals.signal_name or failure() or 'shutdown requested')
            node.destroy_node()
            rclpy.try_shutdown()
    return 1 if failure() else 0
