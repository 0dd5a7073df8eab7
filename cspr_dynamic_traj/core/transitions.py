"""
Transitions of Secs. 5-6 with the paper's sufficient bounds and the exact minimum durations.

Each planner takes the exact state at the end of the previous segment and returns the new
segments with a report: ``bound``, the paper's certificate (eqs. 31, 43, 52; no sampling,
extended here to certify a preload ``tension_min`` too), ``exact``, the smallest duration for
which a dense direct tension solve keeps every limit of the robot, and ``duration``, the one
used: ``exact * (1 + margin)`` (mode ``exact``), the bound (mode ``bound``) or the user's, each
verified by the same dense solve before it is accepted.
"""

from dataclasses import dataclass
import math
from typing import Callable, List, Optional

import numpy as np

from . import coefficients as co
from .feasibility import limited_range
from .laws import get_frequency_law, get_law
from .periodic import check_periodic
from .robot import Limits, Robot
from .segments import margins, margins_at, Segment, Sweep

MODES = ('exact', 'bound')
SCAN_RATIO = 1.3
SCAN_SPAN = 32.0
BISECT_REL = 5e-3
# Each narrowing step solves SECTIONS - 1 durations at once and keeps 1 / SECTIONS.
SECTIONS = 8
FEASIBLE_BATCH = 4
GOLDEN_STEPS = 24
MAX_DURATION = 600.0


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
    """How durations are chosen: mode, safety margin and motion laws."""

    mode: str = 'exact'
    margin: float = 0.10
    law: str = 'quintic'
    frequency_law: str = 'lspb'

    def __post_init__(self) -> None:
        """Validate the mode, margin and laws."""
        from .errors import InvalidInput
        if self.mode not in MODES:
            raise InvalidInput('duration_mode', f'got {self.mode!r}', 'exact, bound')
        if not (math.isfinite(self.margin) and 0.0 <= self.margin <= 10.0):
            raise InvalidInput('safety_margin', f'got {self.margin!r}', 'a number in [0, 10]')
        get_law(self.law)
        get_frequency_law(self.frequency_law)


# ---------------------------------------------------------------------------- the bounds

def preload_factor(robot: Robot, ev: co.EllipseVectors, s_max: float, i: int,
                   centers: tuple) -> float:
    """Upper bound H_i of |D(p)| / (m rho_i) over the motion: tau_i >= t iff mu_i >= t h_i."""
    if robot.limits.tension_min == 0.0:
        return 0.0
    reach = s_max * math.sqrt(co.dot(ev.p_dc, ev.p_dc) + co.dot(ev.p_ds, ev.p_ds))
    depth = max(-co.plane(robot, co.EllipseVectors(tuple(c), ev.p_dc, ev.p_ds)).q0
                for c in centers)
    pl = co.plane(robot, ev)
    depth += s_max * math.hypot(pl.qs, pl.qc)
    distance = _point_segment_distance(np.array(robot.a[i]), centers[0], centers[-1]) - reach
    if distance <= 0.0:
        return math.inf
    return robot.normal_norm * depth / (robot.mass * distance)


