"""What the generator sends when: horizon, stop tail and lapse on a fake clock, no DDS."""

import math

from cspr_dynamic_traj.core.transitions import Options
from cspr_dynamic_traj.generator import Generator, request_from_values
from cspr_dynamic_traj.interpolation import between, quintic_hermite
from cspr_dynamic_traj.requests import robot_from_file
from cspr_dynamic_traj.stream import check_points, ControlGrid, spacings, Stream, tail_grid
from cspr_dynamic_traj.stream import Tolerance
import numpy as np
import pytest

ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6]}
RATE = 500.0
HORIZON = 0.5
TOLERANCE = Tolerance()


class Recorder:
    """An Outbox that keeps what the stream sends, as a drive receiving it would."""

    def __init__(self) -> None:
        self.setpoints = []
        self.trajectories = []
        self.lapses = []
        self.failures = []
        self.allow = True

    def allowed(self) -> bool:
        return self.allow

    def setpoint(self, index, row) -> None:
        self.setpoints.append((index, row))

    def trajectory(self, trajectory) -> bool:
        self.trajectories.append(trajectory)
        return True

    def lapsed(self, lapse) -> None:
        self.lapses.append(lapse)

    def trajectory_failed(self, reason) -> None:
        self.failures.append(reason)


@pytest.fixture
def rig():
    """Return a generator running the lab ellipse (2.2 rad/s), its stream and a recorder."""
    robot = robot_from_file('config/lab_robot.yaml')
    gen = Generator(robot, Options(frequency_law='quintic'), ELLIPSE['center'], lead=0.004)
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.2}), 0.0).success
    return gen, Stream(gen, RATE, 10, HORIZON, 20.0), Recorder()


def run(stream, out, t0, t1):
    """Call step() as a stream thread would, at the times it asks for, from t0 to t1."""
    now, calls = t0, 0
    while now < t1:
        # A time not after now: more is due at once (a catch-up burst).
        now = max(stream.step(now, out), now)
        calls += 1
        assert calls < 10 * (t1 - t0 + 1) * RATE, 'the stream does not advance'
    return now


def follow(trajectories, times, latency=0.0):
    """Lengths and tensions a JTC-style follower commands at times, given what arrived."""
    arrival = np.array([m.built_at + latency for m in trajectories])
    rho, tau = np.full((times.size, 3), np.nan), np.full((times.size, 3), np.nan)
    for k, t in enumerate(times):
        m = trajectories[int(np.searchsorted(arrival, t, side='right')) - 1]
        if t >= m.t[-1]:
            rho[k], tau[k] = m.rho[-1], m.tau[-1]
        else:
            got = between(np.array([t]), m.t, m.rho, m.rho_dot, m.rho_ddot, m.tau)
            rho[k], tau[k] = got.position[0], got.effort[0]
    return rho, tau


def test_quintic_hermite_reproduces_quintics_and_effort_is_linear():
    """The follower model: exact on any quintic; tensions go linearly between points."""
    rng = np.random.default_rng(3)
    poly = np.polynomial.Polynomial(rng.normal(size=6))
    knots = np.array([0.2, 0.5, 0.55, 1.4])
    values = [np.stack([poly.deriv(d)(knots) if d else poly(knots)] * 2, axis=1)
              for d in (0, 1, 2)]
    effort = np.stack([knots * 3.0 + 1.0, -knots], axis=1)
    t = np.linspace(0.2, 1.4, 101)
    got = between(t, knots, *values, effort)
    np.testing.assert_allclose(got.position[:, 0], poly(t), atol=1e-12)
    np.testing.assert_allclose(got.effort, np.stack([t * 3.0 + 1.0, -t], axis=1), atol=1e-12)
    # a cubic-only interpolant would miss a quintic: the test can fail
    s = np.array([0.5])
    y = quintic_hermite(s, np.array([1.0]), *(np.array([[v]]) for v in (0, 0, 0, 1, 0, 0)))
    assert y[0, 0] == pytest.approx(0.5)


