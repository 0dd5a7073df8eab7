"""The generator's ROS-free logic: requests, pending segments, verdicts, unchanged motion."""

import math

from cspr_dynamic_traj.core import Robot
from cspr_dynamic_traj.core.errors import InvalidInput
from cspr_dynamic_traj.core.plain import plain_data
from cspr_dynamic_traj.core.segments import Segment
from cspr_dynamic_traj.core.transitions import Options, periodic_range
from cspr_dynamic_traj.generator import Generator, request_from_values
from cspr_dynamic_traj.requests import robot_from_file
import numpy as np
import pytest
import yaml

ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6]}


@pytest.fixture
def gen():
    robot = robot_from_file('config/lab_robot.yaml')
    return Generator(robot, Options(), [0.0, 0.0, 1.5], lead=0.004)


def _future(gen, t0, t1):
    return gen.sample(np.linspace(t0, t1, 500))


def test_check_never_moves(gen):
    """A check answers with the range and leaves the plan as it was."""
    before = list(gen.plan.segments)
    verdict = gen.check(request_from_values({**ELLIPSE, 'omega': 2.6}))
    assert verdict.success and 'range [1.2743, 3.1890] rad/s' in verdict.summary
    assert gen.plan.segments == before
    assert 'omega_min' in verdict.message


def test_start_then_requests_in_order(gen):
    """start, then change_frequency during the ramp starts exactly at the ramp's end."""
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0).success
    ramp = gen.plan.segments[1]
    assert ramp.kind == 'start'
    verdict = gen.handle('change_frequency', request_from_values({'omega': 2.2}), 0.5)
    assert verdict.success, verdict.summary
    change = gen.plan.segments[2]
    assert change.kind == 'change_frequency' and change.t_start == pytest.approx(ramp.t_end)
    # a second request while one is pending is refused, and changes nothing
    before = list(gen.plan.segments)
    refused = gen.handle('rescale', request_from_values({'factor': 0.8}), 0.6)
    assert not refused.success and 'already pending' in refused.summary
    assert gen.plan.segments == before
    # stop replaces the pending request and starts at the end of the running segment
    assert gen.handle('stop', request_from_values({}), 0.7).success
    kinds = [s.kind for s in gen.plan.segments]
    assert kinds == ['rest', 'start', 'stop', 'rest']
    end = gen.plan.segments[-1]
    sample = gen.sample([end.t_start + 1.0])
    np.testing.assert_allclose(sample.p[0], ELLIPSE['center'], atol=1e-12)
    np.testing.assert_allclose(sample.v[0], 0.0, atol=1e-12)


def test_rejected_requests_leave_motion_unchanged(gen):
    """Infeasible or malformed requests: rejected with a reason, future setpoints identical."""
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    t_end = gen.plan.segments[1].t_end
    reference = _future(gen, 0.0, t_end + 10.0)
    cases = [
        ('change_frequency', {'omega': 3.5}, 'outside the admissible range'),
        ('rescale', {'factor': 3.0}, 'infeasible'),
        ('move_center', {'center': [3.0, 3.0, 1.5]}, 'infeasible'),
        ('start', {**ELLIPSE, 'omega': 2.6}, 'already moving'),
        ('change_frequency', {}, 'request.omega'),
        ('bogus', {}, 'unknown kind'),
    ]
    for kind, values, needle in cases:
        verdict = gen.handle(kind, request_from_values(values), t_end + 1.0)
        assert not verdict.success, kind
        assert needle in verdict.summary, (kind, verdict.summary)
        after = _future(gen, 0.0, t_end + 10.0)
        np.testing.assert_array_equal(after.p, reference.p)
        np.testing.assert_array_equal(after.tau, reference.tau)


def test_requests_at_rest(gen):
    """change_frequency at rest, stop at rest and start without an ellipse are refused."""
    for kind, needle in (('change_frequency', 'at rest'), ('stop', 'already at rest'),
                         ('start', 'no ellipse')):
        verdict = gen.handle(kind, request_from_values({'omega': 2.0}), 0.0)
        assert not verdict.success and needle in verdict.summary


