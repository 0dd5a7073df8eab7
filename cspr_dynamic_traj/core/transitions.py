"""
The planners of Secs. 5-6: frequency change, ramps, rescale, centre shift, chains and stop.

Each planner takes the exact state at the end of the previous segment and returns the new
segments, each with a report: ``bound``, the paper's certificate (``bounds``: no sampling,
extended to certify the preload ``tension_min``), ``exact``, the smallest duration for which
a dense direct tension solve keeps every limit of the robot (``search``), and the duration
used. In mode ``exact`` that is the robust choice: the smallest T keeping every tension
``margin_required`` above ``tension_min`` for every duration in ``[T, T (1 + tolerance)]``.
``margin_required`` is the option's ``tension_margin``, or half the margin that the motion
the transition starts from or ends in keeps, when that is less: a transition cannot keep
more than the periodic motion (or rest) it joins, and half keeps it clear of that motion's
own knife edge. No transition is shorter than one control period.

Near an end of the admissible range a ramp-down or rescale may have no safe duration (the
paper's bound diverges there, Sec. 6.1); as the paper says, a frequency change to mid-range
comes first. A centre shift whose ranges do not overlap goes through a chain of intermediate
ellipses (Sec. 6.2, end).
"""

from dataclasses import dataclass
import math
from typing import Callable, List, Optional, Tuple

import numpy as np

from . import coefficients as co
from .bounds import frequency_bound, psi_ddot_max, ramp_bound, shift_bound
from .ellipse import Ellipse
from .errors import InvalidInput
from .feasibility import clear_hold_margins, hold_margin, limited_range
from .laws import DEFAULT_FREQUENCY_LAW, DEFAULT_LAW, get_frequency_law, get_law
from .periodic import check_periodic
from .robot import Limits, Robot
from .search import BISECT_REL, exact_minimum, MAX_DURATION, robust_minimum, verified_exact
from .search import window_check
from .segments import Margins, margins_at, Segment
from .validate import finite_float

MODES = ('exact', 'bound')
# Defaults of the node and of every offline command (msg_docs/interfaces.md).
DEFAULT_TENSION_MARGIN = 0.5  # N
DEFAULT_DURATION_TOLERANCE = 0.1
DEFAULT_CONTROL_RATE = 500.0  # Hz
MAX_TENSION_MARGIN = 1e9  # N
# A chain of centre shifts: at most MAX_HOPS steps, each ending where the two ranges still
# overlap by HOP_OVERLAP of the narrower one (a common omega with room on both sides).
MAX_HOPS = 16
HOP_OVERLAP = 0.25
HOP_BISECTIONS = 12
HOP_RETRIES = 3
SAME_OMEGA = 1e-12
REFINE_STEPS = 4
# periodic_range memoises this many ellipses (then starts afresh): planning asks for the
# ranges of the same few ellipses again and again.
MEMO_SIZE = 512
_RANGES: dict = {}


class Infeasible(Exception):
    """A well-formed request that no duration (or not the given one) makes safe."""

    def __init__(self, message: str, report: Optional[dict] = None) -> None:
        super().__init__(message)
        self.report = report or {}


@dataclass(frozen=True)
class State:
    """The exact state where the next segment starts: on an ellipse, or at rest at a centre."""

    t: float
    center: np.ndarray
    p_dc: np.ndarray
    p_ds: np.ndarray
    omega: float
    psi: float
    moving: bool

    def ellipse_vectors(self, center: Optional[np.ndarray] = None) -> co.EllipseVectors:
        """Return the current ellipse as coefficient vectors (optionally at another centre)."""
        c = self.center if center is None else center
        return co.EllipseVectors(tuple(c), tuple(self.p_dc), tuple(self.p_ds))


