"""
The trajectory generator's logic, free of ROS: requests in, verdicts and setpoints out.

The node (``ros/trajectory_generator.py``) only converts parameters and messages. Here a
``Generator`` owns one ``Plan`` on a timeline in seconds since the generator started. A
request is planned on a copy of the plan and committed only when it is feasible, so a
rejected request never changes the motion. A request made while a transition runs starts
from the exact state at the end of that transition; at most one request may be pending,
except ``stop``, which is always allowed and replaces a pending request.
"""

import copy
from dataclasses import dataclass, field
import math
from typing import Any, List, Optional

import numpy as np
import yaml

from .core.ellipse import Ellipse, ellipse_from_mapping
from .core.errors import InvalidInput
from .core.feasibility import full_check
from .core.plan import Plan, plan_step, Sample
from .core.robot import Robot
from .core.segments import Segment
from .core.transitions import choose_duration, end_state, held_margin, Infeasible, Options
from .core.transitions import MAX_DURATION, plan_start
from .core.validate import MAX_LENGTH, MAX_OMEGA, omega_value, optional_positive, vector
from .report import fmt

KINDS = ('start', 'change_frequency', 'rescale', 'move_center', 'stop')


@dataclass
class Verdict:
    """The answer to a request: accepted or not, a one-line summary and the full report."""

    success: bool
    summary: str
    report: dict = field(default_factory=dict)

    @property
    def message(self) -> str:
        """Return the one-line verdict followed by the report in YAML."""
        body = yaml.safe_dump(plain_data(self.report), sort_keys=False, default_flow_style=None)
        return f'{self.summary}\n{body}'


@dataclass(frozen=True)
class Request:
    """A request as read from the request.* parameters; None where not set."""

    ellipse: Optional[Ellipse] = None
    center: Optional[np.ndarray] = None
    omega: Optional[float] = None
    factor: Optional[float] = None
    duration: Optional[float] = None


def request_from_values(values: dict) -> Request:
    """Validate request.* values (empty lists and 0.0 mean 'not set')."""
    def given(key: str) -> Any:
        value = values.get(key)
        if value is None:
            return None
        if not isinstance(value, (str, bytes)) and hasattr(value, '__len__'):
            return list(value) if len(value) else None
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value == 0.0:
            return None
        return value

    center = given('center')
    center = None if center is None else vector('request.center', center, limit=MAX_LENGTH)
    ellipse = None
    if center is not None and (given('amplitude') is not None or given('semi_axes') is not None):
        form = {k: list(v) for k in ('amplitude', 'phase', 'semi_axes', 'normal', 'major_axis')
                if (v := given(k)) is not None}
        if 'amplitude' in form and 'phase' not in form:
            form['phase'] = [0.0, 0.0, 0.0]
        ellipse = ellipse_from_mapping({'center': center.tolist(), **form}, 'request')
    duration = _positive('request.duration', given('duration'))
    if duration is not None and duration > MAX_DURATION:
        # Transitions are verified up to MAX_DURATION; far beyond, the time scaling
        # overflows (a 1e200 s stop raised OverflowError in the service callback).
        raise InvalidInput('request.duration', f'got {duration:g} s',
                           f'a transition duration in (0, {MAX_DURATION:g}] s (0 = not set)')
    omega = given('omega')
    omega = None if omega is None else omega_value(
        'request.omega', omega, f'a finite number in (0, {MAX_OMEGA:g}] [rad/s] (0 = not set)')
    return Request(ellipse, center, omega, _positive('request.factor', given('factor')),
                   duration)


def _positive(field_name: str, value: Any) -> Optional[float]:
    return optional_positive(field_name, value, 'a finite number > 0 (0 = not set)')