def test_start_elsewhere_repositions_first(gen):
    """A start centred away from the rest point moves there at rest first (verified)."""
    request = {**ELLIPSE, 'center': [0.2, 0.1, 1.4], 'omega': 2.4}
    verdict = gen.handle('start', request_from_values(request), 0.0)
    assert verdict.success, verdict.summary
    kinds = [s.kind for s in gen.plan.segments]
    assert kinds[:3] == ['rest', 'move_center', 'start']
    move = gen.plan.segments[1]
    assert move.report['min_tension'] >= gen.robot.limits.tension_min


@pytest.mark.parametrize('values, field', [
    ({'center': [0.0, math.nan, 1.0], 'amplitude': [1, 1, 1]}, 'center'),
    ({'center': [0.0, 0.0], 'amplitude': [1, 1, 1]}, 'center'),
    ({'omega': -1.0}, 'request.omega'),
    ({'omega': math.inf}, 'request.omega'),
    ({'factor': 'x'}, 'request.factor'),
    ({'duration': -2.0}, 'request.duration'),
    ({'omega': 2e4}, 'request.omega: got 20000 rad/s, above the physical bound'),
    ({'omega': '2.6'}, "request.omega: got '2.6'"),
])
def test_bad_request_values(values, field):
    """Malformed request values raise InvalidInput naming the field."""
    with pytest.raises(InvalidInput, match=field):
        request_from_values(values)


def test_setpoints_continuous_across_accepted_requests(gen):
    """Position, velocity and acceleration continuous across every accepted change."""
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    t = gen.plan.segments[1].t_end + 0.3
    gen.handle('change_frequency', request_from_values({'omega': 2.2}), t)
    t = gen.plan.segments[-1].t_start + 1.0
    gen.handle('move_center', request_from_values({'center': [0.05, -0.05, 1.45]}), t)
    t = gen.plan.segments[-1].t_start + 1.0
    gen.handle('stop', request_from_values({}), t)
    for segment in gen.plan.segments[1:]:
        a = gen.sample([segment.t_start - 1e-9, segment.t_start + 1e-9])
        assert np.abs(a.p[1] - a.p[0]).max() < 1e-7
        assert np.abs(a.v[1] - a.v[0]).max() < 1e-6
        assert np.abs(a.a[1] - a.a[0]).max() < 1e-5


def test_status_round_trip_at_the_node_defaults():
    """The node's defaults (Fig. 2 robot, Options()): every status segment rebuilds exactly."""
    anchors = np.array([[2.0, 1.0, 0.0], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.0]])
    robot = Robot(anchors, 1.0, 9.81)  # as declare_robot_parameters builds it by default
    rest = anchors.mean(axis=0) - [0.0, 0.0, 1.0]  # the default rest_position
    gen = Generator(robot, Options(), rest, lead=0.1)
    circle = {'center': rest.tolist(), 'semi_axes': [0.3, 0.3], 'normal': [0.0, 0.0, 1.0]}
    lo, hi, _ = periodic_range(robot, _vectors(request_from_values(circle).ellipse))
    requests = [('start', {**circle, 'omega': 0.5 * (lo + hi)}),
                ('change_frequency', {'omega': lo + 0.7 * (hi - lo)}),
                ('rescale', {'factor': 0.9}), ('move_center', {'center': (rest + 0.05).tolist()}),
                ('stop', {})]
    for kind, values in requests:
        now = gen.plan.segments[-1].t_start + 0.2  # while the last hold (or rest) runs
        verdict = gen.handle(kind, request_from_values(values), now)
        assert verdict.success, verdict.summary
    status = gen.status(0.0)
    text = yaml.safe_dump(plain_data(status), sort_keys=False, default_flow_style=None)
    data = yaml.safe_load(text)
    rebuilt = [Segment.from_dict(d) for d in [data['active']] + data['pending']]
    assert [s.kind for s in rebuilt] == [s.kind for s in gen.plan.segments]
    for again, segment in zip(rebuilt, gen.plan.segments):
        assert again.law == segment.law == 'quintic'
        assert again.frequency_law == segment.frequency_law == 'quintic'
        if math.isfinite(segment.duration):
            t = segment.t_start + np.linspace(0.0, segment.duration, 50)
            for x, y in zip(again.at(t), segment.at(t)):
                np.testing.assert_array_equal(x, y)
        assert again.to_dict() == segment.to_dict()


