"""
The connection of two ellipses of one shape (Sec. 6.2): three steps, or a chain.

Where the two admissible ranges overlap: the paper's three steps (a frequency change to the
middle of the overlap, the centre shift, a frequency change to the target omega). Where
they do not, or the one shift has no safe duration: a chain of intermediate ellipses on the
line between the centres, each step as long as the overlap of consecutive ranges allows
(Sec. 6.2, end).
"""

from typing import List

import numpy as np

from .durations import Options
from .errors import Infeasible
from .robot import Robot
from .segments import Segment
from .transitions import end_state, periodic_range, plan_frequency, plan_shift, require_omega
from .transitions import State

# A chain of centre shifts: at most MAX_HOPS steps, each ending where the two ranges still
# overlap by HOP_OVERLAP of the narrower one (a common omega with room on both sides).
MAX_HOPS = 16
HOP_OVERLAP = 0.25
HOP_BISECTIONS = 12
HOP_RETRIES = 3
SAME_OMEGA = 1e-12


def connect(robot: Robot, state: State, center_f: np.ndarray, omega_f: float,
            options: Options) -> List[Segment]:
    """
    Connect two ellipses of one shape by centre shifts and frequency changes (Sec. 6.2).

    Where the two ranges overlap: the paper's three steps (frequency to the middle of the
    overlap, shift, frequency to omega_f). Where they do not, or the one shift has no safe
    duration: a chain of intermediate ellipses on the line between the centres, each step
    as long as the overlap of consecutive ranges allows (the fewest steps along the line).

    Parameters
    ----------
    robot, state
        As for every planner (``transitions``' module docstring); ``state`` moving on
        the start ellipse.
    center_f : array of shape (3,)
        The target centre [m].
    omega_f : float
        The target frequency [rad/s], admissible on the target ellipse.
    options : Options
        How each step's duration is chosen (``durations.Options``).

    Returns
    -------
    list of Segment
        Frequency changes and centre shifts in time order, the last ending on the target
        ellipse at omega_f.

    Raises
    ------
    Infeasible
        When omega_f is outside the target's range, or no chain of at most MAX_HOPS steps
        reaches the target: the message says how far one step goes.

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
    """Return Sec. 6.2's three steps: to omega_sf, shift, to omega_f (equal omegas skip one)."""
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
        """Return whether the range at fraction overlaps the current one by HOP_OVERLAP."""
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