@dataclass(frozen=True)
class Options:
    """
    How durations are chosen.

    Attributes
    ----------
    mode : str
        ``exact`` (the robust choice above the exact minimum) or ``bound`` (the paper's).
    tension_margin : float
        How far above tension_min every tension stays during a transition [N].
    duration_tolerance : float
        The relative slow-down every chosen duration tolerates: [T, T (1 + tolerance)] is safe.
    law, frequency_law : str
        The motion laws of ramps, rescales and shifts, and of frequency changes.
    control_period : float
        One period of the node's stream [s]: no transition is shorter.

    """

    mode: str = 'exact'
    tension_margin: float = DEFAULT_TENSION_MARGIN
    duration_tolerance: float = DEFAULT_DURATION_TOLERANCE
    law: str = DEFAULT_LAW
    frequency_law: str = DEFAULT_FREQUENCY_LAW
    control_period: float = 1.0 / DEFAULT_CONTROL_RATE

    def __post_init__(self) -> None:
        """Validate every field; InvalidInput names the request key."""
        if self.mode not in MODES:
            raise InvalidInput('duration_mode', f'got {self.mode!r}', 'exact, bound')
        margin = finite_float('tension_margin', self.tension_margin,
                              f'a number in [0, {MAX_TENSION_MARGIN:g}] [N]')
        if not 0.0 <= margin <= MAX_TENSION_MARGIN:
            raise InvalidInput('tension_margin', f'got {margin!r}',
                               f'a number in [0, {MAX_TENSION_MARGIN:g}] [N]')
        tolerance = finite_float('duration_tolerance', self.duration_tolerance,
                                 'a number in [0, 1]')
        if not 0.0 <= tolerance <= 1.0:
            raise InvalidInput('duration_tolerance', f'got {tolerance!r}', 'a number in [0, 1]')
        period = finite_float('control_rate', self.control_period, 'a rate in [1, 5000] Hz')
        if not 1.0 / 5000.0 * (1.0 - 1e-12) <= period <= 1.0:
            raise InvalidInput('control_rate', f'got {1.0 / period:g} Hz' if period > 0.0
                               else f'period {period!r} s', 'a rate in [1, 5000] Hz')
        for name, value, lookup in (('motion_law', self.law, get_law),
                                    ('frequency_law', self.frequency_law, get_frequency_law)):
            try:
                lookup(value)
            except (ValueError, TypeError) as err:
                raise InvalidInput(name, f'got {value!r:.80}', str(err).split('accepted: ')[-1]) \
                    from None
        object.__setattr__(self, 'tension_margin', margin)
        object.__setattr__(self, 'duration_tolerance', tolerance)
        object.__setattr__(self, 'control_period', period)

    def to_dict(self) -> dict:
        """Return the options as request keys (msg_docs/requests.md)."""
        return {'duration_mode': self.mode, 'tension_margin': self.tension_margin,
                'duration_tolerance': self.duration_tolerance, 'motion_law': self.law,
                'frequency_law': self.frequency_law, 'control_rate': 1.0 / self.control_period}


def clear_caches() -> None:
    """Forget the memoised ranges and hold margins (for timing a cold request)."""
    _RANGES.clear()
    clear_hold_margins()


# ------------------------------------------------------------------ choosing a duration

def held_margin(robot: Robot, state: State) -> float:
    """Lowest tension minus tension_min [N] of the motion a state is on: its hold, or rest."""
    if state.moving:
        return hold_margin(robot, state.center, state.p_dc, state.p_ds, state.omega)
    return float(np.min(robot.static_tensions(state.center))) - robot.limits.tension_min


def required_margin(options: Options, held: Tuple[float, float]) -> Tuple[float, str]:
    """
    Return the margin [N] a transition keeps, and why it is less than tension_margin ('').

    held is the margin of the motion at the start and at the end of the transition.
    """
    low = min(held)
    if 0.5 * low >= options.tension_margin:
        return options.tension_margin, ''
    which = 'start' if held[0] <= held[1] else 'end'
    return max(0.5 * low, 0.0), (f'half the {low:.4g} N above tension_min that the motion at '
                                 f'its {which} keeps (tension_margin {options.tension_margin:g}'
                                 ' N)')


