"""The planners of Secs. 5-6: user durations, limits, the paper's remedies and chains."""

import math
import re

from cspr_dynamic_traj.core import connections
from cspr_dynamic_traj.core import Ellipse, InvalidInput, Limits, Robot
from cspr_dynamic_traj.core import transitions as tr
from cspr_dynamic_traj.core.segments import Segment
import numpy as np
import pytest
from reference import omega_interval
from transition_cases import dense, fig2, first_cases, KINDS, OPTIONS, random_segment, tol
from transition_cases import vectors


def _numbers(text):
    return [float(x) for x in re.findall(r'-?\d+\.?\d*(?:e-?\d+)?', text)]


@pytest.mark.parametrize('kind', ['start', 'rescale_up', 'frequency_down', 'move_center'])
def test_segment_kinematics_are_consistent(kind):
    """Velocity and acceleration of every kind are the time derivatives of its position."""
    rng = np.random.default_rng(7 + KINDS.index(kind))
    robot, segment = first_cases(rng, kind, 1)[0]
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
    start, end = segment.local(np.array([0.0])), segment.local(np.array([big_t]))
    d0 = segment.p_dc * math.sin(segment.psi0) + segment.p_ds * math.cos(segment.psi0)
    np.testing.assert_allclose(start.p[0], segment.center0 + segment.scale0 * d0, atol=1e-12)
    psi1 = end.psi[0]
    d1 = segment.p_dc * math.sin(psi1) + segment.p_ds * math.cos(psi1)
    np.testing.assert_allclose(end.p[0], segment.center1 + segment.scale1 * d1, atol=1e-12)
    assert start.psi_dot[0] == pytest.approx(segment.omega0, abs=1e-12)
    assert end.psi_dot[0] == pytest.approx(segment.omega1, abs=1e-12)


def test_user_duration_safe_unsafe_and_bound_mode():
    """A safe duration is used; an unsafe one is rejected with the cable, tension and minimum."""
    robot, circle = fig2()
    rest = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 0.0, 0.0, False)
    auto = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS)
    exact, bound = auto.report['exact'], auto.report['bound']
    safe = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS, 1.5 * exact)
    assert safe.duration == 1.5 * exact and safe.report['mode'] == 'given'
    assert safe.report['window'] is None and safe.report['margin_required'] == 0.0
    assert dense(robot, safe)[0] >= 0.0
    unsafe = 0.6 * exact
    low, cable, when, _, _, _ = dense(robot, auto.with_duration(unsafe))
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
    for tiny in (5e-324, 1e-300, 1e-3):
        with pytest.raises(tr.Infeasible, match='shorter than one control period'):
            tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS, tiny)
    by_bound = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, tr.Options('bound'))
    assert by_bound.duration == bound and by_bound.report['mode'] == 'bound'
    assert by_bound.report['window'] == pytest.approx([bound, 1.1 * bound])
    # no margin, no tolerance: the choice is the exact minimum, to the scan's step
    bare = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0,
                         tr.Options(tension_margin=0.0, duration_tolerance=0.0))
    assert exact <= bare.duration <= 1.03 * exact
    wider = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0,
                          tr.Options(tension_margin=1.0, duration_tolerance=0.3))
    assert wider.duration > auto.duration
    assert wider.report['window'] == pytest.approx([wider.duration, 1.3 * wider.duration])


def test_preload_given_duration_names_the_preload():
    """With a preload an unsafe user duration is reported against tension_min, not zero."""
    robot, circle = fig2()
    robot = robot.with_limits(Limits(tension_min=0.3))
    moving = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 2.0, 1.0, True)
    auto = tr.plan_stop(robot, moving, OPTIONS)
    exact = auto.report['exact']
    assert dense(robot, auto.with_duration(0.9 * exact))[0] < 0.3
    with pytest.raises(tr.Infeasible, match=r'< tension_min 0\.3 N'):
        tr.plan_stop(robot, moving, OPTIONS, 0.9 * exact)
    assert dense(robot, auto.with_duration(exact))[0] >= 0.3 - tol(robot)


