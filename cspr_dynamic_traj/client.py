"""
A programmatic client for the trajectory generator, and the ``cspr-traj call`` verb.

ros2cli does not come with the PyPI wheels, so this is how a script (or a shell) sets the
``request.*`` parameters and triggers a service. Every request parameter is set in one
``set_parameters_atomically`` call (unset ones to their 'not set' value), so the trigger
that follows always sees one consistent request, never a mix of two clients' values.

A generator just started is not ready at once: its services appear with discovery, and it
refuses to move until it knows the robot's state. ``wait_ready`` waits for both (the state
from the latched ``~/status``), so that ``cspr-traj call`` typed right after starting the
nodes waits instead of being refused.
"""

import argparse
import math
import sys
import time
from typing import Any, Callable, Optional, Sequence, Tuple

from .report import yaml_mapping
from .request_params import KEYS, REQUEST_PARAMETERS, unset_value

SERVICES = ('check', 'start', 'change_frequency', 'rescale', 'move_center', 'stop')
WAIT_TIMEOUT_S = 10.0
ANSWER_TIMEOUT_S = 30.0  # planning takes milliseconds: this only bounds a generator gone mute
WAIT_NOTICE_S = 0.5  # say what we wait for only when the wait is long enough to notice
SPIN_PERIOD_S = 0.05  # every wait is made of spins this short, so a signal is seen at once
EXIT_NOT_READY = 3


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
        self.status: Optional[dict] = None  # the last ~/status, once wait_ready watches it
        self._status_sub = None
        self._get_params = None
        self._require_state = None  # the future of the generator's require_state

    def wait_ready(self, timeout: float = WAIT_TIMEOUT_S, need_state: bool = True,
                   on_waiting: Optional[Callable[[str], None]] = None) -> Tuple[bool, str]:
        """
        Wait until the services are up and, if ``need_state``, the robot's state is known.

        Returns (ready, what is still missing). ``on_waiting(missing)`` is called once if
        the wait lasts longer than WAIT_NOTICE_S. A generator started with
        ``require_state:=false`` needs no known state.
        """
        self._watch_status()
        start = time.monotonic()
        noticed = on_waiting is None
        while True:
            missing = self._missing(need_state)
            elapsed = time.monotonic() - start
            if not missing or elapsed >= timeout:
                return not missing, missing
            if not noticed and elapsed >= WAIT_NOTICE_S:
                noticed = True
                on_waiting(missing)
            self.executor.spin_once(timeout_sec=SPIN_PERIOD_S)

    def _missing(self, need_state: bool) -> str:
        """Say what the generator still lacks to take a request ('' if nothing)."""
        clients = [self.param_client, *self.triggers.values()]
        down = sum(not c.service_is_ready() for c in clients)
        if down:
            return f'its services ({down} of {len(clients)} not up)'
        if not need_state or not self._state_required():
            return ''
        if self.status is None:
            return 'its status (not received yet)'
        state = self.status.get('robot_state')
        if state == 'known':
            return ''
        detail = self.status.get('robot_state_detail')
        return f"the robot's state ({state}: {detail})"

    def _watch_status(self) -> None:
        """Subscribe to the latched ~/status (once) and keep the last one in self.status."""
        if self._status_sub is not None:
            return
        from std_msgs.msg import String

        from .ros.qos import LATCHED_QOS
        self._status_sub = self.node.create_subscription(
            String, f'{self.base}/status', self._on_status, LATCHED_QOS)

    def _on_status(self, msg: Any) -> None:
        """Keep the last status that parses as a YAML mapping."""
        status = yaml_mapping(msg.data)
        if status is not None:
            self.status = status

    def _state_required(self) -> bool:
        """Whether the generator refuses motion until it knows the state (asked once)."""
        from rcl_interfaces.msg import ParameterType
        from rcl_interfaces.srv import GetParameters
        if self._require_state is None:
            if self._get_params is None:
                self._get_params = self.node.create_client(GetParameters,
                                                           f'{self.base}/get_parameters')
            if not self._get_params.service_is_ready():
                return True
            self._require_state = self._get_params.call_async(GetParameters.Request(
                names=['require_state']))
        if not self._require_state.done() or self._require_state.result() is None:
            return True
        values = self._require_state.result().values
        return not (values and values[0].type == ParameterType.PARAMETER_BOOL and
                    not values[0].bool_value)

    def wait(self, timeout: float = 10.0) -> bool:
        """Wait until the generator's services are available."""
        return all(self._wait_for(c, timeout)
                   for c in [self.param_client, *self.triggers.values()])

    def set_request(self, timeout: float = 10.0, **values) -> Tuple[bool, str]:
        """Set every request.* parameter in one atomic call; unset keys become 'not set'."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParametersAtomically
        unknown = sorted(set(values) - set(KEYS))
        if unknown:
            raise ValueError(f'unknown request key {unknown[0]!r}; accepted: '
                             f'{", ".join(KEYS)}')
        params = []
        for param in REQUEST_PARAMETERS:
            value = values.get(param.key)
            value = unset_value(param.key) if value is None else value
            if param.size:
                field = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                       double_array_value=[float(x) for x in value])
            else:
                field = ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                       double_value=float(value))
            params.append(Parameter(name=f'request.{param.key}', value=field))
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
        deadline = time.monotonic() + timeout
        if not self._wait_for(client, timeout):
            return None
        future = client.call_async(request)
        # Short spins, not spin_until_future_complete's one long wait: rclpy started without
        # its signal handlers (cspr-traj call) sees Ctrl-C only between waits.
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=SPIN_PERIOD_S)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def _wait_for(self, client, timeout: float) -> bool:
        """Wait for a service while spinning, so an in-process server can come up."""
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=SPIN_PERIOD_S)
        return True


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add the call subcommand."""
    parser = sub.add_parser('call', help='set request.* and call a generator service')
    parser.add_argument('service', choices=SERVICES)
    for param in REQUEST_PARAMETERS:
        if param.size:
            parser.add_argument(f'--{param.key.replace("_", "-")}', type=float,
                                nargs=param.size, metavar='X',
                                help=f'request.{param.key} ({param.size} numbers)')
        else:
            parser.add_argument(f'--{param.key}', type=float, help=f'request.{param.key}')
    parser.add_argument('--ns', '--namespace', dest='namespace', default='/cspr',
                        help='generator namespace (default /cspr)')
    parser.add_argument('--timeout', type=float, default=WAIT_TIMEOUT_S, metavar='S',
                        help='seconds to wait for the generator to be ready: services up and '
                        f'(but for check) the robot state known (default {WAIT_TIMEOUT_S:g})')
    parser.set_defaults(func=run, prog=parser.prog)