def choose_duration(robot: Robot, build: Callable[[float], Segment], bound: float,
                    hint: float, options: Options, duration: Optional[float],
                    label: str, paper_bound: Optional[float] = None,
                    held: Tuple[float, float] = (math.inf, math.inf)) -> Segment:
    """
    Pick and verify the duration; attach bound, exact, window and margins to the report.

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    build : callable
        duration [s] -> the segment; it must change only the duration.
    bound : float
        The certificate for tension_min [s] (inf if none).
    hint : float
        A natural time scale [s] for the searches (a period).
    options : Options
        How durations are chosen.
    duration : float or None
        The user's duration [s], verified against the limits as given.
    label : str
        The request kind, for messages.
    paper_bound : float, optional
        The paper's own bound (tau > 0); the same as bound when tension_min is 0.
    held : (float, float)
        The margin [N] of the motion at the start and at the end (``held_margin``).

    Raises
    ------
    Infeasible
        With the reason and the numbers, when no duration (or not the given one) is safe.

    """
    floor = options.control_period
    margin, note = required_margin(options, held)
    paper = bound if paper_bound is None else paper_bound
    report = {'bound': bound if math.isfinite(bound) else None,
              'bound_paper': paper if math.isfinite(paper) else None,
              'mode': options.mode if duration is None else 'given'}
    if duration is not None and duration < floor:
        raise Infeasible(f'{label}: duration {duration:.4g} s is unsafe: shorter than one '
                         f'control period ({floor:.4g} s)', report)
    found = exact_minimum(robot, build, bound, hint, floor)
    chosen, window = _pick(robot, build, bound, found, margin, options, duration, label,
                           report)
    _set_exact(report, verified_exact(robot, build, found), floor)
    robust = report['mode'] == 'exact'
    chosen, window, m = _refined(robot, build, chosen, window, margin if robust else None,
                                 options, label, report)
    report['margin_required'] = margin if robust else 0.0
    if note and robust:
        report['margin_note'] = note
    report.update(_window_report(robot, window, m))
    report.update(_margin_report(m))
    if not m.feasible(robot) or (window is not None and not window.ok):
        raise Infeasible(_violation(robot, m, window, chosen, label, report), report)
    segment = build(chosen)
    segment.report.update(report)
    return segment


def _pick(robot: Robot, build: Callable[[float], Segment], bound: float, found,
          margin: float, options: Options, duration: Optional[float], label: str,
          report: dict) -> tuple:
    """Return the duration to verify and its window check (None for a given duration)."""
    if duration is not None:
        return duration, None
    if options.mode == 'bound':
        if not bound <= MAX_DURATION:
            _set_exact(report, verified_exact(robot, build, found), options.control_period)
            given = f' ({bound:.4g} s > {MAX_DURATION:.0f} s)' if math.isfinite(bound) else ''
            raise Infeasible(f"{label}: the paper's bound gives no finite duration here{given} "
                             '(a range end or a limit binds); use duration_mode exact', report)
        chosen = max(bound, options.control_period)
        return chosen, window_check(robot, build, chosen, options.duration_tolerance, 0.0)
    if not math.isfinite(found.duration):
        raise Infeasible(f'{label}: no duration up to {MAX_DURATION:.0f} s keeps every '
                         'cable within the limits', report)
    return _robust(robot, build, found.duration, margin, options, label, report)


def _refined(robot: Robot, build: Callable[[float], Segment], chosen: float, window,
             margin: Optional[float], options: Options, label: str, report: dict) -> tuple:
    """
    Return the duration, its window and its refined margins (zoomed dense solve).

    A robust choice (margin not None) the refined solve finds below the margin (a dip
    sharper than the search's samples) is stepped past, up to REFINE_STEPS times.
    """
    m = margins_at(robot, build(chosen), [chosen])[0]
    for _ in range(REFINE_STEPS if margin is not None else 0):
        if m.feasible(robot, margin):
            break
        chosen, window = _robust(robot, build, chosen * (1.0 + BISECT_REL), margin, options,
                                 label, report)
        m = margins_at(robot, build(chosen), [chosen])[0]
    return chosen, window, m


def _robust(robot: Robot, build: Callable[[float], Segment], start: float, margin: float,
            options: Options, label: str, report: dict) -> tuple:
    """Return the robust choice at or above start (the exact minimum), or raise Infeasible."""
    chosen, window = robust_minimum(robot, build, max(start, options.control_period), margin,
                                    options.duration_tolerance)
    if not math.isfinite(chosen):
        tol = options.duration_tolerance
        raise Infeasible(f'{label}: no duration T up to {MAX_DURATION:.0f} s keeps every cable '
                         f'{margin:.4g} N above tension_min {robot.limits.tension_min:.4g} N '
                         f'(and every other limit) for every duration in [T, {1 + tol:g} T]; '
                         f'the exact minimum is {start:.4g} s', report)
    return chosen, window


