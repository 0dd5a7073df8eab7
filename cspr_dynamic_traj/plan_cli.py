"""``cspr-traj plan``: plan a request sequence offline, report it, sample it to CSV."""

import argparse
import csv
import math
import sys
from typing import Any, List, Optional, TextIO

import numpy as np

from .core.durations import DEFAULT_CONTROL_RATE, DEFAULT_DURATION_TOLERANCE
from .core.durations import DEFAULT_TENSION_MARGIN, Options
from .core.errors import Infeasible, InvalidInput
from .core.laws import DEFAULT_FREQUENCY_LAW, DEFAULT_LAW
from .core.plan import Plan, plan_sequence
from .core.solve import margins
from .core.validate import finite_float
from .report import fmt, to_json
from .requests import load_request

PLAN_KEYS = {'robot', 'ellipse', 'omega', 'sequence', 'duration_mode', 'tension_margin',
             'duration_tolerance', 'motion_law', 'frequency_law', 'control_rate'}
CSV_COLUMNS = ['t', 'x', 'y', 'z', 'vx', 'vy', 'vz', 'ax', 'ay', 'az', 'rho1', 'rho2', 'rho3',
               'rhodot1', 'rhodot2', 'rhodot3', 'tau1', 'tau2', 'tau3', 'segment']
RATE_RANGE = (1.0, 100000.0)
CONTROL_RATE_RANGE = (1.0, 5000.0)


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add the plan subcommand."""
    parser = sub.add_parser('plan', help='plan a sequence of transitions offline')
    parser.add_argument('request', help='request YAML with robot, ellipse, omega, sequence')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--csv', metavar='OUT.csv', help='write the plan sampled at --rate')
    parser.add_argument('--rate', type=float, default=1000.0, help='CSV sample rate [Hz]')
    parser.add_argument('--duration-mode', choices=('exact', 'bound'), default=None,
                        help='how transition durations are chosen (default: exact)')
    parser.set_defaults(func=run)


def load_plan_request(path: str, mode: Optional[str] = None) -> tuple:
    """Parse a plan request file: robot, ellipse, omega, steps and options."""
    request = load_request(path, PLAN_KEYS)
    steps = request.get('sequence')
    if 'sequence' not in request:
        raise InvalidInput('sequence', 'missing', 'a list of steps, e.g. [{start: {}}]')
    if not isinstance(steps, list):
        raise InvalidInput('sequence', f'got a {_type_name(steps)}',
                           'a list of steps, e.g. [{start: {}}, {stop: {}}]')
    if not steps:
        raise InvalidInput('sequence', 'empty', 'a list of steps, e.g. [{start: {}}]')
    rate = finite_float('control_rate', request.get('control_rate', DEFAULT_CONTROL_RATE),
                        'a rate in [1, 5000] Hz')
    if not CONTROL_RATE_RANGE[0] <= rate <= CONTROL_RATE_RANGE[1]:
        raise InvalidInput('control_rate', f'got {rate:g} Hz', 'a rate in [1, 5000] Hz')
    options = Options(mode or request.get('duration_mode', 'exact'),
                      request.get('tension_margin', DEFAULT_TENSION_MARGIN),
                      request.get('duration_tolerance', DEFAULT_DURATION_TOLERANCE),
                      request.get('motion_law', DEFAULT_LAW),
                      request.get('frequency_law', DEFAULT_FREQUENCY_LAW), 1.0 / rate)
    return request, steps, options


def _type_name(value: Any) -> str:
    """Return the YAML name of a value's type, for messages."""
    names = {dict: 'mapping', str: 'string', int: 'number', float: 'number', bool: 'boolean',
             type(None): 'null'}
    return names.get(type(value), type(value).__name__)


