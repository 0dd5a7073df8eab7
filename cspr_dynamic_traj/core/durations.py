"""
How a transition's duration is chosen and verified: the options, the margin, the report.

``choose_duration`` takes a planner's segment as a function of its duration and returns
it with the duration used and its report: ``bound``, the paper's certificate (``bounds``:
no sampling, extended to certify the preload ``tension_min``), ``exact``, the smallest
duration for which a dense direct tension solve keeps every limit of the robot
(``search``), and the duration used. In mode ``exact`` that is the robust choice: the
smallest T keeping every tension ``margin_required`` above ``tension_min`` for every
duration in ``[T, T (1 + tolerance)]``. ``margin_required`` is the option's
``tension_margin``, or half the margin that the motion the transition starts from or ends
in keeps, when that is less: a transition cannot keep more than the periodic motion (or
rest) it joins, and half keeps it clear of that motion's own knife edge. No transition is
shorter than one control period.
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

from .errors import Infeasible, InvalidInput
from .laws import DEFAULT_FREQUENCY_LAW, DEFAULT_LAW, get_frequency_law, get_law
from .robot import Robot
from .search import BISECT_REL, exact_minimum, MAX_DURATION, robust_minimum, verified_exact
from .search import window_check
from .segments import Segment
from .solve import Margins, margins_at
from .validate import finite_float

MODES = ('exact', 'bound')
# Defaults of the node and of every offline command (msg_docs/interfaces.md).
DEFAULT_TENSION_MARGIN = 0.5  # N
DEFAULT_DURATION_TOLERANCE = 0.1
DEFAULT_CONTROL_RATE = 500.0  # Hz
MAX_TENSION_MARGIN = 1e9  # N
REFINE_STEPS = 4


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
        """
        Validate every field and store the validated numbers.

        Raises
        ------
        InvalidInput
            Naming the request key (``duration_mode``, ``tension_margin``,
            ``duration_tolerance``, ``control_rate``, ``motion_law`` or ``frequency_law``)
            whose value is out of range or unknown.

        """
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
        """
        Return the options as the request keys of msg_docs/requests.md.

        Returns
        -------
        dict
            ``duration_mode``, ``tension_margin`` [N], ``duration_tolerance``,
            ``motion_law``, ``frequency_law`` and ``control_rate`` [Hz].

        """
        return {'duration_mode': self.mode, 'tension_margin': self.tension_margin,
                'duration_tolerance': self.duration_tolerance, 'motion_law': self.law,
                'frequency_law': self.frequency_law, 'control_rate': 1.0 / self.control_period}


def required_margin(options: Options, held: Tuple[float, float]) -> Tuple[float, str]:
    """
    Return the margin a transition keeps above tension_min, and why it is less than asked.

    Parameters
    ----------
    options : Options
        Its tension_margin [N] is what is asked.
    held : (float, float)
        The margin [N] of the motion at the start and at the end of the transition
        (``transitions.held_margin``).

    Returns
    -------
    (float, str)
        tension_margin, or half the lower held margin when that is less (a transition cannot
        keep more than the motion it joins; half keeps it clear of that motion's knife edge),
        never below 0 [N]; and why ('' when it is tension_margin).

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

    The certificate ``bound`` is the paper's sufficient duration (eq. 31 for a frequency
    change, eq. 43 for a ramp, eq. 52 for a centre shift), extended to tension_min.

    Parameters
    ----------
    robot, build
        As for every search (``search``'s module docstring).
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

    Returns
    -------
    Segment
        ``build(T)`` at the chosen duration T [s], its report carrying ``bound``,
        ``bound_paper``, ``exact``, ``exact_below`` [s], ``mode``, ``margin_required`` [N],
        the window and the margins of the dense solve (msg_docs/requests.md).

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
    return build(chosen).with_report(report)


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
    """Return the report's window keys: the window's, or those of a given duration."""
    if window is None:
        return {'window': None, 'margin_held': m.tension_min - robot.limits.tension_min,
                'verified': 'dense direct solve at the given duration'}
    return window.to_report()


def _margin_report(m: Margins) -> dict:
    """Return the report's margin keys: the extreme tensions [N], speed [m/s], accel [m/s^2]."""
    return {'min_tension': m.tension_min, 'min_tension_cable': m.tension_min_cable,
            'min_tension_time': m.tension_min_t, 'max_tension': m.tension_max,
            'max_cable_speed': m.speed_max, 'max_accel': m.accel_max}


def _violation(robot: Robot, m: Margins, window, chosen: float, label: str,
               report: dict) -> str:
    """Return why the chosen duration is unsafe: the first limit broken, with the numbers."""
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