def _set_exact(report: dict, exact, floor: float) -> None:
    """Set exact [s], or null with exact_below the floor when every duration down to it works."""
    report['exact'] = exact.duration if math.isfinite(exact.duration) and not \
        exact.below_floor else None
    report['exact_below'] = floor if exact.below_floor else None


def _window_report(robot: Robot, window, m: Margins) -> dict:
    if window is None:
        return {'window': None, 'margin_held': m.tension_min - robot.limits.tension_min,
                'verified': 'dense direct solve at the given duration'}
    return window.to_report()


def _margin_report(m: Margins) -> dict:
    return {'min_tension': m.tension_min, 'min_tension_cable': m.tension_min_cable,
            'min_tension_time': m.tension_min_t, 'max_tension': m.tension_max,
            'max_cable_speed': m.speed_max, 'max_accel': m.accel_max}


def _violation(robot: Robot, m: Margins, window, chosen: float, label: str,
               report: dict) -> str:
    lim = robot.limits
    exact = report.get('exact')
    hint = f'; the exact minimum is {exact:.4g} s' if exact else ''
    head = f'{label}: duration {chosen:.4g} s is unsafe: '
    if m.tension_min < lim.tension_min:
        return (f'{head}cable {m.tension_min_cable} tension falls to {m.tension_min:.4g} N < '
                f'tension_min {lim.tension_min:.4g} N at t = {m.tension_min_t:.4g} s{hint}')
    if m.tension_max > lim.tension_max:
        return (f'{head}a tension reaches {m.tension_max:.4g} N > tension_max '
                f'{lim.tension_max:.4g} N{hint}')
    if m.speed_max > lim.cable_speed_max:
        return (f'{head}a cable speed reaches {m.speed_max:.4g} m/s > cable_speed_max '
                f'{lim.cable_speed_max:.4g} m/s{hint}')
    if m.accel_max > lim.accel_max:
        return (f'{head}the acceleration reaches {m.accel_max:.4g} m/s^2 > accel_max '
                f'{lim.accel_max:.4g} m/s^2{hint}')
    return (f'{head}a limit breaks at {window.last_failure:.4g} s, within {window.end:.4g} s '
            f'(a drive running it up to {100 * (window.end / chosen - 1):.0f} % slow){hint}')


# ---------------------------------------------------------------------- the planners

def periodic_range(robot: Robot, ev: co.EllipseVectors) -> tuple:
    """
    (omega_min, omega_max, why) of an ellipse under the robot's limits; None when empty.

    Memoised: planning asks for the ranges of the same few ellipses again and again.
    """
    lim = robot.limits
    key = (robot.a, robot.mass, robot.gravity, lim.tension_min, lim.tension_max,
           lim.cable_speed_max, lim.accel_max) + tuple(
               tuple(float(x) for x in v) for v in (ev.center, ev.p_dc, ev.p_ds))
    found = _RANGES.get(key)
    if found is None:
        if len(_RANGES) >= MEMO_SIZE:
            _RANGES.clear()
        found = _RANGES[key] = _periodic_range(robot, ev)
    return found


def _periodic_range(robot: Robot, ev: co.EllipseVectors) -> tuple:
    """Return (omega_min, omega_max, why) of periodic_range, computed."""
    ellipse = Ellipse.from_vectors(ev.center, ev.p_dc, ev.p_ds)
    check = check_periodic(robot, ellipse)
    if not check.range_ok:
        return None, None, '; '.join(r.message for r in check.reasons)
    if robot.limits.active:
        lim = limited_range(robot, ellipse, check)
        if lim.empty:
            return None, None, 'no frequency meets the robot limits'
        return lim.omega_min, lim.omega_max, ''
    return check.omega_min, check.omega_max, ''


def require_omega(robot: Robot, ev: co.EllipseVectors, omega: float, what: str) -> tuple:
    """Raise Infeasible unless omega is in the (limited) admissible range of an ellipse."""
    lo, hi, why = periodic_range(robot, ev)
    if lo is None:
        raise Infeasible(f'{what} is infeasible: {why}')
    if not lo <= omega <= hi:
        raise Infeasible(f'omega {omega:.4g} rad/s is outside the admissible range '
                         f'[{lo:.4g}, {hi:.4g}] rad/s of {what}')
    return lo, hi


