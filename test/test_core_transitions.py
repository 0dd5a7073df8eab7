"""Transitions of Secs. 5-6: bounds and exact minima against dense direct solves."""

import math
import re

from cspr_dynamic_traj.core import check_periodic, Ellipse, Limits, Robot
from cspr_dynamic_traj.core import transitions as tr
from cspr_dynamic_traj.core.segments import margins, margins_at, Segment, Sweep
import numpy as np
import pytest
from reference import omega_interval, random_center, random_robot, solve_tensions

DENSE = 20000
OPTIONS = tr.Options()
KINDS = ('start', 'stop', 'rescale_up', 'rescale_down', 'frequency_up', 'frequency_down',
         'move_center')
# exact_minimum halves its scan start down to 1e-3 s while everything stays feasible.
FLOOR = 1.1e-3
# Preloads as fractions of m g, drawn per case: most random ellipses keep them with a finite
# bound (the bound certifies a preload only conservatively: at 8 % it is infinite for half).
PRELOAD = (0.01, 0.05)
CASES = 30
ISLAND_CASES = 8


def _dense(robot, segment, n=DENSE):
    """(minimum tension [N], its cable 1..3, its local time) of an independent dense solve."""
    tau = np.linspace(0.0, segment.duration, n)
    kin = segment.local(tau)
    tensions = solve_tensions(robot.anchors, robot.mass, robot.gravity, kin.p, kin.a)
    k, cable = np.unravel_index(int(np.argmin(tensions)), tensions.shape)
    return float(tensions[k, cable]), int(cable) + 1, float(tau[k])


def _tol(robot):
    return 1e-8 * robot.mass * robot.gravity


def _vectors(center, p_dc, p_ds):
    return tr.State(0.0, np.asarray(center, float), np.asarray(p_dc, float),
                    np.asarray(p_ds, float), 1.0, 0.0, True).ellipse_vectors()


def _range(robot, center, p_dc, p_ds):
    lo, hi, _ = tr.periodic_range(robot, _vectors(center, p_dc, p_ds))
    return (lo, hi) if lo is not None and hi > lo else None


def _random_case(rng, kind, preload):
    """Draw a robot, an ellipse and a transition of the kind; None when unusable."""
    anchors, mass, gravity = random_robot(rng)
    anchors = anchors[rng.permutation(3)]
    level = float(rng.uniform(*preload)) * mass * gravity if preload else 0.0
    robot = Robot(anchors, mass, gravity, Limits(tension_min=level))
    center = random_center(rng, anchors, (1.0, 3.0))
    ellipse = Ellipse(center, rng.uniform(0.1, 0.8, 3), rng.uniform(-math.pi, math.pi, 3))
    p_dc, p_ds, center = ellipse.p_dc, ellipse.p_ds, np.array(ellipse.center)
    here = _range(robot, center, p_dc, p_ds)
    if here is None:
        return None
    lo, hi = here
    psi = float(rng.uniform(0.0, 2.0 * math.pi))
    omega = lo + float(rng.uniform(0.1, 0.9)) * (hi - lo)
    rest = tr.State(0.0, center, p_dc, p_ds, 0.0, psi, False)
    if kind == 'start':
        return robot, lambda: tr.plan_start(robot, rest, p_dc, p_ds, omega, OPTIONS)
    if kind == 'stop':
        moving = tr.State(0.0, center, p_dc, p_ds, omega, psi, True)
        return robot, lambda: tr.plan_stop(robot, moving, OPTIONS)
    if kind.startswith('rescale'):
        factor = float(rng.uniform(1.1, 1.5) if kind == 'rescale_up' else rng.uniform(0.4, 0.9))
        scaled = _range(robot, center, factor * p_dc, factor * p_ds)
        if scaled is None:
            return None
        low, high = max(lo, scaled[0]), min(hi, scaled[1])
        if low >= high:
            return None
        omega = low + float(rng.uniform(0.1, 0.9)) * (high - low)
        moving = tr.State(0.0, center, p_dc, p_ds, omega, psi, True)
        return robot, lambda: tr.plan_rescale(robot, moving, factor, OPTIONS)
    if kind.startswith('frequency'):
        u0, u1 = sorted(rng.uniform(0.05, 0.95, 2))
        omega_i, omega_f = lo + u0 * (hi - lo), lo + u1 * (hi - lo)
        if kind == 'frequency_down':
            omega_i, omega_f = omega_f, omega_i
        moving = tr.State(0.0, center, p_dc, p_ds, omega_i, psi, True)
        return robot, lambda: tr.plan_frequency(robot, moving, omega_f, OPTIONS)
    target = center + rng.normal(0.0, 0.25, 3)
    there = _range(robot, target, p_dc, p_ds)
    if there is None:
        return None
    low, high = max(lo, there[0]), min(hi, there[1])
    if low >= high:
        return None
    omega = low + float(rng.uniform(0.1, 0.9)) * (high - low)
    moving = tr.State(0.0, center, p_dc, p_ds, omega, psi, True)
    return robot, lambda: tr.plan_shift(robot, moving, target, OPTIONS)


