"""
``cspr-traj bench``: speed of the closed-form core and of the transition planners.

Every figure comes from the run that prints it; only the targets are constants. The machine
is assumed shared and noisy, so each figure is a median over repetitions and each ratio is
formed from figures of the same run.

Extension point: ``SECTIONS`` lists ``(name, function)`` pairs run in order. A section
function takes a ``Context`` and returns a JSON-ready dict of its figures; it prints its
lines with ``ctx.say`` (silent under ``--json``), records each target with ``ctx.target``
(which returns ``'PASS'`` or ``'FAIL'`` to print next to the figure) and reads its effort
from ``ctx.quick``. A section that cannot run here (say rclpy is missing for the ROS
streaming benchmark) raises ``SectionSkipped`` with the reason. The exit code is 0 when
every recorded target passes, 1 otherwise.
"""

import argparse
import gc
import itertools
import json
import math
import os
import platform
import sys
import time
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Tuple

import numpy as np

from .core import bounds
from .core import transitions as tr
from .core.ellipse import Ellipse
from .core.periodic import check_batch, check_periodic
from .core.robot import Robot

# Targets (issue 2 section 5, issue 3 section 7).
CHECK_TARGET_US = 20.0
BATCH_TARGET_PER_S = 1.0e6
BRUTE_RATIO_TARGET = 100.0
PLAN_TARGET_MS = 5.0

BATCH_SIZE = 1_000_000
BRUTE_SAMPLES = 1000
SEED = 2018
KINDS = ('start', 'stop', 'rescale', 'change_frequency', 'move_center')


class Effort(NamedTuple):
    """Repetition counts of one run (full or --quick)."""

    check_repeat: int
    check_number: int
    random_cases: int
    random_repeat: int
    random_number: int
    batch_repeat: int
    chunk_sweep: Tuple[int, ...]
    brute_repeat: int
    brute_number: int
    brute_cases: int
    transition_cases: int
    plan_repeat: int
    bound_number: int


FULL = Effort(check_repeat=9, check_number=2000, random_cases=300, random_repeat=5,
              random_number=100, batch_repeat=5, chunk_sweep=(4096, 65536, 262144),
              brute_repeat=9, brute_number=100, brute_cases=100, transition_cases=20,
              plan_repeat=21, bound_number=200)
QUICK = Effort(check_repeat=5, check_number=500, random_cases=40, random_repeat=3,
               random_number=20, batch_repeat=2, chunk_sweep=(), brute_repeat=5,
               brute_number=20, brute_cases=10, transition_cases=5, plan_repeat=3,
               bound_number=20)


class SectionSkipped(Exception):
    """A section whose prerequisites are missing on this machine; the message says which."""


class Context:
    """What a section gets: effort, a seeded generator, printing and target recording."""

    def __init__(self, quick: bool, text: bool, seed: int = SEED) -> None:
        self.quick = quick
        self.effort = QUICK if quick else FULL
        self.text = text
        self.seed = seed
        self.section = ''
        self.targets: List[dict] = []

    def rng(self, stream: int = 0) -> np.random.Generator:
        """Return a generator of its own for each use, so sections do not share streams."""
        return np.random.default_rng([self.seed, stream])

    def say(self, line: str = '') -> None:
        """Print one line of the text report (nothing under --json)."""
        if self.text:
            print(line, flush=True)

    def target(self, name: str, value: float, op: str, limit: float, unit: str) -> str:
        """Record a target of the current section; return PASS or FAIL."""
        passed = bool(value <= limit if op == '<=' else value >= limit)
        self.targets.append({'section': self.section, 'name': name, 'value': value,
                             'op': op, 'limit': limit, 'unit': unit, 'pass': passed})
        return 'PASS' if passed else 'FAIL'


# ---------------------------------------------------------------------------- timing

class Timing(NamedTuple):
    """Seconds per call, one entry per repetition: wall clock, and this process's CPU time."""

    wall: List[float]
    cpu: List[float]

    def median(self, scale: float = 1.0) -> float:
        """Median wall time per call, times scale (1e6 for microseconds)."""
        return scale * float(np.median(self.wall))

    def median_cpu(self, scale: float = 1.0) -> float:
        """Median CPU time per call, times scale: close to wall time unless descheduled."""
        return scale * float(np.median(self.cpu))


def time_calls(func: Callable, args: tuple, number: int, repeat: int) -> Timing:
    """Time func(*args): `repeat` samples, each the mean of `number` calls, gc off."""
    func(*args)
    enabled = gc.isenabled()
    gc.disable()
    try:
        wall, cpu = [], []
        for _ in range(repeat):
            loop = itertools.repeat(None, number)
            cpu0, start = time.process_time(), time.perf_counter()
            for _ in loop:
                func(*args)
            wall.append((time.perf_counter() - start) / number)
            cpu.append((time.process_time() - cpu0) / number)
        return Timing(wall, cpu)
    finally:
        if enabled:
            gc.enable()


