"""
SIGINT and SIGTERM as a request to stop, handled before rclpy's context goes down.

rclpy's own handlers (installed by ``rclpy.init`` on the default context) shut the context
down inside the signal handler, *before* the program's ``finally`` runs: whatever the
program does on its way out (finish a bag, log what it did, destroy its node) then meets an
invalid context, and rcl prints ``Failed to publish log message to rosout: publisher's
context is invalid`` or raises out of a half-made node. Here the order is the program's:
``init()`` starts rclpy without those handlers, ``StopSignals`` turns the two signals into
a stop request (or a ``KeyboardInterrupt``), the program stops its loop, cleans up while the
context is still valid, and shuts rclpy down last.
"""

import os
import signal
import sys
import threading
import time
from typing import Any, Callable, List, Optional

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_INTERRUPTED = 130  # what a shell reports for a command ended by Ctrl-C
# A node whose clean-up hangs (a stuck executor or middleware call) must still end: an
# operator's Ctrl-C, a launcher's SIGTERM and a supervisor all count on it.
EXIT_STOP_OVERDUE = 1
STOP_DEADLINE_S = 10.0


def init(args: Optional[List[str]] = None) -> None:
    """Initialise rclpy's default context without rclpy's signal handlers."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


class StopSignals:
    """
    Within the block, SIGINT and SIGTERM set ``requested`` (and call ``on_stop``).

    With ``interrupt=True`` both raise ``KeyboardInterrupt`` instead, for commands with
    nothing to finish (a service call, a status view): the exception leaves any wait at
    once. Without it the signal only sets a flag, so a callback half way through writing a
    bag is never cut; the loop sees the flag within its spin period. Further signals while
    stopping are absorbed: the clean-up is bounded, and a bag cut in it would be lost.
    With ``exit_after_s`` (the nodes: STOP_DEADLINE_S) a process still running that long
    after the first signal says so on stderr and exits with EXIT_STOP_OVERDUE.
    """

    def __init__(self, on_stop: Optional[Callable[[], None]] = None,
                 interrupt: bool = False, exit_after_s: Optional[float] = None) -> None:
        self.requested = threading.Event()
        self.signal_name = ''  # the first signal's name (SIGINT, SIGTERM), once one came
        self._on_stop = on_stop
        self._interrupt = interrupt
        self._exit_after_s = exit_after_s
        self._previous: dict = {}

    def __enter__(self) -> 'StopSignals':
        self._previous = {sig: signal.signal(sig, self._handle) for sig in SIGNALS}
        return self

    def __exit__(self, *exc_info: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: Any) -> None:
        first = not self.requested.is_set()
        if first:
            self.signal_name = signal.Signals(signum).name
        self.requested.set()
        if first and self._exit_after_s is not None:
            threading.Thread(target=_exit_after, args=(self._exit_after_s, self.signal_name),
                             daemon=True, name='stop_deadline').start()
        if self._interrupt and first:
            raise KeyboardInterrupt
        if first and self._on_stop is not None:
            self._on_stop()


def _exit_after(seconds: float, signal_name: str) -> None:
    """End the process with EXIT_STOP_OVERDUE if it is still here ``seconds`` from now."""
    time.sleep(seconds)
    sys.stderr.write(f'[ERROR] the clean-up after {signal_name} did not finish within '
                     f'{seconds:g} s: exiting with status {EXIT_STOP_OVERDUE}\n')
    sys.stderr.flush()
    os._exit(EXIT_STOP_OVERDUE)