def test_margin_is_halved_near_a_range_end():
    """A hold keeping less than tension_margin: the transition keeps half of what it keeps."""
    robot, circle = fig2()
    lo, hi, _ = tr.periodic_range(robot, vectors(circle.center, circle.p_dc, circle.p_ds))
    moving = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 0.5 * (lo + hi),
                      0.2, True)
    near = tr.plan_frequency(robot, moving, 0.995 * hi, OPTIONS)
    held = tr.held_margin(robot, tr.end_state(near))
    assert 0.0 < held < 2 * OPTIONS.tension_margin
    assert near.report['margin_required'] == pytest.approx(0.5 * held)
    assert 'the motion at its end keeps' in near.report['margin_note']
    assert dense(robot, near)[0] >= near.report['margin_required'] - tol(robot)
    mid = tr.plan_frequency(robot, moving, 0.5 * (lo + hi) * 1.05, OPTIONS)
    assert mid.report['margin_required'] == OPTIONS.tension_margin
    assert 'margin_note' not in mid.report


def _check_chain(robot, segments, state):
    """Every segment keeps its stated margin (dense solve), C2-continuous with the previous."""
    previous = None
    for segment in segments:
        assert segment.t_start == pytest.approx(state.t, abs=1e-12)
        level = robot.limits.tension_min + segment.report['margin_required']
        low = dense(robot, segment)[0]
        assert low >= level - tol(robot), (segment.kind, low, level)
        if previous is not None:
            a = previous.local(np.array([previous.duration]))
            b = segment.local(np.array([0.0]))
            for x, y in zip(a, b):
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9)
        previous = segment
        state = tr.end_state(segment)
    return state


@pytest.mark.parametrize('fraction', [0.999, 0.001])
def test_stop_at_a_range_end_goes_through_mid_range(fraction):
    """Sec. 6.1's remedy: at 0.999 omega_max (or near omega_min) a stop changes frequency first."""
    robot, circle = fig2()
    lo, hi, _ = tr.periodic_range(robot, vectors(circle.center, circle.p_dc, circle.p_ds))
    omega = fraction * hi if fraction > 0.5 else lo + fraction * (hi - lo)
    for psi in np.linspace(0.0, 2 * math.pi, 7)[:-1]:
        state = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, omega, psi,
                         True)
        segments = tr.stop_segments(robot, state, OPTIONS)
        assert [s.kind for s in segments] == ['change_frequency', 'stop']
        change, stop = segments
        assert change.omega1 == pytest.approx(0.5 * (lo + hi))
        assert 'Sec. 6.1 remedy before the stop' in change.report['reason']
        assert 'keeps only' in change.report['reason']
        assert stop.report['margin_required'] == OPTIONS.tension_margin
        end = _check_chain(robot, segments, state)
        assert not end.moving
        np.testing.assert_allclose(end.center, circle.center, atol=1e-12)


def test_stop_mid_range_is_one_ramp_down():
    """Away from the range ends the stop is the direct ramp-down."""
    robot, circle = fig2()
    state = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 2.0, 0.7, True)
    segments = tr.stop_segments(robot, state, OPTIONS)
    assert [s.kind for s in segments] == ['stop'] and 'reason' not in segments[0].report
    assert tr.stop_segments(robot, state, OPTIONS, 4.0)[0].duration == 4.0


def test_rescale_at_a_range_end_goes_through_mid_range():
    """A rescale at 0.999 omega_max: to mid-range, rescale, back to the same omega."""
    robot, circle = fig2()
    ev = vectors(circle.center, circle.p_dc, circle.p_ds)
    lo, hi, _ = tr.periodic_range(robot, ev)
    omega = 0.999 * hi
    state = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, omega, 0.4, True)
    segments = tr.rescale_segments(robot, state, 0.9, OPTIONS)
    assert [s.kind for s in segments] == ['change_frequency', 'rescale', 'change_frequency']
    assert 'Sec. 6.1 remedy before the rescale' in segments[0].report['reason']
    end = _check_chain(robot, segments, state)
    assert end.omega == omega
    np.testing.assert_allclose(end.p_dc, 0.9 * circle.p_dc, atol=1e-12)