def _summary(ratios):
    if not ratios:
        return 'none finite'
    q = np.percentile(ratios, [0, 25, 50, 75, 100])
    return 'min {:.3g} q25 {:.3g} median {:.3g} q75 {:.3g} max {:.3g}'.format(*q)


@pytest.mark.parametrize('preload', [None, PRELOAD], ids=['taut', 'preload'])
@pytest.mark.parametrize('kind', KINDS)
def test_bound_and_exact_against_dense_solve(kind, preload):
    """
    Tensions >= tension_min at the bound, the exact and the chosen duration; exact is tight.

    Every claim is checked by an independent direct solve at 20000 points: the bound is a
    certificate, the exact minimum is feasible and 3 % less is not (unless every duration
    down to the search floor is feasible), and no wide feasible window lies below it.
    """
    rng = np.random.default_rng(2018 + KINDS.index(kind) + (100 if preload else 0))
    ratios, no_bound, floor, done, attempts = [], 0, 0, 0, 0
    while done < CASES:
        attempts += 1
        assert attempts < 20 * CASES, f'only {done} usable random cases of {kind}'
        case = _random_case(rng, kind, preload)
        if case is None:
            continue
        robot, planner = case
        segment = planner()
        done += 1
        level, tol = robot.limits.tension_min, _tol(robot)
        report = segment.report
        exact, bound = report['exact'], report['bound']
        assert exact is not None and exact > 0.0
        assert report['mode'] == 'exact'
        assert segment.duration >= exact * (1.0 + OPTIONS.margin) * (1.0 - 1e-12)
        low, cable, when = _dense(robot, segment)
        assert low >= level - tol, (kind, 'chosen', segment.duration, low, cable, when)
        # the refined minimum is a true sample at least as low as the 20000 (corners of the
        # LSPB law leave the dense samples up to about 1e-5 m g above it)
        assert low - 1e-4 * robot.mass * robot.gravity <= report['min_tension'] <= low + tol
        low, cable, when = _dense(robot, segment.with_duration(exact))
        assert low >= level - tol, (kind, 'exact', exact, low, cable, when)
        below = _dense(robot, segment.with_duration(0.97 * exact))[0]
        at_floor = below >= level
        if bound is None:
            no_bound += 1
        else:
            assert bound >= exact, (kind, bound, exact)
            low, cable, when = _dense(robot, segment.with_duration(bound))
            assert low >= level - tol, (kind, 'bound', bound, low, cable, when)
            if not at_floor:
                ratios.append(bound / exact)
        if at_floor:
            # a fast enough frequency change can pull every cable taut: then no duration
            # down to the search floor is infeasible, and the planner says so
            floor += 1
            assert exact <= FLOOR, (kind, 'not tight', exact, below)
            for trial in np.geomspace(0.5 * exact, segment.duration, 8):
                assert _dense(robot, segment.with_duration(trial), 4000)[0] >= level, trial
        elif done <= ISLAND_CASES:
            for fraction in np.geomspace(1.0 / 16.0, 0.9, 25):
                trial = segment.with_duration(fraction * exact)
                low = _dense(robot, trial, 4000)[0]
                assert low < level + 1e-3 * robot.mass * robot.gravity, \
                    (kind, 'feasible window below exact', fraction, exact, low)
    what = 'tension_min = 0' if preload is None else 'tension_min = 1-5 % of m g'
    print(f'\n{kind}, {what}: bound/exact over {len(ratios)} of {done} cases: '
          f'{_summary(ratios)}; {no_bound} without a finite bound; {floor} feasible down to '
          'the search floor (any duration works: no ratio)')
    assert len(ratios) >= CASES // 2