def _vectors(ellipse):
    from cspr_dynamic_traj.core import coefficients as co
    return co.EllipseVectors(ellipse.center, tuple(ellipse.p_dc), tuple(ellipse.p_ds))


def test_margins_in_the_verdict():
    """An accepted request says the margin it held; the report has its window and margin."""
    robot = robot_from_file('config/lab_robot.yaml')
    gen = Generator(robot, Options(tension_margin=0.5), [0.0, 0.0, 1.5], lead=0.004)
    verdict = gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.26}), 0.0)
    assert verdict.success and 'margin held 0.5' in verdict.summary
    ramp = verdict.report['segments'][0]
    assert ramp['margin_required'] == 0.5 and ramp['margin_held'] >= 0.5
    assert ramp['window'] == pytest.approx([ramp['duration'], 1.1 * ramp['duration']])
    assert ramp['bound'] is not None  # the preload certificate exists on the lab robot
    assert robot.limits.accel_max == 20.0 and ramp['max_accel'] <= 20.0


def _assert_c2(plan, t0, t1):
    """Position, velocity, acceleration continuous at every segment start in (t0, t1)."""
    for segment in plan.segments[1:]:
        if not t0 < segment.t_start < t1:
            continue
        a = plan.sample([segment.t_start - 1e-9, segment.t_start + 1e-9])
        assert np.abs(a.p[1] - a.p[0]).max() < 1e-7
        assert np.abs(a.v[1] - a.v[0]).max() < 1e-6
        assert np.abs(a.a[1] - a.a[0]).max() < 1e-5


def test_every_instant_of_an_accepted_motion_has_a_verified_stop(gen):
    """At any time of start, hold, frequency change, hold: a stop tail to rest, C2, taut."""
    from cspr_dynamic_traj.stops import STOP_PHASES
    verdict = gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    assert verdict.report['stops_verified'] == {'transition_ends': 1, 'hold_phases': 36}
    t = gen.plan.segments[-1].t_start + 1.3
    assert gen.handle('change_frequency', request_from_values({'omega': 2.2}), t).success
    limit = gen.robot.limits.tension_min
    for t in np.linspace(0.0, gen.plan.segments[-1].t_start + 8.0, 41):
        tail = gen.stop_tail(t)
        plan = tail.plan
        k = gen.plan.index_at(t)
        running = gen.plan.segments[k]
        assert tail.moving == (running.kind != 'rest')
        assert plan.at_rest and plan.open_ended
        if running.kind == 'hold':
            period = 2 * math.pi / running.omega0
            assert t <= tail.stop_at <= t + period / STOP_PHASES + 1e-9
        elif running.kind != 'rest':
            assert tail.stop_at == running.t_end
        # the tail is the plan up to the stop, then a verified stop to rest
        ahead = np.linspace(0.0, t, 50)
        np.testing.assert_array_equal(plan.sample(ahead).p, gen.plan.sample(ahead).p)
        stops = [s for s in plan.segments if s.t_start >= tail.stop_at - 1e-12]
        if running.kind != 'rest':
            assert stops[0].kind == 'stop' and stops[-1].kind == 'rest'
            assert all(s.report['min_tension'] >= limit for s in stops[:-1])
            dense = plan.sample(np.linspace(tail.stop_at, plan.end_time, 2000))
            assert dense.tau.min() >= limit - 1e-6
        _assert_c2(plan, 0.0, plan.end_time + 1.0)
        np.testing.assert_allclose(plan.sample([plan.end_time + 1.0]).v[0], 0.0, atol=1e-12)


