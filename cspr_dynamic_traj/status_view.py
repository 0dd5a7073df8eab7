"""
``cspr-traj status``: what the generator and the simulator of one namespace are doing.

ros2cli is not in the wheels and the generator's ``~/status`` is YAML inside a
``std_msgs/String``, so this is the operator's view: the generator's phase, its active and
pending segments with their durations and margins, the robot state it knows (all from the
latched ``~/status``), its health and the simulator's (``/diagnostics``: level, watchdog,
slack events, tracking error). Once, or ``--follow``: reprinted whenever the view changes,
until Ctrl-C. ``--json`` prints the same view as one JSON object (a line each in follow).
"""

import argparse
import datetime
import json
import math
import sys
from typing import Any, Optional

from .core.plain import plain_data
from .report import yaml_mapping

GENERATOR = 'trajectory_generator'
SIMULATOR_HARDWARE_ID = 'cspr_winch_simulator'
SIMULATOR_SUFFIX = ': simulated cable drive'
DEFAULT_TIMEOUT_S = 5.0
# Once the generator's status is in, how long to wait for the diagnostics (1 and 2 Hz): a
# robot without the simulator has none of its own, and waits no longer than this.
DIAGNOSTICS_GRACE_S = 3.0
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
# Simulator figures that move with every report: shown in neither view, so follow reprints
# on a change of state, not twice a second.
VOLATILE = ('sim time [s]', 'real-time factor', 'min tension [N]', 'max tension [N]',
            'setpoints late', 'setpoints restamped on arrival')
EXIT_NO_GENERATOR = 3


class StatusWatch:
    """Collect a namespace's generator status and the diagnostics of its two nodes."""

    def __init__(self, node: Any, namespace: str = '/cspr') -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import String

        from .ros.qos import latched_qos
        self.namespace = namespace
        self.generator = f'{namespace}/{GENERATOR}'
        self.status: Optional[dict] = None
        self.generator_health: Optional[dict] = None
        self.simulator: Optional[dict] = None
        # Depth 10, not the writer's 1: phase changes 0.1 s apart must each be seen by a
        # follow loop held up for longer.
        node.create_subscription(String, f'{self.generator}/status', self._on_status,
                                 latched_qos(10))
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)

    @property
    def complete(self) -> bool:
        """Whether every part of the view has arrived."""
        return None not in (self.status, self.generator_health, self.simulator)

    def _on_status(self, msg: Any) -> None:
        """Keep the last status that parses as a YAML mapping."""
        status = yaml_mapping(msg.data)
        if status is not None:
            self.status = status

    def _on_diagnostics(self, msg: Any) -> None:
        """Keep the last status of the generator and of this namespace's simulator."""
        for status in msg.status:
            if status.hardware_id == self.generator:
                self.generator_health = _health(status)
            elif status.hardware_id == SIMULATOR_HARDWARE_ID and \
                    _namespace_of(status.name) == self.namespace:
                self.simulator = _health(status)

    def view(self) -> dict:
        """Return the view: plain data, the same for text and JSON."""
        return {'namespace': self.namespace,
                'generator': generator_view(self.generator, self.status,
                                            self.generator_health),
                'simulator': simulator_view(self.simulator)}


def _health(status: Any) -> dict:
    """Return a DiagnosticStatus as plain data."""
    level = status.level[0] if isinstance(status.level, (bytes, bytearray)) else status.level
    return {'name': status.name, 'level': LEVELS.get(int(level), str(level)),
            'message': status.message, 'values': {kv.key: kv.value for kv in status.values}}


def _namespace_of(status_name: str) -> str:
    """Return the namespace of the node in a status name '/ns/node: what'."""
    node = status_name.split(': ', 1)[0]
    return node.rsplit('/', 1)[0] or '/'


def generator_view(node: str, status: Optional[dict], health: Optional[dict]) -> Optional[dict]:
    """Return the generator's part of the view, or None if nothing came from it."""
    if status is None and health is None:
        return None
    status = status or {}
    robot = status.get('robot') or {}
    pending = status.get('pending') or []
    active = status.get('active')
    return {'node': node, 'phase': status.get('phase'), 'plan_time': status.get('time'),
            'robot_state': status.get('robot_state'),
            'robot_state_detail': status.get('robot_state_detail'),
            'level': health['level'] if health else None,
            'message': health['message'] if health else None,
            'active': segment_view(active, robot) if active else None,
            'pending': [segment_view(s, robot) for s in pending]}


