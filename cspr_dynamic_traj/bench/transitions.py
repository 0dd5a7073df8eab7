"""
The ``transitions`` bench section: planning time of each kind, bound/exact, margin held.

Every timed call starts with the planner's memo caches cleared (a cold request); the
stream's stop tail, which asks for the same hold at other phases, is timed warm apart.
"""

import gc
import math
import time
from typing import Any, Callable, Dict, List, NamedTuple, Optional

import numpy as np

from .examples import fig2_example, random_center, random_robot
from .harness import Context
from .timing import spread, time_calls, Timing
from ..core import bounds
from ..core import transitions as tr
from ..core.ellipse import Ellipse
from ..core.periodic import check_periodic
from ..core.robot import Robot

PLAN_TARGET_MS = 5.0
KINDS = ('start', 'stop', 'rescale', 'change_frequency', 'move_center')


class TransitionCase(NamedTuple):
    """One feasible robot and ellipse with a target for every transition kind."""

    label: str
    robot: Robot
    rest: tr.State
    moving: tr.State
    p_dc: np.ndarray
    p_ds: np.ndarray
    omega: float
    omega_f: float
    factor: float
    center_f: np.ndarray


def _planners(case: TransitionCase, options: tr.Options) -> Dict[str, Callable]:
    robot, moving = case.robot, case.moving
    return {
        'start': lambda: tr.plan_start(robot, case.rest, case.p_dc, case.p_ds, case.omega,
                                       options),
        'stop': lambda: tr.plan_stop(robot, moving, options),  # the direct ramp-down
        'rescale': lambda: tr.plan_rescale(robot, moving, case.factor, options),
        'change_frequency': lambda: tr.plan_frequency(robot, moving, case.omega_f, options),
        'move_center': lambda: tr.plan_shift(robot, moving, case.center_f, options),
    }


def _bounds(case: TransitionCase, options: tr.Options) -> Dict[str, Callable]:
    """Time the bound alone: each kind's bound with the arguments its planner passes."""
    robot, omega, law = case.robot, case.omega, options.law
    ev = case.moving.ellipse_vectors()
    return {
        'start': lambda: bounds.ramp_bound(robot, ev, omega, 0.0, 1.0, law),
        'stop': lambda: bounds.ramp_bound(robot, ev, omega, 1.0, 0.0, law),
        'rescale': lambda: bounds.ramp_bound(robot, ev, omega, 1.0, case.factor, law),
        'change_frequency': lambda: bounds.frequency_bound(robot, ev, omega, case.omega_f,
                                                           options.frequency_law),
        'move_center': lambda: bounds.shift_bound(robot, ev, case.center_f, omega, law),
    }


def make_case(label: str, robot: Robot, ellipse: Ellipse, omega: float, omega_f: float,
              factor: float, center_f: Any, options: tr.Options) -> Optional[TransitionCase]:
    """Build a case and plan each kind once; None if any kind is infeasible."""
    rest = tr.State(0.0, np.array(ellipse.center), np.zeros(3), np.zeros(3), 0.0, 0.0, False)
    try:
        start = tr.plan_start(robot, rest, ellipse.p_dc, ellipse.p_ds, omega, options)
        case = TransitionCase(label, robot, rest, tr.end_state(start), ellipse.p_dc,
                              ellipse.p_ds, omega, omega_f, factor,
                              np.asarray(center_f, dtype=float))
        for plan in _planners(case, options).values():
            plan()
    except tr.Infeasible:
        return None
    return case