def test_a_stop_request_is_the_stop_tail_of_its_start_time(gen):
    """The same code path: a stop requested at t starts where the tail for t + lead does."""
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    for now in (0.7, gen.plan.segments[-1].t_start + 0.9, gen.plan.segments[-1].t_start + 5.3):
        tail = gen.stop_tail(now + gen.lead)
        trial = gen.propose('stop', request_from_values({}), now)
        assert trial.verdict.success, trial.verdict.summary
        assert trial.start == tail.stop_at
        times = np.linspace(now, tail.plan.end_time + 1.0, 3000)
        np.testing.assert_array_equal(trial.plan.sample(times).p, tail.plan.sample(times).p)
        assert gen.plan is trial.base  # proposing changed nothing


def test_stops_of_later_revolutions_are_the_first_revolution_shifted(gen):
    """A stop 100 periods into the hold equals one planned there from scratch."""
    from cspr_dynamic_traj.core.transitions import end_state, stop_segments
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    hold = gen.plan.segments[-1]
    t = hold.t_start + 100 * 2 * math.pi / hold.omega0 + 0.4
    tail = gen.stop_tail(t)
    fresh = stop_segments(gen.robot, end_state(hold.with_duration(tail.stop_at - hold.t_start)),
                          gen.options)
    used = [s for s in tail.plan.segments if s.kind == 'stop']
    assert len(used) == len(fresh)
    for a, b in zip(used, fresh):
        assert a.t_start == pytest.approx(b.t_start, abs=1e-9)
        assert a.duration == b.duration
        local = np.linspace(0.0, a.duration, 200)
        np.testing.assert_allclose(a.local(local).p, b.local(local).p, atol=1e-9)


def _no_stop_where(monkeypatch, infeasible):
    """Make core.transitions.stop_segments find no stop from the states infeasible() picks."""
    from cspr_dynamic_traj.core import transitions as tr
    real = tr.stop_segments

    def planner(robot, state, options, duration=None):
        if infeasible(state):
            raise tr.Infeasible('no duration up to 600 s keeps every cable within the limits')
        return real(robot, state, options, duration)
    monkeypatch.setattr(tr, 'stop_segments', planner)


def test_a_transition_whose_end_cannot_be_stopped_is_refused(gen, monkeypatch):
    """No stop from the end of a frequency change: refused, saying so; the motion unchanged."""
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    t = gen.plan.segments[-1].t_start + 1.0
    before, reference = list(gen.plan.segments), _future(gen, 0.0, 30.0)
    _no_stop_where(monkeypatch, lambda state: state.omega == 2.3)
    verdict = gen.handle('change_frequency', request_from_values({'omega': 2.3}), t)
    assert not verdict.success
    assert 'no feasible stop from the end of the change_frequency' in verdict.summary
    assert 'could not be stopped there is refused' in verdict.summary
    assert gen.plan.segments == before
    np.testing.assert_array_equal(_future(gen, 0.0, 30.0).p, reference.p)
    assert gen.handle('change_frequency', request_from_values({'omega': 2.4}), t).success


def test_a_hold_with_one_phase_that_cannot_be_stopped_is_refused(gen, monkeypatch):
    """No stop from the states near psi = pi (wider than a stop phase): the start is refused."""
    step = 2 * math.pi / 36

    def near_half_turn(state):
        return state.moving and abs((state.psi % (2 * math.pi)) - math.pi) < 0.51 * step
    _no_stop_where(monkeypatch, near_half_turn)
    verdict = gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    assert not verdict.success
    assert 'deg of the periodic hold at omega 2.6 rad/s' in verdict.summary, verdict.summary
    assert [s.kind for s in gen.plan.segments] == ['rest']


def test_adopting_a_tail_stops_the_plan_and_a_new_start_follows_it(gen):
    """adopt(stop_tail(t)): the plan rests at the centre after the tail; start works after."""
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    t = gen.plan.segments[-1].t_start + 2.0
    tail = gen.stop_tail(t)
    gen.adopt(tail)
    assert gen.plan is tail.plan and gen.phase(tail.stop_at + 0.01) == 'RAMP_DOWN'
    assert gen.phase(tail.plan.end_time + 0.01) == 'REST'
    refused = gen.handle('stop', request_from_values({}), tail.stop_at + 0.1)
    assert not refused.success and 'already at rest' in refused.summary
    again = gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.4}),
                       tail.plan.end_time + 0.5)
    assert again.success, again.summary
    assert gen.plan.segments[-2].t_start >= tail.plan.end_time