def test_connect_three_steps():
    """Connect with omega outside the overlap or another target omega in three steps."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    start = _horizontal([-1, 1, -2], 1.2)
    target = np.array([-1.0, 1.0, -3.0])
    lo_f, hi_f, _ = tr.periodic_range(robot, vectors(target, start.p_dc, start.p_ds))
    lo_s, hi_s, _ = tr.periodic_range(robot, vectors(start.center, start.p_dc, start.p_ds))
    overlap = (max(lo_s, lo_f), min(hi_s, hi_f))
    assert overlap[0] < overlap[1] < 2.6
    for omega_s, omega_f in ((2.6, 2.0), (2.0, 1.5), (1.8, 1.8)):
        state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds, omega_s, 0.4,
                         True)
        segments = connections.connect(robot, state, target, omega_f, OPTIONS)
        kinds = [s.kind for s in segments]
        assert kinds == ['change_frequency', 'move_center', 'change_frequency'], kinds
        shift = segments[1]
        assert shift.omega0 == shift.omega1 == pytest.approx(0.5 * sum(overlap), rel=1e-12)
        end = _check_chain(robot, segments, state)
        np.testing.assert_allclose(end.center, target, atol=1e-12)
        assert end.omega == omega_f and end.moving
    state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds, 2.6, 0.0, True)
    with pytest.raises(tr.Infeasible, match=r'omega 2\.6 rad/s is outside the admissible '
                       rf'range \[{lo_f:.4g}, {hi_f:.4g}\] rad/s of the target ellipse'):
        connections.connect(robot, state, target, 2.6, OPTIONS)


def _horizontal(center, radius):
    return Ellipse.from_geometric(center, [radius, radius], normal=[0, 0, 1])


def _overlaps(a, b):
    return max(a[0], b[0]) <= min(a[1], b[1])


def _reference_range(robot, center, ellipse):
    w_lo, w_hi = omega_interval(robot.anchors, robot.mass, robot.gravity, center,
                                ellipse.amplitude, ellipse.phase)
    return math.sqrt(max(w_lo, 0.0)), math.sqrt(w_hi)


@pytest.mark.parametrize('radius, depth, hops', [(1.2, -8.0, 2), (2.4, -12.0, 3),
                                                 (1.2, -20.0, 2)])
def test_long_shift_through_a_chain(radius, depth, hops):
    """Ranges without overlap: a chain along the line, consecutive ranges overlapping."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    start = _horizontal([-1, 1, -1], radius)
    target = np.array([-1.0, 1.0, depth])
    range_s = _reference_range(robot, start.center, start)
    range_f = _reference_range(robot, target, start)
    assert not _overlaps(range_s, range_f), (range_s, range_f)
    state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds, 0.5 * sum(range_s),
                     0.0, True)
    segments = connections.connect(robot, state, target, 0.5 * sum(range_f), OPTIONS)
    shifts = [s for s in segments if s.kind == 'move_center']
    assert len(shifts) >= hops
    # every step shifts at a common omega of its two ellipses (independent ranges)
    for shift in shifts:
        before = _reference_range(robot, shift.center0, start)
        after = _reference_range(robot, shift.center1, start)
        assert before[0] <= shift.omega0 <= before[1] and after[0] <= shift.omega0 <= after[1]
        np.testing.assert_allclose(np.cross(shift.center1 - start.center,
                                            target - start.center), 0.0, atol=1e-9)
    # each step goes as far as the overlap rule allows: a bit further it does not hold
    for shift in shifts[:-1]:
        here = tr.periodic_range(robot, vectors(shift.center0, start.p_dc, start.p_ds))[:2]
        further = shift.center1 + 0.02 * (target - shift.center1)
        there = tr.periodic_range(robot, vectors(further, start.p_dc, start.p_ds))[:2]
        width = min(here[1], there[1]) - max(here[0], there[0])
        assert width < connections.HOP_OVERLAP * min(here[1] - here[0], there[1] - there[0])
    end = _check_chain(robot, segments, state)
    np.testing.assert_allclose(end.center, target, atol=1e-12)