def test_fig2_ratios_and_ends_of_the_range():
    """Fig. 2: the start bound is loose (notes: 2.8x to 9.4x) and diverges at the range ends."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    circle = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    rest = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 0.0, 0.0, False)
    check = check_periodic(robot, circle)
    lo, hi = check.omega_min, check.omega_max
    ratios = []
    for omega in np.linspace(lo, hi, 9)[1:-1]:
        segment = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, omega, OPTIONS)
        ratios.append(segment.report['bound'] / segment.report['exact'])
        assert _dense(robot, segment.with_duration(segment.report['bound']))[0] >= 0.0
    assert min(ratios) > 1.5 and max(ratios) < 40.0, ratios
    # loosest near the ends, as the paper says
    assert ratios[0] > ratios[3] and ratios[-1] > ratios[3]
    ev = rest.ellipse_vectors()
    for omega in (lo, hi):
        # eq. (43) diverges at the ends (rounding may leave it finite but astronomic), while
        # the exact minimum stays bounded, as the paper says
        assert tr.ramp_bound(robot, ev, omega, 0.0, 1.0, 'quintic') > 1e9
        at_end = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, omega, OPTIONS)
        exact = at_end.report['exact']
        assert 1.0 < exact < 10.0
        assert _dense(robot, at_end.with_duration(exact))[0] >= -_tol(robot)
        assert _dense(robot, at_end.with_duration(0.97 * exact))[0] < 0.0
        with pytest.raises(tr.Infeasible, match='no finite duration'):
            tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, omega, tr.Options(mode='bound'))
    print('\nFig. 2 start bound/exact across the range:', np.round(ratios, 2).tolist())


def test_frequency_bound_is_eq31():
    """At the frequency bound, the peak psi_ddot of the law equals psi_ddot_max (eq. 31)."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    circle = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    moving = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 2.0, 0.3, True)
    segment = tr.plan_frequency(robot, moving, 2.5, OPTIONS)
    bound = segment.report['bound']
    tau = np.linspace(0.0, bound, 100001)
    psi = segment.with_duration(bound).local(tau).psi
    psi_ddot = np.gradient(np.gradient(psi, tau), tau)
    assert np.max(np.abs(psi_ddot)) == pytest.approx(segment.report['psi_ddot_max'], rel=1e-3)
    assert segment.report['range'] == pytest.approx([1.3659339, 2.7130358], abs=1e-6)


