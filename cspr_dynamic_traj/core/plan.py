"""
A plan: one continuous timeline of segments, evaluated at any time.

Appending plans the new segment from the exact state at the end of the previous one, so
position, velocity and acceleration are continuous (C2) at every boundary, and so is the
phase psi. The last segment may be open-ended (a rest or a periodic hold that lasts until
the next request); ``close_at`` ends it when the next segment must start.
"""

import bisect
import copy
import math
from typing import Any, List, NamedTuple, Optional

import numpy as np

from . import transitions as tr
from .connections import connect
from .durations import Options
from .dynamics import cable_kinematics, tensions
from .errors import Infeasible, InvalidInput
from .robot import Robot
from .search import MAX_DURATION
from .segments import Segment


class Sample(NamedTuple):
    """
    The plan at n times: kinematics, cable lengths and their derivatives, tensions.

    ``t`` [s], ``index`` (the segment of each time) and ``psi`` [rad] have shape (n,);
    ``p`` [m], ``v`` [m/s], ``a`` [m/s^2], ``rho`` [m], ``rho_dot`` [m/s], ``tau`` [N] and
    ``rho_ddot`` [m/s^2] (the second derivatives of the lengths) have shape (n, 3).
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    rho: np.ndarray
    rho_dot: np.ndarray
    tau: np.ndarray
    index: np.ndarray
    psi: np.ndarray
    rho_ddot: np.ndarray


class Plan:
    """
    A timeline of segments starting at rest at a point, with the options that plan it.

    Parameters
    ----------
    robot : Robot
        The robot every segment is planned and sampled for.
    rest_at : array_like, shape (3,)
        Where the robot rests at ``t0`` [m].
    options : Options
        How the transitions appended are planned (the laws of the rest and holds too).
    t0 : float
        The plan time [s] of the first, open-ended rest.

    Attributes
    ----------
    segments : list of Segment
        In time order, each starting where the previous one ends; read it, change it only
        through ``append``, ``close_at`` and ``cut_after``.

    """

    def __init__(self, robot: Robot, rest_at: Any, options: Options = Options(),
                 t0: float = 0.0) -> None:
        """Start the timeline with an open-ended rest at rest_at from t0 (class docstring)."""
        self.robot = robot
        self.options = options
        point = np.asarray(rest_at, dtype=float)
        zero = np.zeros(3)
        self.segments: List[Segment] = [Segment(
            kind='rest', t_start=t0, duration=math.inf, p_dc=zero, p_ds=zero, center0=point,
            center1=point, scale0=0.0, scale1=0.0, omega0=0.0, omega1=0.0, psi0=0.0,
            law=options.law, frequency_law=options.frequency_law)]
        self._starts = [t0]

    @property
    def end_time(self) -> float:
        """When the last finite segment ends (the start of an open-ended last segment)."""
        last = self.segments[-1]
        return last.t_start if math.isinf(last.duration) else last.t_end

    @property
    def at_rest(self) -> bool:
        """Whether the plan ends at rest."""
        return self.segments[-1].scale1 == 0.0

    @property
    def open_ended(self) -> bool:
        """Whether the last segment lasts until the next request."""
        return math.isinf(self.segments[-1].duration)

    def end_state(self) -> tr.State:
        """
        Return the exact state where the next segment will start.

        Returns
        -------
        State
            The end of the last finite segment (``transitions.end_state``), or the point of
            an open-ended rest.

        Raises
        ------
        RuntimeError
            When the plan ends in an open-ended hold (``close_at`` it first): an open rest ends
            where it starts.

        """
        last = self.segments[-1]
        if math.isinf(last.duration):
            if last.kind != 'rest':
                raise RuntimeError('close the open-ended hold before planning after it')
            last = last.with_duration(0.0)
        return tr.end_state(last)

    def copy(self) -> 'Plan':
        """
        Return a copy whose timeline changes apart from this one's.

        Returns
        -------
        Plan
            The same robot and options, its own segment list (the segments themselves are
            shared: they are immutable).

        """
        other = copy.copy(self)
        other.segments = list(self.segments)
        other._starts = list(self._starts)
        return other

    def cut_after(self, index: int, duration: Optional[float] = None) -> None:
        """
        Drop every segment after segment ``index``; give that one ``duration`` if given.

        Parameters
        ----------
        index : int
            The segment to keep last (0-based).
        duration : float, optional
            Its new duration [s]; ``math.inf`` makes it open-ended again (a rest or hold that
            lasts until the next request). None keeps its duration.

        """
        del self.segments[index + 1:]
        del self._starts[index + 1:]
        if duration is not None:
            self.segments[index] = self.segments[index].with_duration(duration)

    def close_at(self, t: float) -> None:
        """
        End an open-ended last segment at plan time t; a finite last segment is kept.

        Parameters
        ----------
        t : float
            The plan time [s] the last segment ends at.

        Raises
        ------
        ValueError
            When t is before the last segment's start.

        """
        last = self.segments[-1]
        if not math.isinf(last.duration):
            return
        if t < last.t_start:
            raise ValueError(f'cannot close the last segment at {t} < its start {last.t_start}')
        self.segments[-1] = last.with_duration(t - last.t_start)

    def append(self, segments: List[Segment], open_end: bool = True) -> None:
        """
        Add planned segments, then (``open_end``) an open-ended rest or hold from their end state.

        Parameters
        ----------
        segments : list of Segment
            Planned from this plan's end state, in time order; an open-ended last segment is
            closed where the first of them starts.
        open_end : bool
            Whether to end the plan with an open-ended rest (at rest) or periodic hold.

        """
        for segment in segments:
            self._push(segment)
        if open_end:
            state = tr.end_state(self.segments[-1])
            kind = 'hold' if state.moving else 'rest'
            self._push(_static(kind, state, self.options))

    def _push(self, segment: Segment) -> None:
        """Append a segment, closing an open-ended last segment where it starts."""
        last = self.segments[-1]
        if math.isinf(last.duration):
            self.segments[-1] = last.with_duration(segment.t_start - last.t_start)
        self.segments.append(segment)
        self._starts.append(segment.t_start)

    def index_at(self, t: float) -> int:
        """
        Return the index of the segment running at plan time t.

        Parameters
        ----------
        t : float
            The plan time [s].

        Returns
        -------
        int
            The last segment starting at or before t (a boundary belongs to the later
            segment); 0 before the plan's start.

        """
        return max(bisect.bisect_right(self._starts, t) - 1, 0)

    def sample(self, t: Any) -> Sample:
        """
        Evaluate the plan at plan times t, the tensions by direct solve (eqs. 6-7).

        Parameters
        ----------
        t : float or array_like of shape (n,)
            The plan times [s].

        Returns
        -------
        Sample
            Kinematics, cable lengths and rates, their second derivatives and the tensions of
            a direct solve at each time (shapes in ``Sample``). A time on a boundary belongs to
            the later segment; the last segment is held at its end.

        """
        times = np.atleast_1d(np.asarray(t, dtype=float))
        index = np.maximum(np.searchsorted(self._starts, times, side='right') - 1, 0)
        p, v, a = (np.empty((times.size, 3)) for _ in range(3))
        psi = np.empty(times.size)
        for k in np.unique(index):
            mask = index == k
            segment = self.segments[k]
            local = times[mask] - segment.t_start
            if math.isfinite(segment.duration):
                local = np.minimum(local, segment.duration)
            kin = segment.local(np.maximum(local, 0.0))
            p[mask], v[mask], a[mask], psi[mask] = kin.p, kin.v, kin.a, kin.psi
        rho, rho_dot, rho_ddot = cable_kinematics(self.robot, p, v, a)
        return Sample(times, p, v, a, rho, rho_dot, tensions(self.robot, p, a), index, psi,
                      rho_ddot)

    def reports(self) -> List[dict]:
        """
        Return each segment's report.

        Returns
        -------
        list of dict
            ``Segment.to_dict`` of each segment in time order: its kind, times [s], shape
            [m], frequencies [rad/s], laws and report.

        """
        return [s.to_dict() for s in self.segments]


def _static(kind: str, state: tr.State, options: Options) -> Segment:
    """Return an open-ended rest or periodic hold of kind from state."""
    scale = 1.0 if state.moving else 0.0
    return Segment(kind=kind, t_start=state.t, duration=math.inf, p_dc=state.p_dc,
                   p_ds=state.p_ds, center0=state.center, center1=state.center, scale0=scale,
                   scale1=scale, omega0=state.omega, omega1=state.omega, psi0=state.psi,
                   law=options.law, frequency_law=options.frequency_law)


def hold(plan: Plan, duration: float) -> Segment:
    """
    Return a periodic hold or a rest of the given duration from the plan's end (Sec. 4).

    Parameters
    ----------
    plan : Plan
        The plan; it ends moving (a hold at its ellipse and omega) or at rest.
    duration : float
        The hold's duration [s].

    Returns
    -------
    Segment
        Kind ``hold`` (moving) or ``rest``, starting at the plan's end state, not yet
        appended.

    Raises
    ------
    RuntimeError
        When the plan ends in an open-ended hold (``Plan.end_state``).

    """
    state = plan.end_state()
    return _static('hold' if state.moving else 'rest', state, plan.options) \
        .with_duration(duration)


STEP_KEYS = {
    'start': {'omega', 'duration'},
    'hold': {'periods', 'duration'},
    'change_frequency': {'omega', 'duration'},
    'rescale': {'factor', 'duration'},
    'move_center': {'center', 'omega', 'duration'},
    'stop': {'duration'},
}


def plan_step(plan: Plan, kind: str, params: dict, ellipse: Any = None,
              default_omega: Optional[float] = None) -> List[Segment]:
    """
    Plan one step of a request sequence from the plan's end state.

    Parameters
    ----------
    plan : Plan
        The plan so far (its robot and options plan the step).
    kind : str
        start, hold, change_frequency, rescale, move_center or stop (``STEP_KEYS``).
    params : dict
        The step's validated parameters (``parse_step``): omega [rad/s], duration [s],
        periods, factor, center [m].
    ellipse : Ellipse, optional
        The request's ellipse (a start ramps up to it, repositioning first at rest elsewhere:
        ``transitions.start_segments``).
    default_omega : float, optional
        The request's omega [rad/s], for a start without its own.

    Returns
    -------
    list of Segment
        The step's segments, planned from the plan's end state (not yet appended).

    Raises
    ------
    InvalidInput
        A parameter missing, or a duration given where the planner chooses them.
    Infeasible
        The step is not possible from this state, or has no safe duration.

    """
    state = plan.end_state()
    robot, options = plan.robot, plan.options
    duration = params.get('duration')
    if kind == 'start':
        if state.moving:
            raise Infeasible('start: the robot is already moving; stop first')
        if ellipse is None:
            raise InvalidInput('ellipse', 'missing', 'an ellipse to start on')
        omega = params.get('omega', default_omega)
        if omega is None:
            raise InvalidInput('omega', 'missing', 'an omega [rad/s] for start')
        return tr.start_segments(robot, state, ellipse, omega, options, duration)
    if not state.moving:
        raise Infeasible(f'{kind}: the robot is at rest; a start must come first')
    if kind == 'hold':
        periods = params.get('periods')
        seconds = duration if periods is None else periods * 2 * math.pi / state.omega
        if not math.isfinite(seconds):  # 1e308 periods: finite, but not in seconds
            raise InvalidInput('hold.periods', f'{periods:g} periods last {seconds} s',
                               'a number of periods whose hold is finite')
        return [hold(plan, seconds)]
    if kind == 'change_frequency':
        return [tr.plan_frequency(robot, state, params['omega'], options, duration)]
    if kind == 'rescale':
        return tr.rescale_segments(robot, state, params['factor'], options, duration)
    if kind == 'move_center':
        return _move_center(robot, state, np.asarray(params['center'], dtype=float),
                            params.get('omega'), options, duration)
    if kind == 'stop':
        return tr.stop_segments(robot, state, options, duration)
    raise InvalidInput('sequence', f'unknown step {kind!r}', ', '.join(STEP_KEYS))


def _move_center(robot: Robot, state: tr.State, center: np.ndarray, omega: Optional[float],
                 options: Options, duration: Optional[float]) -> List[Segment]:
    """
    Plan a direct shift when omega suits both ellipses, else ``connections.connect``.

    A direct shift without a safe duration (and without a given one) is replaced by the
    connection too: three steps, or a chain of intermediate ellipses.
    """
    target = state.omega if omega is None else omega
    if target == state.omega:
        ev_f = state.ellipse_vectors(center)
        lo_s, hi_s, _ = tr.periodic_range(robot, state.ellipse_vectors())
        lo_f, hi_f, why = tr.periodic_range(robot, ev_f)
        if lo_f is None:
            raise Infeasible(f'move_center: the ellipse about {center.tolist()} is '
                             f'infeasible: {why}')
        if max(lo_s, lo_f) <= state.omega <= min(hi_s, hi_f):
            if duration is not None:
                return [tr.plan_shift(robot, state, center, options, duration)]
            try:
                return [tr.plan_shift(robot, state, center, options)]
            except Infeasible as err:
                try:
                    return connect(robot, state, center, target, options)
                except Infeasible:
                    raise err from None
    if duration is not None:
        raise InvalidInput('move_center.duration', 'given for a three-step connection',
                           'no duration: omega is outside the overlap of the two ranges, so '
                           'the shift needs three steps whose durations the planner chooses')
    return connect(robot, state, center, target, options)


def plan_sequence(robot: Robot, ellipse: Any, omega: Optional[float], steps: list,
                  options: Options = Options()) -> Plan:
    """
    Plan a whole request sequence from rest at the ellipse centre; all or nothing.

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    ellipse : Ellipse
        The request's ellipse: the robot starts at rest at its centre.
    omega : float or None
        The request's omega [rad/s], for a start without its own.
    steps : list of dict
        The sequence, each entry ``{kind: {parameters}}`` (msg_docs/requests.md).
    options : Options
        How durations are chosen.

    Returns
    -------
    Plan
        Every step planned, ending with an open-ended rest (after a stop) or hold.

    Raises
    ------
    InvalidInput
        A malformed step or sequence (found before anything is planned), naming the step.
    Infeasible
        A step with no safe plan: ``step N (kind): ...``.

    """
    # Every step is validated before any is planned: malformed input is reported as such.
    if not isinstance(steps, list):
        raise InvalidInput('sequence', f'got a {type(steps).__name__}',
                           'a list of steps, e.g. [{start: {}}, {stop: {}}]')
    parsed = [parse_step(number, step) for number, step in enumerate(steps, 1)]
    check_order(parsed, ellipse.center)
    plan = Plan(robot, ellipse.center, options)
    for number, (kind, params) in enumerate(parsed, 1):
        try:
            segments = plan_step(plan, kind, params, ellipse, omega)
        except Infeasible as err:
            raise Infeasible(f'step {number} ({kind}): {err}', err.report) from None
        except InvalidInput as err:
            # Found while planning (a missing omega, a duration for a three-step shift).
            raise InvalidInput(f'sequence[{number}].{err.field}', err.problem,
                               err.accepted) from None
        plan.append(segments, open_end=False)
    if plan.segments[-1].kind != 'rest' or len(plan.segments) == 1:
        plan.append([], open_end=True)
    return plan


def check_order(parsed: list, home: Any) -> None:
    """
    Validate the sequence as a sequence: a start only at rest at home, the rest only moving.

    The robot starts at rest at the ellipse centre (home); a stop leaves it at rest at the
    centre it then has.

    Parameters
    ----------
    parsed : list of (str, dict)
        The steps as ``parse_step`` returns them.
    home : array_like of shape (3,)
        The ellipse centre, where the robot starts at rest [m].

    Raises
    ------
    InvalidInput
        Naming the step (``sequence[N].kind``): a start while moving or at rest away from
        home, or another step at rest.

    """
    home = np.asarray(home, dtype=float)
    center, moving, since = home, False, 0
    for number, (kind, params) in enumerate(parsed, 1):
        where = f'sequence[{number}].{kind}'
        if kind == 'start':
            if moving:
                raise InvalidInput(where, f'the robot is already moving (since sequence[{since}])',
                                   'a stop before the next start')
            if not tr.same_point(center, home):
                raise InvalidInput(where, f'the robot rests at {np.round(center, 6).tolist()} '
                                   f'(since sequence[{since}]), not at the ellipse centre '
                                   f'{home.tolist()}',
                                   'a start only at rest at the ellipse centre')
            moving, since = True, number
            continue
        if not moving:
            since_text = f' (since sequence[{since}])' if since else ''
            raise InvalidInput(where, f'the robot is at rest{since_text}',
                               'a start first: every step but start needs the robot moving')
        if kind == 'move_center':
            center = np.asarray(params['center'], dtype=float)
        if kind == 'stop':
            moving, since = False, number


def parse_step(number: int, step: Any) -> tuple:
    """
    Validate one sequence entry ``{kind: {params}}`` (msg_docs/requests.md).

    Parameters
    ----------
    number : int
        The entry's position in the sequence (1-based), for the field names.
    step : any
        The entry: a mapping with one key, the kind (``STEP_KEYS``), whose value is a mapping
        of parameters or None.

    Returns
    -------
    (str, dict)
        The kind, and its validated parameters: omega [rad/s], duration [s], periods,
        factor (floats > 0) and center [m] (array of shape (3,)).

    Raises
    ------
    InvalidInput
        Naming the field (``sequence[N].kind.key``): not a one-step mapping, an unknown
        kind or key, a value out of range, a required key missing.

    """
    where = f'sequence[{number}]'
    if not isinstance(step, dict) or len(step) != 1:
        raise InvalidInput(where, f'got {step!r}', 'a mapping with one step, e.g. {start: {}}')
    kind, params = next(iter(step.items()))
    if kind not in STEP_KEYS:
        raise InvalidInput(where, f'unknown step {kind!r}', ', '.join(STEP_KEYS))
    params = {} if params is None else params
    if not isinstance(params, dict):
        raise InvalidInput(f'{where}.{kind}', f'got {params!r}', 'a mapping of parameters')
    unknown = sorted(set(params) - STEP_KEYS[kind], key=str)  # keys may be numbers or null
    if unknown:
        raise InvalidInput(f'{where}.{kind}.{unknown[0]}', 'unknown key',
                           ', '.join(sorted(STEP_KEYS[kind])) or 'no keys')
    return kind, _step_values(f'{where}.{kind}', kind, params)


def _step_values(where: str, kind: str, params: dict) -> dict:
    """Return a step's parameters validated, or raise InvalidInput naming the field."""
    from .validate import finite_float, MAX_LENGTH, omega_value, vector
    out = {}
    for key, value in params.items():
        if key == 'center':
            out[key] = vector(f'{where}.center', value, limit=MAX_LENGTH)
            continue
        if key == 'omega':
            out[key] = omega_value(f'{where}.omega', value)
            continue
        number = finite_float(f'{where}.{key}', value, 'a finite number > 0')
        if number <= 0.0:
            raise InvalidInput(f'{where}.{key}', f'got {number}', 'a finite number > 0')
        if key == 'duration' and kind != 'hold' and number > MAX_DURATION:
            # The planner verifies transitions up to MAX_DURATION; far beyond it the
            # polynomial time scaling overflows.
            raise InvalidInput(f'{where}.duration', f'got {number:g} s',
                               f'a transition duration in (0, {MAX_DURATION:g}] s')
        out[key] = number
    required = {'change_frequency': 'omega', 'rescale': 'factor', 'move_center': 'center'}
    if kind in required and required[kind] not in out:
        raise InvalidInput(f'{where}.{required[kind]}', 'missing', 'see msg_docs/requests.md')
    if kind == 'hold' and ('periods' in out) == ('duration' in out):
        raise InvalidInput(where, 'needs exactly one of periods or duration',
                           '{periods: N} or {duration: seconds}')
    return out