def run(args: argparse.Namespace) -> int:
    """Plan the request; write the CSV if asked; then print the report."""
    if not (math.isfinite(args.rate) and RATE_RANGE[0] <= args.rate <= RATE_RANGE[1]):
        raise InvalidInput('--rate', f'got {args.rate}', 'a rate in [1, 100000] Hz')
    request, steps, options = load_plan_request(args.request, args.duration_mode)
    try:
        plan = plan_sequence(request['robot'], request['ellipse'], request['omega'], steps,
                             options)
    except Infeasible as err:
        report = {'feasible': False, 'reason': str(err), 'segments': []}
        print(to_json(report) if args.json else f'INFEASIBLE: {err}')
        return 1
    report = plan_report(plan)
    if args.csv:
        # Written before anything is printed: an unwritable path is one line on stderr.
        try:
            with _open_csv(args.csv) as stream:
                write_csv(plan, stream, args.rate)
        except OSError as err:
            raise InvalidInput('--csv', f'cannot write {args.csv} ({err.strerror})',
                               'a writable file path') from None
    print(to_json(report) if args.json else plan_text(report))
    if args.csv and not args.json:
        print(f'wrote {args.csv}')
    return 0


def plan_report(plan: Plan) -> dict:
    """Return the plan as plain data: segments (Segment.to_dict), robot and options."""
    segments = []
    for segment in plan.segments:
        if segment.kind == 'rest' and segment.duration == 0.0:
            continue
        item = segment.to_dict()
        item.setdefault('bound', None)
        item.setdefault('exact', None)
        if 'min_tension' not in item:
            item['min_tension'] = (margins(plan.robot, segment).tension_min
                                   if math.isfinite(segment.duration) else None)
        segments.append(item)
    return {'feasible': True, 'duration': plan.end_time, 'segments': segments,
            'robot': plan.robot.to_dict(), 'options': plan.options.to_dict()}


def plan_text(report: dict) -> str:
    """Readable table of the plan."""
    lines = [f'PLANNED: {len(report["segments"])} segments, {report["duration"]:.3f} s',
             f'{"kind":<17}{"t_start":>9}{"duration":>10}{"bound":>10}{"exact":>10}'
             f'{"min tau [N]":>13}{"margin [N]":>12}']
    for s in report['segments']:
        exact = fmt(s['exact'], '', 3) if s.get('exact_below') is None else \
            f'<{fmt(s["exact_below"], "", 3)}'
        lines.append(f'{s["kind"]:<17}{s["t_start"]:>9.3f}{fmt(s["duration"], "", 3):>10}'
                     f'{fmt(s["bound"], "", 3):>10}{exact:>10}'
                     f'{fmt(s.get("min_tension"), "", 3):>13}'
                     f'{fmt(s.get("margin_held"), "", 3) if "margin_held" in s else "":>12}')
        if s.get('reason'):
            lines.append(f'  {s["reason"]}')
    return '\n'.join(lines)


def _open_csv(path: str) -> TextIO:
    try:
        return open(path, 'w', newline='', encoding='utf-8')
    except OSError as err:
        raise InvalidInput('--csv', f'cannot write {path} ({err.strerror})',
                           'a writable file path') from None


def write_csv(plan: Plan, stream: TextIO, rate: float) -> None:
    """Sample the plan at rate [Hz] and write the CSV columns of msg_docs/requests.md."""
    # One sample at or past the end, so the last row shows the plan's final state.
    t = np.arange(0.0, plan.end_time + 1.0 / rate, 1.0 / rate)
    sample = plan.sample(t)
    kinds = [plan.segments[i].kind for i in sample.index]
    writer = csv.writer(stream)
    writer.writerow(CSV_COLUMNS)
    data = np.column_stack([sample.t, sample.p, sample.v, sample.a, sample.rho,
                            sample.rho_dot, sample.tau])
    for row, kind in zip(data, kinds):
        writer.writerow([f'{x:.9g}' for x in row] + [kind])


def main(argv: List[str] = None) -> int:
    """Run as ``python -m cspr_dynamic_traj.plan_cli``: ``cspr-traj plan ARGV``."""
    from .command_line import subcommand_main
    return subcommand_main(register_cli, 'plan', argv)


if __name__ == '__main__':
    sys.exit(main())
