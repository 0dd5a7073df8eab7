"""
A programmatic client for the trajectory generator, and the ``cspr-traj call`` verb.

ros2cli does not come with the PyPI wheels, so this is how a script (or a shell) sets the
``request.*`` parameters and triggers a service. Every request parameter is set in one
``set_parameters_atomically`` call (unset ones to their 'not set' value), so the trigger
that follows always sees one consistent request, never a mix of two clients' values.
"""

import argparse
import math
import sys
from typing import Optional, Sequence, Tuple

ARRAY_KEYS = {'center': 3, 'amplitude': 3, 'phase': 3, 'semi_axes': 2, 'normal': 3,
              'major_axis': 3}
SCALAR_KEYS = ('omega', 'factor', 'duration')
SERVICES = ('check', 'start', 'change_frequency', 'rescale', 'move_center', 'stop')


class GeneratorClient:
    """Set request.* atomically and call the generator's Trigger services."""

    def __init__(self, node, namespace: str = '/cspr', name: str = 'trajectory_generator',
                 executor=None):
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import Trigger
        self.node = node
        if executor is None:
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
        # Spinning through the caller's executor lets one test process hold both ends.
        self.executor = executor
        base = f'{namespace.rstrip("/")}/{name}'
        self.base = base
        self.param_client = node.create_client(SetParametersAtomically,
                                               f'{base}/set_parameters_atomically')
        self.triggers = {s: node.create_client(Trigger, f'{base}/{s}') for s in SERVICES}

    def wait(self, timeout: float = 10.0) -> bool:
        """Wait until the generator's services are available."""
        return all(self._wait_for(c, timeout)
                   for c in [self.param_client, *self.triggers.values()])

    def set_request(self, timeout: float = 10.0, **values) -> Tuple[bool, str]:
        """Set every request.* parameter in one atomic call; unset keys become 'not set'."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParametersAtomically
        unknown = sorted(set(values) - set(ARRAY_KEYS) - set(SCALAR_KEYS))
        if unknown:
            raise ValueError(f'unknown request key {unknown[0]!r}; accepted: '
                             f'{", ".join(list(ARRAY_KEYS) + list(SCALAR_KEYS))}')
        params = []
        for key in ARRAY_KEYS:
            array = [float(x) for x in (values.get(key) or [])]
            params.append(Parameter(name=f'request.{key}', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=array)))
        for key in SCALAR_KEYS:
            number = values.get(key)
            params.append(Parameter(name=f'request.{key}', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE,
                double_value=0.0 if number is None else float(number))))
        result = self._call(self.param_client, SetParametersAtomically.Request(
            parameters=params), timeout)
        if result is None:
            return False, f'no answer from {self.base}/set_parameters_atomically'
        return result.result.successful, result.result.reason

    def trigger(self, service: str, timeout: float = 30.0) -> Tuple[bool, str]:
        """Call one Trigger service: (success, message)."""
        from std_srvs.srv import Trigger
        if service not in self.triggers:
            raise ValueError(f'unknown service {service!r}; accepted: {", ".join(SERVICES)}')
        result = self._call(self.triggers[service], Trigger.Request(), timeout)
        if result is None:
            return False, f'no answer from {self.base}/{service} within {timeout} s'
        return result.success, result.message

    def request(self, service: str, timeout: float = 30.0, **values) -> Tuple[bool, str]:
        """Set the request atomically, then trigger the service."""
        ok, reason = self.set_request(timeout, **values)
        if not ok:
            return False, f'request rejected by the parameter check: {reason}'
        return self.trigger(service, timeout)

    def _call(self, client, request, timeout: float):
        if not self._wait_for(client, timeout):
            return None
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        return future.result() if future.done() else None

    def _wait_for(self, client, timeout: float) -> bool:
        """Wait for a service while spinning, so an in-process server can come up."""
        import time
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add the call subcommand."""
    parser = sub.add_parser('call', help='set request.* and call a generator service')
    parser.add_argument('service', choices=SERVICES)
    for key, size in ARRAY_KEYS.items():
        parser.add_argument(f'--{key.replace("_", "-")}', type=float, nargs=size,
                            metavar='X', help=f'request.{key} ({size} numbers)')
    for key in SCALAR_KEYS:
        parser.add_argument(f'--{key}', type=float, help=f'request.{key}')
    parser.add_argument('--namespace', default='/cspr', help='generator namespace')
    parser.add_argument('--timeout', type=float, default=30.0, help='seconds to wait')
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Call the service; print the verdict; exit 0 accepted, 1 rejected, 3 no generator."""
    from .bag.ament_env import ensure_ament_prefix_path
    ensure_ament_prefix_path()
    import rclpy
    values = {k: getattr(args, k) for k in list(ARRAY_KEYS) + list(SCALAR_KEYS)
              if getattr(args, k) is not None}
    for key, value in values.items():
        numbers = value if isinstance(value, list) else [value]
        if not all(math.isfinite(x) for x in numbers):
            print(f'cspr-traj call: error: --{key}: got {value}; accepted: finite numbers',
                  file=sys.stderr)
            return 2
    rclpy.init()
    node = rclpy.create_node('cspr_traj_call')
    try:
        client = GeneratorClient(node, args.namespace)
        ok, message = client.request(args.service, args.timeout, **values)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(message)
    if message.startswith('no answer'):
        return 3
    return 0 if ok else 1


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run as ``python -m cspr_dynamic_traj.client``."""
    from .cli import main as cli_main
    return cli_main(['call'] + list(sys.argv[1:] if argv is None else argv))