def _segment(kind: str, state: State, duration: float, options: Options, **kw) -> Segment:
    base = {'kind': kind, 't_start': state.t, 'duration': duration, 'p_dc': state.p_dc,
            'p_ds': state.p_ds, 'center0': state.center, 'center1': state.center,
            'scale0': 1.0, 'scale1': 1.0, 'omega0': state.omega, 'omega1': state.omega,
            'psi0': state.psi, 'law': options.law, 'frequency_law': options.frequency_law}
    base.update(kw)
    return Segment(**base)


def _at(state: State, **changes) -> State:
    """Return the state with some fields changed (the target of a transition)."""
    fields = {'t': state.t, 'center': state.center, 'p_dc': state.p_dc, 'p_ds': state.p_ds,
              'omega': state.omega, 'psi': state.psi, 'moving': state.moving}
    fields.update(changes)
    return State(**fields)


def plan_start(robot: Robot, state: State, p_dc: np.ndarray, p_ds: np.ndarray, omega: float,
               options: Options, duration: Optional[float] = None) -> Segment:
    """Rest -> ellipse about the rest position at omega (Sec. 6.1, U: 0 -> 1)."""
    target = State(state.t, state.center, p_dc, p_ds, omega, state.psi, True)
    ev = target.ellipse_vectors()
    require_omega(robot, ev, omega, 'the target ellipse')
    bound, paper = _bounds(ramp_bound, robot, ev, omega, 0.0, 1.0, options.law)
    held = (held_margin(robot, _at(target, moving=False)), held_margin(robot, target))
    return choose_duration(
        robot, lambda t: _segment('start', target, t, options, scale0=0.0), bound,
        2 * math.pi / omega, options, duration, 'start', paper, held)


def plan_stop(robot: Robot, state: State, options: Options,
              duration: Optional[float] = None) -> Segment:
    """Ellipse -> rest at its centre (Sec. 6.1, U: 1 -> 0), directly at the current omega."""
    ev = state.ellipse_vectors()
    bound, paper = _bounds(ramp_bound, robot, ev, state.omega, 1.0, 0.0, options.law)
    held = (held_margin(robot, state), held_margin(robot, _at(state, moving=False)))
    return choose_duration(
        robot, lambda t: _segment('stop', state, t, options, scale1=0.0), bound,
        2 * math.pi / state.omega, options, duration, 'stop', paper, held)


def stop_segments(robot: Robot, state: State, options: Options,
                  duration: Optional[float] = None) -> List[Segment]:
    """
    Return the path from a state on an ellipse to rest at its centre (Sec. 6.1).

    The one stop planner: a requested ``stop`` and the stream's stop tail both use it. Near
    an end of the range (the hold keeps less than tension_margin), or when the direct
    ramp-down has no safe duration, a frequency change to mid-range comes first (the
    paper's remedy); the other way is tried when the first fails. A given duration is
    always the direct ramp-down's.
    """
    if duration is not None:
        return [plan_stop(robot, state, options, duration)]
    near = held_margin(robot, state) < options.tension_margin
    return _direct_or_remedy(robot, state, options, 'stop', near,
                             lambda: [plan_stop(robot, state, options)],
                             lambda why: _stop_remedy(robot, state, options, why))


def _direct_or_remedy(robot: Robot, state: State, options: Options, kind: str, near: bool,
                      direct: Callable[[], List[Segment]],
                      remedy: Callable[[str], List[Segment]]) -> List[Segment]:
    """Try the direct plan and the Sec. 6.1 remedy, the remedy first near a range end."""
    held = held_margin(robot, state)
    why_near = (f'the hold at omega {state.omega:.4g} rad/s keeps only {held:.4g} N above '
                f'tension_min (< tension_margin {options.tension_margin:g} N)')
    if near:
        try:
            return remedy(why_near)
        except Infeasible as first:
            try:
                return direct()
            except Infeasible:
                raise first from None
    try:
        return direct()
    except Infeasible as first:
        try:
            return remedy(f'the direct {kind} is infeasible ({first})')
        except Infeasible as second:
            raise Infeasible(f'{first}; the Sec. 6.1 remedy (a frequency change to '
                             f'mid-range first) fails too: {second}', first.report) from None


