"""Plans: C2 timelines of mixed random sequences, rest at the end, all-or-nothing requests."""

import math

from cspr_dynamic_traj.core import Ellipse, Limits, Robot
from cspr_dynamic_traj.core import transitions as tr
from cspr_dynamic_traj.core.errors import InvalidInput
from cspr_dynamic_traj.core.plan import parse_step, Plan, plan_sequence, plan_step
import numpy as np
import pytest
from reference import random_center, random_robot, solve_tensions

FIG2_ANCHORS = [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]
FIG2_STEPS = [{'start': {}}, {'hold': {'periods': 3}}, {'change_frequency': {'omega': 2.5}},
              {'rescale': {'factor': 1.2}}, {'move_center': {'center': [-0.8, 1.1, -2.1]}},
              {'stop': {}}]


def _fig2():
    robot = Robot(FIG2_ANCHORS, 1.0, 9.81)
    circle = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    return robot, circle


def _dense_min(robot, segment, n=20000):
    kin = segment.local(np.linspace(0.0, segment.duration, n))
    return float(solve_tensions(robot.anchors, robot.mass, robot.gravity, kin.p, kin.a).min())


def _vectors(center, state):
    return state.ellipse_vectors(np.asarray(center, dtype=float))


def _pick(rng, plan, ellipse, home):
    """Pick a random next step from the plan's end state: (kind, params) or None."""
    state = plan.end_state()
    robot = plan.robot
    lo, hi, _ = tr.periodic_range(robot, state.ellipse_vectors())
    at_home = np.allclose(state.center, home)
    choice = rng.choice(['hold', 'change_frequency', 'rescale', 'move_center', 'stop'],
                        p=[0.2, 0.25, 0.2, 0.25, 0.1])
    if choice == 'hold':
        return 'hold', ({'periods': float(rng.uniform(0.3, 1.5))} if rng.uniform() < 0.5
                        else {'duration': float(rng.uniform(0.2, 2.0))})
    if choice == 'change_frequency':
        return 'change_frequency', {'omega': lo + float(rng.uniform(0.1, 0.9)) * (hi - lo)}
    if choice == 'rescale':
        factor = float(rng.uniform(0.75, 1.25))
        vectors = state.ellipse_vectors()._replace(
            p_dc=tuple(factor * x for x in state.p_dc), p_ds=tuple(factor * x for x in state.p_ds))
        low, high, _ = tr.periodic_range(robot, vectors)
        if low is None or not low <= state.omega <= high:
            return None
        return 'rescale', {'factor': factor}
    if choice == 'move_center':
        target = np.array(home) if not at_home else state.center + rng.normal(0.0, 0.2, 3)
        low, high, _ = tr.periodic_range(robot, _vectors(target, state))
        if low is None:
            return None
        params = {'center': target}
        if rng.uniform() < 0.4:
            params['omega'] = low + float(rng.uniform(0.2, 0.8)) * (high - low)
        elif not low <= state.omega <= high:
            return None
        return 'move_center', params
    if at_home:
        return 'stop', {}
    return None


def _random_sequence(rng, count):
    """Draw a robot and ellipse and plan about count random steps, one by one."""
    while True:
        anchors, mass, gravity = random_robot(rng)
        anchors = anchors[rng.permutation(3)]
        preload = float(rng.choice([0.0, 0.02])) * mass * gravity
        robot = Robot(anchors, mass, gravity, Limits(tension_min=preload))
        ellipse = Ellipse(random_center(rng, anchors, (1.2, 3.0)), rng.uniform(0.1, 0.5, 3),
                          rng.uniform(-math.pi, math.pi, 3))
        state = tr.State(0.0, np.array(ellipse.center), ellipse.p_dc, ellipse.p_ds, 0.0, 0.0,
                         False)
        lo, hi, _ = tr.periodic_range(robot, state.ellipse_vectors())
        if lo is not None and hi > lo:
            break
    omega = lo + float(rng.uniform(0.3, 0.7)) * (hi - lo)
    plan = Plan(robot, ellipse.center)
    steps = []
    while len(steps) < count:
        if plan.at_rest:
            kind, params = 'start', {}
        else:
            picked = _pick(rng, plan, ellipse, ellipse.center)
            if picked is None:
                continue
            kind, params = picked
        try:
            segments = plan_step(plan, kind, params, ellipse, omega)
        except tr.Infeasible:
            continue
        plan.append(segments, open_end=False)
        steps.append({kind: {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                             for k, v in params.items()}})
    if not plan.at_rest:
        plan.append([tr.plan_stop(robot, plan.end_state(), plan.options)], open_end=False)
        steps.append({'stop': {}})
    plan.append([], open_end=True)
    return robot, ellipse, omega, steps, plan