def test_a_request_starts_after_the_streamed_horizon(gen):
    """earliest: a request never starts before the end of the horizon already sent."""
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    t = gen.plan.segments[-1].t_start + 1.0
    verdict = gen.handle('change_frequency', request_from_values({'omega': 2.3}), t,
                         earliest=t + 0.5)
    assert verdict.success and verdict.report['starts_at'] == t + 0.5


def test_a_stop_before_a_pending_start_begins_cancels_it(gen):
    """A stop replaces a pending request, also a start not begun yet: nothing moves."""
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0,
                      earliest=1.0).success
    verdict = gen.handle('stop', request_from_values({}), 0.3)
    assert verdict.success and 'cancelled' in verdict.summary, verdict.summary
    assert [s.kind for s in gen.plan.segments] == ['rest']
    np.testing.assert_array_equal(_future(gen, 0.0, 10.0).v, 0.0)
    again = gen.handle('stop', request_from_values({}), 0.4)
    assert not again.success and 'already at rest' in again.summary


@pytest.mark.parametrize('case', ['hold', 'rest', 'after_transition', 'stop'])
def test_a_delayed_request_is_the_request_planned_later(gen, case):
    """Moved by whole periods (or, at rest, any time): the same as planning it then."""
    if case != 'rest':
        assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0).success
    hold = gen.plan.segments[-1]
    period = 2 * math.pi / hold.omega0 if case != 'rest' else 1.0
    now = {'hold': hold.t_start + 1.1, 'rest': 0.5, 'after_transition': 0.5,
           'stop': hold.t_start + 1.1}[case]
    kind, values = {'hold': ('change_frequency', {'omega': 2.3}),
                    'rest': ('start', {**ELLIPSE, 'omega': 2.6}),
                    'after_transition': ('rescale', {'factor': 0.9}),
                    'stop': ('stop', {})}[case]
    if case == 'rest':
        dt = 0.7371
    else:
        dt = 3 * period
    early = gen.propose(kind, request_from_values(values), now)
    assert early.verdict.success, early.verdict.summary
    late = gen.delayed(early, dt)
    assert late.start == pytest.approx(early.start + dt, abs=1e-12)
    # planning at the later time from the plan as it would be then gives the same motion
    # (a hair early: a stop phase computed as start + 3 periods may round past itself)
    fresh = gen.propose(kind, request_from_values(values), now,
                        earliest=early.start + dt - 1e-12)
    assert fresh.start == pytest.approx(late.start, abs=1e-9)
    times = np.linspace(0.0, late.plan.end_time + 3.0, 4000)
    a, b = late.plan.sample(times), fresh.plan.sample(times)
    np.testing.assert_allclose(a.p, b.p, atol=1e-9)
    np.testing.assert_allclose(a.tau, b.tau, rtol=1e-7)
    _assert_c2(late.plan, 0.0, late.plan.end_time + 1.0)
    # the stops verified for the request moved with it: every tail is a lookup, none planned
    gen.commit(late)
    before = dict(gen.stops._entries)
    for t in np.linspace(now, gen.plan.end_time + 2.0, 15):
        gen.stop_tail(t)
    assert gen.stops._entries.keys() == before.keys()


def test_a_request_at_the_end_of_a_transition_followed_by_another_cannot_move(gen):
    """A start state that does not last (a pending frequency change follows): None."""
    gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.6}), 0.0)
    t = gen.plan.segments[-1].t_start + 1.0
    gen.handle('change_frequency', request_from_values({'omega': 2.3}), t)
    stop = gen.propose('stop', request_from_values({}), t)  # replaces nothing: it runs
    assert stop.verdict.success
    change = gen.plan.segments[-2]
    assert stop.start == change.t_end
    assert gen.delayed(stop, 2 * math.pi / 2.3) is not None  # after it: the open hold
    period = 2 * math.pi / 2.3
    assert gen.delayed(stop, 0.37 * period) is None  # not a whole period of that hold