def spread(values: Any) -> dict:
    """Min, median and max of a sequence."""
    values = np.asarray(values, dtype=float)
    return {'min': float(values.min()), 'median': float(np.median(values)),
            'max': float(values.max()), 'count': int(values.size)}


# ------------------------------------------------------------------------ the examples

def fig2_example() -> Tuple[Robot, Ellipse, float]:
    """Return the paper's Fig. 2 robot and circle in a z-up frame, at omega = 2 rad/s."""
    robot = Robot([[2.0, 1.0, 0.0], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.0]], 1.0, 9.81)
    return robot, Ellipse.from_geometric([-1.0, 1.0, -2.0], [1.2, 1.2], normal=[1, 2, -3]), 2.0


def random_robot(rng: np.random.Generator) -> Robot:
    """Anchors at different heights in random order (triangle area > 1 m^2), random mass."""
    while True:
        xy = rng.uniform(-3.0, 3.0, (3, 2))
        e1, e2 = xy[1] - xy[0], xy[2] - xy[0]
        if 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0]) > 1.0:
            break
    anchors = np.column_stack([xy, rng.uniform(2.0, 4.0, 3)])
    return Robot(anchors, float(rng.uniform(0.5, 5.0)), float(rng.choice([9.81, 3.71])))


def random_center(rng: np.random.Generator, anchors: np.ndarray,
                  depth: Tuple[float, float] = (0.5, 3.0)) -> np.ndarray:
    """Return a point below the anchor plane that projects inside the anchor triangle."""
    point = rng.dirichlet([2.0, 2.0, 2.0]) @ anchors
    point[2] -= rng.uniform(*depth)
    return point


def random_check_cases(rng: np.random.Generator, count: int) -> List[tuple]:
    """(robot, ellipse, omega) like the core tests: mostly feasible, some not, omega anywhere."""
    cases = []
    while len(cases) < count:
        robot = random_robot(rng)
        center = random_center(rng, robot.anchors)
        if rng.uniform() < 0.12:
            center[:2] += 1.5 * (robot.anchors[int(rng.integers(3)), :2]
                                 - robot.anchors[:, :2].mean(0))
        amplitude = rng.uniform(0.0, 1.8, 3) * rng.choice([0.0, 1.0, 1.0, 1.0], 3)
        if not amplitude.any():
            amplitude[0] = 0.7
        ellipse = Ellipse(center, amplitude, rng.uniform(-math.pi, math.pi, 3))
        free = check_periodic(robot, ellipse)
        if free.range_ok and math.isfinite(free.omega_max):
            # inside the range most of the time, outside (the slack explanation) sometimes
            omega = rng.uniform(0.8 * free.omega_min, 1.2 * free.omega_max)
            omega = max(omega, 0.05 * free.omega_max)
        else:
            omega = free.omega_n if free.omega_n else 2.0
        cases.append((robot, ellipse, float(omega)))
    return cases


# ----------------------------------------------------------------- the brute force

class BruteForce:
    """
    The omega range from direct tension solves at fixed phase samples, without refinement.

    At each sample psi_k the acceleration is ``-w p_d(psi_k)`` with ``w = omega^2``, so
    ``tau = slope w + offset``: one solve with two right-hand sides gives both, and the
    range is the intersection of the half-lines ``tau_i >= 0`` (test/reference.py without
    its golden-section refinement). The sample grid is computed once, as a real checker
    would. ``method`` is ``cramer`` (all samples and cables as stacked component arrays,
    explicit 3x3 inverse) or ``solve`` (batched ``numpy.linalg.solve``).
    """

    def __init__(self, samples: int = BRUTE_SAMPLES) -> None:
        psi = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
        self.samples = samples
        self.sin, self.cos = np.sin(psi), np.cos(psi)

    def range_cramer(self, robot: Robot, center: np.ndarray, p_dc: np.ndarray,
                     p_ds: np.ndarray) -> Tuple[Any, Any]:
        """
        Return (w_min, w_max) via explicit 3x3 inverses over stacked component arrays.

        The inputs have shape (..., 3): one ellipse, or a batch of them for a throughput
        comparison with ``check_batch``; the outputs have the leading shape.
        """
        d = p_dc[..., :, None] * self.sin + p_ds[..., :, None] * self.cos
        # u[..., i, :, n]: unit vector from the end effector to anchor i at sample n
        u = (robot.anchors - center[..., None, :])[..., None] - d[..., None, :, :]
        u *= 1.0 / np.sqrt((u * u).sum(axis=-2))[..., None, :]
        uj, uk = u[..., [1, 2, 0], :, :], u[..., [2, 0, 1], :, :]
        c = np.empty_like(u)
        for k, (m, n) in enumerate(((1, 2), (2, 0), (0, 1))):
            np.multiply(uj[..., m, :], uk[..., n, :], out=c[..., k, :])
            c[..., k, :] -= uj[..., n, :] * uk[..., m, :]
        inv_det = 1.0 / (u[..., 0, :, :] * c[..., 0, :, :]).sum(axis=-2)
        # m (acc - g): offset m (0, 0, g), slope -m p_d; tau_i = c_i . rhs / det
        offset = c[..., 2, :] * (robot.mass * robot.gravity * inv_det)[..., None, :]
        slope = (c * d[..., None, :, :]).sum(axis=-2) * (-robot.mass * inv_det)[..., None, :]
        return half_lines(slope, offset)

    def range_solve(self, robot: Robot, center: np.ndarray, p_dc: np.ndarray,
                    p_ds: np.ndarray) -> Tuple[float, float]:
        """Return (w_min, w_max) via one batched numpy.linalg.solve with two right sides."""
        d = self.sin[:, None] * p_dc + self.cos[:, None] * p_ds
        u = robot.anchors[None] - (center + d)[:, None, :]
        u /= np.linalg.norm(u, axis=2, keepdims=True)
        rhs = np.empty((self.samples, 3, 2))
        rhs[:, :, 0] = (0.0, 0.0, robot.mass * robot.gravity)
        rhs[:, :, 1] = -robot.mass * d
        tau = np.linalg.solve(np.swapaxes(u, 1, 2), rhs)
        return half_lines(tau[:, :, 1], tau[:, :, 0])