def _assert_c2(plan):
    """
    One-sided limits agree at every boundary: p, v, a and psi, and psi_dot while moving.

    At rest the phase rate is that of a zero-size ellipse: a start ramps the size up from
    zero at constant omega (eq. 32), so psi_dot may jump there without moving anything.
    """
    for left, right in zip(plan.segments[:-1], plan.segments[1:]):
        assert right.t_start == pytest.approx(left.t_end, abs=1e-12)
        a = left.local(np.array([left.duration]))
        b = right.local(np.array([0.0]))
        for name, x, y in zip(a._fields, a, b):
            if name == 'psi_dot' and left.scale1 == 0.0:
                continue
            scale = max(1.0, float(np.abs(x).max()))
            assert np.abs(x - y).max() <= 1e-9 * scale, (left.kind, right.kind, name, x, y)
        # the plan evaluates to the same values on both sides of the boundary
        t = right.t_start
        near = plan.sample(np.array([t - 1e-9, t, t + 1e-9]))
        assert np.abs(near.p[0] - near.p[2]).max() < 1e-6
        assert np.abs(near.v[0] - near.v[2]).max() < 1e-4


def test_long_random_sequences_are_c2_and_verified():
    """Mixed random sequences: C2 everywhere, every segment feasible, rest at the centre."""
    rng = np.random.default_rng(33)
    kinds = set()
    for _ in range(3):
        robot, ellipse, omega, steps, plan = _random_sequence(rng, 14)
        kinds.update(s.kind for s in plan.segments)
        _assert_c2(plan)
        level = robot.limits.tension_min
        for segment in plan.segments[:-1]:
            if segment.duration > 0.0:
                low = _dense_min(robot, segment, 8000)
                assert low >= level - 1e-8 * robot.mass * robot.gravity, (segment.kind, low)
        # after the final stop: at rest at the centre where it stopped, forever
        last_stop = [s for s in plan.segments if s.kind == 'stop'][-1]
        assert plan.segments[-1].kind == 'rest' and math.isinf(plan.segments[-1].duration)
        after = plan.sample(plan.end_time + np.array([0.0, 0.5, 30.0]))
        np.testing.assert_allclose(after.p, np.tile(last_stop.center1, (3, 1)), atol=1e-12)
        assert np.abs(after.v).max() <= 1e-12 and np.abs(after.a).max() <= 1e-12
        np.testing.assert_allclose(after.tau[0], robot.static_tensions(last_stop.center1),
                                   rtol=1e-9)
        # the same steps through plan_sequence give the same timeline
        again = plan_sequence(robot, ellipse, omega, steps)
        assert [s.kind for s in again.segments] == [s.kind for s in plan.segments]
        np.testing.assert_allclose([s.t_start for s in again.segments],
                                   [s.t_start for s in plan.segments], rtol=1e-12)
    assert kinds >= {'rest', 'start', 'hold', 'change_frequency', 'rescale', 'move_center',
                     'stop'}, kinds


def test_fig2_sequence_and_sampling():
    """The issue's Fig. 2 sequence: segments in order, sampling and indices, C2, rest."""
    robot, circle = _fig2()
    plan = plan_sequence(robot, circle, 2.0, FIG2_STEPS)
    kinds = [s.kind for s in plan.segments]
    assert kinds == ['rest', 'start', 'hold', 'change_frequency', 'rescale', 'move_center',
                     'stop', 'rest']
    assert plan.segments[0].duration == 0.0 and plan.at_rest and plan.open_ended
    _assert_c2(plan)
    hold = plan.segments[2]
    assert hold.duration == pytest.approx(3 * 2 * math.pi / 2.0, rel=1e-12)
    t = np.linspace(-1.0, plan.end_time + 1.0, 5001)
    sample = plan.sample(t)
    for k, segment in enumerate(plan.segments):
        inside = (t >= segment.t_start) & (t < segment.t_end)
        if k and segment.duration > 0:
            assert np.all(sample.index[inside] == k)
    assert sample.index[0] == 0
    tau = solve_tensions(robot.anchors, 1.0, 9.81, sample.p, sample.a)
    np.testing.assert_allclose(sample.tau, tau, rtol=1e-9, atol=1e-9)
    assert tau.min() >= -1e-8
    np.testing.assert_allclose(sample.rho, np.linalg.norm(sample.p[:, None] - robot.anchors,
                                                          axis=2), rtol=1e-12)
    np.testing.assert_allclose(sample.p[-1], [-0.8, 1.1, -2.1], atol=1e-12)
    # a plan in mode bound uses the bound of every transition
    bounded = plan_sequence(robot, circle, 2.0, FIG2_STEPS, tr.Options(mode='bound'))
    for segment in bounded.segments:
        if segment.report.get('bound') is not None:
            assert segment.duration == segment.report['bound']
            assert segment.report['mode'] == 'bound'


