"""
Transition durations found by dense direct solves: the exact minimum and the robust choice.

Feasibility is not monotone in the duration: a transition may be safe in several windows of
durations with unsafe gaps between them. The exact minimum is the smallest duration whose
dense solve keeps every limit of the robot; the robust choice is the smallest duration T
that keeps every tension a margin above ``tension_min`` (and every other limit) for every
duration in ``[T, T (1 + tolerance)]``, so a drive that runs the transition up to that much
slower stays safe. Each search scans durations in batches (``solve.Sweep``: one direct
solve for all of them) and its answer is verified by a denser solve.

Every search takes ``robot``, whose limits (tension_min, tension_max, cable_speed_max,
accel_max) the dense solve checks, and ``build``: duration [s] -> the transition's segment,
changing nothing but its duration.
"""

import math
from typing import Callable, NamedTuple, Optional, Tuple

import numpy as np

from .robot import Robot
from .segments import Segment
from .solve import sample_counts, Sweep

MAX_DURATION = 600.0
# Exact minimum: a geometric scan up from SCAN_SPAN below both the certificate and a period,
# SCAN_BATCH durations per solve with SCAN_DENSITY times the samples of margins, in steps of
# SCAN_RATIO (FAR_RATIO below NEAR_SPAN and beyond FAR_SPAN periods, where transitions are
# too short to be feasible or the slack varies slowly); at every local peak of the scanned
# slack a search for a window narrower than a step (PEAK_ROUNDS rounds of PEAK_POINTS); the
# first crossing narrowed to BISECT_REL (SECTIONS - 1 durations per solve); the result
# verified with VERIFY_DENSITY times the samples, stepped up (at most VERIFY_STEPS times).
SCAN_RATIO = 1.04
FAR_RATIO = 1.1
NEAR_SPAN = 0.25
FAR_SPAN = 16.0
SCAN_SPAN = 32.0
SCAN_BATCH = 24
SCAN_DENSITY = 0.5
PEAK_POINTS = 11
PEAK_ROUNDS = 3
BISECT_REL = 5e-3
SECTIONS = 24
VERIFY_DENSITY = 4
VERIFY_STEPS = 8
# Robust choice: WINDOW_STEPS scan steps per tolerance window, BATCH durations per solve at
# SCAN_DENSITY; a window is verified at durations WINDOW_PHASE of a revolution apart in the
# end phase (at least WINDOW_MIN, at most WINDOW_MAX of them) with WINDOW_DENSITY times the
# samples of margins, twice the search's. Without a tolerance the grid steps by
# ZERO_TOLERANCE_RATIO.
WINDOW_STEPS = 6
BATCH = 16
WINDOW_MIN = 9
WINDOW_MAX = 33
WINDOW_PHASE = 1.0 / 16.0
WINDOW_DENSITY = 1
ZERO_TOLERANCE_RATIO = 1.02


class Exact(NamedTuple):
    """
    The exact minimum duration of a transition, by dense direct solve.

    Attributes
    ----------
    duration : float
        The smallest duration keeping every limit [s] (inf if none up to MAX_DURATION).
    below_floor : bool
        Whether every duration down to the floor (one control period) is feasible, so the
        minimum lies below it and ``duration`` is the floor.

    """

    duration: float
    below_floor: bool


class Window(NamedTuple):
    """
    The check of one duration over its tolerance window, by dense direct solve.

    Attributes
    ----------
    start, end : float
        The window [T, T (1 + tolerance)] [s].
    count, samples : int
        The durations solved in it, and the samples of each (at least).
    low : float
        The lowest tension minus tension_min over the window [N].
    ok : bool
        Every limit holds, tensions the margin above tension_min, at every duration.
    last_failure : float
        The last duration where a limit broke [s] (NaN if none).

    """

    start: float
    end: float
    count: int
    samples: int
    low: float
    ok: bool
    last_failure: float

    def to_report(self) -> dict:
        """
        Return the check as report keys (msg_docs/requests.md).

        Returns
        -------
        dict
            ``window``: [start, end] [s]; ``margin_held``: the lowest tension minus
            tension_min over the window [N]; ``verified``: how many durations were solved,
            with how many samples each.

        """
        return {'window': [self.start, self.end], 'margin_held': self.low,
                'verified': f'dense direct solve at {self.count} durations in the window, '
                            f'>= {self.samples} samples each'}


# ------------------------------------------------------------------ exact minimum duration