def half_lines(slope: np.ndarray, offset: np.ndarray) -> Tuple[Any, Any]:
    """
    Intersect slope w + offset >= 0 over the last two axes: (w_min >= 0, w_max).

    NaN where a zero slope meets a negative offset (no w at all); floats for 2-D inputs.
    """
    pos = slope > 0.0
    neg = slope < 0.0
    sloped = pos | neg
    ratio = np.divide(offset, slope, out=np.zeros_like(slope), where=sloped)
    w_min = np.maximum(-ratio.min(axis=(-2, -1), initial=np.inf, where=pos), 0.0)
    w_max = -ratio.max(axis=(-2, -1), initial=-np.inf, where=neg)
    if not sloped.all():
        dead = ((offset < 0.0) & ~sloped).any(axis=(-2, -1))
        w_min, w_max = np.where(dead, np.nan, w_min), np.where(dead, np.nan, w_max)
    if slope.ndim == 2:
        return float(w_min), float(w_max)
    return w_min, w_max


def relative_errors(check: Any, w_min: float, w_max: float) -> List[float]:
    """Relative errors of the sampled omega bounds against the closed form (finite ones)."""
    out = []
    for exact, sampled in ((check.omega_min, w_min), (check.omega_max, w_max)):
        if exact and math.isfinite(exact) and sampled >= 0.0:
            out.append(abs(math.sqrt(sampled) - exact) / exact)
    return out


# ------------------------------------------------------------------------ core section

def bench_core(ctx: Context) -> dict:
    """Issue 2 section 5: one check, the batch throughput and the brute-force ratio."""
    eff = ctx.effort
    robot, ellipse, omega = fig2_example()
    ctx.say('core: check_periodic(robot, ellipse, omega), one full call '
            '(Robot and Ellipse built beforehand)')
    fig2 = time_calls(check_periodic, (robot, ellipse, omega), eff.check_number,
                      eff.check_repeat)
    fig2_us = fig2.median(1e6)
    verdict = ctx.target('check_periodic_fig2_median_us', fig2_us, '<=', CHECK_TARGET_US, 'us')
    ctx.say(f'  Fig. 2 circle, omega 2        median {fig2_us:8.2f} us   (cpu '
            f'{fig2.median_cpu(1e6):.2f}; min {1e6 * min(fig2.wall):.2f}, max '
            f'{1e6 * max(fig2.wall):.2f}; {eff.check_repeat} x {eff.check_number} calls)   '
            f'target <= {CHECK_TARGET_US:g} us  {verdict}')

    cases = random_check_cases(ctx.rng(1), eff.random_cases)
    timings = [time_calls(check_periodic, case, eff.random_number, eff.random_repeat)
               for case in cases]
    per_case = [t.median() for t in timings]
    checks = [check_periodic(*case) for case in cases]
    tally = _tally(checks)
    ranged = [t for t, c in zip(per_case, checks) if c.range_ok]
    random_us = 1e6 * float(np.median(per_case))
    random_cpu = 1e6 * float(np.median([t.median_cpu() for t in timings]))
    verdict = ctx.target('check_periodic_random_median_us', random_us, '<=', CHECK_TARGET_US,
                         'us')
    label = f'random sample ({len(cases)})'
    ctx.say(f'  {label:29s} median {random_us:8.2f} us   (cpu {random_cpu:.2f}; per-case '
            f'medians {1e6 * min(per_case):.2f} .. {1e6 * max(per_case):.2f}; with a range '
            f'{len(ranged)}: {1e6 * float(np.median(ranged)):.2f})   '
            f'target <= {CHECK_TARGET_US:g} us  {verdict}')
    ctx.say('    outcomes: ' + ', '.join(f'{k} {v}' for k, v in tally.items()))

    batch = _bench_batch(ctx, robot)
    brute = _bench_brute(ctx, (robot, ellipse, omega), cases, checks)
    brute['over_batch'] = brute['fig2_median_us'] * 1e-6 * batch['median_per_s']
    ctx.say(f'  for scale: brute per ellipse / check_batch per ellipse '
            f'{brute["over_batch"]:.0f} x (information, no target)')
    return {
        'check_periodic': {
            'fig2': {'median_us': fig2_us, 'cpu_median_us': fig2.median_cpu(1e6),
                     'min_us': 1e6 * min(fig2.wall), 'max_us': 1e6 * max(fig2.wall),
                     'repeat': eff.check_repeat, 'number': eff.check_number, 'omega': omega},
            'random': {'median_us': random_us, 'cpu_median_us': random_cpu,
                       'cases': len(cases), 'per_case_us': spread(1e6 * np.array(per_case)),
                       'range_computed_median_us': 1e6 * float(np.median(ranged)),
                       'outcomes': tally, 'repeat': eff.random_repeat,
                       'number': eff.random_number},
        },
        'batch': batch,
        'brute_force': brute,
    }