def test_user_durations_in_a_sequence():
    """A safe user duration is used as given; an unsafe one names cable, tension, minimum."""
    robot, circle = _fig2()
    auto = plan_sequence(robot, circle, 2.0, [{'start': {}}])
    exact = auto.segments[1].report['exact']
    plan = plan_sequence(robot, circle, 2.0, [{'start': {'duration': 4.0}},
                                              {'stop': {'duration': 6.0}}])
    assert [s.duration for s in plan.segments[1:3]] == [4.0, 6.0]
    assert all(s.report['mode'] == 'given' for s in plan.segments[1:3])
    assert min(_dense_min(robot, s) for s in plan.segments[1:3]) >= 0.0
    with pytest.raises(tr.Infeasible) as err:
        plan_sequence(robot, circle, 2.0, [{'start': {}}, {'hold': {'periods': 1}},
                                           {'stop': {'duration': 0.5}}])
    message = str(err.value)
    assert message.startswith('step 3 (stop): stop: duration 0.5 s is unsafe: cable ')
    assert 'tension falls to -' in message and 'the exact minimum is ' in message
    with pytest.raises(tr.Infeasible, match=f'the exact minimum is {exact:.4g} s'):
        plan_sequence(robot, circle, 2.0, [{'start': {'duration': 0.5 * exact}}])


def test_move_center_three_steps_and_intermediate_in_a_sequence():
    """move_center with another omega, and across non-overlapping ranges: verified, C2."""
    robot = Robot(FIG2_ANCHORS, 1.0, 9.81)
    shallow = Ellipse.from_geometric([-1, 1, -1], [1.2, 1.2], normal=[0, 0, 1])
    # 1 m -> 1.5 m deep at another omega: three steps; 1.5 m -> 8 m deep: the ranges
    # [1.58, 3.25] and [0.68, 1.41] rad/s do not overlap, so via an intermediate centre
    plan = plan_sequence(robot, shallow, 2.9, [
        {'start': {}}, {'move_center': {'center': [-1, 1, -1.5], 'omega': 2.5}},
        {'move_center': {'center': [-1, 1, -8], 'omega': 1.0}}, {'stop': {}}])
    kinds = [s.kind for s in plan.segments]
    assert kinds.count('move_center') == 3 and kinds[-2:] == ['stop', 'rest'], kinds
    _assert_c2(plan)
    for segment in plan.segments[1:-1]:
        assert _dense_min(robot, segment) >= -1e-8, segment.kind
    np.testing.assert_allclose(plan.sample(plan.end_time + 1.0).p[0], [-1, 1, -8], atol=1e-12)
    stop = plan.segments[-2]
    assert stop.omega0 == 1.0