def random_transition_case(rng: np.random.Generator, label: str,
                           options: tr.Options) -> Optional[TransitionCase]:
    """Draw a random robot and ellipse, omega mid-range, targets inside their ranges."""
    robot = random_robot(rng)
    center = random_center(rng, robot.anchors, (0.8, 2.5))
    ellipse = Ellipse(center, rng.uniform(0.15, 0.8, 3), rng.uniform(-math.pi, math.pi, 3))
    check = check_periodic(robot, ellipse)
    if not check.range_ok or not math.isfinite(check.omega_max):
        return None
    lo, hi = check.omega_min, check.omega_max
    omega = 0.5 * (lo + hi)
    omega_f = lo + (hi - lo) * float(rng.choice([0.2, 0.8]))
    factor = float(rng.choice([0.8, 1.2]))
    direction = rng.normal(size=3)
    center_f = center + direction / np.linalg.norm(direction) * rng.uniform(0.05, 0.3)
    for other in (ellipse.scaled(factor), ellipse.shifted(center_f)):
        other_check = check_periodic(robot, other)
        if not (other_check.range_ok and other_check.omega_min <= omega
                <= other_check.omega_max):
            return None
    return make_case(label, robot, ellipse, omega, omega_f, factor, center_f, options)


def transition_cases(ctx: Context, options: tr.Options) -> List[TransitionCase]:
    """Return the Fig. 2 example (the shipped plan's steps) plus random feasible cases."""
    robot, ellipse, omega = fig2_example()
    cases = [make_case('fig2', robot, ellipse, omega, 2.5, 1.2, [-0.8, 1.1, -2.1], options)]
    rng = ctx.rng(3)
    wanted = ctx.effort.transition_cases + 1
    for _ in range(40 * wanted):
        if len(cases) >= wanted:
            break
        case = random_transition_case(rng, f'random{len(cases)}', options)
        if case is not None:
            cases.append(case)
    return [c for c in cases if c is not None]


def run(ctx: Context) -> dict:
    """
    Planning time of each kind with the robust choice; bound/exact, chosen/exact, margin held.

    Every timed call starts with the planner's memo caches cleared (a cold request); the
    stream's stop tail, which asks for the same hold at other phases, is timed warm apart.
    """
    eff = ctx.effort
    options = tr.Options()
    cases = transition_cases(ctx, options)
    ctx.say(f'transitions: {len(cases)} cases (Fig. 2 + {len(cases) - 1} random feasible), '
            f'mode {options.mode}, tension margin {options.tension_margin:g} N over '
            f'[T, {1 + options.duration_tolerance:g} T], law {options.law}, frequency law '
            f'{options.frequency_law}; {eff.plan_repeat} repetitions, kinds interleaved, '
            'caches cleared before each call')
    planners = [_planners(case, options) for case in cases]
    samples = _time_planners(planners, eff.plan_repeat)
    reports = {kind: [planners[k][kind]().report for k in range(len(cases))] for kind in KINDS}
    durations = {kind: [planners[k][kind]().duration for k in range(len(cases))]
                 for kind in KINDS}
    out: Dict[str, Any] = {'cases': len(cases), 'labels': [c.label for c in cases],
                           'repeat': eff.plan_repeat, 'mode': options.mode,
                           'tension_margin': options.tension_margin,
                           'duration_tolerance': options.duration_tolerance, 'kinds': {}}
    ctx.say(f'  {"kind":17s} {"plan median":>11s} {"per-case range":>20s} '
            f'{"cpu":>8s} {"bound alone":>11s}   {"bound/exact":>23s} {"chosen/exact":>19s} '
            f'{"margin held [N]":>16s}')
    for kind in KINDS:
        out['kinds'][kind] = _kind_figures(ctx, kind, cases, samples[kind], reports[kind],
                                           durations[kind], options)
    worst = max(KINDS, key=lambda kind: out['kinds'][kind]['plan_median_ms'])
    out['slowest_kind'] = worst
    out['stop_tail'] = _bench_stop_tail(ctx, cases, options)
    return out


def _time_planners(planners: list, repeat: int) -> Dict[str, List[Timing]]:
    """Wall and CPU time of every planner of every case, caches cleared before each call."""
    samples = {kind: [Timing([], []) for _ in planners] for kind in KINDS}
    gc.disable()
    try:
        for _ in range(repeat):
            for k, plans in enumerate(planners):
                for kind in KINDS:
                    tr.clear_caches()
                    cpu, start = time.process_time(), time.perf_counter()
                    plans[kind]()
                    samples[kind][k].wall.append(time.perf_counter() - start)
                    samples[kind][k].cpu.append(time.process_time() - cpu)
    finally:
        gc.enable()
    return samples