def _mid_range(robot: Robot, state: State, ev: co.EllipseVectors, label: str) -> float:
    """Return the middle of the overlap of the ranges of the current ellipse and ev."""
    lo, hi, why = periodic_range(robot, state.ellipse_vectors())
    lo2, hi2, why2 = periodic_range(robot, ev)
    if lo is None or lo2 is None:
        raise Infeasible(f'{label}: no admissible range ({why or why2})')
    low, high = max(lo, lo2), min(hi, hi2)
    if low > high:
        raise Infeasible(f'{label}: the ranges [{lo:.4g}, {hi:.4g}] and [{lo2:.4g}, {hi2:.4g}] '
                         'rad/s do not overlap')
    mid = 0.5 * (low + high)
    if abs(mid - state.omega) <= 1e-9 * mid:
        raise Infeasible(f'{label}: omega {state.omega:.4g} rad/s is already mid-range')
    return mid


def _remedy_change(robot: Robot, state: State, mid: float, options: Options, kind: str,
                   why: str) -> Segment:
    """Plan the frequency change to mid-range that comes first, its reason in its report."""
    change = plan_frequency(robot, state, mid, options)
    change.report['reason'] = (f'Sec. 6.1 remedy before the {kind}: {why}; first to '
                               f'mid-range omega {mid:.4g} rad/s')
    return change


def _stop_remedy(robot: Robot, state: State, options: Options, why: str) -> List[Segment]:
    mid = _mid_range(robot, state, state.ellipse_vectors(), 'stop remedy')
    change = _remedy_change(robot, state, mid, options, 'stop', why)
    return [change, plan_stop(robot, end_state(change), options)]


def plan_rescale(robot: Robot, state: State, factor: float, options: Options,
                 duration: Optional[float] = None) -> Segment:
    """Ellipse -> the same ellipse scaled by factor, same centre and phases (Sec. 6.1)."""
    target = state.ellipse_vectors()
    scaled = _scaled(state, factor)
    require_omega(robot, scaled, state.omega, f'the ellipse scaled by {factor:.4g}')
    bound, paper = _bounds(ramp_bound, robot, target, state.omega, 1.0, factor, options.law)
    end = _at(state, p_dc=factor * state.p_dc, p_ds=factor * state.p_ds)
    held = (held_margin(robot, state), held_margin(robot, end))
    return choose_duration(
        robot, lambda t: _segment('rescale', state, t, options, scale1=factor), bound,
        2 * math.pi / state.omega, options, duration, 'rescale', paper, held)


def rescale_segments(robot: Robot, state: State, factor: float, options: Options,
                     duration: Optional[float] = None) -> List[Segment]:
    """
    Return the rescale by factor, through mid-range near a range end (Sec. 6.1 remedy).

    The remedy is a frequency change to the middle of the overlap of the two ellipses'
    ranges, the rescale there, and a frequency change back to the current omega.
    """
    if duration is not None:
        return [plan_rescale(robot, state, factor, options, duration)]
    require_omega(robot, _scaled(state, factor), state.omega,
                  f'the ellipse scaled by {factor:.4g}')
    near = held_margin(robot, state) < options.tension_margin
    return _direct_or_remedy(robot, state, options, 'rescale', near,
                             lambda: [plan_rescale(robot, state, factor, options)],
                             lambda why: _rescale_remedy(robot, state, factor, options, why))


def _rescale_remedy(robot: Robot, state: State, factor: float, options: Options,
                    why: str) -> List[Segment]:
    mid = _mid_range(robot, state, _scaled(state, factor), 'rescale remedy')
    change = _remedy_change(robot, state, mid, options, 'rescale', why)
    rescale = plan_rescale(robot, end_state(change), factor, options)
    back = plan_frequency(robot, end_state(rescale), state.omega, options)
    back.report['reason'] = f'Sec. 6.1 remedy: back to omega {state.omega:.4g} rad/s'
    return [change, rescale, back]


def _scaled(state: State, factor: float) -> co.EllipseVectors:
    return co.EllipseVectors(tuple(state.center), tuple(factor * x for x in state.p_dc),
                             tuple(factor * x for x in state.p_ds))