FIG2_BAD = [
    ([{'start': {'omega': 3.1}}], tr.Infeasible,
     'omega 3.1 rad/s is outside the admissible range [1.366, 2.713] rad/s of the target'),
    ([{'start': {}}, {'change_frequency': {'omega': 3.1}}], tr.Infeasible,
     'step 2 (change_frequency): omega 3.1 rad/s is outside the admissible range [1.366, '
     '2.713] rad/s of the ellipse'),
    ([{'start': {}}, {'rescale': {'factor': 3.0}}], tr.Infeasible,
     'the ellipse scaled by 3 is infeasible: the ellipse reaches 0.151411 m above the anchor'),
    ([{'start': {}}, {'move_center': {'center': [5, 5, -2]}}], tr.Infeasible,
     'the ellipse about [5.0, 5.0, -2.0] is infeasible: the centre projects 4.9923 m outside'),
    # malformed as a sequence: found before anything is planned
    ([{'hold': {'periods': 1}}], InvalidInput,
     'sequence[1].hold: the robot is at rest (accepted: a start first'),
    ([{'stop': {}}], InvalidInput, 'sequence[1].stop: the robot is at rest'),
    ([{'start': {}}, {'start': {}}], InvalidInput,
     'sequence[2].start: the robot is already moving (since sequence[1])'),
    ([{'start': {}}, {'stop': {}}, {'stop': {}}], InvalidInput,
     'sequence[3].stop: the robot is at rest (since sequence[2])'),
    ([{'start': {}}, {'move_center': {'center': [-0.8, 1.1, -2.1]}}, {'stop': {}},
      {'start': {}}], InvalidInput,
     'sequence[4].start: the robot rests at [-0.8, 1.1, -2.1] (since sequence[3])'),
    ([{'start': {'omega': 1e200}}], InvalidInput,
     'sequence[1].start.omega: got 1e+200 rad/s, above the physical bound 10000 rad/s'),
    ([{'start': {}}, {'rescale': {'factor': -1}}], InvalidInput,
     'sequence[2].rescale.factor: got -1.0'),
    ([{'start': {}}, {'rescale': {'factor': 0}}], InvalidInput,
     'sequence[2].rescale.factor: got 0.0'),
    ([{'start': {'duration': 0}}], InvalidInput, 'sequence[1].start.duration: got 0.0'),
    ([{'start': {'duration': -2}}], InvalidInput, 'sequence[1].start.duration: got -2.0'),
    ([{'start': {'duration': 'fast'}}], InvalidInput, "sequence[1].start.duration: got 'fast'"),
    ([{'start': {}}, {'hold': {'periods': 0}}], InvalidInput, 'sequence[2].hold.periods'),
    ([{'start': {}}, {'jump': {}}], InvalidInput, "sequence[2]: unknown step 'jump'"),
    ([{'start': {}}, {'rescale': {'factor': 1.1, 'speed': 2}}], InvalidInput,
     'sequence[2].rescale.speed: unknown key'),
    ([{'start': {}}, {'hold': {'periods': 2, 'duration': 3}}], InvalidInput,
     'needs exactly one of periods or duration'),
    ([{'start': {}}, {'hold': {}}], InvalidInput, 'needs exactly one of periods or duration'),
    ([{'start': {}}, {'rescale': {}}], InvalidInput, 'sequence[2].rescale.factor: missing'),
    ([{'start': {}}, {'move_center': {'center': [1, 2]}}], InvalidInput,
     'sequence[2].move_center.center'),
    (['start'], InvalidInput, 'sequence[1]: got'),
    ([{'start': {}, 'stop': {}}], InvalidInput, 'sequence[1]: got'),
    ([{'start': {}}, {'move_center': {'center': [-1, 1, -3], 'omega': 1.5, 'duration': 3}}],
     InvalidInput, 'sequence[2].move_center.duration: given for a three-step connection'),
    # malformed input is reported as such even after an infeasible step
    ([{'start': {'omega': 3.1}}, {'hold': {'periods': 1, 'duration': 2}}], InvalidInput,
     'sequence[2].hold'),
]


@pytest.mark.parametrize('steps, error, needle', FIG2_BAD)
def test_bad_steps_rejected_with_the_reason(steps, error, needle):
    """Each bad sequence raises the right error with the reason; nothing is returned."""
    robot, circle = _fig2()
    with pytest.raises(error) as err:
        plan_sequence(robot, circle, 2.0, steps)
    assert needle in str(err.value)


def test_long_shift_goes_through_a_chain():
    """A 2.4 m circle from 1 m to 12 m deep: no one intermediate works, a chain does."""
    robot = Robot(FIG2_ANCHORS, 1.0, 9.81)
    wide = Ellipse.from_geometric([-1, 1, -1], [2.4, 2.4], normal=[0, 0, 1])
    plan = plan_sequence(robot, wide, 3.0, [{'start': {}},
                                            {'move_center': {'center': [-1, 1, -12],
                                                             'omega': 0.9}}, {'stop': {}}])
    kinds = [s.kind for s in plan.segments]
    assert kinds.count('move_center') >= 3 and kinds[-2:] == ['stop', 'rest'], kinds
    _assert_c2(plan)
    for segment in plan.segments[1:-1]:
        level = segment.report.get('margin_required', 0.0) - 1e-8
        assert _dense_min(robot, segment) >= level, segment.kind
    np.testing.assert_allclose(plan.sample(plan.end_time + 1.0).p[0], [-1, 1, -12],
                               atol=1e-12)