def _kind_figures(ctx: Context, kind: str, cases: list, timings: List[Timing],
                  reports: List[dict], durations: List[float], options: tr.Options) -> dict:
    """Print and return one kind's figures: times, bound/exact, chosen/exact, margin held."""
    eff = ctx.effort
    per_case = [t.median(1e3) for t in timings]
    best = float(np.median([1e3 * min(t.wall) for t in timings]))
    cpu = float(np.median([t.median_cpu(1e3) for t in timings]))
    bound_us = [time_calls(func, (), eff.bound_number, 3).median(1e6)
                for func in (_bounds(case, options)[kind] for case in cases)]
    ratios = [r['bound'] / r['exact'] for r in reports
              if r.get('bound') is not None and r.get('exact')]
    chosen = [d / r['exact'] for d, r in zip(durations, reports) if r.get('exact')]
    held = [r['margin_held'] for r in reports]
    required = [r['margin_required'] for r in reports]
    median = float(np.median(per_case))
    verdict = ctx.target(f'plan_{kind}_median_ms', median, '<=', PLAN_TARGET_MS, 'ms')
    ratio = spread(ratios) if ratios else None
    ratio_text = (f'{ratio["min"]:.2f} / {ratio["median"]:.2f} / {ratio["max"]:.2f}'
                  if ratio else 'no finite bound')
    chosen_spread = spread(chosen) if chosen else None
    chosen_text = (f'{chosen_spread["min"]:.3f} / {chosen_spread["median"]:.3f} / '
                   f'{chosen_spread["max"]:.3f}' if chosen_spread else 'no exact')
    ctx.say(f'  {kind:17s} {median:8.2f} ms  ({min(per_case):6.2f} .. '
            f'{max(per_case):6.2f} ms) {cpu:5.2f} ms {float(np.median(bound_us)):8.1f} us   '
            f'{ratio_text:>23s} {chosen_text:>19s} {min(held):7.3f} / {np.median(held):.3f}'
            f'   target <= {PLAN_TARGET_MS:g} ms  {verdict}')
    return {
        'plan_median_ms': median, 'plan_per_case_ms': spread(per_case),
        'plan_fastest_ms': best, 'plan_cpu_median_ms': cpu,
        'bound_median_us': float(np.median(bound_us)), 'bound_per_case_us': spread(bound_us),
        'bound_over_exact': ratio, 'infinite_bounds': len(cases) - len(ratios),
        'exact_s': spread([r['exact'] for r in reports if r.get('exact')]),
        'chosen_over_exact': chosen_spread,
        'margin_held_n': {'min': float(min(held)), 'median': float(np.median(held)),
                          'max': float(max(held)), 'count': len(held)},
        'margin_required_n': {'min': float(min(required)), 'max': float(max(required))},
    }


def _bench_stop_tail(ctx: Context, cases: list, options: tr.Options) -> dict:
    """stop_segments from each case's hold at random phases, caches warm (as the stream)."""
    rng = ctx.rng(5)
    phases = 5 if ctx.quick else 20
    times, kinds = [], []
    gc.disable()
    try:
        for case in cases:
            hold = case.moving
            tr.stop_segments(case.robot, hold, options)
            for psi in rng.uniform(0.0, 2.0 * math.pi, phases):
                state = tr.State(hold.t, hold.center, hold.p_dc, hold.p_ds, hold.omega,
                                 float(psi), True)
                start = time.perf_counter()
                path = tr.stop_segments(case.robot, state, options)
                times.append(1e3 * (time.perf_counter() - start))
                kinds.append(len(path))
    finally:
        gc.enable()
    median = float(np.median(times))
    ctx.say(f'  stop tail: stop_segments from a hold at {len(times)} random phases (caches '
            f'warm): median {median:.2f} ms, max {max(times):.2f} ms; '
            f'{kinds.count(2)} through a frequency change first')
    return {'median_ms': median, 'per_call_ms': spread(times), 'calls': len(times),
            'through_frequency_change': kinds.count(2)}