def exact_minimum(robot: Robot, build: Callable[[float], Segment], bound: float,
                  hint: float, floor: float) -> Exact:
    """
    Return the smallest duration whose dense direct solve keeps every limit.

    Parameters
    ----------
    robot, build
        As for every search (the module docstring).
    bound : float
        A certified duration [s] (inf if none): the scan starts far below it.
    hint : float
        A natural time scale [s] (a period): the scan starts far below it too.
    floor : float
        The shortest duration looked at [s]; if it is feasible, ``below_floor`` is set.

    Returns
    -------
    Exact
        inf if no duration up to MAX_DURATION is feasible. Not yet verified by the
        refined solve (``verified_exact`` does that).

    Notes
    -----
    The scan goes up from SCAN_SPAN below the bound and the hint (constants above), in
    batches, and stops at the first feasible duration; a feasible window narrower than a step
    is found at a local peak of the scanned slack. A window narrower than a step whose peak
    the scan does not show is missed: at 4 % steps the tests find none on their random robots
    and on a family built to have non-monotone windows.

    """
    scan = Sweep(robot, build(hint), SCAN_DENSITY)
    low = max(min(bound, hint) / SCAN_SPAN, floor)
    found = _scan_up(scan, low, hint)
    if found is None:
        return Exact(math.inf, False)
    lo, hi = found
    if lo == hi:
        # Feasible at the scan's start: halve down to an infeasible duration or the floor.
        while lo > floor:
            lo = max(0.5 * lo, floor)
            if scan([lo])[0] < 0.0:
                break
        else:
            return Exact(floor, True)
        lo, hi = _scan_up(scan, lo, hint)
    while hi - lo > BISECT_REL * hi:
        lo, hi = _narrow(scan, lo, hi, 0.0)
    return Exact(hi, False)


def _scan_up(scan: Sweep, low: float, hint: float) -> Optional[tuple]:
    """
    Scan up from low to the first feasible window: (infeasible, feasible) durations.

    (low, low) when low itself is feasible; None when nothing is up to MAX_DURATION. The
    scan solves SCAN_BATCH durations at a time; a local peak of its slack is searched for a
    window narrower than a step.
    """
    times: list = []
    values: list = []
    while not times or times[-1] < MAX_DURATION:
        t = times[-1] if times else low
        ratio = SCAN_RATIO if NEAR_SPAN * hint <= t < FAR_SPAN * hint else FAR_RATIO
        grid = [min(t * ratio ** k, MAX_DURATION) for k in range(0 if not times else 1,
                                                                 SCAN_BATCH + 1)]
        start = len(times)
        times.extend(grid)
        values.extend(scan(grid).tolist())
        if start == 0 and values[0] >= 0.0:
            return low, low
        for j in range(max(start, 1), len(times)):
            if values[j] >= 0.0:
                return times[j - 1], times[j]
            if j >= 2 and values[j - 1] > max(values[j - 2], values[j]):
                inside = _peak(scan, times[j - 2], times[j])
                if inside is not None:
                    return times[j - 2], inside
    return None


def verified_exact(robot: Robot, build: Callable[[float], Segment], found: Exact) -> Exact:
    """
    Step the exact minimum up until a solve VERIFY_DENSITY times denser accepts it.

    The scan's samples may miss a sharp dip; the denser solve (with the parabola through
    each sampled extreme) does not, so the minimum reported is one that holds.

    Parameters
    ----------
    robot, build
        As for every search (the module docstring).
    found : Exact
        ``exact_minimum``'s answer.

    Returns
    -------
    Exact
        The same when infinite or below the floor; else at most VERIFY_STEPS steps of
        BISECT_REL above.

    """
    hi = found.duration
    if not math.isfinite(hi) or found.below_floor:
        return found
    sweep = Sweep(robot, build(hi), VERIFY_DENSITY)
    for _ in range(VERIFY_STEPS):
        if sweep([hi])[0] >= 0.0 or hi >= MAX_DURATION:
            break
        hi *= 1.0 + BISECT_REL
    return Exact(hi, False)


def _scan_grid(low: float, upper: float, ratio: float = SCAN_RATIO) -> list:
    """Return low, low r, low r^2, ... (r = ratio), the last one clipped to upper."""
    times, t = [low], low
    while t < upper:
        t = min(t * ratio, upper)
        times.append(t)
    return times


def _narrow(sweep: Sweep, lo: float, hi: float, margin: float) -> tuple:
    """Split (infeasible lo, feasible hi) in SECTIONS; keep the first crossing of the grid."""
    points = lo + (hi - lo) * np.arange(1, SECTIONS) / SECTIONS
    feasible = np.flatnonzero(sweep(points, margin) >= 0.0)
    if feasible.size == 0:
        return float(points[-1]), hi
    k = int(feasible[0])
    return (float(points[k - 1]) if k else lo), float(points[k])


def _peak(sweep: Sweep, a: float, b: float) -> Optional[float]:
    """Return a feasible duration at a local peak of the slack in (a, b), or None (zooming)."""
    for _ in range(PEAK_ROUNDS):
        points = a + (b - a) * np.arange(1, PEAK_POINTS + 1) / (PEAK_POINTS + 1)
        values = sweep(points)
        k = int(np.argmax(values))
        if values[k] >= 0.0:
            return float(points[k])
        a = float(points[k - 1]) if k else a
        b = float(points[k + 1]) if k + 1 < points.size else b
    return None


