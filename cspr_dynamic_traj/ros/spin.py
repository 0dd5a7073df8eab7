"""Spin a node until shutdown, surviving an exception raised by one bad request."""

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def spin_until_shutdown(node: Node) -> None:
    """
    Spin like rclpy.spin, but log and go on when one callback raises.

    rclpy's own parameter service raises out of the executor on a malformed request (an
    unknown ParameterValue type): with rclpy.spin that one message would end the node,
    and with it the cable stream. Ctrl-C and an external shutdown still end the loop.
    """
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context):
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