def plan_frequency(robot: Robot, state: State, omega_f: float, options: Options,
                   duration: Optional[float] = None) -> Segment:
    """Change omega -> omega_f along the same ellipse (Sec. 5)."""
    ev = state.ellipse_vectors()
    lo, hi = require_omega(robot, ev, omega_f, 'the ellipse')
    bound, paper = _bounds(frequency_bound, robot, ev, state.omega, omega_f,
                           options.frequency_law)
    held = (held_margin(robot, state), held_margin(robot, _at(state, omega=omega_f)))
    segment = choose_duration(
        robot, lambda t: _segment('change_frequency', state, t, options, omega1=omega_f),
        bound, 2 * math.pi / max(state.omega, omega_f), options, duration, 'change_frequency',
        paper, held)
    segment.report['psi_ddot_max'] = psi_ddot_max(robot, ev, state.omega, omega_f)
    segment.report['range'] = [lo, hi]
    return segment


def plan_shift(robot: Robot, state: State, center_f: np.ndarray, options: Options,
               duration: Optional[float] = None) -> Segment:
    """Centre shift of the same ellipse at constant omega (Sec. 6.2)."""
    ev = state.ellipse_vectors()
    center_f = np.asarray(center_f, dtype=float)
    require_omega(robot, co.EllipseVectors(tuple(center_f), ev.p_dc, ev.p_ds), state.omega,
                  'the shifted ellipse')
    bound, paper = _bounds(shift_bound, robot, ev, center_f, state.omega, options.law)
    held = (held_margin(robot, state), held_margin(robot, _at(state, center=center_f)))
    return choose_duration(
        robot, lambda t: _segment('move_center', state, t, options, center1=center_f),
        bound, 2 * math.pi / state.omega, options, duration, 'move_center', paper, held)


def _bounds(bound_of: Callable[..., float], robot: Robot, *args) -> tuple:
    """Return the bound certifying the robot's tension_min, and the paper's (tau > 0)."""
    bound = bound_of(robot, *args)
    if robot.limits.tension_min == 0.0:
        return bound, bound
    return bound, bound_of(robot.with_limits(Limits()), *args)


def end_state(segment: Segment) -> State:
    """Return the exact state at the end of a finite segment."""
    factor = segment.scale1
    return State(segment.t_end, segment.center1, factor * segment.p_dc if factor else
                 segment.p_dc, factor * segment.p_ds if factor else segment.p_ds,
                 segment.omega1, segment.end_phase(), factor != 0.0)


# ------------------------------------------------------------------ connections and chains

def connect(robot: Robot, state: State, center_f: np.ndarray, omega_f: float,
            options: Options) -> List[Segment]:
    """
    Connect two ellipses of one shape by centre shifts and frequency changes (Sec. 6.2).

    Where the two ranges overlap: the paper's three steps (frequency to the middle of the
    overlap, shift, frequency to omega_f). Where they do not, or the one shift has no safe
    duration: a chain of intermediate ellipses on the line between the centres, each step
    as long as the overlap of consecutive ranges allows (the fewest steps along the line).
    """
    center_f = np.asarray(center_f, dtype=float)
    require_omega(robot, state.ellipse_vectors(center_f), omega_f, 'the target ellipse')
    range_s = periodic_range(robot, state.ellipse_vectors())[:2]
    range_f = periodic_range(robot, state.ellipse_vectors(center_f))[:2]
    overlap = (max(range_s[0], range_f[0]), min(range_s[1], range_f[1]))
    if overlap[0] <= overlap[1]:
        try:
            return _three_steps(robot, state, center_f, omega_f, options,
                                0.5 * (overlap[0] + overlap[1]))
        except Infeasible as err:
            try:
                return _chain(robot, state, center_f, omega_f, options, max_step=0.5)
            except Infeasible:
                raise err from None
    return _chain(robot, state, center_f, omega_f, options, max_step=1.0)


def _three_steps(robot: Robot, state: State, center_f: np.ndarray, omega_f: float,
                 options: Options, omega_sf: float) -> List[Segment]:
    out: List[Segment] = []
    if abs(state.omega - omega_sf) > SAME_OMEGA:
        out.append(plan_frequency(robot, state, omega_sf, options))
        state = end_state(out[-1])
    out.append(plan_shift(robot, state, center_f, options))
    state = end_state(out[-1])
    if abs(omega_f - omega_sf) > SAME_OMEGA:
        out.append(plan_frequency(robot, state, omega_f, options))
    return out