# ------------------------------------------------------------------ robust duration

def window_check(robot: Robot, build: Callable[[float], Segment], duration: float,
                 tolerance: float, margin: float) -> Window:
    """
    Check every limit, tensions margin [N] above tension_min, over [T, T (1 + tolerance)].

    The window's durations are spaced so that the phase at the transition's end moves by at
    most WINDOW_PHASE of a revolution between two of them (WINDOW_MIN to WINDOW_MAX
    durations), each solved densely (WINDOW_DENSITY times the samples of the search).

    Parameters
    ----------
    robot, build
        As for every search (the module docstring).
    duration : float
        T [s].
    tolerance : float
        The relative slow-down the window covers.
    margin : float
        How far above tension_min every tension must stay [N].

    Returns
    -------
    Window
        The window [T, T (1 + tolerance)] [s], the durations and samples solved, the lowest
        tension minus tension_min [N], whether every limit held and the last failure [s].

    """
    end = duration * (1.0 + tolerance)
    segment = build(duration)
    if tolerance > 0.0:
        turns = 0.5 * (abs(segment.omega0) + abs(segment.omega1)) * (end - duration) \
            / (2.0 * math.pi)
        count = int(min(WINDOW_MAX, max(WINDOW_MIN, math.ceil(turns / WINDOW_PHASE) + 1)))
        durations = np.linspace(duration, end, count)
    else:
        durations = np.array([duration])
    sweep = Sweep(robot, segment, WINDOW_DENSITY)
    low, other = sweep.parts(durations)
    bad = np.flatnonzero(np.minimum(low - margin, other) < 0.0)
    samples = int(sample_counts(segment, durations[:1], WINDOW_DENSITY)[0])
    return Window(duration, end, durations.size, samples, float(low.min()), bad.size == 0,
                  float(durations[bad[-1]]) if bad.size else math.nan)


def robust_minimum(robot: Robot, build: Callable[[float], Segment], start: float,
                   margin: float, tolerance: float) -> Tuple[float, Optional[Window]]:
    """
    Return the smallest duration T >= start robust over [T, T (1 + tolerance)], and its check.

    Parameters
    ----------
    robot, build
        As for every search (the module docstring).
    start : float
        Where to start looking [s]: the exact minimum, or the floor.
    margin : float
        How far above tension_min every tension must stay [N].
    tolerance : float
        The relative slow-down the duration must tolerate (0.1: 10 % longer stays safe).

    Returns
    -------
    (float, Window or None)
        inf and None when no such T exists up to MAX_DURATION.

    """
    sweep = Sweep(robot, build(start), SCAN_DENSITY)
    ratio = (1.0 + tolerance) ** (1.0 / WINDOW_STEPS) if tolerance > 0.0 \
        else ZERO_TOLERANCE_RATIO
    steps = WINDOW_STEPS if tolerance > 0.0 else 0
    t, batches = start, 0
    while t <= MAX_DURATION:
        grid = np.minimum(t * ratio ** np.arange(BATCH), MAX_DURATION * (1.0 + tolerance))
        ok = sweep(grid, margin) >= 0.0
        runs = np.array([ok[j:j + steps + 1].all() for j in range(BATCH - steps)])
        if runs.any():
            chosen = float(grid[int(np.argmax(runs))])
            if chosen > MAX_DURATION:
                break
            check = window_check(robot, build, chosen, tolerance, margin)
            if check.ok:
                return chosen, check
            t = max(check.last_failure * (1.0 + BISECT_REL), chosen * ratio)
            continue
        batches += 1
        t = float(grid[BATCH - steps - 1]) * ratio
        if batches == 2:
            t = _skip_ahead(sweep, t, margin, tolerance)
    return math.inf, None


def _skip_ahead(sweep: Sweep, t: float, margin: float, tolerance: float) -> float:
    """
    Jump to just before the first feasible duration of a coarse scan from t (inf if none).

    The coarse grid's ratio is 1 + tolerance, so every window [T, T (1 + tolerance)] holds
    one of its durations: no robust window starts before the predecessor of the first
    feasible one.
    """
    ratio = 1.0 + tolerance if tolerance > 0.0 else 1.1
    times = _scan_grid(t, MAX_DURATION, ratio)
    for first in range(0, len(times), BATCH):
        part = times[first:first + BATCH]
        feasible = np.flatnonzero(sweep(part, margin) >= 0.0)
        if feasible.size:
            k = first + int(feasible[0])
            return float(times[k - 1]) if k else t
    return math.inf
