"""The generator's ROS-free logic: requests, pending segments, verdicts, unchanged motion."""

import math

from cspr_dynamic_traj.core import Robot
from cspr_dynamic_traj.core.errors import InvalidInput
from cspr_dynamic_traj.core.segments import Segment
from cspr_dynamic_traj.core.transitions import Options, periodic_range
from cspr_dynamic_traj.generator import Generator, plain_data, request_from_values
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