def _chain(robot: Robot, state: State, center_f: np.ndarray, omega_f: float,
           options: Options, max_step: float) -> List[Segment]:
    """
    Shift along the line to center_f in the fewest steps whose ranges overlap, then omega_f.

    From each centre the next one is the farthest point of the line (at most max_step of the
    rest of the way) whose range still overlaps the current one by HOP_OVERLAP of the
    narrower; a step that cannot be planned is halved (HOP_RETRIES times).
    """
    origin, out = np.array(state.center, dtype=float), []
    total = float(np.linalg.norm(center_f - origin))
    here, steps = 0.0, []
    current = periodic_range(robot, state.ellipse_vectors())[:2]
    for _ in range(MAX_HOPS):
        if here >= 1.0:
            break
        limit = here + max_step * (1.0 - here)
        reach = _reach(robot, state, origin, center_f, here, limit, current)
        if reach <= here:
            raise Infeasible(_chain_refusal(robot, state, origin, center_f, here, current,
                                            total, steps))
        hop, state, current = _hop(robot, state, origin, center_f, here, reach, current,
                                   options)
        out.extend(hop[0])
        steps.append((hop[1] - here) * total)
        here = hop[1]
    if here < 1.0:
        raise Infeasible(f'move_center: a chain of {MAX_HOPS} intermediate ellipses reaches '
                         f'only {here * total:.4g} m of the {total:.4g} m to '
                         f'{np.round(center_f, 6).tolist()}: one step covers '
                         f'{min(steps):.4g} to {max(steps):.4g} m')
    if abs(state.omega - omega_f) > SAME_OMEGA:
        out.append(plan_frequency(robot, state, omega_f, options))
    return out


def _hop(robot: Robot, state: State, origin: np.ndarray, center_f: np.ndarray, here: float,
         reach: float, current: tuple, options: Options) -> tuple:
    """Plan one step of a chain (halving it if it cannot be planned): segments, new state."""
    error = None
    for _ in range(HOP_RETRIES + 1):
        center = origin + reach * (center_f - origin)
        there = periodic_range(robot, state.ellipse_vectors(center))[:2]
        omega = 0.5 * (max(current[0], there[0]) + min(current[1], there[1]))
        try:
            segments = _three_steps(robot, state, center, omega, options, omega)
        except Infeasible as err:
            error = err
            reach = here + 0.5 * (reach - here)
            continue
        return (segments, reach), end_state(segments[-1]), there
    raise Infeasible(f'move_center: a chain step to {np.round(center, 6).tolist()} cannot be '
                     f'planned: {error}', error.report)


def _reach(robot: Robot, state: State, origin: np.ndarray, center_f: np.ndarray, here: float,
           limit: float, current: tuple) -> float:
    """Return the farthest fraction of the line in (here, limit] a step may end at."""
    def overlaps(fraction: float) -> bool:
        center = origin + fraction * (center_f - origin)
        lo, hi, _ = periodic_range(robot, state.ellipse_vectors(center))
        if lo is None:
            return False
        width = min(hi, current[1]) - max(lo, current[0])
        return width >= HOP_OVERLAP * min(hi - lo, current[1] - current[0])

    if overlaps(limit):
        return limit
    lo, hi = here, limit
    for _ in range(HOP_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if overlaps(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _chain_refusal(robot: Robot, state: State, origin: np.ndarray, center_f: np.ndarray,
                   here: float, current: tuple, total: float, steps: list) -> str:
    """Why no step leaves a centre: the distance one step covers, and what is next."""
    center = origin + here * (center_f - origin)
    ahead = origin + min(here + 1e-3, 1.0) * (center_f - origin)
    lo, hi, why = periodic_range(robot, state.ellipse_vectors(ahead))
    beyond = (f'the ellipse just beyond has no admissible range ({why})' if lo is None else
              f'the ellipse just beyond has range [{lo:.4g}, {hi:.4g}] rad/s')
    done = (f'{len(steps)} steps of {min(steps):.4g} to {max(steps):.4g} m cover '
            f'{here * total:.4g} m of the {total:.4g} m, then ' if steps else '')
    return (f'move_center: the ranges do not overlap and no chain of intermediate ellipses '
            f'along the line reaches {np.round(center_f, 6).tolist()}: {done}one step from '
            f'{np.round(center, 6).tolist()} (range [{current[0]:.4g}, {current[1]:.4g}] '
            f'rad/s) covers 0 m of the {(1.0 - here) * total:.4g} m left, as '
            f'{beyond} overlapping it by less than {HOP_OVERLAP:g} of the narrower range')