@pytest.mark.parametrize('kind', ['start', 'rescale_up', 'frequency_down', 'move_center'])
def test_segment_kinematics_are_consistent(kind):
    """Velocity and acceleration of every kind are the time derivatives of its position."""
    rng = np.random.default_rng(7 + KINDS.index(kind))
    case = None
    while case is None:
        case = _random_case(rng, kind, None)
    robot, planner = case
    segment = planner()
    big_t = segment.duration
    tau = np.linspace(0.0, big_t, 4001)
    kin = segment.local(tau)
    h = big_t / 4000
    inner = slice(1, -1)
    dv = (kin.p[2:] - kin.p[:-2]) / (2 * h)
    da = (kin.p[2:] - 2 * kin.p[1:-1] + kin.p[:-2]) / h ** 2
    scale_v, scale_a = np.abs(kin.v).max(), np.abs(kin.a).max()
    assert np.abs(dv - kin.v[inner]).max() < 1e-4 * scale_v
    assert np.abs(da - kin.a[inner]).max() < 1e-3 * scale_a
    dpsi = (kin.psi[2:] - kin.psi[:-2]) / (2 * h)
    assert np.abs(dpsi - kin.psi_dot[inner]).max() < 1e-5 * np.abs(kin.psi_dot).max()
    # the ends: the start state and the target ellipse, at rest or on it
    start, end = segment.local(np.array([0.0])), segment.local(np.array([big_t]))
    d0 = segment.p_dc * math.sin(segment.psi0) + segment.p_ds * math.cos(segment.psi0)
    np.testing.assert_allclose(start.p[0], segment.center0 + segment.scale0 * d0, atol=1e-12)
    psi1 = end.psi[0]
    d1 = segment.p_dc * math.sin(psi1) + segment.p_ds * math.cos(psi1)
    np.testing.assert_allclose(end.p[0], segment.center1 + segment.scale1 * d1, atol=1e-12)
    assert start.psi_dot[0] == pytest.approx(segment.omega0, abs=1e-12)
    assert end.psi_dot[0] == pytest.approx(segment.omega1, abs=1e-12)


def _fig2():
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    circle = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    return robot, circle


def _numbers(text):
    return [float(x) for x in re.findall(r'-?\d+\.?\d*(?:e-?\d+)?', text)]


def test_user_duration_safe_unsafe_and_bound_mode():
    """A safe duration is used; an unsafe one is rejected with the cable, tension and minimum."""
    robot, circle = _fig2()
    rest = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 0.0, 0.0, False)
    auto = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS)
    exact, bound = auto.report['exact'], auto.report['bound']
    safe = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS, 1.5 * exact)
    assert safe.duration == 1.5 * exact and safe.report['mode'] == 'given'
    assert _dense(robot, safe)[0] >= 0.0
    unsafe = 0.6 * exact
    low, cable, when = _dense(robot, auto.with_duration(unsafe))
    assert low < 0.0
    with pytest.raises(tr.Infeasible) as err:
        tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS, unsafe)
    message = str(err.value)
    assert f'duration {unsafe:.4g} s is unsafe: cable {cable} tension falls to' in message
    reported = float(re.search(r'falls to (\S+) N', message).group(1))
    assert reported == pytest.approx(low, rel=2e-3, abs=1e-6)
    assert f'the exact minimum is {exact:.4g} s' in message
    at = float(re.search(r'at t = (\S+) s', message).group(1))
    assert at == pytest.approx(when, abs=2e-3 * unsafe)
    assert err.value.report['exact'] == exact
    for tiny in (5e-324, 1e-300, 1e-160):
        # too short to sample: as unsafe as any other unsafe duration
        with pytest.raises(tr.Infeasible, match='is unsafe: too short for the dense solve'):
            tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS, tiny)
    by_bound = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, tr.Options('bound'))
    assert by_bound.duration == bound and by_bound.report['mode'] == 'bound'
    for margin in (0.0, 0.5):
        chosen = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0,
                               tr.Options(margin=margin))
        assert chosen.duration == pytest.approx(exact * (1 + margin), rel=1e-12)


def test_preload_given_duration_names_the_preload():
    """With a preload an unsafe user duration is reported against tension_min, not zero."""
    robot, circle = _fig2()
    robot = robot.with_limits(Limits(tension_min=0.3))
    moving = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 2.0, 1.0, True)
    auto = tr.plan_stop(robot, moving, OPTIONS)
    exact = auto.report['exact']
    low = _dense(robot, auto.with_duration(0.9 * exact))[0]
    assert low < 0.3
    with pytest.raises(tr.Infeasible, match=r'< tension_min 0\.3 N'):
        tr.plan_stop(robot, moving, OPTIONS, 0.9 * exact)
    assert _dense(robot, auto.with_duration(exact))[0] >= 0.3 - _tol(robot)