def test_chain_refused_with_the_distance_one_step_covers(monkeypatch):
    """A chain that cannot reach is refused, saying how far one step goes."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    start = _horizontal([-1, 1, -1], 2.4)
    target = np.array([-1.0, 1.0, -12.0])
    range_s = tr.periodic_range(robot, vectors(start.center, start.p_dc, start.p_ds))[:2]
    range_f = tr.periodic_range(robot, vectors(target, start.p_dc, start.p_ds))[:2]
    state = tr.State(0.0, np.array(start.center), start.p_dc, start.p_ds, 0.5 * sum(range_s),
                     0.0, True)
    # fewer steps allowed than the five this shift takes
    monkeypatch.setattr(connections, 'MAX_HOPS', 2)
    with pytest.raises(tr.Infeasible, match=r'a chain of 2 intermediate ellipses reaches only '
                       r'\S+ m of the 11 m .* one step covers \S+ to \S+ m') as err:
        connections.connect(robot, state, target, 0.5 * sum(range_f), OPTIONS)
    text = str(err.value)
    covered = float(re.search(r'reaches only (\S+) m', text).group(1))
    short, long_ = (float(x) for x in re.search(r'covers (\S+) to (\S+) m', text).groups())
    assert 0.0 < short <= long_ and covered == pytest.approx(short + long_, rel=1e-3)
    # no overlap is ever enough: the first step covers nothing, and the message says so
    monkeypatch.setattr(connections, 'MAX_HOPS', 16)
    monkeypatch.setattr(connections, 'HOP_OVERLAP', 2.0)
    with pytest.raises(tr.Infeasible, match=r'one step from \[-1\.0, 1\.0, -1\.0\] \(range '
                       r'\[\S+, \S+\] rad/s\) covers 0 m of the 11 m left'):
        connections.connect(robot, state, target, 0.5 * sum(range_f), OPTIONS)


@pytest.mark.parametrize('kind', KINDS)
def test_no_plan_exceeds_accel_max_or_tension_max(kind):
    """Tight accel_max and tension_max: every accepted transition stays within both."""
    rng = np.random.default_rng(400 + KINDS.index(kind))
    accepted = 0
    for _ in range(12):
        limits = {'accel_max': float(rng.uniform(4.0, 10.0)),
                  'tension_max': float(rng.uniform(0.8, 1.5))}
        case = random_segment(rng, kind, limits=limits)
        if case is None:
            continue
        robot, segment = case
        accepted += 1
        low, _, _, high, accel, _ = dense(robot, segment)
        assert high <= robot.limits.tension_max * (1 + 1e-9), (kind, high)
        assert accel <= robot.limits.accel_max * (1 + 1e-9), (kind, accel)
        assert low >= robot.limits.tension_min + segment.report['margin_required'] - tol(robot)
    assert accepted >= 3


def test_segment_defaults_follow_options():
    """Segments carry the options' motion laws; bad options are refused naming the key."""
    robot, circle = fig2()
    rest = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 0.0, 0.0, False)
    septic = tr.Options(law='septic', frequency_law='lspb')
    segment = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, septic)
    assert isinstance(segment, Segment) and segment.law == 'septic'
    assert segment.frequency_law == 'lspb'
    assert dense(robot, segment)[0] >= 0.0
    quintic = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, 2.0, OPTIONS)
    assert segment.report['bound'] != quintic.report['bound']
    assert OPTIONS.law == OPTIONS.frequency_law == 'quintic'
    for bad, field in (({'mode': 'fast'}, 'duration_mode'), ({'tension_margin': -0.1},
                       'tension_margin'), ({'tension_margin': math.nan}, 'tension_margin'),
                       ({'tension_margin': '2'}, 'tension_margin'),
                       ({'duration_tolerance': 1.5}, 'duration_tolerance'),
                       ({'duration_tolerance': True}, 'duration_tolerance'),
                       ({'law': 'lspb'}, 'motion_law'), ({'frequency_law': 3}, 'frequency_law'),
                       ({'control_period': 2.0}, 'control_rate')):
        with pytest.raises(InvalidInput, match=field):
            tr.Options(**bad)