def segment_view(segment: dict, robot: dict) -> dict:
    """Return a segment's timing and margins, with the distance of each to its limit."""
    out = {'phase': segment.get('phase'), 'kind': segment.get('kind'),
           't_start': segment.get('t_start'), 'duration': segment.get('duration'),
           'omega': segment.get('omega')}
    for key in ('exact', 'bound', 'min_tension', 'max_tension', 'max_cable_speed'):
        if segment.get(key) is not None:
            out[key] = segment[key]
    margin = {}
    if out['duration'] and out.get('exact'):
        margin['duration'] = out['duration'] / out['exact'] - 1.0
    if 'min_tension' in out:
        margin['tension_min'] = out['min_tension'] - float(robot.get('tension_min') or 0.0)
    for key, limit in (('max_tension', 'tension_max'), ('max_cable_speed', 'cable_speed_max')):
        bound = _limit(robot.get(limit))
        if key in out and bound is not None:
            margin[limit] = bound - out[key]
    out['margin'] = margin
    return out


def _limit(value: Any) -> Optional[float]:
    """Return a robot limit, or None where there is none (0 or inf)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if 0.0 < number < math.inf else None


def simulator_view(health: Optional[dict]) -> Optional[dict]:
    """Return the simulator's part of the view, or None if it sent no diagnostics."""
    if health is None:
        return None
    values = {k: _typed(v) for k, v in health['values'].items()
              if k not in VOLATILE and not k.startswith('latency')}
    return {'node': health['name'][:-len(SIMULATOR_SUFFIX)]
            if health['name'].endswith(SIMULATOR_SUFFIX) else health['name'],
            'level': health['level'], 'message': health['message'], 'values': values}


def _typed(text: str) -> Any:
    """Return a diagnostic value as a number where it is one, else the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def to_text(view: dict) -> str:
    """Render the view for a terminal."""
    lines = [f'{view["namespace"]}']
    gen = view['generator']
    if gen is None:
        lines.append(f'generator  no status from {view["namespace"]}/{GENERATOR}')
    else:
        health = f'{gen["level"]} {gen["message"]}' if gen['level'] else 'no diagnostics'
        lines.append(f'generator  {gen["node"]}: {health}')
        lines.append(f'  phase    {gen["phase"]} (plan time {_num(gen["plan_time"], "s")})')
        lines.append(f'  robot    {gen["robot_state"]}: {gen["robot_state_detail"]}')
        if gen['active']:
            lines.append(f'  active   {_segment_text(gen["active"])}')
        for segment in gen['pending']:
            lines.append(f'  pending  {_segment_text(segment)}')
    sim = view['simulator']
    if sim is None:
        lines.append('simulator  no diagnostics')
    else:
        values = sim['values']
        lines.append(f'simulator  {sim["node"]}: {sim["level"]} {sim["message"]}')
        lines.append(f'  watchdog {values.get("watchdog")} ({values.get("watchdog trips")} '
                     f'trips); slack events {values.get("slack events")} (slack now: '
                     f'{values.get("slack cables now")}); max tracking error '
                     f'{_mm(values.get("max tracking error [m]"))}')
    return '\n'.join(lines)


def _segment_text(segment: dict) -> str:
    """One line: phase, start, duration, then the margins a transition has."""
    duration = 'open-ended' if segment['duration'] is None else _num(segment['duration'], 's')
    parts = [f'{segment["phase"]:<16} from {_num(segment["t_start"], "s")}, {duration}']
    margin = segment['margin']
    if 'exact' in segment:
        extra = f', {margin["duration"] * 100:+.1f} %' if 'duration' in margin else ''
        bound = f', bound {_num(segment["bound"], "s")}' if 'bound' in segment else ''
        parts.append(f'exact {_num(segment["exact"], "s")}{extra}{bound}')
    if 'min_tension' in segment:
        parts.append(f'tension {_num(segment["min_tension"], "N", 2)} '
                     f'({margin["tension_min"]:+.2f} N over the minimum)')
    if 'tension_max' in margin:
        parts.append(f'max {_num(segment["max_tension"], "N", 2)} '
                     f'({margin["tension_max"]:.2f} N below the limit)')
    if 'cable_speed_max' in margin:
        parts.append(f'cable speed {_num(segment["max_cable_speed"], "m/s", 2)} '
                     f'({margin["cable_speed_max"]:.2f} m/s below the limit)')
    return '; '.join(parts)


def _num(value: Any, unit: str, digits: int = 3) -> str:
    """Format a number with its unit ('?' if missing)."""
    if value is None:
        return '?'
    return f'{float(value):.{digits}f} {unit}'


def _mm(value: Any) -> str:
    """Format a length in metres as millimetres ('?' if not a number)."""
    try:
        return f'{float(value) * 1e3:.3g} mm'
    except (TypeError, ValueError):
        return '?'


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add the status subcommand."""
    parser = sub.add_parser('status', help="show the generator's phase, segments, robot "
                            "state and the simulator's diagnostics")
    parser.add_argument('--ns', default='/cspr', help='namespace of the nodes (default /cspr)')
    parser.add_argument('--follow', action='store_true',
                        help='reprint whenever the view changes, until Ctrl-C')
    parser.add_argument('--json', action='store_true',
                        help='print JSON (one object; one line each with --follow)')
    parser.add_argument('--timeout', type=float, default=DEFAULT_TIMEOUT_S, metavar='S',
                        help='seconds to wait for the generator (default '
                        f'{DEFAULT_TIMEOUT_S:g})')
    parser.set_defaults(func=run, prog=parser.prog)