def run(args: argparse.Namespace) -> int:
    """Call the service; print the verdict; exit 0 accepted, 1 rejected, 3 not ready."""
    from .bag.ament_env import ensure_ament_prefix_path
    from .ros import stop_signals
    ensure_ament_prefix_path()
    prog = getattr(args, 'prog', 'cspr-traj call')
    values = {k: getattr(args, k) for k in KEYS if getattr(args, k) is not None}
    problem = _bad_arguments(args, values)
    if problem:
        print(f'{prog}: error: {problem}', file=sys.stderr)
        return 2
    # Nothing to finish on Ctrl-C or SIGTERM: leave the wait at once, then clean up.
    with stop_signals.StopSignals(interrupt=True):
        try:
            return _call_generator(args, values, prog)
        except KeyboardInterrupt:
            return stop_signals.EXIT_INTERRUPTED


def _bad_arguments(args: argparse.Namespace, values: dict) -> Optional[str]:
    """Say what is wrong with the command line (the namespace is normalised), or None."""
    from .command_line import seconds_problem
    from .ros.names import normalize_namespace
    try:
        args.namespace = normalize_namespace(args.namespace, '--ns')
    except ValueError as err:
        return str(err)
    problem = seconds_problem('--timeout', args.timeout)
    if problem:
        return problem
    for key, value in values.items():
        numbers = value if isinstance(value, list) else [value]
        if not all(math.isfinite(x) for x in numbers):
            return f'--{key}: got {value}; accepted: finite numbers'
    return None


def _call_generator(args: argparse.Namespace, values: dict, prog: str) -> int:
    """Wait until the generator is ready, make the request, print the verdict."""
    import rclpy
    from .ros import stop_signals
    stop_signals.init()
    node = rclpy.create_node('cspr_traj_call')
    try:
        client = GeneratorClient(node, args.namespace)
        need_state = args.service != 'check'
        what = "its services up and the robot's state known" if need_state else \
            'its services up'
        ready, missing = client.wait_ready(
            args.timeout, need_state, lambda now: print(
                f'{prog}: waiting up to {args.timeout:g} s for {client.base} to have {what}; '
                f'missing now: {now}', file=sys.stderr, flush=True))
        if not ready:
            print(f'{prog}: error: {client.base} not ready within {args.timeout:g} s: '
                  f'missing {missing}', file=sys.stderr)
            return EXIT_NOT_READY
        ok, message = client.request(args.service, ANSWER_TIMEOUT_S, **values)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(message)
    if message.startswith('no answer'):
        return EXIT_NOT_READY
    return 0 if ok else 1


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run as ``python -m cspr_dynamic_traj.client``: ``cspr-traj call ARGV``."""
    from .command_line import subcommand_main
    return subcommand_main(register_cli, 'call', argv)


if __name__ == '__main__':
    sys.exit(main())