def test_missing_omega_and_parse_step():
    """A start needs an omega from the step or the request; parse_step keeps the numbers."""
    robot, circle = _fig2()
    with pytest.raises(InvalidInput, match=r'sequence\[1\]\.omega: missing'):
        plan_sequence(robot, circle, None, [{'start': {}}])
    plan = plan_sequence(robot, circle, None, [{'start': {'omega': 2.0}}])
    assert plan.segments[1].omega1 == 2.0
    kind, params = parse_step(4, {'move_center': {'center': [1, 2, 3], 'omega': 2.5}})
    assert kind == 'move_center' and params['omega'] == 2.5
    with pytest.raises(InvalidInput, match=r"sequence\[4\]\.move_center\.omega: got '2\.5'"):
        parse_step(4, {'move_center': {'center': [1, 2, 3], 'omega': '2.5'}})
    with pytest.raises(InvalidInput, match=r'sequence\[2\]\.move_center\.center'):
        parse_step(2, {'move_center': {'center': ['1', 2, 3]}})
    with pytest.raises(InvalidInput, match=r'sequence: got a dict'):
        plan_sequence(robot, circle, 2.0, {'start': {}})
    np.testing.assert_array_equal(params['center'], [1.0, 2.0, 3.0])
    assert parse_step(1, {'stop': None}) == ('stop', {})


def test_plan_timeline_api():
    """close_at, open-ended holds and index_at behave as documented."""
    robot, circle = _fig2()
    plan = Plan(robot, circle.center)
    assert plan.at_rest and plan.open_ended and plan.end_time == 0.0
    np.testing.assert_allclose(plan.sample(5.0).p[0], circle.center)
    plan.append(plan_step(plan, 'start', {}, circle, 2.0))
    assert plan.segments[-1].kind == 'hold' and plan.open_ended
    with pytest.raises(RuntimeError):
        plan.end_state()
    start = plan.segments[-1].t_start
    with pytest.raises(ValueError):
        plan.close_at(start - 1.0)
    plan.close_at(start + 1.0)
    assert plan.end_time == pytest.approx(start + 1.0) and not plan.open_ended
    assert plan.index_at(start + 0.5) == len(plan.segments) - 1
    assert plan.index_at(-10.0) == 0
    plan.append([tr.plan_stop(robot, plan.end_state(), plan.options)])
    assert plan.at_rest and plan.segments[-1].kind == 'rest'
    _assert_c2(plan)


def test_sampled_length_accelerations_match_finite_differences():
    """rho_ddot = (|v|^2 + (p - a_i).acc - rho_dot^2) / rho: central differences of rho_dot."""
    robot, circle = _fig2()
    plan = Plan(robot, circle.center)
    plan.append(plan_step(plan, 'start', {}, circle, 2.0))
    plan.close_at(plan.segments[-1].t_start + 2.0)
    plan.append(plan_step(plan, 'change_frequency', {'omega': 2.5}))
    plan.close_at(plan.segments[-1].t_start + 1.0)
    plan.append(tr.stop_segments(robot, plan.end_state(), plan.options))
    # every segment kind of the plan, boundaries excluded (acceleration is C0 there)
    bounds = [s.t_start for s in plan.segments]
    t = np.linspace(0.05, plan.end_time - 0.05, 997)
    t = t[np.min(np.abs(t[:, None] - np.array(bounds)[None, :]), axis=1) > 1e-3]
    h = 1e-5
    s = plan.sample(t)
    fd = (plan.sample(t + h).rho_dot - plan.sample(t - h).rho_dot) / (2 * h)
    assert s.rho_ddot.shape == (t.size, 3)
    assert np.max(np.abs(s.rho_ddot)) > 0.5  # a motion, not a rest
    np.testing.assert_allclose(s.rho_ddot, fd, atol=1e-6 * np.max(np.abs(fd)) + 1e-7)
    # and twice differentiating the lengths agrees too (a check of rho_dot's own formula)
    fd2 = (plan.sample(t + 1e-4).rho - 2 * s.rho + plan.sample(t - 1e-4).rho) / 1e-8
    np.testing.assert_allclose(s.rho_ddot, fd2, atol=1e-3)
    at_rest = plan.sample([plan.end_time + 1.0])
    np.testing.assert_array_equal(at_rest.rho_ddot, 0.0)