def test_a_trajectory_is_the_horizon_on_the_grid_then_the_stop_tail(rig):
    """Content: grid points from now to now + horizon, then a tail that ends at rest, taut."""
    gen, stream, out = rig
    now = gen.plan.segments[-1].t_start + 0.7731
    m = stream.trajectories.build(now)
    k = np.arange(math.floor(now * RATE), math.floor((now + HORIZON) * RATE) + 1)
    np.testing.assert_array_equal(m.t[:m.tail_from], k / RATE)
    assert m.t[0] <= now < m.t[0] + 1 / RATE and m.horizon_end == k[-1] / RATE
    s = gen.plan.sample(m.t[:m.tail_from])
    for name in ('rho', 'rho_dot', 'rho_ddot', 'tau'):
        np.testing.assert_array_equal(getattr(m, name)[:m.tail_from], getattr(s, name))
    tail = m.t[m.tail_from:]
    assert np.all(np.diff(m.t) > 0) and tail.size > 10
    assert m.spacing >= 10 / RATE  # coarser than the control grid
    assert tail[-1] == m.tail.plan.end_time  # the last point: where rest begins
    np.testing.assert_allclose(m.rho_dot[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(m.rho_ddot[-1], 0.0, atol=1e-12)
    centre = gen.robot.static_tensions(ELLIPSE['center'])
    np.testing.assert_allclose(m.tau[-1], centre, rtol=1e-9)
    assert m.tau.min() >= gen.robot.limits.tension_min
    # The same plan sampled in another batch: equal to rounding (numpy's norm may differ by 1 ulp).
    np.testing.assert_allclose(m.tail.plan.sample(tail).rho, m.rho[m.tail_from:], rtol=1e-14)


def test_at_rest_a_trajectory_has_no_tail(rig):
    """At rest (before the start): the horizon only, every point the rest."""
    robot = rig[0].robot
    gen = Generator(robot, Options(), ELLIPSE['center'], lead=0.004)
    m = Stream(gen, RATE, 10, HORIZON, 20.0).trajectories.build(3.0)
    assert m.tail_from == m.t.size == int(HORIZON * RATE) + 1 and m.spacing == 0.0
    assert not m.tail.moving
    np.testing.assert_allclose(m.rho, np.tile(m.rho[0], (m.t.size, 1)), atol=1e-15)


@pytest.mark.parametrize('offset', [0.3, 1.9, 2.77, 3.3, 4.8])
def test_tail_spacing_meets_the_interpolation_tolerance(rig, offset):
    """Checked apart on a 1 ms grid: lengths within 0.05 mm, tensions within 1 %."""
    gen, stream, _ = rig
    ramp = gen.plan.segments[1]
    m = stream.trajectories.build(ramp.t_start + offset)  # during the ramp and the hold
    tail = slice(m.tail_from - 1, None)
    knots = m.t[tail]
    dense = np.union1d(np.arange(knots[0], knots[-1], 1e-3), knots)
    truth = m.tail.plan.sample(dense)
    got = between(dense, knots, m.rho[tail], m.rho_dot[tail], m.rho_ddot[tail], m.tau[tail])
    assert np.max(np.abs(got.position - truth.rho)) <= TOLERANCE.length
    assert np.max(np.abs(got.effort - truth.tau) / truth.tau) <= TOLERANCE.tension
    # the spacing is the coarsest of the ladder that passes: the next coarser does not
    ladder = spacings(1.0 / RATE)
    assert m.spacing in ladder
    if m.spacing < ladder[0]:
        coarser = ladder[ladder.index(m.spacing) - 1]
        bounds = np.array([s.t_start for s in m.tail.plan.segments if knots[0] < s.t_start
                           <= knots[-1]] + [knots[-1]])
        grid = tail_grid(knots[0], knots[-1], coarser, np.unique(bounds))
        assert check_points(m.tail.plan, knots[0], grid, TOLERANCE) is None
    print(f'offset {offset} s: {m.t.size} points, {m.t.size - m.tail_from} in the tail '
          f'({m.t[-1] - m.horizon_end:.2f} s) at {1e3 * m.spacing:g} ms; worst length '
          f'error {1e6 * np.max(np.abs(got.position - truth.rho)):.2f} um, tension '
          f'{100 * np.max(np.abs(got.effort - truth.tau) / truth.tau):.2f} %')


def test_a_stall_shorter_than_the_horizon_changes_nothing_the_robot_follows(rig):
    """0.4 s without a step mid-hold: the follower's command stays on the plan throughout."""
    gen, stream, out = rig
    plan = gen.plan
    hold = gen.plan.segments[-1].t_start
    now = run(stream, out, 0.0, hold + 1.0)
    now = run(stream, out, now + 0.4, hold + 2.5)  # the stall
    assert out.lapses == [] and gen.plan is plan
    times = np.linspace(0.1, hold + 2.5, 4001)
    for latency in (0.0, 0.02):
        rho, tau = follow(out.trajectories, times, latency)
        s = plan.sample(times)
        assert np.max(np.abs(rho - s.rho)) <= TOLERANCE.length
        assert np.max(np.abs(tau - s.tau) / s.tau) <= TOLERANCE.tension
    # no grid point was sent twice or out of order, the stale ones skipped
    sent = [k for k, _ in out.setpoints]
    assert sent == sorted(set(sent)) and stream.skipped == 1


def test_a_stall_longer_than_the_horizon_adopts_the_tail_sent(rig):
    """1.5 s without a step: the generator takes the last tail as its plan, the robot's path."""
    gen, stream, out = rig
    hold = gen.plan.segments[-1].t_start
    now = run(stream, out, 0.0, hold + 1.0)
    last = out.trajectories[-1]
    resumed = now + 1.5
    run(stream, out, resumed, resumed + 4.0)
    assert len(out.lapses) == 1
    lapse = out.lapses[0]
    assert lapse.horizon_end == last.horizon_end and lapse.detected_at == resumed
    assert lapse.stop_at == last.tail.stop_at and lapse.rest_at == last.tail.plan.end_time
    assert gen.plan is last.tail.plan  # exactly what was sent
    assert gen.phase(resumed) in ('RAMP_DOWN', 'REST')
    # what the follower does from the last trajectory on is the tail; nothing jumps back
    times = np.linspace(last.built_at, resumed + 4.0, 3001)
    rho, tau = follow(out.trajectories, times)
    s = last.tail.plan.sample(times)
    assert np.max(np.abs(rho - s.rho)) <= TOLERANCE.length
    # it moves nothing by itself afterwards: at rest at the centre
    end = gen.plan.sample([resumed + 4.0])
    np.testing.assert_allclose(end.p[0], ELLIPSE['center'], atol=1e-12)
    np.testing.assert_allclose(end.v[0], 0.0, atol=1e-12)
    after = [m for m in out.trajectories if m.built_at >= resumed]
    for m in after:
        np.testing.assert_array_equal(m.rho, gen.plan.sample(m.t).rho)
    assert not [m for m in after if m.built_at > lapse.rest_at and m.tail.moving]
    # a new start works, from where the tail left the robot
    verdict = gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.4}),
                         resumed + 4.0, stream.trajectories.committed)
    assert verdict.success, verdict.summary


