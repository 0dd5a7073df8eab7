"""Exact and robust durations against independent dense solves, on non-monotone windows too."""

import math

from cspr_dynamic_traj.core import Limits
from cspr_dynamic_traj.core import transitions as tr
from cspr_dynamic_traj.core.solve import margins, margins_at, Sweep
import numpy as np
import pytest
from transition_cases import dense, dense_window, fig2, first_cases, KINDS, random_segment, tol
from transition_cases import within_limits

CASES = 12
ISLAND_CASES = 4
PRELOAD = (0.01, 0.05)
FAMILY = 6


def _check_durations(robot, segment, options=tr.Options(), islands=False):
    """Every claim of a robust-mode report, each checked by the independent dense solve."""
    report, level = segment.report, robot.limits.tension_min
    margin, big_t = report['margin_required'], segment.duration
    assert report['mode'] == 'exact'
    assert 0.0 <= margin <= options.tension_margin
    assert report['window'] == pytest.approx([big_t, big_t * (1 + options.duration_tolerance)])
    assert big_t >= options.control_period
    # the whole window keeps the stated margin, and the report says what it held
    low = dense_window(robot, segment, options.duration_tolerance)
    assert low >= level + margin - tol(robot), (segment.kind, big_t, low, margin)
    assert report['margin_held'] >= margin - tol(robot)
    assert report['margin_held'] == pytest.approx(low - level, abs=2e-3 * robot.mass * 9.81)
    at_t = dense(robot, segment)[0]
    assert at_t - 1e-4 * robot.mass * robot.gravity <= report['min_tension'] <= at_t + tol(robot)
    exact = report['exact']
    assert within_limits(robot, segment)
    if exact is None:
        # feasible down to the floor: reported as below it, never as the floor
        assert report['exact_below'] == options.control_period
        assert within_limits(robot, segment.with_duration(options.control_period), 4000)
        return
    assert report['exact_below'] is None and exact <= big_t
    assert within_limits(robot, segment.with_duration(exact), margin=-tol(robot))
    # the true minimum to 1 %: just below it a limit breaks
    assert not within_limits(robot, segment.with_duration(0.99 * exact))
    if islands:
        for fraction in np.geomspace(1.0 / 32.0, 0.99, 40):
            trial = segment.with_duration(max(fraction * exact, options.control_period))
            assert not within_limits(robot, trial, 3000,
                                     margin=1e-3 * robot.mass * robot.gravity), \
                (segment.kind, 'feasible window below exact', fraction, exact)


@pytest.mark.parametrize('preload', [None, PRELOAD], ids=['taut', 'preload'])
@pytest.mark.parametrize('kind', KINDS)
def test_exact_and_robust_durations_against_dense_solve(kind, preload):
    """Random robots: the window keeps the margin, exact is the true minimum to 1 %."""
    rng = np.random.default_rng(2018 + KINDS.index(kind) + (100 if preload else 0))
    ratios = []
    for number, (robot, segment) in enumerate(first_cases(rng, kind, CASES, preload=preload)):
        _check_durations(robot, segment, islands=number < ISLAND_CASES)
        if segment.report['exact']:
            ratios.append(segment.duration / segment.report['exact'])
    print(f'\n{kind} chosen/exact: ' + ' '.join(f'{r:.3f}' for r in sorted(ratios)))


def _windows(robot, segment, periods):
    """Feasibility (tension_min) of a dense solve at durations of the given periods."""
    period = 2.0 * math.pi / max(segment.omega0, segment.omega1)
    return np.array([dense(robot, segment.with_duration(p * period), 2000)[0]
                     >= robot.limits.tension_min for p in periods])


def _family(count):
    """
    Cases built to have non-monotone feasibility in the duration, confirmed by dense solves.

    Reduced gravity, omega near an end of the range, ramps: a dense scan of durations must
    show a feasible window, then an infeasible gap, then feasibility again.
    """
    rng = np.random.default_rng(11)
    periods = np.geomspace(0.2, 4.0, 90)
    found, attempts = [], 0
    while len(found) < count:
        attempts += 1
        assert attempts < 400, f'only {len(found)} non-monotone cases'
        kind = str(rng.choice(['start', 'stop']))
        ends = (0.03, 0.15) if rng.uniform() < 0.5 else (0.85, 0.97)
        case = random_segment(rng, kind, gravity=3.71, fractions=ends,
                              limits={'accel_max': None})
        if case is None:
            continue  # e.g. a range so narrow that no duration up to 600 s is safe
        robot, segment = case
        ok = _windows(robot, segment, periods)
        if not ok.any():
            continue
        after = ok[int(np.argmax(ok)):]
        if after.all() or not after[np.argmin(after):].any():
            continue
        found.append((robot, segment))
    return found


def test_non_monotone_windows():
    """On a family with feasible windows and gaps, every claim holds; a duration margin fails."""
    knife_edges = 0
    for robot, segment in _family(FAMILY):
        _check_durations(robot, segment, islands=True)
        exact = segment.report['exact']
        # the old rule, exact x 1.1, is robust to a 10 % slow-down only by luck
        if dense_window(robot, segment.with_duration(1.1 * exact), 0.1) < \
                robot.limits.tension_min:
            knife_edges += 1
    assert knife_edges >= 1, 'the family has no case where a duration margin fails'


