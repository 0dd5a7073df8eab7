"""
The trajectory generator's logic, free of ROS: requests in, verdicts and setpoints out.

The node (``ros/trajectory_generator.py``) only converts parameters and messages. Here a
``Generator`` owns one ``Plan`` on a timeline in seconds since the generator started. A
request is planned on a copy of the plan and committed only when it is feasible, so a
rejected request never changes the motion. A request made while a transition runs starts
from the exact state at the end of that transition; at most one request may be pending,
except ``stop``, which is always allowed and replaces a pending request.

Every accepted motion can be stopped at every instant: a request is accepted only when the
stop from the end of each of its transitions and from every stop phase of the periodic hold
it ends in are planned and verified (``StopBook``). A stop, requested or the stream's stop
tail (``stop_tail``), takes one of those: a transition runs to its end, a hold to its next
stop phase, then the verified stop.
"""

from dataclasses import dataclass, field
import math
from typing import Any, List, NamedTuple, Optional

import numpy as np
import yaml

from . import request_params
from .core import transitions as tr
from .core.durations import Options
from .core.ellipse import Ellipse, ellipse_from_mapping
from .core.errors import Infeasible, InvalidInput
from .core.feasibility import full_check
from .core.plain import plain_data
from .core.plan import hold, Plan, plan_step, Sample
from .core.robot import Robot
from .core.search import MAX_DURATION
from .core.segments import Segment
from .core.transitions import end_state, start_segments
from .core.validate import MAX_LENGTH, MAX_OMEGA, omega_value, optional_positive, vector
from .report import fmt
from .stops import shifted, STOP_PHASES, StopBook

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
    """Validate request.* values by key; an unset one (``request_params.given``) is None."""
    def given(key: str) -> Any:
        return request_params.given(values.get(key))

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
        # Transitions are verified up to MAX_DURATION; far beyond it the polynomial time
        # scaling overflows.
        raise InvalidInput('request.duration', f'got {duration:g} s',
                           f'a transition duration in (0, {MAX_DURATION:g}] s (0 = not set)')
    omega = given('omega')
    omega = None if omega is None else omega_value(
        'request.omega', omega, f'a finite number in (0, {MAX_OMEGA:g}] [rad/s] (0 = not set)')
    return Request(ellipse, center, omega, _positive('request.factor', given('factor')),
                   duration)


def _positive(field_name: str, value: Any) -> Optional[float]:
    return optional_positive(field_name, value, 'a finite number > 0 (0 = not set)')


class Proposal(NamedTuple):
    """A planned request, not yet in force: the plan and stops it would bring, or why not."""

    kind: str
    base: Plan
    plan: Optional[Plan]
    stops: Optional[StopBook]
    start: float
    verdict: Verdict
    first: int = 0  # where the new segments begin in plan


class Tail(NamedTuple):
    """
    The plan a stop requested for time t gives: what the robot does if nothing else comes.

    ``plan`` is the generator's plan up to t, then the running segment finished (a periodic
    hold runs on to its next verified stop phase), the stop, and rest; ``stop_at`` is when
    the plan leaves the generator's (inf when nothing would change: at rest, or already on
    the way there); ``moving`` is False when the robot rests from t on.
    """

    plan: Plan
    stop_at: float
    moving: bool