def _tally(checks: list) -> Dict[str, int]:
    out = {'feasible': 0, 'omega_outside': 0, 'range_empty': 0, 'plane': 0,
           'static_workspace': 0}
    for check in checks:
        key = 'feasible' if check.feasible else check.reasons[0].condition
        out[key if key in out else 'range_empty'] += 1
    return out


def _batch_inputs(rng: np.random.Generator, robot: Robot, n: int) -> tuple:
    """N random ellipses for one robot about the Fig. 2 centre, random omega."""
    center = np.array([-1.0, 1.0, -2.0]) + rng.uniform(-1.0, 1.0, (n, 3))
    amplitude = rng.uniform(0.0, 1.5, (n, 3))
    phase = rng.uniform(-math.pi, math.pi, (n, 3))
    return center, amplitude, phase, rng.uniform(1.0, 3.0, n)


def _bench_batch(ctx: Context, robot: Robot) -> dict:
    import inspect
    eff = ctx.effort
    chunk = inspect.signature(check_batch).parameters['chunk'].default
    inputs = _batch_inputs(ctx.rng(2), robot, BATCH_SIZE)
    check_batch(robot, *(x[:1000] for x in inputs))

    def rate(size: int, repeat: int) -> Timing:
        return time_calls(lambda: check_batch(robot, *inputs, chunk=size), (), 1, repeat)

    timing = rate(chunk, eff.batch_repeat)
    result = check_batch(robot, *inputs)
    median = BATCH_SIZE / timing.median()
    verdict = ctx.target('check_batch_per_s', median, '>=', BATCH_TARGET_PER_S, 'ellipses/s')
    ctx.say(f'core: check_batch, {BATCH_SIZE:,} ellipses with omega (Fig. 2 robot), default '
            f'chunk {chunk}')
    ctx.say(f'  throughput                    median {median:12,.0f} ellipses/s   '
            f'(cpu {BATCH_SIZE / timing.median_cpu():,.0f}/s; {eff.batch_repeat} runs, '
            f'{timing.median():.3f} s each; {100.0 * float(result.feasible.mean()):.1f} % '
            f'feasible)   target >= {BATCH_TARGET_PER_S:,.0f}/s  {verdict}')
    sweep = {}
    for size in eff.chunk_sweep:
        sweep[str(size)] = BATCH_SIZE / rate(size, 3).median()
    if sweep:
        ctx.say('  other chunk sizes (median of 3): ' + ', '.join(
            f'{k}: {v:,.0f}/s' for k, v in sweep.items()))
    return {'ellipses': BATCH_SIZE, 'chunk': chunk, 'median_per_s': median,
            'cpu_median_per_s': BATCH_SIZE / timing.median_cpu(),
            'runs_per_s': [BATCH_SIZE / t for t in timing.wall],
            'feasible_fraction': float(result.feasible.mean()), 'chunk_sweep_per_s': sweep}


def _paired(closed: tuple, brute: Callable, brute_args: tuple, number: int,
            repeat: int) -> Tuple[Timing, Timing, List[float]]:
    """Alternate closed-form and brute-force blocks so both see the same machine load."""
    closed_t, brute_t = Timing([], []), Timing([], [])
    ratios = []
    for _ in range(repeat):
        c = time_calls(check_periodic, closed, 10 * number, 1)
        b = time_calls(brute, brute_args, number, 1)
        for whole, part in ((closed_t, c), (brute_t, b)):
            whole.wall.extend(part.wall)
            whole.cpu.extend(part.cpu)
        ratios.append(b.wall[0] / c.wall[0])
    return closed_t, brute_t, ratios