@pytest.mark.parametrize('sent_after', [False, True])
def test_a_request_accepted_then_a_stall_adopts_the_tail_actually_sent(rig, sent_after):
    """The adopted tail is the last one sent: without the request if it never went out."""
    gen, stream, out = rig
    hold = gen.plan.segments[-1].t_start
    now = run(stream, out, 0.0, hold + 1.0)
    committed = stream.trajectories.committed
    verdict = gen.handle('change_frequency', request_from_values({'omega': 2.5}), now,
                         committed)
    assert verdict.success and verdict.report['starts_at'] >= committed
    stream.buffer.invalidate()
    if sent_after:
        run(stream, out, now, now + 0.1)
    last = out.trajectories[-1]
    run(stream, out, now + 2.0, now + 2.1)
    assert gen.plan is last.tail.plan
    kinds = [s.kind for s in gen.plan.segments]
    assert ('change_frequency' in kinds) == sent_after, kinds
    assert kinds[-2:] == ['stop', 'rest'] and len(out.lapses) == 1


def test_every_stall_length_lands_on_a_sent_path(rig):
    """Stalls from 0.05 to 2 s at many moments: the follower's command is always continuous."""
    gen, stream, out = rig
    robot = gen.robot
    rng = np.random.default_rng(11)
    now = run(stream, out, 0.0, 1.0)
    for _ in range(6):
        now = run(stream, out, now + float(rng.uniform(0.05, 2.0)), now + 0.3)
        if not gen.plan.segments[-1].kind == 'hold':
            gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.2}), now,
                       stream.trajectories.committed)
            stream.buffer.invalidate()
    times = np.arange(0.1, now, 1e-3)
    rho, tau = follow(out.trajectories, times)
    step = np.max(np.abs(np.diff(rho, axis=0)))
    assert step < 4.0 * 1e-3 * 1.001  # cable_speed_max 4 m/s: no jump anywhere
    assert np.min(tau) >= robot.limits.tension_min * (1 - TOLERANCE.tension)


