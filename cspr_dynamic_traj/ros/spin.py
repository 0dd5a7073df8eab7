"""Spin a node until shutdown, surviving an exception raised by one bad request."""

import gc
from typing import Callable, Optional

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def events_executor(node: Node) -> Executor:
    """
    Return rclpy's EventsExecutor for the node's context, or a SingleThreadedExecutor.

    The EventsExecutor (C++, ``rclpy.experimental`` in Jazzy) dispatches a message for a
    fraction of the SingleThreadedExecutor's cost, which rebuilds its wait set in Python
    on every spin: at a 1 kHz stream that is the difference between keeping up and not.
    It is experimental, so an rclpy without it falls back to the stable executor.
    """
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an rclpy older than Jazzy
        return SingleThreadedExecutor(context=node.context)
    return EventsExecutor(context=node.context)


def spin_until_shutdown(node: Node, executor: Optional[Executor] = None,
                        stop: Optional[Callable[[], bool]] = None) -> None:
    """
    Spin like rclpy.spin, but log and go on when one callback raises.

    rclpy's own parameter service raises out of the executor on a malformed request (an
    unknown ParameterValue type): with rclpy.spin that one message would end the node,
    and with it the cable stream. Ctrl-C and an external shutdown still end the loop, and
    so does ``stop()`` turning true (checked between callbacks: a signal handler that sets
    a flag ends the spin without interrupting a callback half-way).
    ``executor`` defaults to a SingleThreadedExecutor on the node's context.
    """
    if executor is None:
        executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not (stop is not None and stop()):
            try:
                executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                break
            except KeyboardInterrupt:
                raise
            except Exception as err:  # one bad request must not end the node
                if not rclpy.ok(context=node.context):
                    break
                node.get_logger().error(f'a callback failed and was dropped: '
                                        f'{type(err).__name__}: {err}')
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def spin_events(node: Node, stop: Optional[Callable[[], bool]] = None) -> None:
    """
    Spin the node on the EventsExecutor (``events_executor``) until shutdown.

    The nodes' main(): a stream thread needs the GIL every period, and the wait-set
    executor takes it at every wake-up.  ``spin_once`` in a loop, not ``spin()``: with
    rclpy 7.1 Ctrl-C does not stop the EventsExecutor's ``spin()``, while Python's
    KeyboardInterrupt comes out of ``spin_once``.  What is alive when the spin starts
    (modules, numpy, rclpy, the node) is frozen out of the garbage collector, which then
    scans only what the run adds: a full collection of it pauses the stream (~17 ms).
    """
    gc.collect()
    gc.freeze()
    spin_until_shutdown(node, events_executor(node), stop)