def run(args: argparse.Namespace) -> int:
    """Print the view once or on every change; exit 0, 2 bad input, 3 no generator."""
    from .bag.ament_env import ensure_ament_prefix_path
    from .command_line import seconds_problem
    from .ros import stop_signals
    from .ros.names import normalize_namespace
    prog = getattr(args, 'prog', 'cspr-traj status')
    try:
        namespace = normalize_namespace(args.ns, '--ns')
    except ValueError as err:
        print(f'{prog}: error: {err}', file=sys.stderr)
        return 2
    problem = seconds_problem('--timeout', args.timeout)
    if problem:
        print(f'{prog}: error: {problem}', file=sys.stderr)
        return 2
    ensure_ament_prefix_path()
    # The signal only ends the follow loop: the view is never cut half printed.
    with stop_signals.StopSignals() as stop:
        return _watch(args, namespace, stop.requested)


def _watch(args: argparse.Namespace, namespace: str, stop: Any) -> int:
    """Spin a node of our own, print the view; return the exit status."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from .ros import stop_signals
    stop_signals.init()
    node = rclpy.create_node('cspr_traj_status')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        watch = StatusWatch(node, namespace)
        _first_view(watch, executor, args.timeout, stop)
        if not stop.is_set():
            _show(watch, executor, args, stop)
        return 0 if watch.status is not None else EXIT_NO_GENERATOR
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


def _show(watch: StatusWatch, executor: Any, args: argparse.Namespace, stop: Any) -> None:
    """Print the view; with --follow again on every change, until a stop request."""
    render = _json_text if args.json else to_text
    shown = render(watch.view())
    _print(shown, args.json)
    while args.follow and not stop.is_set():
        executor.spin_once(timeout_sec=0.1)
        # Compared as printed: a figure the text does not show reprints only the JSON.
        text = render(watch.view())
        if text != shown:
            shown = text
            _print(text, args.json)


def _first_view(watch: StatusWatch, executor: Any, timeout: float, stop: Any) -> None:
    """Spin until every part arrived, the grace after the status ran out, or the timeout."""
    import time
    start = time.monotonic()
    status_at = None
    while not stop.is_set() and not watch.complete:
        now = time.monotonic()
        if watch.status is not None and status_at is None:
            status_at = now
        if now - start >= timeout or (status_at and now - status_at >= DIAGNOSTICS_GRACE_S):
            return
        executor.spin_once(timeout_sec=0.05)


def _json_text(view: dict) -> str:
    """Render the view as one line of JSON (NaN and inf as null)."""
    return json.dumps(plain_data(view, 'null'))


def _print(text: str, as_json: bool) -> None:
    """Print one rendered view, stamped with the local time it is printed."""
    now = datetime.datetime.now()
    if as_json:
        stamp = json.dumps(now.isoformat(timespec='milliseconds'))
        print(f'{{"time": {stamp}, {text[1:]}', flush=True)
    else:
        print(f'{now:%H:%M:%S.%f}'[:-3] + '  ' + text + '\n', flush=True)
