"""
The single-segment planners of Secs. 5-6: frequency change, ramps, rescale, centre shift, stop.

Each planner takes the exact state at the end of the previous segment and returns the new
segments, their durations chosen and verified by ``durations.choose_duration`` (bound,
exact minimum, robust choice, report). Near an end of the admissible range a ramp-down or
rescale may have no safe duration (the paper's bound diverges there, Sec. 6.1); as the
paper says, a frequency change to mid-range comes first. The connection of two ellipses
and chains of intermediates are ``connections``.

The planners share four parameters: ``robot`` (anchors, mass, gravity and the limits every
plan keeps), ``state`` (the ``State`` where the transition starts), ``options`` (how the
duration is chosen: ``durations.Options``) and ``duration`` (a duration [s] used as given
and verified against the limits; None lets ``options.mode`` choose). Each returns its
segments in time order, each with its report (``bound``, ``bound_paper``, ``exact``, the
margins, ``window``: msg_docs/requests.md), and raises ``Infeasible`` with the reason and
the numbers where omega is outside the target's admissible range or no duration (or not
the given one) keeps every limit.
"""

from dataclasses import dataclass
import math
from typing import Callable, List, Optional

import numpy as np

from . import coefficients as co
from .bounds import frequency_bound, psi_ddot_max, ramp_bound, shift_bound
from .durations import choose_duration, Options
from .ellipse import Ellipse
from .errors import Infeasible
from .feasibility import clear_hold_margins, hold_margin, limited_range
from .periodic import check_periodic
from .robot import Limits, Robot
from .segments import Segment

# periodic_range memoises this many ellipses (then starts afresh): planning asks for the
# ranges of the same few ellipses again and again.
MEMO_SIZE = 512
_RANGES: dict = {}
# Rest points closer than this [m] are one: a start there ramps up without a reposition.
SAME_POINT = 1e-9


@dataclass(frozen=True)
class State:
    """
    The exact state where the next segment starts: on an ellipse, or at rest at a centre.

    Attributes
    ----------
    t : float
        Plan time [s].
    center : array of shape (3,)
        The ellipse's centre, or the rest point [m].
    p_dc, p_ds : arrays of shape (3,)
        The ellipse's shape, ``p_d = p_dc sin(psi) + p_ds cos(psi)`` (eq. 22) [m]; at rest, the
        shape of the ellipse the robot left (or zero).
    omega : float
        psi_dot [rad/s].
    psi : float
        The phase [rad] (continuous along a plan).
    moving : bool
        On the ellipse (True) or at rest at ``center`` (False).

    """

    t: float
    center: np.ndarray
    p_dc: np.ndarray
    p_ds: np.ndarray
    omega: float
    psi: float
    moving: bool

    def ellipse_vectors(self, center: Optional[np.ndarray] = None) -> co.EllipseVectors:
        """
        Return the current ellipse as the coefficient vectors of eq. (22).

        Parameters
        ----------
        center : array of shape (3,), optional
            Another centre [m] for the same shape; the state's centre when None.

        Returns
        -------
        EllipseVectors
            The centre, p_dc and p_ds [m], each a tuple of 3 floats.

        """
        c = self.center if center is None else center
        return co.EllipseVectors(tuple(c), tuple(self.p_dc), tuple(self.p_ds))


def clear_caches() -> None:
    """Forget the memoised ranges and hold margins (for timing a cold request)."""
    _RANGES.clear()
    clear_hold_margins()


def held_margin(robot: Robot, state: State) -> float:
    """
    Return how far [N] above tension_min the motion a state is on keeps every tension.

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    state : State
        Moving: the periodic hold on its ellipse at its omega (``feasibility.hold_margin``);
        at rest: the static tensions at its centre.

    Returns
    -------
    float
        The lowest tension of that motion minus tension_min [N] (negative if it breaks it).

    """
    if state.moving:
        return hold_margin(robot, state.center, state.p_dc, state.p_ds, state.omega)
    return float(np.min(robot.static_tensions(state.center))) - robot.limits.tension_min


def rest_below_limit(robot: Robot, point: np.ndarray) -> str:
    """
    Return why no motion can start from rest at a point, or '' when one can.

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    point : array of shape (3,)
        Where the robot rests [m].

    Returns
    -------
    str
        '' where every static tension is at least tension_min; else which cable holds less,
        and what would help (every plan keeps tension_min, from its first instant on).

    """
    tensions = robot.static_tensions(np.asarray(point, dtype=float))
    low = int(np.argmin(tensions))
    tension_min = robot.limits.tension_min
    if tensions[low] >= tension_min:
        return ''
    return (f'the robot rests at {np.round(point, 4).tolist()} m, where cable {low + 1} holds '
            f'{tensions[low]:.3g} N, below tension_min {tension_min:g} N: every motion from '
            'there starts below the limit; lower tension_min, or bring the robot to where '
            'every static tension is at least tension_min')