def test_the_control_grid_catches_up_then_skips_and_never_drifts():
    """Late by up to catch_up: every missed point at once; later: jump to the latest."""
    grid = ControlGrid(1000.0, 20)
    assert grid.due(99, 0.1005) == (100, False)
    assert grid.due(99, 0.115) == (100, False)  # 15 ms late: the burst
    assert grid.due(99, 0.1505) == (150, True)  # 50 ms late: stale, skip
    assert grid.time(150) == 0.15


def test_trajectories_go_out_on_their_own_grid(rig):
    """20 Hz on multiples of 50 ms; after a stall one goes out at once, then the grid."""
    gen, stream, out = rig
    run(stream, out, 0.0, 1.0)
    built = [m.built_at for m in out.trajectories]
    assert len(built) == 20
    np.testing.assert_allclose(np.array(built) / 0.05, np.arange(20), atol=1e-6)
    run(stream, out, 1.234, 1.4)
    assert [round(m.built_at, 6) for m in out.trajectories[20:]] == [1.234, 1.25, 1.3, 1.35]


def test_while_a_request_is_planned_nothing_is_committed_beyond_its_start(rig):
    """The barrier clips the horizon (the tail then stops from it) and holds setpoints."""
    gen, stream, out = rig
    now = run(stream, out, 0.0, 3.0)
    stream.barrier = stream.trajectories.committed + 0.1  # as the node sets it
    m = stream.trajectories.build(now + 0.1, stream.barrier)  # now + horizon passes it
    assert m.horizon_end <= stream.barrier < m.horizon_end + 1 / RATE
    assert m.tail.stop_at >= m.horizon_end and m.tail.moving
    assert stream.trajectories.build(now, now - 0.1) is None
    sent = len(out.trajectories)
    run(stream, out, now, now + 0.8)
    assert max(k for k, _ in out.setpoints) / RATE < stream.barrier
    assert len(out.trajectories) > sent
    assert max(m.horizon_end for m in out.trajectories[sent:]) <= stream.barrier


def test_nothing_goes_out_until_allowed(rig):
    """The robot-state gate: no setpoint, no trajectory; then the grid from where it is."""
    gen, stream, out = rig
    out.allow = False
    now = run(stream, out, 0.0, 0.5)
    assert not out.setpoints and not out.trajectories
    out.allow = True
    run(stream, out, now, now + 0.1)
    assert out.setpoints[0][0] == round(now * RATE) and out.trajectories


def test_a_failed_tail_sends_nothing_and_the_lapse_rule_takes_over(rig, monkeypatch):
    """No stop tail can be made: nothing goes out, so the robot stays on the last tail."""
    from cspr_dynamic_traj.core.transitions import Infeasible
    gen, stream, out = rig
    now = run(stream, out, 0.0, 2.5)
    last = out.trajectories[-1]

    def broken(t):
        raise Infeasible('no stop verified here')
    monkeypatch.setattr(gen, 'stop_tail', broken)
    now = run(stream, out, now, last.horizon_end - 0.01)
    assert out.failures and 'no stop verified here' in out.failures[0]
    assert out.trajectories[-1] is last and not out.lapses
    now = run(stream, out, now, last.horizon_end + 0.1)
    assert len(out.lapses) == 1 and gen.plan is last.tail.plan
    monkeypatch.undo()
    run(stream, out, now, now + 0.5)
    assert out.trajectories[-1] is not last and len(out.lapses) == 1


def test_trajectory_bytes_round_trip_through_trajectory_cdr_and_rclpy(rig):
    """The published bytes: rclpy and trajectory_cdr read back the stream's arrays exactly."""
    from cspr_dynamic_traj.ros import messages, trajectory_cdr
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory
    gen, stream, _ = rig
    m = stream.trajectories.build(4.321)
    t_ns = np.round(m.t * 1e9).astype(np.int64)
    stamp = 1_700_000_000_000_000_000 + int(t_ns[0])
    data = messages.cable_trajectory(stamp, 'world', t_ns - t_ns[0], m.rho, m.rho_dot,
                                     m.rho_ddot, m.tau)
    msg = deserialize_message(data, JointTrajectory)
    assert list(msg.joint_names) == ['cable_1', 'cable_2', 'cable_3']
    assert msg.header.frame_id == 'world'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp, 10 ** 9)
    assert len(msg.points) == m.t.size
    first = msg.points[0].time_from_start
    assert (first.sec, first.nanosec) == (0, 0)
    for k in (0, m.tail_from - 1, m.tail_from, m.t.size - 1):
        point = msg.points[k]
        got = point.time_from_start.sec * 10 ** 9 + point.time_from_start.nanosec
        assert got == t_ns[k] - t_ns[0]
        assert list(point.positions) == m.rho[k].tolist()
        assert list(point.velocities) == m.rho_dot[k].tolist()
        assert list(point.accelerations) == m.rho_ddot[k].tolist()
        assert list(point.effort) == m.tau[k].tolist()
    back = trajectory_cdr.decode(data)
    assert back.stamp_ns == stamp and back.joint_names == messages.CABLE_NAMES
    np.testing.assert_array_equal(back.time_from_start_ns, t_ns - t_ns[0])
    for name, array in (('positions', m.rho), ('velocities', m.rho_dot),
                        ('accelerations', m.rho_ddot), ('effort', m.tau)):
        np.testing.assert_array_equal(getattr(back, name), array)