def _bench_brute(ctx: Context, fig2: tuple, cases: list, checks: list) -> dict:
    eff = ctx.effort
    robot, ellipse, omega = fig2
    brute = BruteForce()
    args = (robot, np.array(ellipse.center), ellipse.p_dc, ellipse.p_ds)
    times = {}
    for method in ('cramer', 'solve'):
        func = getattr(brute, f'range_{method}')
        times[method] = time_calls(func, args, eff.brute_number, eff.brute_repeat).median(1e6)
    method = min(times, key=times.get)
    func = getattr(brute, f'range_{method}')
    closed_t, brute_t, pair_ratios = _paired(fig2, func, args, eff.brute_number,
                                             eff.brute_repeat)
    fig2_errors = relative_errors(check_periodic(robot, ellipse), *func(*args))
    ratio = float(np.median(pair_ratios))
    equal = _bench_equal_accuracy(ctx, fig2)
    ctx.say(f'core: brute-force sampled check, {BRUTE_SAMPLES} direct solves per period, '
            'half-lines in w = omega^2, no refinement (information: less accurate)')
    ctx.say(f'  Fig. 2 circle                 median {brute_t.median(1e6):8.2f} us with '
            f'{method} (cpu {brute_t.median_cpu(1e6):.2f}; alone: '
            + ', '.join(f'{k} {v:.1f} us' for k, v in times.items()) + ')')
    ctx.say(f'  accuracy vs closed form       max rel. error {max(fig2_errors):.2e} on the '
            'omega range ends (sampling misses the extremes: range too wide)')
    ctx.say(f'  ratio brute / closed form     {ratio:8.1f} x   (paired blocks: brute '
            f'{brute_t.median(1e6):.1f} us, check_periodic {closed_t.median(1e6):.2f} us; cpu '
            f'{brute_t.median_cpu() / closed_t.median_cpu():.1f} x)   no target: not at '
            'equal accuracy')

    ratios, errors = [], []
    chosen = [k for k, c in enumerate(checks) if c.range_ok][:eff.brute_cases]
    equal.update(_equal_accuracy_random(ctx, cases, chosen))
    for k in chosen:
        robot_k, ellipse_k, _ = cases[k]
        case_args = (robot_k, np.array(ellipse_k.center), ellipse_k.p_dc, ellipse_k.p_ds)
        ratios.append(float(np.median(_paired(cases[k], func, case_args,
                                              max(eff.brute_number // 10, 2), 3)[2])))
        errors.extend(relative_errors(checks[k], *func(*case_args)))
    random_ratio = float(np.median(ratios))
    ctx.say(f'  random sample ({len(chosen)} with a range) median ratio {random_ratio:.1f} x '
            f'({min(ratios):.1f} .. {max(ratios):.1f}); rel. error median '
            f'{float(np.median(errors)):.1e}, max {max(errors):.1e}')
    return {'equal_accuracy': equal, 'samples': BRUTE_SAMPLES, 'method': method,
            'fig2_us': times,
            'fig2_median_us': brute_t.median(1e6), 'fig2_cpu_median_us': brute_t.median_cpu(1e6),
            'fig2_paired_check_us': closed_t.median(1e6), 'fig2_ratio': ratio,
            'fig2_rel_error_max': max(fig2_errors),
            'random': {'cases': len(chosen), 'ratio': spread(ratios),
                       'rel_error': spread(errors)}}


def _brute_refined(robot: Robot, ellipse: Ellipse) -> tuple:
    """Return the range from sampled direct solves refined to the closed form's accuracy."""
    from .core.feasibility import numerical_range
    result = numerical_range(robot, ellipse)
    return result.omega_min, result.omega_max


def _bench_equal_accuracy(ctx: Context, fig2: tuple) -> dict:
    """Time the closed form against direct solves refined to 1e-9 rad/s (limited_range)."""
    eff = ctx.effort
    robot, ellipse, _ = fig2
    closed = time_calls(check_periodic, (robot, ellipse), eff.brute_number, eff.brute_repeat)
    brute = time_calls(_brute_refined, (robot, ellipse), max(eff.brute_number // 20, 2),
                       eff.brute_repeat)
    check = check_periodic(robot, ellipse)
    lo, hi = _brute_refined(robot, ellipse)
    error = max(abs(lo - check.omega_min), abs(hi - check.omega_max))
    ratio = brute.median() / closed.median()
    verdict = ctx.target('brute_over_closed_fig2', ratio, '>=', BRUTE_RATIO_TARGET, 'x')
    ctx.say('core: brute force at equal accuracy: 512 direct solves per period, each binding '
            'extreme refined by zooming (core.feasibility.numerical_range)')
    ctx.say(f'  Fig. 2 circle                 median {brute.median(1e6):8.1f} us, range ends '
            f'within {error:.1e} rad/s of the closed form')
    ctx.say(f'  ratio brute / closed form     {ratio:8.1f} x   target >= '
            f'{BRUTE_RATIO_TARGET:g} x  {verdict}')
    return {'fig2_brute_us': brute.median(1e6), 'fig2_check_us': closed.median(1e6),
            'fig2_ratio': ratio, 'fig2_abs_error': error}


def _equal_accuracy_random(ctx: Context, cases: list, chosen: list) -> dict:
    ratios = []
    for k in chosen[:max(len(chosen) // 3, 3)]:
        robot_k, ellipse_k, _ = cases[k]
        closed = time_calls(check_periodic, (robot_k, ellipse_k), 50, 3)
        brute = time_calls(_brute_refined, (robot_k, ellipse_k), 2, 3)
        ratios.append(brute.median() / closed.median())
    ratio = float(np.median(ratios))
    verdict = ctx.target('brute_over_closed_random', ratio, '>=', BRUTE_RATIO_TARGET, 'x')
    ctx.say(f'  random sample ({len(ratios)}) median ratio {ratio:.1f} x '
            f'({min(ratios):.1f} .. {max(ratios):.1f})   target >= {BRUTE_RATIO_TARGET:g} x  '
            f'{verdict}')
    return {'random_ratio': spread(ratios)}


# ---------------------------------------------------------------- transitions section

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


def bench_transitions(ctx: Context) -> dict:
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


# ---------------------------------------------------------------------- stream section

# Targets (issue 4 section 4), on this 2-core machine.
STREAM_ON_TIME_TARGET = 99.9  # % of periods published within 0.5 ms of their time
STREAM_P99_TARGET_MS = 1.0  # stamp to receipt in the simulator
STREAM_CPU_TARGET = 30.0  # generator, % of one core
LOCKSTEP_RTF_TARGET = 5.0  # simulated s / wall s
STREAM_PRIORITY = 50  # the second line: SCHED_FIFO priority of the generator's stream thread


def bench_stream(ctx: Context) -> dict:
    """Issue 4 section 4: 1000 Hz between two node processes; the lockstep real-time factor."""
    if not sys.platform.startswith('linux'):
        raise SectionSkipped('needs Linux (/proc for the CPU time of processes)')
    from .bag.ament_env import ensure_ament_prefix_path
    ensure_ament_prefix_path()
    try:
        import rclpy  # noqa: F401
        from diagnostic_msgs.msg import DiagnosticArray  # noqa: F401
        from sensor_msgs.msg import JointState  # noqa: F401
    except ImportError as err:
        raise SectionSkipped(f'rclpy cannot be imported ({err})') from None
    from . import bench_stream as bs
    from .requests import config_dir
    # Discovery stays on this machine, for this process as for the node processes.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    params = os.path.join(config_dir(), 'lab_robot.yaml')
    window = 5.0 if ctx.quick else 30.0
    moving = (True,) if ctx.quick else (False, True)
    root = hasattr(os, 'geteuid') and os.geteuid() == 0
    ctx.say(f'stream: trajectory_generator and winch_simulator (wall clock) as two processes '
            f'at {bs.RATE:g} Hz, lab robot, {window:g} s per run, each on a DDS domain of its '
            f'own (localhost); generator on the lab ellipse (start, omega '
            f'{bs.ELLIPSE["omega"]} rad/s) or at rest')
    how = 'as root, so it can apply' if root else 'without root: it may fall back'
    ctx.say(f'  stream_priority {STREAM_PRIORITY} = SCHED_FIFO for the stream thread: this '
            f'bench runs {how}')
    ctx.say(f'  {"run":22s} {"on time":>8s} {"periods":>7s} {"pub.":>6s} {"worst*":>8s}   '
            f'{"latency p50 / p99*":>20s}   {"CPU gen":>7s}   {"sim":>6s} {"others":>6s} '
            f'{"runnable":>8s}')
    saved = bs.terminate_as_interrupt()
    runs = []
    try:
        for priority in (0, STREAM_PRIORITY):
            for move in moving:
                run = bs.stream_run(params, priority, move, window, bs.new_domain_id())
                runs.append(run)
                _say_stream_run(ctx, run)
        ctx.say('  * worst lateness: since the generator started (its stats are cumulative); '
                'latency: since the simulator started (start-up and ~1 s of settling '
                'included). The rest is over the window: differences of the diagnostics '
                'that open and close it, CPU from /proc/<pid>/stat as % of one core, others '
                '= CPUs kept busy by other processes (/proc/stat), runnable = threads '
                'runnable on the machine (median/max of ~3 samples a second; above the CPU '
                'count, threads wait for a CPU)')
        floor = _bench_floor(ctx, bs, window)
        lockstep = _bench_lockstep(ctx, bs, params)
    finally:
        bs.restore_terminate(saved)
    return {'rate_hz': bs.RATE, 'window_s': window, 'ellipse': bs.ELLIPSE, 'root': root,
            'runs': runs, 'sleep_loop_floor': floor, 'lockstep': lockstep}


def _bench_floor(ctx: Context, bs: Any, window: float) -> list:
    """Measure the machine's own floor for the on-time target: a bare 1 kHz sleep loop."""
    seconds = min(window, 10.0)
    floor = [bs.sleep_loop_floor(priority, seconds) for priority in (0, STREAM_PRIORITY)]
    each = ', '.join(f'priority {f["priority"]}: {f["on_time_percent"]:.3f} % on time, worst '
                     f'{f["worst_ms"]:.1f} ms' for f in floor)
    ctx.say(f'stream: floor of this machine, a bare Python loop sleeping to a 1 ms grid for '
            f'{seconds:g} s (no ROS, no DDS; information): {each}')
    return floor


def _say_stream_run(ctx: Context, run: dict) -> None:
    where = 'moving' if run['moving'] else 'rest'
    fifo = ' FIFO' if run['stream_thread_fifo'] else ''
    label = f'{where}, priority {run["priority"]}{fifo}'
    tag = f'{where}_prio{run["priority"]}'
    cpu = run['cpu_percent']
    on_time = ctx.target(f'stream_on_time_percent_{tag}', run['on_time_percent'], '>=',
                         STREAM_ON_TIME_TARGET, '%')
    p99 = ctx.target(f'stream_latency_p99_ms_{tag}', run['latency_p99_ms'], '<=',
                     STREAM_P99_TARGET_MS, 'ms')
    gen = ctx.target(f'stream_generator_cpu_percent_{tag}', cpu['generator'], '<=',
                     STREAM_CPU_TARGET, '%')
    ctx.say(f'  {label:22s} {run["on_time_percent"]:7.3f}% {run["periods"]:7d} '
            f'{run["published_percent"]:5.1f}% {run["worst_lateness_ms_since_start"]:6.1f} ms'
            f'   {run["latency_p50_ms"]:6.2f} / {run["latency_p99_ms"]:6.2f} ms   '
            f'{cpu["generator"]:5.1f} %   {cpu["simulator"]:5.1f} % '
            f'{run["others_busy_cpus"]:6.2f} {run["runnable_median"]:4.0f}/'
            f'{run["runnable_max"]:.0f}')
    ctx.say(f'    on time >= {STREAM_ON_TIME_TARGET:g} % {on_time}, p99 <= '
            f'{STREAM_P99_TARGET_MS:g} ms {p99}, generator <= {STREAM_CPU_TARGET:g} % {gen}')
    sim = run['simulator']
    notes = [f'skipped ahead {run["skipped_ahead"]}', f'watchdog trips {sim["watchdog_trips"]}',
             f'slack events {sim["slack_events"]}', f'bad setpoints {sim["bad_setpoints"]}',
             f'max tracking error {1e3 * sim["max_tracking_error_m"]:.2f} mm',
             f'start-up {run["startup_s"]:.1f} s',
             f'load average {run["loadavg_1min_end"]:.2f} at the end']
    if run['priority'] and not run['stream_thread_fifo']:
        notes.append('SCHED_FIFO NOT applied' + (' (see the warning in its log)'
                                                 if run['priority_warning'] else ''))
    if run['stream_endpoints'] != [1, 1]:
        notes.append(f'WARNING: {run["stream_endpoints"][0]} publishers, '
                     f'{run["stream_endpoints"][1]} subscribers on cable_setpoints (another '
                     'run on this domain?)')
    ctx.say('    ' + ', '.join(notes))


def _bench_lockstep(ctx: Context, bs: Any, params: str) -> dict:
    """Lockstep simulator fed in this process at the 1000 Hz stamp spacing: RTF."""
    seconds, repeat = (1.0, 1) if ctx.quick else (5.0, 3)
    setpoints = bs.lockstep_setpoints(seconds)
    # The target is for the executor the winch_simulator process spins (ros/spin.py).
    kind = bs.node_executor_kind()
    runs = [bs.lockstep_rtf(params, setpoints, kind, bs.new_domain_id()) for _ in range(repeat)]
    other = 'single' if kind == 'events' else None
    single = bs.lockstep_rtf(params, setpoints, other, bs.new_domain_id()) if other else None
    rtf = float(np.median([r['rtf'] for r in runs]))
    per_cpu = float(np.median([r['rtf_per_cpu_s'] for r in runs]))
    physics = float(np.median([r['physics_rtf'] for r in runs]))
    each = ', '.join(f'{r["rtf"]:.2f}' for r in runs)
    verdict = ctx.target('lockstep_rtf', rtf, '>=', LOCKSTEP_RTF_TARGET, 'x')
    name = {'events': 'EventsExecutor', 'single': 'SingleThreadedExecutor'}
    ctx.say(f'stream: lockstep winch_simulator (control_rate {bs.RATE:g}), {len(setpoints)} '
            f'setpoints of the lab ellipse from rest (CDR bytes) fed in-process as fast as it '
            f'takes them ({repeat} x {seconds:g} s simulated)')
    ctx.say(f'  real-time factor, {name[kind]} (as the node spins)  median {rtf:5.2f} x   '
            f'(runs {each}; per CPU second of this process {per_cpu:.2f}; inside '
            f'WinchSimulator alone {physics:.2f})   target >= {LOCKSTEP_RTF_TARGET:g} x  '
            f'{verdict}')
    if single is not None:
        ctx.say(f'  real-time factor, SingleThreadedExecutor (information)  '
                f'{single["rtf"]:5.2f} x   (per CPU second {single["rtf_per_cpu_s"]:.2f}; '
                f'physics alone {single["physics_rtf"]:.2f})')
    return {'seconds': seconds, 'setpoints': len(setpoints), 'executor': kind, 'runs': runs,
            'rtf_median': rtf, 'rtf_per_cpu_s_median': per_cpu, 'physics_rtf_median': physics,
            'single': single}


# ------------------------------------------------------------------------------ runner

# (name, function) run in order; see the module docstring. Planned additions: the ROS
# streaming benchmark (issue 4 section 4, 1000 Hz between two processes) and the
# recorder's memory figure.
SECTIONS: List[Tuple[str, Callable[[Context], dict]]] = [
    ('core', bench_core),
    ('transitions', bench_transitions),
    ('stream', bench_stream),
    ('hosts', lambda ctx: __import__('cspr_dynamic_traj.bench_hosts').bench_hosts.run(ctx)),
    ('faults', lambda ctx: __import__('cspr_dynamic_traj.bench_faults').bench_faults.run(ctx)),
]


def environment() -> dict:
    """Where the figures were measured."""
    load = os.getloadavg() if hasattr(os, 'getloadavg') else None
    return {'python': platform.python_version(), 'numpy': np.__version__,
            'machine': platform.machine(), 'system': platform.system(),
            'cpus': os.cpu_count(), 'loadavg_start': list(load) if load else None}


def machine_ticks() -> Optional[Tuple[float, float]]:
    """Busy and total CPU seconds of the whole machine so far (Linux /proc/stat), or None."""
    try:
        with open('/proc/stat', encoding='ascii') as stream:
            fields = [float(x) for x in stream.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    hz = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)
    return (sum(fields) - idle) / hz, sum(fields) / hz


def others_busy(before: Optional[tuple], own_cpu: float) -> Optional[float]:
    """Mean number of CPUs that other processes kept busy since `before`, or None."""
    after = machine_ticks()
    if before is None or after is None or after[1] <= before[1]:
        return None
    cpus = os.cpu_count() or 1
    return max(0.0, (after[0] - before[0] - own_cpu) / (after[1] - before[1]) * cpus)


def finite_json(value: Any) -> Any:
    """Replace non-finite floats by None, recursively, so the output is strict JSON."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def run(args: argparse.Namespace) -> int:
    """Run every section; print the text report or one JSON object; 1 if a target fails."""
    quick = bool(getattr(args, 'quick', False))
    as_json = bool(getattr(args, 'json', False))
    ctx = Context(quick, text=not as_json)
    command = 'cspr-traj bench' + (' --quick' if quick else '') + (' --json' if as_json else '')
    env = environment()
    ctx.say(f'{command}: python {env["python"]}, numpy {env["numpy"]}, {env["cpus"]} cpus, '
            f'load {env["loadavg_start"]}; medians of this run')
    began, cpu0, ticks = time.perf_counter(), time.process_time(), machine_ticks()
    sections: Dict[str, Any] = {}
    for name, func in SECTIONS:
        ctx.section = name
        ctx.say()
        try:
            sections[name] = func(ctx)
        except SectionSkipped as why:
            sections[name] = {'skipped': str(why)}
            ctx.say(f'{name}: skipped: {why}')
    failed = [t for t in ctx.targets if not t['pass']]
    elapsed = time.perf_counter() - began
    env['others_busy_cpus'] = others_busy(ticks, time.process_time() - cpu0)
    busy = env['others_busy_cpus']
    ctx.say()
    ctx.say(f'{len(ctx.targets) - len(failed)}/{len(ctx.targets)} targets pass'
            + (': FAIL ' + ', '.join(t['name'] for t in failed) if failed else '')
            + f' ({elapsed:.1f} s; other processes kept '
            + ('?' if busy is None else f'{busy:.2f}') + f' of {env["cpus"]} cpus busy)')
    if as_json:
        report = {'command': command, 'quick': quick, 'environment': env, 'seed': ctx.seed,
                  'elapsed_s': elapsed, 'sections': sections, 'targets': ctx.targets,
                  'all_pass': not failed}
        print(json.dumps(finite_json(report), indent=1, allow_nan=False))
    sys.stdout.flush()
    return 1 if failed else 0