@pytest.mark.parametrize('kind', KINDS)
def test_given_duration_slower_than_the_used_one_is_accepted(kind):
    """A duration 5 % or 10 % longer than the one used is accepted as given, and is safe."""
    rng = np.random.default_rng(77 + KINDS.index(kind))
    for robot, segment in first_cases(rng, kind, 4, preload=PRELOAD):
        state = tr.State(0.0, segment.center0, segment.p_dc, segment.p_ds, segment.omega0,
                         segment.psi0, segment.scale0 != 0.0)
        for factor in (1.05, 1.1):
            given = factor * segment.duration
            again = _replan(robot, segment, state, given)
            assert again.duration == given and again.report['mode'] == 'given'
            assert dense(robot, again)[0] >= robot.limits.tension_min - tol(robot)
            assert again.report['margin_held'] >= segment.report['margin_required'] - \
                tol(robot)


def _replan(robot, segment, state, duration):
    """Plan the segment's transition again, with a given duration."""
    options = tr.Options()
    if segment.kind == 'start':
        rest = tr.State(0.0, state.center, state.p_dc, state.p_ds, 0.0, state.psi, False)
        return tr.plan_start(robot, rest, segment.p_dc, segment.p_ds, segment.omega1, options,
                             duration)
    if segment.kind == 'stop':
        return tr.plan_stop(robot, state, options, duration)
    if segment.kind == 'rescale':
        return tr.plan_rescale(robot, state, segment.scale1, options, duration)
    if segment.kind == 'change_frequency':
        return tr.plan_frequency(robot, state, segment.omega1, options, duration)
    return tr.plan_shift(robot, state, segment.center1, options, duration)


def test_floor_one_control_period_and_below_it():
    """A tiny frequency change: never shorter than a control period; exact is 'below' it."""
    robot, circle = fig2()
    ideal = robot.with_limits(Limits(accel_max=None))
    moving = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 2.0, 0.3, True)
    for rate in (500.0, 100.0):
        options = tr.Options(control_period=1.0 / rate)
        segment = tr.plan_frequency(ideal, moving, 2.0005, options)
        assert segment.report['exact'] is None
        assert segment.report['exact_below'] == pytest.approx(1.0 / rate)
        assert segment.duration >= 1.0 / rate
        with pytest.raises(tr.Infeasible, match='shorter than one control period'):
            tr.plan_frequency(ideal, moving, 2.0005, options, 0.5 / rate)
    # with the default acceleration limit the same change is slower, and within it
    limited = tr.plan_frequency(robot, moving, 2.3, tr.Options())
    assert dense(robot, limited)[4] <= robot.limits.accel_max * (1 + 1e-9)


@pytest.mark.parametrize('kind', KINDS)
def test_sweep_is_the_batched_early_exit_solve(kind):
    """Sweep gives per duration the slack of margins(early_exit=True); parts splits it."""
    rng = np.random.default_rng(31 + KINDS.index(kind))
    robot, segment = first_cases(rng, kind, 1, preload=PRELOAD)[0]
    durations = segment.duration * np.geomspace(0.05, 4.0, 23)
    mg = robot.mass * robot.gravity
    for limits in (robot.limits, Limits(0.02 * mg, 3.0 * mg, 4.0, 6.0)):
        limited = robot.with_limits(limits)
        low, other = [], []
        for big_t in durations:
            m = margins(limited, segment.with_duration(big_t), early_exit=True)
            low.append(m.tension_min - limits.tension_min)
            other.append(min(limits.tension_max - m.tension_max,
                             limits.cable_speed_max - m.speed_max,
                             limits.accel_max - m.accel_max))
        got_low, got_other = Sweep(limited, segment).parts(durations)
        np.testing.assert_allclose(got_low, low, rtol=1e-9, atol=1e-9 * mg)
        # near a limit the same parabola; far below every limit the samples' sign
        near = np.array(other) < 0.05 * min(limits.tension_max, limits.accel_max,
                                            limits.cable_speed_max)
        np.testing.assert_allclose(got_other[near], np.array(other)[near], rtol=1e-9,
                                   atol=1e-9 * mg)
        assert np.all((got_other >= 0) == (np.array(other) >= 0))
        margin = 0.01 * mg
        np.testing.assert_allclose(Sweep(limited, segment)(durations, margin),
                                   np.minimum(got_low - margin, got_other))


def test_margins_at_solves_several_durations_as_margins_does():
    """margins_at gives, per duration, exactly margins of the segment with that duration."""
    rng = np.random.default_rng(47)
    robot, segment = first_cases(rng, 'frequency_up', 1, preload=PRELOAD)[0]
    mg = robot.mass * robot.gravity
    durations = segment.duration * np.array([1.0, 0.6, 2.5])
    for limits in (robot.limits, Limits(0.02 * mg, 3.0 * mg, 4.0, 6.0)):
        limited = robot.with_limits(limits)
        together = margins_at(limited, segment, durations)
        for big_t, m in zip(durations, together):
            assert m == margins(limited, segment.with_duration(big_t))
            low, _, _, high, accel, _ = dense(limited, segment.with_duration(big_t), 20000)
            assert m.tension_min == pytest.approx(low, abs=1e-4 * mg)
            assert m.tension_max == pytest.approx(high, abs=1e-4 * mg)
            assert m.accel_max == pytest.approx(accel, rel=1e-4)