class Generator:
    """Plans requests on one timeline and evaluates setpoints at any time."""

    def __init__(self, robot: Robot, options: Options, rest_at: Any, lead: float) -> None:
        self.robot = robot
        self.options = options
        self.lead = lead
        self.plan = Plan(robot, rest_at, options, 0.0)
        self.stops = StopBook()

    # ------------------------------------------------------------------ requests

    def check(self, request: Request) -> Verdict:
        """Check the requested ellipse at request.omega; never moves the robot."""
        if request.ellipse is None:
            return Verdict(False, 'rejected check: no ellipse set (request.center with '
                           'request.amplitude/phase or request.semi_axes/normal)')
        report = full_check(self.robot, request.ellipse, request.omega)
        return Verdict(bool(report['feasible']), _check_summary(report), report)

    def handle(self, kind: str, request: Request, now: float,
               earliest: float = -math.inf) -> Verdict:
        """Plan a start/change_frequency/rescale/move_center/stop request and commit it."""
        return self.commit(self.propose(kind, request, now, earliest))

    def propose(self, kind: str, request: Request, now: float,
                earliest: float = -math.inf) -> Proposal:
        """
        Plan a request made at time now on a copy of the plan; nothing changes until commit.

        The request starts at now + lead or at ``earliest`` (the end of the horizon already
        streamed), whichever is later, and after the running transition. It is accepted only
        if a feasible stop is verified from the end of each of its segments and from every
        stop phase of the periodic hold it ends in (``StopBook``).
        """
        t = max(now + self.lead, earliest)
        try:
            if kind == 'stop':
                trial, t_switch, new = self._stop_trial(t, request)
                stops = self.stops.kept_for(trial)
            else:
                trial, t_switch = self._trial(kind, t)
                before = len(trial.segments)
                trial.append(self._plan(kind, trial, request), open_end=True)
                new = trial.segments[before:]
                stops = self.stops.kept_for(trial)
                stops.verify(self.robot, new, self.options)
            first = len(trial.segments) - len(new)
        except (Infeasible, InvalidInput) as err:
            verdict = Verdict(False, f'rejected {kind}: {err}', {'request': kind,
                                                                 'reason': str(err)})
            return Proposal(kind, self.plan, None, None, math.nan, verdict)
        report = {'request': kind, 'requested_at': now, 'starts_at': t_switch,
                  'segments': [segment_dict(s) for s in new]}
        if kind != 'stop':
            report['stops_verified'] = {'transition_ends': stops.ends_in(new),
                                        'hold_phases': STOP_PHASES}
        return Proposal(kind, self.plan, trial, stops, t_switch,
                        Verdict(True, _accepted_summary(kind, new), report), first)

    def waiting(self, t: float) -> tuple:
        """
        Return when a request made for time t can start at the earliest, and how it moves.

        The second value is the period [s] by which the request could start later with the
        same segments (``delayed``): a periodic hold's period, 0.0 at rest (any time), None
        when what runs then does not last (a transition ends into something else).
        """
        segment = self.plan.segments[self.plan.index_at(t)]
        start = t if segment.kind in ('hold', 'rest') else segment.t_end
        waits = self.plan.segments[self.plan.index_at(start)]
        if not math.isinf(waits.duration):
            return start, None
        return start, 2.0 * math.pi / waits.omega0 if waits.kind == 'hold' else 0.0

    def delayed(self, proposal: Proposal, dt: float) -> Optional[Proposal]:
        """
        Return the proposal started dt [s] later, or None if its start state does not last.

        Planning may outlast the time a request was planned to start at. Where the plan
        holds an ellipse from there on the same state comes back every period, and a rest
        never changes: moved by whole periods (or, at rest, by any time) the request's
        segments and their verified stops are the same, later. A request that starts at the
        end of a transition followed by anything but the open hold or rest cannot move.
        """
        if proposal.plan is None or dt <= 0.0:
            return proposal
        new = proposal.plan.segments[proposal.first:]
        if all(s.kind == 'rest' for s in new):  # a stop that cancels a start: nothing moves
            return proposal._replace(start=proposal.start + dt)
        base = proposal.base
        waits = base.segments[base.index_at(proposal.start)]
        if not (math.isinf(waits.duration) and waits.kind in ('hold', 'rest')):
            return None
        turns = 0
        if waits.kind == 'hold':
            period = 2.0 * math.pi / waits.omega0
            turns = round(dt / period)
            if abs(turns * period - dt) > 1e-9 * max(1.0, dt):
                return None
        dpsi = 2.0 * math.pi * turns
        moved = [shifted(s, dt, dpsi) for s in new]
        plan = proposal.plan.copy()
        last = plan.segments[proposal.first - 1]
        if last.kind == waits.kind and last.t_start == waits.t_start:
            plan.cut_after(proposal.first - 1, last.duration + dt)
        else:  # a transition ran up to the start: its hold (or rest) fills the delay
            plan.cut_after(proposal.first - 1)
            plan.append([hold(plan, dt)], open_end=False)
        plan.append(moved, open_end=False)
        # the base's entries hold the stops of a hold that now fills the delay
        stops = self.stops.union(proposal.stops).moved(new, dt, dpsi).kept_for(plan)
        report = dict(proposal.verdict.report, starts_at=proposal.start + dt,
                      segments=[segment_dict(s) for s in moved])
        verdict = Verdict(True, proposal.verdict.summary, report)
        return proposal._replace(plan=plan, stops=stops, start=proposal.start + dt,
                                 verdict=verdict)

    def commit(self, proposal: Proposal) -> Verdict:
        """Put an accepted proposal in force, unless the plan changed since it was made."""
        if proposal.plan is None:
            return proposal.verdict
        if self.plan is not proposal.base:
            reason = ('the plan changed while this request was planned (the stream lapsed '
                      'and the robot stops on its last tail); nothing changed: call again')
            return Verdict(False, f'rejected {proposal.kind}: {reason}',
                           {'request': proposal.kind, 'reason': reason})
        self.plan, self.stops = proposal.plan, proposal.stops
        return proposal.verdict

    def _trial(self, kind: str, t: float) -> tuple:
        """Return a copy of the plan cut where a request made for time t starts, and then."""
        trial = self.plan.copy()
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
        trial.cut_after(k)
        return trial, running.t_end

    def _stop_trial(self, t: float, request: Request) -> tuple:
        """Return the plan of a stop requested for time t, when it starts and its segments."""
        k = self.plan.index_at(t)
        running = self.plan.segments[k]
        if running.scale1 == 0.0:
            if not any(math.isfinite(s.duration) for s in self.plan.segments[k + 1:]):
                raise Infeasible('the robot is already at rest')
            # A request waits after a rest (a start not begun yet): the stop cancels it.
            trial = self.plan.copy()
            trial.cut_after(k, math.inf if running.kind == 'rest' else None)
            if running.kind != 'rest':
                trial.append([], open_end=True)
            return trial, t, trial.segments[k:]
        if request.duration is None and _stopping(self.plan, k):
            raise Infeasible('the robot is already stopping: it is at rest at t = '
                             f'{self.plan.end_time:.3f} s')
        trial, t_switch, stop = _stopped(self, t, request.duration)
        before = len(trial.segments)
        trial.append(stop, open_end=True)
        return trial, t_switch, trial.segments[before:]

    def stop_tail(self, t: float) -> Tail:
        """
        Return what a stop requested for time t gives: the stream's stop tail.

        The same code path as a ``stop`` request (``_stopped``): the running transition
        finished, or a periodic hold run on to its next verified stop phase, then the stop
        planned and verified when the motion was accepted. Raises Infeasible only if no
        stop was verified for that state (the stream then sends nothing: see stream.py).
        """
        k = self.plan.index_at(t)
        running = self.plan.segments[k]
        if running.scale1 == 0.0 or _stopping(self.plan, k):
            trial = self.plan.copy()
            if running.kind == 'rest':
                trial.cut_after(k, math.inf)
                return Tail(trial, math.inf, False)
            trial.cut_after(_rest_index(trial, k))
            trial.append([], open_end=True)
            return Tail(trial, math.inf, True)
        trial, t_switch, stop = _stopped(self, t, None)
        trial.append(stop, open_end=True)
        return Tail(trial, t_switch, True)

    def rest_at(self, point: Any) -> None:
        """Start over at rest at a point [m] (a robot found resting there, nothing sent)."""
        self.plan = Plan(self.robot, point, self.options, 0.0)
        self.stops = StopBook()

    def adopt(self, tail: Tail) -> None:
        """Make a stop tail the plan: the robot follows it since the stream lapsed."""
        self.plan = tail.plan
        self.stops = self.stops.kept_for(tail.plan)

    def _plan(self, kind: str, trial: Plan, request: Request) -> List[Segment]:
        if kind not in KINDS:
            raise InvalidInput('request', f'unknown kind {kind!r}', ', '.join(KINDS))
        state = trial.end_state()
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
        return start_segments(self.robot, state, request.ellipse, request.omega, self.options,
                              request.duration)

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