class Generator:
    """Plans requests on one timeline and evaluates setpoints at any time."""

    def __init__(self, robot: Robot, options: Options, rest_at: Any, lead: float) -> None:
        self.robot = robot
        self.options = options
        self.lead = lead
        self.plan = Plan(robot, rest_at, options, 0.0)

    # ------------------------------------------------------------------ requests

    def check(self, request: Request) -> Verdict:
        """Check the requested ellipse at request.omega; never moves the robot."""
        if request.ellipse is None:
            return Verdict(False, 'rejected check: no ellipse set (request.center with '
                           'request.amplitude/phase or request.semi_axes/normal)')
        report = full_check(self.robot, request.ellipse, request.omega)
        return Verdict(bool(report['feasible']), _check_summary(report), report)

    def handle(self, kind: str, request: Request, now: float) -> Verdict:
        """Plan a start/change_frequency/rescale/move_center/stop request made at time now."""
        try:
            trial, t_switch = self._trial(kind, now)
            before = len(trial.segments)
            segments = self._plan(kind, trial, request)
            trial.append(segments, open_end=True)
        except (Infeasible, InvalidInput) as err:
            return Verdict(False, f'rejected {kind}: {err}', {'request': kind,
                                                              'reason': str(err)})
        self.plan = trial
        new = trial.segments[before:]
        report = {'request': kind, 'requested_at': now, 'starts_at': t_switch,
                  'segments': [segment_dict(s) for s in new]}
        return Verdict(True, _accepted_summary(kind, new), report)

    def _trial(self, kind: str, now: float) -> tuple:
        """Return a copy of the plan cut where the new request may start, and that time."""
        trial = _copy_plan(self.plan)
        t = now + self.lead
        k = trial.index_at(t)
        running = trial.segments[k]
        if math.isinf(running.duration):
            trial.close_at(t)
            return trial, t
        pending = trial.segments[k + 1:]
        if any(math.isfinite(s.duration) for s in pending) and kind != 'stop':
            waiting = next(s.kind for s in pending if math.isfinite(s.duration))
            raise Infeasible(f'a {waiting} request is already pending after the running '
                             f'{running.kind}; wait for it to start (only stop may replace it)')
        _truncate(trial, k + 1)
        return trial, running.t_end

    def _plan(self, kind: str, trial: Plan, request: Request) -> List[Segment]:
        if kind not in KINDS:
            raise InvalidInput('request', f'unknown kind {kind!r}', ', '.join(KINDS))
        state = trial.end_state()
        if kind == 'stop':
            if not state.moving:
                raise Infeasible('the robot is already at rest')
            return plan_step(trial, 'stop', _params(request, ()))
        if kind == 'start':
            return self._start(trial, request)
        if not state.moving:
            raise Infeasible(f'the robot is at rest: {kind} needs a running ellipse '
                             '(call start first)')
        needed = {'change_frequency': ('omega',), 'rescale': ('factor',),
                  'move_center': ('center',)}[kind]
        for key in needed:
            if getattr(request, key) is None:
                raise InvalidInput(f'request.{key}', 'not set', f'request.{key} for {kind}')
        return plan_step(trial, kind, _params(request, needed + ('omega',)))

    def _start(self, trial: Plan, request: Request) -> List[Segment]:
        state = trial.end_state()
        if state.moving:
            raise Infeasible('the robot is already moving; stop first')
        if request.ellipse is None:
            raise InvalidInput('request', 'no ellipse set', 'request.center with '
                               'request.amplitude/phase or request.semi_axes/normal')
        if request.omega is None:
            raise InvalidInput('request.omega', 'not set', 'a frequency > 0 [rad/s]')
        out: List[Segment] = []
        ellipse = request.ellipse
        center = np.array(ellipse.center)
        if np.linalg.norm(center - state.center) > 1e-9:
            # At rest elsewhere: a verified rest-to-rest move to the centre comes first.
            out.append(reposition(self.robot, state, center, self.options))
            state = end_state(out[-1])
        out.append(plan_start(self.robot, state, ellipse.p_dc, ellipse.p_ds, request.omega,
                              self.options, request.duration))
        return out

    # ------------------------------------------------------------------ evaluation

    def sample(self, t: Any) -> Sample:
        """Setpoints at plan times t."""
        return self.plan.sample(t)

    def phase(self, t: float) -> str:
        """Return the phase name at time t (REST, RAMP_UP, PERIODIC, ...)."""
        return self.plan.segments[self.plan.index_at(t)].phase

    def status(self, t: float) -> dict:
        """Phase, active and pending segments at time t, with the robot they are for."""
        k = self.plan.index_at(t)
        segments = self.plan.segments
        return {'time': t, 'phase': segments[k].phase, 'robot': self.robot.to_dict(),
                'active': segment_dict(segments[k]),
                'pending': [segment_dict(s) for s in segments[k + 1:]]}