# ---------------------------------------------------------------------- the planners

def periodic_range(robot: Robot, ev: co.EllipseVectors) -> tuple:
    """
    Return the admissible omega range of an ellipse under the robot's limits (Sec. 4).

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    ev : EllipseVectors
        The ellipse: its centre and p_dc, p_ds [m] (eq. 22).

    Returns
    -------
    (float, float, str) or (None, None, str)
        omega_min, omega_max [rad/s] (eq. 27, narrowed to tension_min, tension_max,
        cable_speed_max and accel_max by ``feasibility.limited_range``) and '' ; None, None and
        the reason when no omega is admissible. Memoised: planning asks for the ranges of the
        same few ellipses again and again.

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
    """
    Return the admissible range of an ellipse, or raise Infeasible unless omega is in it.

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    ev : EllipseVectors
        The ellipse (``periodic_range``).
    omega : float
        The frequency [rad/s] the ellipse is to be held at.
    what : str
        The ellipse's name in the message (``the target ellipse``).

    Returns
    -------
    (float, float)
        omega_min, omega_max [rad/s].

    Raises
    ------
    Infeasible
        When the range is empty or omega is outside it, with the range.

    """
    lo, hi, why = periodic_range(robot, ev)
    if lo is None:
        raise Infeasible(f'{what} is infeasible: {why}')
    if not lo <= omega <= hi:
        raise Infeasible(f'omega {omega:.4g} rad/s is outside the admissible range '
                         f'[{lo:.4g}, {hi:.4g}] rad/s of {what}')
    return lo, hi


def _segment(kind: str, state: State, duration: float, options: Options, **kw) -> Segment:
    """Return a segment of ``kind`` starting at state, unchanged but for the fields in kw."""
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
    """
    Rest -> the ellipse about the rest point at omega (Sec. 6.1, amplitude U: 0 -> 1).

    Parameters
    ----------
    robot, state, options, duration
        As for every planner (the module docstring); ``state`` at rest, where
        the ellipse is centred.
    p_dc, p_ds : arrays of shape (3,)
        The target ellipse's shape [m] (eq. 22).
    omega : float
        The frequency [rad/s] of the ramp and of the hold it ends in.

    Returns
    -------
    Segment
        The ramp-up (kind ``start``), the paper's bound that of eqs. (34)-(43).

    Raises
    ------
    Infeasible
        When omega is outside the target's range, or no duration keeps every limit.

    """
    target = State(state.t, state.center, p_dc, p_ds, omega, state.psi, True)
    ev = target.ellipse_vectors()
    require_omega(robot, ev, omega, 'the target ellipse')
    bound, paper = _bounds(ramp_bound, robot, ev, omega, 0.0, 1.0, options.law)
    held = (held_margin(robot, _at(target, moving=False)), held_margin(robot, target))
    return choose_duration(
        robot, lambda t: _segment('start', target, t, options, scale0=0.0), bound,
        2 * math.pi / omega, options, duration, 'start', paper, held)


def start_segments(robot: Robot, state: State, ellipse: Ellipse, omega: float, options: Options,
                   duration: Optional[float] = None) -> List[Segment]:
    """
    Return the path from rest to an ellipse at omega: the one start policy.

    At rest at the ellipse's centre, the ramp-up (``plan_start``); at rest elsewhere, a
    verified rest-to-rest move to the centre first (``reposition``).

    Parameters
    ----------
    robot, state, options, duration
        As for every planner (the module docstring); ``state`` at rest, and a
        given duration is the ramp-up's.
    ellipse : Ellipse
        The target ellipse (its centre, p_dc and p_ds).
    omega : float
        The frequency [rad/s] of the ramp-up and of the hold it ends in.

    Returns
    -------
    list of Segment
        [the reposition (a ``move_center`` at scale 0), if any, then the ramp-up].

    Raises
    ------
    Infeasible
        As ``plan_start``; also where the centre is outside the static workspace, and where
        the robot rests below tension_min (``rest_below_limit``).

    """
    why = rest_below_limit(robot, state.center)
    if why:
        raise Infeasible(f'start: {why}')
    out: List[Segment] = []
    center = np.array(ellipse.center)
    if not same_point(center, state.center):
        out.append(reposition(robot, state, center, options))
        state = end_state(out[-1])
    out.append(plan_start(robot, state, ellipse.p_dc, ellipse.p_ds, omega, options, duration))
    return out


def same_point(a: np.ndarray, b: np.ndarray) -> bool:
    """
    Return whether two rest points are one: closer than SAME_POINT.

    Parameters
    ----------
    a, b : array_like of shape (3,)
        The points [m].

    Returns
    -------
    bool
        ``|a - b| <= SAME_POINT`` (1e-9 m).

    """
    return bool(np.linalg.norm(np.asarray(a, dtype=float) - b) <= SAME_POINT)


def reposition(robot: Robot, state: State, center: np.ndarray, options: Options) -> Segment:
    """
    Plan a rest-to-rest move along a straight line to a point of the static workspace.

    Parameters
    ----------
    robot, state, options
        As for every planner (the module docstring); ``state`` at rest.
    center : array of shape (3,)
        Where the robot is to rest [m].

    Returns
    -------
    Segment
        A ``move_center`` at scale 0 along ``options.law``, its duration chosen by
        ``choose_duration`` (no paper bound exists for it: ``bound`` is null) and verified by a
        dense solve.

    Raises
    ------
    Infeasible
        Where the point is outside the static workspace, or no duration keeps every limit.

    """
    if not bool(robot.in_static_workspace(center)):
        raise Infeasible(f'the ellipse centre {np.round(center, 6).tolist()} is outside the '
                         'static workspace: the robot cannot rest there')

    def build(duration: float) -> Segment:
        """Return the move at the given duration [s]."""
        return _segment('move_center', state, duration, options, center1=center, scale0=0.0,
                        scale1=0.0, omega0=0.0, omega1=0.0)

    distance = float(np.linalg.norm(center - state.center))
    hint = max(0.5, 2.0 * math.sqrt(distance / robot.gravity))
    held = (held_margin(robot, state),
            float(np.min(robot.static_tensions(center))) - robot.limits.tension_min)
    return choose_duration(robot, build, math.inf, hint, options, None, 'reposition',
                           held=held)


def plan_stop(robot: Robot, state: State, options: Options,
              duration: Optional[float] = None) -> Segment:
    """
    Ellipse -> rest at its centre at the current omega (Sec. 6.1, amplitude U: 1 -> 0).

    Parameters
    ----------
    robot, state, options, duration
        As for every planner (the module docstring); ``state`` moving.

    Returns
    -------
    Segment
        The direct ramp-down (kind ``stop``), the paper's bound that of eqs. (34)-(43);
        ``stop_segments`` adds the remedy near a range end.

    Raises
    ------
    Infeasible
        When no duration (or not the given one) keeps every limit.

    """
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
    paper's remedy, its ``reason`` in its report); the other way is tried when the first
    fails.

    Parameters
    ----------
    robot, state, options
        As for every planner (the module docstring); ``state`` moving.
    duration : float, optional
        A given duration [s], always the direct ramp-down's (no remedy is tried).

    Returns
    -------
    list of Segment
        [the ramp-down], or [the change to mid-range, the ramp-down there].

    Raises
    ------
    Infeasible
        Why the direct plan fails, then why the remedy does.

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
    return change.with_report({'reason': f'Sec. 6.1 remedy before the {kind}: {why}; first '
                                         f'to mid-range omega {mid:.4g} rad/s'})


def _stop_remedy(robot: Robot, state: State, options: Options, why: str) -> List[Segment]:
    """Return the Sec. 6.1 remedy of a stop: the change to mid-range, the ramp-down there."""
    mid = _mid_range(robot, state, state.ellipse_vectors(), 'stop remedy')
    change = _remedy_change(robot, state, mid, options, 'stop', why)
    return [change, plan_stop(robot, end_state(change), options)]


def plan_rescale(robot: Robot, state: State, factor: float, options: Options,
                 duration: Optional[float] = None) -> Segment:
    """
    Ellipse -> the same ellipse scaled by factor, same centre and phases (Sec. 6.1).

    The amplitude goes from 1 to F along ``options.law`` (U(1) = F U(0)).

    Parameters
    ----------
    robot, state, options, duration
        As for every planner (the module docstring); ``state`` moving.
    factor : float
        F > 0: the amplitudes are multiplied by it.

    Returns
    -------
    Segment
        The direct rescale (kind ``rescale``), the paper's bound that of eqs. (34)-(43)
        with U from 1 to F.

    Raises
    ------
    Infeasible
        When omega is outside the scaled ellipse's range, or no duration keeps every limit.

    """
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
    ranges, the rescale there, and a frequency change back to the current omega (each with
    its ``reason``). It comes first near a range end (the hold keeps less than
    tension_margin); elsewhere only when the direct rescale has no safe duration.

    Parameters
    ----------
    robot, state, options
        As for every planner (the module docstring); ``state`` moving.
    factor : float
        F > 0: the amplitudes are multiplied by it.
    duration : float, optional
        A given duration [s], always the direct rescale's (no remedy is tried).

    Returns
    -------
    list of Segment
        [the rescale], or [the change to mid-range, the rescale, the change back].

    Raises
    ------
    Infeasible
        When omega is outside the scaled ellipse's range, or why the direct plan fails,
        then why the remedy does.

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
    """Return the Sec. 6.1 remedy of a rescale: to mid-range, the rescale, back to omega."""
    mid = _mid_range(robot, state, _scaled(state, factor), 'rescale remedy')
    change = _remedy_change(robot, state, mid, options, 'rescale', why)
    rescale = plan_rescale(robot, end_state(change), factor, options)
    back = plan_frequency(robot, end_state(rescale), state.omega, options).with_report(
        {'reason': f'Sec. 6.1 remedy: back to omega {state.omega:.4g} rad/s'})
    return [change, rescale, back]


def _scaled(state: State, factor: float) -> co.EllipseVectors:
    """Return the state's ellipse with p_dc and p_ds multiplied by factor, same centre."""
    return co.EllipseVectors(tuple(state.center), tuple(factor * x for x in state.p_dc),
                             tuple(factor * x for x in state.p_ds))