def _rest_index(plan: Plan, k: int) -> Optional[int]:
    """Return where the plan comes to rest from segment k on without holding, or None."""
    for i in range(k, len(plan.segments)):
        segment = plan.segments[i]
        if segment.scale1 == 0.0:
            return i
        if math.isinf(segment.duration) or (i > k and segment.kind == 'hold'):
            return None
    return None


def _stopping(plan: Plan, k: int) -> bool:
    """Whether the robot, moving in segment k, is already on its way to rest."""
    return plan.segments[k].scale1 != 0.0 and _rest_index(plan, k) is not None


def _stopped(gen: Generator, t: float, duration: Optional[float]) -> tuple:
    """
    Return a copy of the plan cut where a stop for time t starts, that time, and the stop.

    A periodic hold runs on to its next verified stop phase; any other segment finishes.
    Without a duration the stop is the one verified when the motion was accepted.
    """
    trial = gen.plan.copy()
    k = trial.index_at(t)
    running = trial.segments[k]
    if running.kind == 'hold':
        t_stop = gen.stops.next_phase(running, t)
        trial.cut_after(k, t_stop - running.t_start)
    else:
        t_stop = running.t_end
        trial.cut_after(k)
    cut = trial.segments[k]
    if duration is not None:
        stop = tr.stop_segments(gen.robot, end_state(cut), gen.options, duration)
    elif running.kind == 'hold':
        stop = gen.stops.from_hold(gen.robot, running, t_stop, gen.options)
    else:
        stop = gen.stops.from_end(gen.robot, running, gen.options)
    return trial, t_stop, stop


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
    if not parts:  # a stop that cancels a request not begun yet
        return f'accepted {kind}: the pending request is cancelled; the robot stays at rest'
    return f'accepted {kind}: ' + '; '.join(parts)