def _check_chain(robot, segments, state):
    """Every segment feasible by the dense solve and C2-continuous with the previous one."""
    previous = None
    for segment in segments:
        assert segment.t_start == pytest.approx(state.t, abs=1e-12)
        low = _dense(robot, segment)[0]
        assert low >= robot.limits.tension_min - _tol(robot), (segment.kind, low)
        if previous is not None:
            a = previous.local(np.array([previous.duration]))
            b = segment.local(np.array([0.0]))
            for x, y in zip(a, b):
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9)
        previous = segment
        state = tr.end_state(segment)
    return state


def _horizontal(center, radius):
    return Ellipse.from_geometric(center, [radius, radius], normal=[0, 0, 1])


def test_connect_three_steps():
    """Connect with omega outside the overlap or another target omega in three steps."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    start = _horizontal([-1, 1, -2], 1.2)
    target = np.array([-1.0, 1.0, -3.0])
    lo_f, hi_f, _ = tr.periodic_range(robot, _vectors(target, start.p_dc, start.p_ds))
    lo_s, hi_s, _ = tr.periodic_range(robot, _vectors(start.center, start.p_dc, start.p_ds))
    overlap = (max(lo_s, lo_f), min(hi_s, hi_f))
    assert overlap[0] < overlap[1] < 2.6
    for omega_s, omega_f in ((2.6, 2.0), (2.0, 1.5), (1.8, 1.8)):
        state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds, omega_s, 0.4,
                         True)
        segments = tr.connect(robot, state, target, omega_f, OPTIONS)
        kinds = [s.kind for s in segments]
        assert kinds == ['change_frequency', 'move_center', 'change_frequency'], kinds
        shift = segments[1]
        assert shift.omega0 == shift.omega1 == pytest.approx(0.5 * sum(overlap), rel=1e-12)
        end = _check_chain(robot, segments, state)
        np.testing.assert_allclose(end.center, target, atol=1e-12)
        assert end.omega == omega_f and end.moving
    # keeping omega 2.6 on the target ellipse is impossible: rejected with the range
    state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds, 2.6, 0.0, True)
    with pytest.raises(tr.Infeasible, match=r'omega 2\.6 rad/s is outside the admissible '
                       rf'range \[{lo_f:.4g}, {hi_f:.4g}\] rad/s of the target ellipse'):
        tr.connect(robot, state, target, 2.6, OPTIONS)


def _overlaps(a, b):
    return max(a[0], b[0]) <= min(a[1], b[1])


def _reference_range(robot, center, ellipse):
    w_lo, w_hi = omega_interval(robot.anchors, robot.mass, robot.gravity, center,
                                ellipse.amplitude, ellipse.phase)
    return math.sqrt(max(w_lo, 0.0)), math.sqrt(w_hi)


def test_connect_through_an_intermediate_centre():
    """Ranges without overlap (1 m and 8 m deep): a plan via a centre in between, verified."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    start = _horizontal([-1, 1, -1], 1.2)
    target = np.array([-1.0, 1.0, -8.0])
    range_s = _reference_range(robot, start.center, start)
    range_f = _reference_range(robot, target, start)
    assert not _overlaps(range_s, range_f), (range_s, range_f)
    omega_s = 0.5 * sum(range_s)
    state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds, omega_s, 0.0, True)
    segments = tr.connect(robot, state, target, 1.0, OPTIONS)
    shifts = [s for s in segments if s.kind == 'move_center']
    assert len(shifts) == 2 and len(segments) <= 6
    middle = shifts[0].center1
    # the intermediate centre lies between the two and its range overlaps both
    np.testing.assert_allclose(middle[:2], start.center[:2], atol=1e-12)
    assert target[2] < middle[2] < start.center[2]
    range_m = _reference_range(robot, middle, start)
    assert _overlaps(range_m, range_s) and _overlaps(range_m, range_f)
    assert all(range_m[0] <= s.omega0 <= range_m[1] for s in shifts[:1])
    end = _check_chain(robot, segments, state)
    np.testing.assert_allclose(end.center, target, atol=1e-12)
    assert end.omega == 1.0