def plan_frequency(robot: Robot, state: State, omega_f: float, options: Options,
                   duration: Optional[float] = None) -> Segment:
    """
    Change omega -> omega_f along the same ellipse (Sec. 5), psi_dot along ``frequency_law``.

    Parameters
    ----------
    robot, state, options, duration
        As for every planner (the module docstring); ``state`` moving.
    omega_f : float
        The target frequency [rad/s], in the ellipse's admissible range.

    Returns
    -------
    Segment
        The frequency change (kind ``change_frequency``), the paper's bound
        ``|omega_f - omega| V_e / psi_ddot_max`` of eq. (31); its report adds
        ``psi_ddot_max`` [rad/s^2] (eq. 31, certifying tension_min) and the ellipse's
        admissible ``range`` [rad/s].

    Raises
    ------
    Infeasible
        When omega_f is outside the ellipse's range, or no duration keeps every limit.

    """
    ev = state.ellipse_vectors()
    lo, hi = require_omega(robot, ev, omega_f, 'the ellipse')
    bound, paper = _bounds(frequency_bound, robot, ev, state.omega, omega_f,
                           options.frequency_law)
    held = (held_margin(robot, state), held_margin(robot, _at(state, omega=omega_f)))
    segment = choose_duration(
        robot, lambda t: _segment('change_frequency', state, t, options, omega1=omega_f),
        bound, 2 * math.pi / max(state.omega, omega_f), options, duration, 'change_frequency',
        paper, held)
    return segment.with_report({'psi_ddot_max': psi_ddot_max(robot, ev, state.omega, omega_f),
                                'range': [lo, hi]})


def plan_shift(robot: Robot, state: State, center_f: np.ndarray, options: Options,
               duration: Optional[float] = None) -> Segment:
    """
    Shift the centre of the ellipse at constant omega (Sec. 6.2, p_C,s + U p_sf, eq. 44).

    Parameters
    ----------
    robot, state, options, duration
        As for every planner (the module docstring); ``state`` moving.
    center_f : array of shape (3,)
        The target centre [m]; omega must be admissible on the shifted ellipse too.

    Returns
    -------
    Segment
        The centre shift (kind ``move_center``), the paper's bound that of eqs. (44)-(52).

    Raises
    ------
    Infeasible
        When omega is outside the shifted ellipse's range, or no duration keeps every limit.

    """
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
    """
    Return the exact state at the end of a finite segment.

    Parameters
    ----------
    segment : Segment
        A segment of finite duration.

    Returns
    -------
    State
        Its end: centre1, the shape at scale1 (the shape itself at scale 0, moving False),
        omega1 and the phase at the end.

    """
    factor = segment.scale1
    return State(segment.t_end, segment.center1, factor * segment.p_dc if factor else
                 segment.p_dc, factor * segment.p_ds if factor else segment.p_ds,
                 segment.omega1, segment.end_phase(), factor != 0.0)
