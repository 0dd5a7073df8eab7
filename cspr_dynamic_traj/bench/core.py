"""The ``core`` bench section: one check, the batch throughput, the brute-force ratio."""

import math
from typing import Callable, Dict, List, Tuple

import numpy as np

from .examples import fig2_example, random_check_cases
from .harness import Context
from .reference import brute_refined, BRUTE_SAMPLES, BruteForce, relative_errors
from .timing import spread, time_calls, Timing
from ..core.periodic import check_batch, check_periodic
from ..core.robot import Robot

# Targets of the core section.
CHECK_TARGET_US = 20.0
BATCH_TARGET_PER_S = 1.0e6
BRUTE_RATIO_TARGET = 100.0
BATCH_SIZE = 1_000_000


def run(ctx: Context) -> dict:
    """Time one check, the batch throughput and the brute-force ratio."""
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


def _bench_equal_accuracy(ctx: Context, fig2: tuple) -> dict:
    """Time the closed form against direct solves refined to 1e-9 rad/s (limited_range)."""
    eff = ctx.effort
    robot, ellipse, _ = fig2
    closed = time_calls(check_periodic, (robot, ellipse), eff.brute_number, eff.brute_repeat)
    brute = time_calls(brute_refined, (robot, ellipse), max(eff.brute_number // 20, 2),
                       eff.brute_repeat)
    check = check_periodic(robot, ellipse)
    lo, hi = brute_refined(robot, ellipse)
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
        brute = time_calls(brute_refined, (robot_k, ellipse_k), 2, 3)
        ratios.append(brute.median() / closed.median())
    ratio = float(np.median(ratios))
    verdict = ctx.target('brute_over_closed_random', ratio, '>=', BRUTE_RATIO_TARGET, 'x')
    ctx.say(f'  random sample ({len(ratios)}) median ratio {ratio:.1f} x '
            f'({min(ratios):.1f} .. {max(ratios):.1f})   target >= {BRUTE_RATIO_TARGET:g} x  '
            f'{verdict}')
    return {'random_ratio': spread(ratios)}