def test_connect_rejected_when_no_intermediate_exists():
    """Narrow ranges (a 2.4 m circle, 1 m and 12 m deep): no centre between overlaps both."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    start = _horizontal([-1, 1, -1], 2.4)
    target = np.array([-1.0, 1.0, -12.0])
    range_s = _reference_range(robot, start.center, start)
    range_f = _reference_range(robot, target, start)
    for fraction in np.linspace(0.0, 1.0, 41):
        center = np.array(start.center) + fraction * (target - start.center)
        range_m = _reference_range(robot, center, start)
        assert not (_overlaps(range_m, range_s) and _overlaps(range_m, range_f)), fraction
    state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds,
                     0.5 * sum(range_s), 0.0, True)
    with pytest.raises(tr.Infeasible, match='do not overlap and no intermediate centre') as err:
        tr.connect(robot, state, target, 0.5 * sum(range_f), OPTIONS)
    numbers = _numbers(str(err.value))
    for value in (range_s[0], range_s[1], range_f[0], range_f[1]):
        assert any(abs(n - value) < 1e-3 * value for n in numbers), (value, numbers)


def test_segment_defaults_follow_options():
    """Segments carry the options' motion laws; an unknown mode or margin is rejected."""
    robot, circle = _fig2()
    rest = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 0.0, 0.0, False)
    septic = tr.Options(law='septic', frequency_law='quintic')
    segment = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, septic)
    assert isinstance(segment, Segment) and segment.law == 'septic'
    assert _dense(robot, segment)[0] >= 0.0
    quintic = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS)
    assert segment.report['bound'] != quintic.report['bound']
    for bad in ({'mode': 'fast'}, {'margin': -0.1}, {'margin': math.nan}):
        with pytest.raises(ValueError):
            tr.Options(**bad)


@pytest.mark.parametrize('kind', KINDS)
def test_sweep_is_the_batched_early_exit_solve(kind):
    """Sweep gives at once, per duration, the slack of margins(early_exit=True) to the limits."""
    rng = np.random.default_rng(31 + KINDS.index(kind))
    case = None
    while case is None:
        case = _random_case(rng, kind, PRELOAD)
    robot, planner = case
    segment = planner()
    durations = segment.duration * np.geomspace(0.05, 4.0, 23)
    mg = robot.mass * robot.gravity
    for limits in (robot.limits, Limits(0.02 * mg, 3.0 * mg, 4.0)):
        limited = robot.with_limits(limits)
        expected = []
        for big_t in durations:
            m = margins(limited, segment.with_duration(big_t), early_exit=True)
            expected.append(min(m.tension_min - limits.tension_min,
                                limits.tension_max - m.tension_max,
                                limits.cable_speed_max - m.speed_max))
        got = Sweep(limited, segment)(durations)
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * mg)


def test_margins_at_solves_several_durations_as_margins_does():
    """margins_at gives, per duration, exactly margins of the segment with that duration."""
    rng = np.random.default_rng(47)
    case = None
    while case is None:
        case = _random_case(rng, 'frequency_up', PRELOAD)
    robot, planner = case
    segment = planner()
    mg = robot.mass * robot.gravity
    durations = segment.duration * np.array([1.0, 0.6, 2.5])
    for limits in (robot.limits, Limits(0.02 * mg, 3.0 * mg, 4.0)):
        limited = robot.with_limits(limits)
        together = margins_at(limited, segment, durations)
        for big_t, m in zip(durations, together):
            assert m == margins(limited, segment.with_duration(big_t))