def test_a_stall_at_rest_changes_no_plan(rig):
    """At rest with nothing pending, the plan is its own tail: kept, no lapse reported."""
    robot = rig[0].robot
    gen = Generator(robot, Options(), ELLIPSE['center'], lead=0.004)
    stream, out = Stream(gen, RATE, 10, HORIZON, 20.0), Recorder()
    plan = gen.plan
    now = run(stream, out, 0.0, 1.0)
    run(stream, out, now + 2.0, now + 2.5)
    assert gen.plan is plan and not out.lapses
    # but a start accepted and never sent is dropped by the lapse: the robot never saw it
    now = run(stream, out, now + 2.5, now + 3.0)
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.2}), now,
                      stream.trajectories.committed).success
    run(stream, out, now + 2.0, now + 2.1)
    assert len(out.lapses) == 1 and [s.kind for s in gen.plan.segments] == ['rest']


def test_slow_planning_moves_the_request_by_whole_periods_and_nothing_jumps(rig):
    """2 s of planning in a hold: the barrier moves on by periods, the request follows it."""
    gen, stream, out = rig
    hold = gen.plan.segments[-1]
    period = 2 * math.pi / hold.omega0
    now = run(stream, out, 0.0, hold.t_start + 1.0)
    committed = stream.trajectories.committed
    planned, stream.barrier_step = gen.waiting(max(now + gen.lead, committed))
    assert stream.barrier_step == pytest.approx(period)
    stream.barrier = planned
    proposal = gen.propose('change_frequency', request_from_values({'omega': 2.5}), now,
                           committed)
    now = run(stream, out, now, now + 2.0)  # the stream goes on while planning takes 2 s
    moved = stream.barrier - planned
    assert moved > 1.5 and abs(moved / period - round(moved / period)) < 1e-9
    assert all(m.horizon_end <= stream.barrier for m in out.trajectories)
    assert min(m.t[m.tail_from - 1] - m.built_at for m in out.trajectories[-30:]) \
        >= HORIZON - 1 / RATE  # no horizon was clipped
    late = gen.delayed(proposal, moved)
    assert late.start >= stream.trajectories.committed
    assert gen.commit(late).success
    stream.barrier, stream.barrier_step = math.inf, None
    stream.buffer.invalidate()
    end = run(stream, out, now, late.start + 3.0)
    times = np.arange(0.1, end, 1e-3)
    rho, tau = follow(out.trajectories, times)
    s = gen.plan.sample(times)
    assert np.max(np.abs(rho - s.rho)) <= TOLERANCE.length  # the robot's path is the plan
    assert gen.phase(late.start + 0.01) == 'FREQUENCY_CHANGE' and not out.lapses


def test_horizon_rows_reused_from_the_last_trajectory_are_the_plans(rig):
    """Successive messages share rows; each is still exactly the plan, also after a change."""
    gen, stream, _ = rig
    hold = gen.plan.segments[-1].t_start
    for k in range(6):
        now = hold + 0.3 + 0.05 * k
        if k == 3:
            assert gen.handle('change_frequency', request_from_values({'omega': 2.5}), now,
                              stream.trajectories.committed).success
        if k == 5:  # a plan that differs everywhere, the cached rows too
            gen.rest_at([0.05, 0.0, 1.5])
        m = stream.trajectories.build(now)
        s = gen.plan.sample(m.t[:m.tail_from])
        for name in ('rho', 'rho_dot', 'rho_ddot', 'tau'):
            np.testing.assert_array_equal(getattr(m, name)[:m.tail_from], getattr(s, name))
        stream.trajectories.sent(m)