def segment_dict(segment: Segment) -> dict:
    """Return ``Segment.to_dict``: the one serialisation (``Segment.from_dict`` rebuilds it)."""
    return segment.to_dict()


def _params(request: Request, keys: tuple) -> dict:
    out = {}
    for key in keys:
        value = getattr(request, key)
        if value is not None:
            out[key] = value
    if request.duration is not None:
        out['duration'] = request.duration
    return out


def _copy_plan(plan: Plan) -> Plan:
    trial = copy.copy(plan)
    trial.segments = list(plan.segments)
    trial._starts = list(plan._starts)
    return trial


def _truncate(plan: Plan, count: int) -> None:
    del plan.segments[count:]
    del plan._starts[count:]


def _check_summary(report: dict) -> str:
    head = 'feasible' if report['feasible'] else 'infeasible'
    text = (f'{head}: range [{fmt(report["omega_min"])}, {fmt(report["omega_max"])}] rad/s, '
            f'omega_n {fmt(report["omega_n"])} rad/s')
    if 'limited' in report:
        lim = report['limited']
        text += f', within limits [{fmt(lim["omega_min"])}, {fmt(lim["omega_max"])}] rad/s'
    if 'min_tension' in report:
        text += f', min tension {fmt(report["min_tension"]["value"])} N'
    if report['reasons']:
        text += '; ' + '; '.join(r['message'] for r in report['reasons'])
    return text


def _accepted_summary(kind: str, segments: List[Segment]) -> str:
    parts = []
    for s in segments:
        r = s.report
        if 'mode' not in r:
            continue
        exact = fmt(r.get('exact'), '', 3) if r.get('exact_below') is None else \
            f'< {fmt(r["exact_below"], "", 4)}'
        parts.append(f'{s.kind} {fmt(s.duration, "s", 3)} (bound {fmt(r.get("bound"), "", 3)}'
                     f', paper {fmt(r.get("bound_paper"), "", 3)}, exact {exact}), min '
                     f'tension {fmt(r.get("min_tension"), "N", 3)}, margin held '
                     f'{fmt(r.get("margin_held"), "N", 3)}')
    return f'accepted {kind}: ' + '; '.join(parts)


def plain_data(value: Any) -> Any:
    """Plain Python data for YAML (numpy scalars and arrays converted, inf as .inf)."""
    if isinstance(value, dict):
        return {str(k): plain_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_data(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain_data(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def reposition(robot: Robot, state: Any, center: np.ndarray, options: Options) -> Segment:
    """Plan a rest-to-rest move along a straight line, verified by a dense solve."""
    if not bool(robot.in_static_workspace(center)):
        raise Infeasible(f'the ellipse centre {np.round(center, 6).tolist()} is outside the '
                         'static workspace: the robot cannot rest there')

    def build(duration: float) -> Segment:
        return Segment('move_center', state.t, duration, state.p_dc, state.p_ds, state.center,
                       np.asarray(center, dtype=float), 0.0, 0.0, 0.0, 0.0, state.psi,
                       options.law, options.frequency_law)

    distance = float(np.linalg.norm(center - state.center))
    hint = max(0.5, 2.0 * math.sqrt(distance / robot.gravity))
    held = (held_margin(robot, state),
            float(np.min(robot.static_tensions(center))) - robot.limits.tension_min)
    return choose_duration(robot, build, math.inf, hint, options, None, 'reposition',
                           held=held)