def _point_segment_distance(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    length2 = float(ab @ ab)
    t = 0.0 if length2 == 0.0 else min(max(float((point - a) @ ab) / length2, 0.0), 1.0)
    return float(np.linalg.norm(point - (a + t * ab)))


def ramp_bound(robot: Robot, ev: co.EllipseVectors, omega: float, s0: float, s1: float,
               law_name: str) -> float:
    """Sufficient duration for a scale change s0 -> s1 at constant omega (eqs. 34-43)."""
    law = get_law(law_name)
    delta, s_max = abs(s1 - s0), max(s0, s1)
    to_rest = s0 == 0.0 or s1 == 0.0
    uv = law.uv_e * delta * delta if to_rest else s_max * delta * law.v_e
    w = omega * omega
    worst = 0.0
    for i, c in enumerate(co.cables(robot, ev)):
        phi = math.hypot(c.c_a, c.d_a)
        q_uv = 2.0 * omega * c.e_a
        h = preload_factor(robot, ev, s_max, i, (np.array(ev.center),))
        mu_t2 = c.e_c - s_max * math.hypot(c.c_v * w + c.c_c, c.d_v * w + c.d_c) \
            - robot.limits.tension_min * h
        mu_c = -delta * phi * law.w_e
        mu_t = -delta * 2.0 * omega * phi * law.v_e
        if q_uv * (s1 - s0) < 0.0:
            mu_t -= abs(q_uv) * uv
        if not mu_t2 > 0.0:
            return math.inf
        worst = max(worst, (-mu_t + math.sqrt(mu_t * mu_t - 4.0 * mu_t2 * mu_c)) / (2 * mu_t2))
    return worst


def shift_bound(robot: Robot, ev_s: co.EllipseVectors, center_f: np.ndarray, omega: float,
                law_name: str) -> float:
    """Sufficient duration for a centre shift at constant omega (eqs. 44-52)."""
    law = get_law(law_name)
    c_s = np.array(ev_s.center)
    delta = tuple(center_f - c_s)
    ev_f = co.EllipseVectors(tuple(center_f), ev_s.p_dc, ev_s.p_ds)
    w, s = omega * omega, robot.sigma
    worst = 0.0
    for i, (cs, cf) in enumerate(zip(co.cables(robot, ev_s), co.cables(robot, ev_f))):
        b = robot.b[i]
        c_sf = s * co.dot(co.cross(b, ev_s.p_ds), delta)
        d_sf = s * co.dot(co.cross(b, ev_s.p_dc), delta)
        e_sf = co.dot(cs.lam, delta)
        radius = math.hypot(c_sf, d_sf)
        mu_c = min(law.w_min * (e_sf + radius), law.w_max * (e_sf - radius), 0.0)
        mu2 = [c.e_c - math.hypot(c.c_v * w + c.c_c, c.d_v * w + c.d_c) for c in (cs, cf)]
        h = preload_factor(robot, ev_s, 1.0, i, (c_s, np.asarray(center_f)))
        mu_t2 = min(mu2) - robot.limits.tension_min * h
        if not mu_t2 > 0.0:
            return math.inf
        worst = max(worst, math.sqrt(-mu_c / mu_t2))
    return worst


def psi_ddot_max(robot: Robot, ev: co.EllipseVectors, omega_i: float, omega_f: float) -> float:
    """eq. (31): the largest |psi_ddot| keeping both corners of R_psi inside every Omega_i."""
    best = math.inf
    for i, c in enumerate(co.cables(robot, ev)):
        h = preload_factor(robot, ev, 1.0, i, (np.array(ev.center),))
        e_c = c.e_c - robot.limits.tension_min * h
        if not e_c > 0.0:
            return 0.0
        if c.e_a != 0.0:
            best = min(best, e_c / abs(c.e_a))
        for omega in (omega_i, omega_f):
            best = min(best, _corner_limit(c, e_c, omega * omega))
    return best


def _corner_limit(c: co.CableCoefficients, e_c: float, w: float) -> float:
    """Half-width in psi_ddot of Omega_i at w: E^2 - C^2 - D^2 > 0, affine in psi_ddot."""
    c0, d0 = c.c_v * w + c.c_c, c.d_v * w + c.d_c
    a2 = c.e_a * c.e_a - c.c_a * c.c_a - c.d_a * c.d_a
    a1 = 2.0 * (c.e_a * e_c - c.c_a * c0 - c.d_a * d0)
    a0 = e_c * e_c - c0 * c0 - d0 * d0
    if not a0 > 0.0:
        return 0.0
    if a2 >= 0.0:
        if a2 == 0.0 and a1 != 0.0:
            return abs(a0 / a1)
        disc = a1 * a1 - 4.0 * a2 * a0
        if a2 == 0.0 or disc < 0.0:
            return math.inf
        roots = [(-a1 - math.sqrt(disc)) / (2 * a2), (-a1 + math.sqrt(disc)) / (2 * a2)]
        return min(abs(r) for r in roots)
    disc = math.sqrt(a1 * a1 - 4.0 * a2 * a0)
    return min(abs((-a1 - disc) / (2 * a2)), abs((-a1 + disc) / (2 * a2)))


def frequency_bound(robot: Robot, ev: co.EllipseVectors, omega_i: float, omega_f: float,
                    law_name: str) -> float:
    """Sufficient duration for omega_i -> omega_f: |delta omega| V_e / psi_ddot_max (Sec. 5)."""
    limit = psi_ddot_max(robot, ev, omega_i, omega_f)
    if not limit > 0.0:
        return math.inf
    return abs(omega_f - omega_i) * get_frequency_law(law_name).v_e / limit


# ------------------------------------------------------------------ exact minimum duration

def exact_minimum(robot: Robot, build: Callable[[float], Segment], bound: float,
                  hint: float) -> float:
    """
    Return the smallest duration whose dense direct solve keeps every limit.

    inf if none is found up to the bound (when it verifies) or MAX_DURATION. build must
    change only the duration of the segment it returns.
    """
    return _exact_and_margins(robot, build, bound, hint, lambda big_t: None)[0]


def _exact_and_margins(robot: Robot, build: Callable[[float], Segment], bound: float,
                       hint: float, then: Callable[[float], Optional[float]]) -> tuple:
    """
    Return exact_minimum and the refined margins at then(exact) (None if it says None).

    The verification of the exact minimum and the check of the duration that follows from
    it are one refined solve.
    """
    hi = _search(robot, build, bound, hint)
    if not math.isfinite(hi):
        return hi, None
    while True:
        after = then(hi)
        checks = margins_at(robot, build(hi), [hi] + ([] if after is None else [after]))
        if checks[0].feasible(robot) or hi >= MAX_DURATION:
            return hi, (None if after is None else checks[1])
        # The search samples coarsely: step up to a duration the refined solve accepts.
        hi *= 1.0 + BISECT_REL


def _search(robot: Robot, build: Callable[[float], Segment], bound: float,
            hint: float) -> float:
    """
    Return the first duration the early-exit solve accepts (inf if none), not yet verified.

    Feasibility need not be monotone in the duration, so the search scans upward from far
    below both the certified (or first found) feasible duration and the hint (a period: the
    bound may be orders of magnitude loose), searches every local peak of the scanned slack
    for a feasible window narrower than a scan step, and narrows the first crossing. Each
    stage solves all its durations in one batch (Sweep); the answer is verified by margins.
    """
    sweep = Sweep(robot, build(hint))
    scan = None
    if 0.0 < bound < math.inf:
        times = _scan_grid(min(bound, hint) / SCAN_SPAN, bound)
        values = sweep(times)
        if values[-1] >= 0.0:
            scan = times, values
    if scan is None:
        # No certificate, or one that does not hold (tension_max or speed limits bind, or
        # rounding left an astronomic bound at a range end): look up to MAX_DURATION.
        upper = _first_feasible(sweep, hint)
        if not math.isfinite(upper):
            return math.inf
        times = _scan_grid(min(upper, hint) / SCAN_SPAN, upper)
        scan = times, sweep(times)
    times, values = scan
    if values[0] >= 0.0:
        # Feasible far below: halve down to an infeasible start or the floor, and rescan.
        low = times[0]
        while low > 1e-3:
            low *= 0.5
            if sweep([low])[0] < 0.0:
                break
        times = _scan_grid(low, times[-1])
        values = sweep(times)
    lo, hi = _first_window(lambda t: float(sweep([t])[0]), times, values)
    while hi - lo > BISECT_REL * hi:
        lo, hi = _narrow(sweep, lo, hi)
    return hi


def _scan_grid(low: float, upper: float) -> list:
    """Return low, low r, low r^2, ... (r = SCAN_RATIO), the last one clipped to upper."""
    times, t = [low], low
    while t < upper:
        t = min(t * SCAN_RATIO, upper)
        times.append(t)
    return times


def _narrow(sweep: Sweep, lo: float, hi: float) -> tuple:
    """Split (infeasible lo, feasible hi) in SECTIONS; keep the first crossing of the grid."""
    points = lo + (hi - lo) * np.arange(1, SECTIONS) / SECTIONS
    feasible = np.flatnonzero(sweep(points) >= 0.0)
    if feasible.size == 0:
        return float(points[-1]), hi
    k = int(feasible[0])
    return (float(points[k - 1]) if k else lo), float(points[k])


def _first_window(slack: Callable[[float], float], times: list, values: np.ndarray) -> tuple:
    """
    Return (infeasible, feasible) durations around the first feasible window of a scan.

    times is the scan grid, ending at a feasible duration, and values its slack.
    """
    if values[0] >= 0.0:
        return times[0], times[0]
    for j in range(1, len(times)):
        if values[j] >= 0.0:
            return times[j - 1], times[j]
        if j >= 2 and values[j - 1] > max(values[j - 2], values[j]):
            inside = _golden_peak(slack, times[j - 2], times[j])
            if inside is not None:
                return times[j - 2], inside
    return times[-1], times[-1]


def _golden_peak(slack: Callable[[float], float], a: float, b: float) -> Optional[float]:
    """Golden-section search for a feasible duration at a local peak of the slack in (a, b)."""
    ratio = 0.5 * (math.sqrt(5.0) - 1.0)
    x1, x2 = b - ratio * (b - a), a + ratio * (b - a)
    f1, f2 = slack(x1), slack(x2)
    for _ in range(GOLDEN_STEPS):
        if f1 >= 0.0 or f2 >= 0.0:
            return x1 if f1 >= 0.0 else x2
        if f1 > f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - ratio * (b - a)
            f1 = slack(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + ratio * (b - a)
            f2 = slack(x2)
    return None


def _first_feasible(sweep: Sweep, start: float) -> float:
    """Return the first feasible of start, 1.5 start, ... up to MAX_DURATION (or inf)."""
    t = max(start, 1e-2)
    while True:
        times = [min(t * 1.5 ** k, MAX_DURATION) for k in range(FEASIBLE_BATCH)]
        feasible = np.flatnonzero(sweep(times) >= 0.0)
        if feasible.size:
            return times[int(feasible[0])]
        if times[-1] >= MAX_DURATION:
            return math.inf
        t = times[-1] * 1.5


def choose_duration(robot: Robot, build: Callable[[float], Segment], bound: float,
                    hint: float, options: Options, duration: Optional[float],
                    label: str, paper_bound: Optional[float] = None) -> Segment:
    """
    Pick and verify the duration; attach bound/exact/duration and margins to the report.

    ``bound`` certifies the robot's tension_min; ``paper_bound``, the paper's own bound,
    certifies only tau > 0 (the same number when tension_min is 0).
    """
    def planned(exact: float) -> Optional[float]:
        """Return the duration checked below, when it can be solved with the exact one."""
        if duration is not None:
            big_t = duration
        elif options.mode == 'bound':
            big_t = bound
        else:
            big_t = exact * (1.0 + options.margin)
        return big_t if _samplable(big_t) and big_t <= MAX_DURATION else None

    exact, checked = _exact_and_margins(robot, build, bound, hint, planned)
    paper = bound if paper_bound is None else paper_bound
    report = {'bound': bound if math.isfinite(bound) else None,
              'bound_paper': paper if math.isfinite(paper) else None,
              'exact': exact if math.isfinite(exact) else None, 'mode': options.mode}
    if duration is not None:
        chosen = duration
        report['mode'] = 'given'
    elif options.mode == 'bound':
        if not bound <= MAX_DURATION:
            given = f' ({bound:.4g} s > {MAX_DURATION:.0f} s)' if math.isfinite(bound) else ''
            raise Infeasible(f"{label}: the paper's bound gives no finite duration here{given} "
                             '(a range end or a limit binds); use duration_mode exact', report)
        chosen = bound
    else:
        if not math.isfinite(exact):
            raise Infeasible(f'{label}: no duration up to {MAX_DURATION:.0f} s keeps every '
                             'cable within the limits', report)
        chosen = exact * (1.0 + options.margin)
    if not _samplable(chosen):
        # 5e-324 s: the samples collapse onto the two ends and nothing in between is seen.
        exact_text = f'; the exact minimum is {exact:.4g} s' if math.isfinite(exact) else ''
        raise Infeasible(f'{label}: duration {chosen:.4g} s is unsafe: too short for the '
                         f'dense solve to sample (1/T^2 overflows){exact_text}', report)
    segment = build(chosen)
    m = checked if checked is not None and planned(exact) == chosen else margins(robot, segment)
    if not m.feasible(robot) and duration is None and options.mode == 'exact':
        # Non-monotone feasibility: step up until a verified duration is found.
        while not m.feasible(robot) and chosen < MAX_DURATION:
            chosen *= 1.02
            segment = build(chosen)
            m = margins(robot, segment)
    report.update(_margin_report(m, chosen))
    if not m.feasible(robot):
        raise Infeasible(_violation(robot, m, chosen, label, report), report)
    segment.report.update(report)
    return segment


def _samplable(big_t: float) -> bool:
    """Whether the dense solve can sample a duration (1/T^2 finite, T > 0)."""
    return big_t * big_t > 0.0 and math.isfinite(1.0 / (big_t * big_t))


def _margin_report(m, chosen: float) -> dict:
    return {'duration': chosen, 'min_tension': m.tension_min,
            'min_tension_cable': m.tension_min_cable, 'min_tension_time': m.tension_min_t,
            'max_tension': m.tension_max, 'max_cable_speed': m.speed_max}


def _violation(robot: Robot, m, chosen: float, label: str, report: dict) -> str:
    lim = robot.limits
    exact = report.get('exact')
    hint = f'; the exact minimum is {exact:.4g} s' if exact else ''
    if m.tension_min < lim.tension_min:
        return (f'{label}: duration {chosen:.4g} s is unsafe: cable {m.tension_min_cable} '
                f'tension falls to {m.tension_min:.4g} N < tension_min {lim.tension_min:.4g} N '
                f'at t = {m.tension_min_t:.4g} s{hint}')
    if m.tension_max > lim.tension_max:
        return (f'{label}: duration {chosen:.4g} s is unsafe: a tension reaches '
                f'{m.tension_max:.4g} N > tension_max {lim.tension_max:.4g} N{hint}')
    return (f'{label}: duration {chosen:.4g} s is unsafe: a cable speed reaches '
            f'{m.speed_max:.4g} m/s > cable_speed_max {lim.cable_speed_max:.4g} m/s{hint}')


# ---------------------------------------------------------------------- the planners

def periodic_range(robot: Robot, ev: co.EllipseVectors) -> tuple:
    """(omega_min, omega_max, why) of an ellipse under the robot's limits; None when empty."""
    from .ellipse import Ellipse
    ellipse = Ellipse.from_vectors(ev.center, ev.p_dc, ev.p_ds)
    check = check_periodic(robot, ellipse)
    if not check.range_ok:
        return None, None, '; '.join(r.message for r in check.reasons)
    if robot.limits.active:
        lim = limited_range(robot, ellipse)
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


def plan_start(robot: Robot, state: State, p_dc: np.ndarray, p_ds: np.ndarray, omega: float,
               options: Options, duration: Optional[float] = None) -> Segment:
    """Rest -> ellipse about the rest position at omega (Sec. 6.1, U: 0 -> 1)."""
    target = State(state.t, state.center, p_dc, p_ds, omega, state.psi, True)
    ev = target.ellipse_vectors()
    require_omega(robot, ev, omega, 'the target ellipse')
    bound, paper = _bounds(ramp_bound, robot, ev, omega, 0.0, 1.0, options.law)
    return choose_duration(
        robot, lambda t: _segment('start', target, t, options, scale0=0.0), bound,
        2 * math.pi / omega, options, duration, 'start', paper)


def plan_stop(robot: Robot, state: State, options: Options,
              duration: Optional[float] = None) -> Segment:
    """Ellipse -> rest at its centre (Sec. 6.1, U: 1 -> 0)."""
    ev = state.ellipse_vectors()
    bound, paper = _bounds(ramp_bound, robot, ev, state.omega, 1.0, 0.0, options.law)
    return choose_duration(
        robot, lambda t: _segment('stop', state, t, options, scale1=0.0), bound,
        2 * math.pi / state.omega, options, duration, 'stop', paper)


def stop_segments(robot: Robot, state: State, options: Options,
                  duration: Optional[float] = None) -> List[Segment]:
    """
    Return the path from a state on an ellipse to rest at its centre (Sec. 6.1).

    The one stop planner: a requested ``stop`` and the stream's stop tail both use it.
    """
    return [plan_stop(robot, state, options, duration)]


def plan_rescale(robot: Robot, state: State, factor: float, options: Options,
                 duration: Optional[float] = None) -> Segment:
    """Ellipse -> the same ellipse scaled by factor, same centre and phases (Sec. 6.1)."""
    target = state.ellipse_vectors()
    scaled = co.EllipseVectors(target.center, tuple(factor * x for x in state.p_dc),
                               tuple(factor * x for x in state.p_ds))
    require_omega(robot, scaled, state.omega, f'the ellipse scaled by {factor:.4g}')
    bound, paper = _bounds(ramp_bound, robot, target, state.omega, 1.0, factor, options.law)
    return choose_duration(
        robot, lambda t: _segment('rescale', state, t, options, scale1=factor), bound,
        2 * math.pi / state.omega, options, duration, 'rescale', paper)


def plan_frequency(robot: Robot, state: State, omega_f: float, options: Options,
                   duration: Optional[float] = None) -> Segment:
    """Change omega -> omega_f along the same ellipse (Sec. 5)."""
    ev = state.ellipse_vectors()
    lo, hi = require_omega(robot, ev, omega_f, 'the ellipse')
    bound, paper = _bounds(frequency_bound, robot, ev, state.omega, omega_f,
                           options.frequency_law)
    segment = choose_duration(
        robot, lambda t: _segment('change_frequency', state, t, options, omega1=omega_f),
        bound, 2 * math.pi / max(state.omega, omega_f), options, duration, 'change_frequency',
        paper)
    segment.report['psi_ddot_max'] = psi_ddot_max(robot, ev, state.omega, omega_f)
    segment.report['range'] = [lo, hi]
    return segment


def plan_shift(robot: Robot, state: State, center_f: np.ndarray, options: Options,
               duration: Optional[float] = None) -> Segment:
    """Centre shift of the same ellipse at constant omega (Sec. 6.2)."""
    ev = state.ellipse_vectors()
    require_omega(robot, co.EllipseVectors(tuple(center_f), ev.p_dc, ev.p_ds), state.omega,
                  'the shifted ellipse')
    bound, paper = _bounds(shift_bound, robot, ev, np.asarray(center_f), state.omega,
                           options.law)
    return choose_duration(
        robot, lambda t: _segment('move_center', state, t, options,
                                  center1=np.asarray(center_f, dtype=float)),
        bound, 2 * math.pi / state.omega, options, duration, 'move_center', paper)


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


def connect(robot: Robot, state: State, center_f: np.ndarray, omega_f: float,
            options: Options) -> List[Segment]:
    """
    Three-step connection of two ellipses (Sec. 6.2): frequency, shift, frequency.

    The common omega is the middle of the overlap of the two ranges; without overlap, an
    intermediate centre on the segment between them whose range overlaps both is sought.
    """
    ev_s = state.ellipse_vectors()
    ev_f = state.ellipse_vectors(np.asarray(center_f, dtype=float))
    require_omega(robot, ev_f, omega_f, 'the target ellipse')
    lo_s, hi_s, _ = periodic_range(robot, ev_s)
    lo_f, hi_f, _ = periodic_range(robot, ev_f)
    if max(lo_s, lo_f) <= min(hi_s, hi_f):
        return _three_steps(robot, state, center_f, omega_f, options,
                            0.5 * (max(lo_s, lo_f) + min(hi_s, hi_f)))
    middle = _intermediate(robot, state, np.asarray(center_f, dtype=float), (lo_s, hi_s),
                           (lo_f, hi_f))
    if middle is None:
        raise Infeasible(f'the ranges [{lo_s:.4g}, {hi_s:.4g}] and [{lo_f:.4g}, {hi_f:.4g}] '
                         'rad/s of the two ellipses do not overlap and no intermediate centre '
                         'between them overlaps both')
    center_m, omega_m = middle
    first = connect(robot, state, center_m, omega_m, options)
    return first + connect(robot, end_state(first[-1]), center_f, omega_f, options)


def _three_steps(robot: Robot, state: State, center_f: np.ndarray, omega_f: float,
                 options: Options, omega_sf: float) -> List[Segment]:
    out: List[Segment] = []
    if abs(state.omega - omega_sf) > 1e-12:
        out.append(plan_frequency(robot, state, omega_sf, options))
        state = end_state(out[-1])
    out.append(plan_shift(robot, state, center_f, options))
    state = end_state(out[-1])
    if abs(omega_f - omega_sf) > 1e-12:
        out.append(plan_frequency(robot, state, omega_f, options))
    return out


def _intermediate(robot: Robot, state: State, center_f: np.ndarray, range_s: tuple,
                  range_f: tuple) -> Optional[tuple]:
    """Find a centre between the two whose range overlaps both: (centre, its mid omega)."""
    for fraction in np.linspace(0.5, 0.05, 10).tolist() + np.linspace(0.55, 0.95, 9).tolist():
        center = state.center + fraction * (center_f - state.center)
        lo, hi, _ = periodic_range(robot, state.ellipse_vectors(center))
        if lo is None:
            continue
        if max(lo, range_s[0]) <= min(hi, range_s[1]) and \
                max(lo, range_f[0]) <= min(hi, range_f[1]):
            return center, 0.5 * (lo + hi)
    return None
