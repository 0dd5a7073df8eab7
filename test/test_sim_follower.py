"""
The trajectory follower on a fake clock: interpolation, replacement, trimming, bad messages.

No ROS: trajectories are built from the analytic core's plan (``trajectories.py``) and fed
as the CDR bytes a raw subscription hands over (``trajectory_cdr.encode``); the clock is an
integer the test moves.  Run with ``-s`` to see the interpolation errors.
"""

import math

from cspr_dynamic_traj.ros import trajectory_cdr
from cspr_dynamic_traj.sim import follower as fl
from cspr_dynamic_traj.sim.commands import BadCommand, BadCommands
from cspr_dynamic_traj.sim.follower import Follower, Points, take
import numpy as np
import pytest
from trajectories import encode, lab_plan, message, message_times, NAMES, NS, plan_points, \
    points

NOW = 1000 * NS  # the fake clock's present
TOL = 1e-4  # join_tolerance [m], the node's default
EA = 5.0e4  # the lab cable: tensions of this magnitude are absurd


@pytest.fixture(scope='module')
def lab():
    """Return the lab robot and the plan start, stop on the lab ellipse (ends at rest)."""
    return lab_plan()


def at_rest(robot, plan, start_ns: int) -> Follower:
    """Return a follower holding the plan's initial rest from start_ns."""
    first = plan_points(robot, plan, [0.0])
    return Follower(tuple(first['rho'][0]), tuple(first['tau'][0]), start_ns, TOL)


def ns(times: np.ndarray) -> np.ndarray:
    """Return plan times [s] rounded to the nanosecond, where the follower is sampled."""
    return np.round(np.asarray(times) * NS) / NS


def samples(follower: Follower, times_ns) -> np.ndarray:
    """Return (n, 12) rows: rho, rate, acc, tau at each time."""
    return np.array([np.concatenate(follower.sample(int(t))) for t in times_ns])


def quintic(coeffs: np.ndarray, t: np.ndarray) -> tuple:
    """Return p, v, a (n, 3) of per-cable quintics coeffs (3, 6) at times t [s]."""
    p = (t[:, None] ** np.arange(6)) @ coeffs.T
    dc = coeffs[:, 1:] * np.arange(1, 6)
    v = (t[:, None] ** np.arange(5)) @ dc.T
    ddc = dc[:, 1:] * np.arange(1, 5)
    a = (t[:, None] ** np.arange(4)) @ ddc.T
    return p, v, a


# ------------------------------------------------------------------ interpolation
def test_quintic_coefficients_reproduce_any_quintic():
    """Between points given by one quintic, the interpolant is that quintic (to rounding)."""
    rng = np.random.default_rng(1)
    coeffs = rng.normal(size=(3, 6)) * [1.0, 1.0, 1.0, 0.5, 0.3, 0.2]
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 2.0, 8)), [2.0]])
    p, v, a = quintic(coeffs, t)
    c = fl.quintic_coefficients(np.diff(t), p, v, a)
    s = rng.uniform(0.0, 1.0, 50)
    for k in range(t.size - 1):
        local = s * (t[k + 1] - t[k])
        got = (local[:, None] ** np.arange(6)) @ c[k].T
        want, _, _ = quintic(coeffs, t[k] + local)
        assert np.allclose(got, want, rtol=0.0, atol=1e-12)


def test_follower_is_exact_for_quintic_data():
    """Positions, rates and accelerations sampled anywhere equal the quintic the points lie on."""
    rng = np.random.default_rng(2)
    coeffs = rng.normal(size=(3, 6)) * 0.2
    coeffs[:, 0] = [2.0, 2.5, 3.0]
    coeffs[:, 1:3] = 0.0  # at rest at t = 0, as the follower's initial hold: the join is exact
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.05, 1.0, 12)), [1.2]])
    t = np.round(t * NS) / NS  # the values where the knots are, to the nanosecond
    p, v, a = quintic(coeffs, t)
    v[-1], a[-1] = 0.0, 0.0  # not a quintic at the end any more: stop sampling before it
    tau = rng.uniform(1.0, 20.0, (t.size, 3))
    pts = Points(NOW + np.round(t * NS).astype(np.int64), p, v, a, tau)
    follower = Follower(tuple(p[0]), tuple(tau[0]), NOW - NS, TOL)
    assert follower.offer(pts, NOW) is None
    probe = np.sort(rng.uniform(0.0, t[-2], 400))
    got = samples(follower, NOW + np.round(probe * NS))
    want = np.hstack(quintic(coeffs, np.round(probe * NS) / NS))
    assert np.max(np.abs(got[:, :9] - want)) < 1e-9


@pytest.mark.parametrize('step, length_tol, tension_tol', [
    (0.001, 1e-9, 1e-3), (0.02, 5e-5, 0.01), (0.05, 5e-5, 0.05)])
def test_plan_samples_are_interpolated_within_tolerance(lab, step, length_tol, tension_tol):
    """
    The plan sampled every ``step`` s, read back between the points.

    1 ms (the control grid): exact to a nanometre.  20 ms, a coarse stop tail: within the
    issue's 0.05 mm of length and 1 % of tension.  50 ms: lengths still within 0.05 mm,
    tensions (linear in between) within 5 %.
    """
    robot, plan = lab
    end = plan.end_time
    values = plan_points(robot, plan, np.append(np.arange(0.0, end, step), end))
    follower = at_rest(robot, plan, NOW - NS)
    assert follower.offer(points(values, NOW), NOW) is None
    probe = np.linspace(0.0, end, 20001)
    got = samples(follower, NOW + np.round(probe * NS))
    plan_at = plan_points(robot, plan, np.round(probe * NS) / NS)
    length = np.max(np.abs(got[:, 0:3] - plan_at['rho']))
    rate = np.max(np.abs(got[:, 3:6] - plan_at['rate']))
    tension = np.max(np.abs(got[:, 9:12] - plan_at['tau']) / plan_at['tau'])
    print(f'\npoints every {step * 1e3:g} ms: length error {length * 1e3:.3g} mm, rate error '
          f'{rate * 1e3:.3g} mm/s, tension error {tension:.3%}')
    assert length < length_tol and tension < tension_tol


def test_tensions_are_linear_between_points():
    """A point's tension weighs by the fraction of its interval that has passed."""
    rho = np.full((3, 3), 2.0)
    zero = np.zeros((3, 3))
    tau = np.array([[1.0, 2.0, 3.0], [5.0, 2.0, 0.0], [5.0, 2.0, 0.0]])
    t = NOW + np.array([0, NS // 10, NS // 5], np.int64)
    follower = Follower((2.0, 2.0, 2.0), (1.0, 2.0, 3.0), NOW - NS, TOL)
    assert follower.offer(Points(t, rho, zero, zero, tau), NOW) is None
    for w in (0.0, 0.25, 0.5, 0.9):
        got = follower.sample(NOW + int(w * NS // 10)).tau
        assert np.allclose(got, tau[0] + w * (tau[1] - tau[0]), atol=1e-12)


def test_the_end_holds_the_last_point(lab):
    """Past its last point the trajectory holds it at rest, and says so."""
    robot, plan = lab
    values = plan_points(robot, plan, np.append(np.arange(0.0, plan.end_time, 0.01),
                                                plan.end_time))
    follower = at_rest(robot, plan, NOW - NS)
    assert follower.state(NOW) == fl.WAITING
    assert follower.offer(points(values, NOW), NOW) is None
    end = follower.end_ns
    assert end == NOW + round(plan.end_time * NS)
    assert follower.state(end - 1) == fl.FOLLOWING and follower.moving(NOW + NS)
    for after in (end, end + NS, end + 3600 * NS):
        held = follower.sample(after)
        assert follower.state(after) == fl.HOLDING and not follower.moving(after)
        assert np.allclose(held.rho, values['rho'][-1], atol=0.0)
        assert held.rate == (0.0, 0.0, 0.0) and held.acc == (0.0, 0.0, 0.0)
    # The plan's own rest begins where its stop ends.
    assert abs(follower.rest_from_ns - end) <= 0.011 * NS


# -------------------------------------------------------------------- replacement
def _moving(lab, step: float = 0.001):
    """Return robot, plan, a follower on the whole plan from NOW, and the plan values."""
    robot, plan = lab
    values = plan_points(robot, plan, np.append(np.arange(0.0, plan.end_time, step),
                                                plan.end_time))
    follower = at_rest(robot, plan, NOW - NS)
    assert follower.offer(points(values, NOW), NOW) is None
    return robot, plan, follower, values


def _shifted(values: dict, start: float, offset: float) -> dict:
    """Return the plan values from plan time ``start`` on, lengths ``offset`` m longer."""
    keep = values['t'] >= start - 1e-12
    out = {k: v[keep] for k, v in values.items()}
    out['rho'] = out['rho'] + offset
    return out


def test_a_new_trajectory_replaces_the_old_from_its_first_point(lab):
    """Received at 1.0 s, starting at 1.3 s: the old until 1.3 s, the new after its 2nd point."""
    robot, plan, follower, values = _moving(lab)
    new = _shifted(values, 1.3, 0.05e-3)  # 0.05 mm longer: within the join tolerance
    now = NOW + NS
    assert follower.offer(points(new, NOW), now) is None and follower.accepted == 2
    old = plan_points(robot, plan, ns(np.linspace(1.0, 1.3, 31)))
    before = samples(follower, NOW + np.round(old['t'] * NS))
    assert np.max(np.abs(before[:, :3] - old['rho'])) < 1e-9
    later = _shifted(plan_points(robot, plan, ns(np.linspace(1.302, 2.5, 200))), 0.0, 0.05e-3)
    after = samples(follower, NOW + np.round(later['t'] * NS))
    assert np.max(np.abs(after[:, :3] - later['rho'])) < 1e-9
    # The join (1.3 s to 1.301 s) takes up the 0.05 mm smoothly: the offset from the plan
    # rises from 0 to 0.05 mm in steps no larger than the blend's peak slope, 1.875 d / T.
    times = np.arange(1_300_000_000, 1_301_000_001, 10_000)
    offset = samples(follower, NOW + times)[:, 0:3] - plan_points(robot, plan, times / NS)['rho']
    assert np.allclose(offset[0], 0.0, atol=1e-9) and np.allclose(offset[-1], 0.05e-3, atol=1e-9)
    assert np.max(np.abs(np.diff(offset, axis=0))) < 1.875 * 0.05e-3 * 0.01 * 1.01


def test_a_trajectory_that_starts_in_the_past_is_applied_from_now_on(lab):
    """
    Stamped 0.2 s ago: its points before the present are never commanded, the join is C2.

    The present is the robot's: the physics' time (``keep_from_ns``), here 2 ms behind the
    clock, as a drive that steps whole periods is. ROS 2's JTC would sample the new message
    at now and jump by its 0.05 mm offset; here the command at the present is the old
    trajectory's, and the offset is taken up before the next point.
    """
    robot, plan, follower, values = _moving(lab)
    now = NOW + 1_500_000_000 + 400_000  # between two grid points
    present = now - 2_000_000
    new = _shifted(values, 1.3, 0.05e-3)
    assert follower.offer(points(new, NOW), now, keep_from_ns=present) is None
    past = plan_points(robot, plan, ns(np.linspace(1.498, (present - NOW) / NS, 25)))
    got = samples(follower, NOW + np.round(past['t'] * NS))
    assert np.max(np.abs(got[:, :3] - past['rho'])) < 1e-9, 'the past was changed'
    # At the present the command is the old trajectory's state, length, rate and
    # acceleration; on either side they move by no more than the join's jerk allows in 1 ns.
    old_now = plan_points(robot, plan, [(present - NOW) / NS])
    at = follower.sample(present)
    for field, value in zip(('rho', 'rate', 'acc'), (at.rho, at.rate, at.acc)):
        assert np.allclose(value, old_now[field][0], rtol=0.0, atol=1e-8), field
    left, right = (follower.sample(present + d) for d in (-1, 1))
    assert max(abs(x - y) for x, y in zip(left.rho + left.rate, right.rho + right.rate)) < 1e-6
    assert max(abs(x - y) for x, y in zip(left.acc, right.acc)) < 1.0
    jtc_jump = np.max(np.abs(np.array(follower.sample(present).rho) -
                             plan_points(robot, plan, [(present - NOW) / NS])['rho'][0] -
                             0.05e-3))
    assert jtc_jump > 0.04e-3  # what sampling the new message at now would have commanded
    later = _shifted(plan_points(robot, plan, ns(np.linspace(1.5025, 3.0, 100))), 0.0, 0.05e-3)
    after = samples(follower, NOW + np.round(later['t'] * NS))
    assert np.max(np.abs(after[:, :3] - later['rho'])) < 1e-9


def test_a_join_is_not_squeezed_against_a_point_just_ahead(lab):
    """Now 1 us before a grid point: that point is dropped, the join spans 1.001 ms."""
    robot, plan, follower, values = _moving(lab)
    now = NOW + 1_000_000_000 - 1_000
    assert follower.offer(points(_shifted(values, 0.5, 0.03e-3), NOW), now) is None
    join = samples(follower, np.arange(now, now + 1_002_000, 2_000))
    plan_acc = np.max(np.abs(values['acc']))
    # A quintic taking up d at rest over T peaks at 5.77 d / T^2: 173 m/s^2 for 0.03 mm over
    # 1.001 ms, where the 1 us sliver to the dropped point would have needed 1.7e8.
    assert np.max(np.abs(join[:, 6:9])) < 6.0 * 0.03e-3 / 1.001e-3 ** 2 + plan_acc


def test_consecutive_messages_on_one_plan_follow_the_plan(lab):
    """Twenty messages of 0.5 s and a 20 ms tail, one every 50 ms, each trimmed: the plan."""
    robot, plan = lab
    follower = at_rest(robot, plan, NOW - NS)
    probe_t, probe = [], []
    for k in range(20):
        start = 0.05 * k
        times = message_times(start, 0.5, 1000.0, 0.02, plan.end_time)
        now = NOW + round((start + 0.003) * NS)  # each arrives 3 ms after its stamp
        assert follower.offer(points(plan_points(robot, plan, times), NOW), now,
                              keep_from_ns=now - 1_000_000) is None
        for t in np.linspace(start + 0.003, start + 0.053, 11):
            probe_t.append(t)
            probe.append(np.concatenate(follower.sample(NOW + round(t * NS))))
    want = plan_points(robot, plan, probe_t)
    got = np.array(probe)
    assert np.max(np.abs(got[:, :3] - want['rho'])) < 1e-8
    # Rates within 10 um/s: the first join starts from the initial rest, 3 ms into the start.
    assert np.max(np.abs(got[:, 3:6] - want['rate'])) < 1e-5


# ----------------------------------------------------------------- bad messages
def _bytes(values: dict, stamp_ns: int, names=NAMES) -> bytes:
    return encode(stamp_ns, values, names)


def _bad_cases(robot, plan) -> list:
    """Return (kind, bytes) of messages the follower must refuse, about the present NOW."""
    good = plan_points(robot, plan, np.append(np.arange(0.0, 1.0, 0.01), plan.end_time))
    cases = [('names', _bytes(good, NOW, ('cable_1', 'cable_2', 'cable_4'))),
             ('names', _bytes(good, NOW, ('cable_1', 'cable_1', 'cable_2'))),
             ('decode', _bytes(good, NOW)[:-9]),
             ('decode', _bytes(good, NOW)[:12] + b'\xff' * 40),
             ('decode', b'\x00\x01\x00')]
    two = {k: (v[:, :2] if k != 't' and v.ndim == 2 else v) for k, v in good.items()}
    cases.append(('sizes', _bytes(two, NOW, NAMES[:2])))
    empty = {k: v[:0] for k, v in good.items()}
    cases.append(('empty', _bytes(empty, NOW)))
    for field in ('rho', 'rate', 'acc', 'tau'):
        broken = {k: v.copy() for k, v in good.items()}
        broken[field][5, 1] = math.nan if field != 'tau' else math.inf
        cases.append(('non-finite', _bytes(broken, NOW)))
    backwards = {k: v.copy() for k, v in good.items()}
    backwards['t'][7] = backwards['t'][6]
    cases.append(('times', _bytes(backwards, NOW)))
    short = {k: v.copy() for k, v in good.items()}
    short['rho'][3, 0] = 0.0
    cases.append(('lengths', _bytes(short, NOW)))
    pulling = {k: v.copy() for k, v in good.items()}
    pulling['tau'][2, 2] = EA
    cases.append(('tensions', _bytes(pulling, NOW)))
    cases.append(('stamp', _bytes(good, NOW + 2 * NS)))
    cases.append(('stamp', _bytes(good, NOW - 2 * NS)))
    cases.append(('stamp', _bytes(good, 0)))  # JTC's "start now": not absolute, refused
    early = plan_points(robot, plan, np.arange(0.0, 0.5, 0.01))
    early['rate'][-1], early['acc'][-1] = 0.0, 0.0
    cases.append(('stale', _bytes(early, NOW - 900_000_000)))
    moving = plan_points(robot, plan, np.arange(0.0, 1.0, 0.01))
    cases.append(('not at rest', _bytes(moving, NOW)))
    off = {k: v.copy() for k, v in good.items()}
    off['rho'] = off['rho'] + 0.2e-3
    cases.append(('jump', _bytes(off, NOW)))
    return cases


def test_every_kind_of_bad_message_is_ignored_and_counted(lab):
    """Each is refused with its kind; the trajectory in force is untouched, then one is taken."""
    robot, plan = lab
    follower = at_rest(robot, plan, NOW - NS)
    good = plan_points(robot, plan, np.append(np.arange(0.0, 2.0, 0.005), plan.end_time))
    assert take(follower, _bytes(good, NOW - NS // 2), NOW - NS // 2, NS, EA) == NOW - NS // 2
    probe = NOW + np.arange(-NS // 2, 3 * NS, NS // 7)
    before, end, accepted = samples(follower, probe), follower.end_ns, follower.accepted
    bad, expected = BadCommands(), {}
    for kind, data in _bad_cases(robot, plan):
        result = take(follower, data, NOW, NS, EA)
        assert isinstance(result, BadCommand) and result.kind == kind, (kind, result)
        bad.add(result)
        expected[kind] = expected.get(kind, 0) + 1
        assert np.array_equal(samples(follower, probe), before), kind
        assert (follower.end_ns, follower.accepted) == (end, accepted), kind
    assert bad.kinds == expected and bad.count == sum(expected.values())
    assert set(expected) == {'names', 'sizes', 'decode', 'empty', 'non-finite', 'times',
                             'lengths', 'tensions', 'stamp', 'stale', 'not at rest', 'jump'}
    # The same plan again, stamped as the first: trimmed to now and taken.
    assert take(follower, _bytes(good, NOW - NS // 2), NOW, NS, EA) == NOW - NS // 2
    assert follower.accepted == accepted + 1


def test_missing_fields_are_sizes():
    """Positions, velocities and accelerations are all needed; effort may be absent (0 N)."""
    n = 3
    full = {'stamp_ns': NOW, 'frame_id': 'world', 'joint_names': NAMES,
            'time_from_start_ns': np.array([0, NS // 10, NS // 5], np.int64),
            'positions': np.full((n, 3), 2.0), 'velocities': np.zeros((n, 3)),
            'accelerations': np.zeros((n, 3)), 'effort': None}
    out = fl.validate(trajectory_cdr.Trajectory(**full), NOW, NS)
    assert isinstance(out, Points) and np.array_equal(out.tau, np.zeros((n, 3)))
    for name in ('positions', 'velocities', 'accelerations'):
        out = fl.validate(trajectory_cdr.Trajectory(**{**full, name: None}), NOW, NS)
        assert isinstance(out, BadCommand) and out.kind == 'sizes' and name in out.text


def test_permuted_joint_names_are_put_in_anchor_order(lab):
    """cable_3, cable_1, cable_2 on the wire is the same trajectory."""
    robot, plan = lab
    good = plan_points(robot, plan, np.append(np.arange(0.0, 1.0, 0.01), plan.end_time))
    order = [2, 0, 1]
    permuted = {k: (v[:, order] if v.ndim == 2 else v) for k, v in good.items()}
    a, b = at_rest(robot, plan, NOW - NS), at_rest(robot, plan, NOW - NS)
    assert take(a, _bytes(good, NOW), NOW, NS) == NOW
    assert take(b, _bytes(permuted, NOW, [NAMES[i] for i in order]), NOW, NS) == NOW
    probe = NOW + np.arange(0, NS, NS // 13)
    assert np.array_equal(samples(a, probe), samples(b, probe))


def test_a_single_point_ahead_is_reached_from_now_and_held():
    """One point at rest 0.2 s ahead, 0.08 mm away: a quintic from the state now, then held."""
    follower = Follower((2.0, 2.0, 2.0), (5.0, 5.0, 5.0), NOW - NS, TOL)
    one = Points(np.array([NOW + NS // 5]), np.array([[2.00008, 2.0, 2.0]]), np.zeros((1, 3)),
                 np.zeros((1, 3)), np.array([[6.0, 5.0, 5.0]]))
    assert follower.offer(one, NOW) is None
    path = samples(follower, NOW + np.arange(0, NS // 5 + 1, NS // 100))
    assert path[0, 0] == 2.0 and path[-1, 0] == 2.00008 and np.all(np.diff(path[:, 0]) > 0.0)
    assert path[0, 3] == 0.0 and abs(path[-1, 3]) < 1e-12
    assert follower.sample(NOW + NS).rho == (2.00008, 2.0, 2.0)
    assert follower.state(NOW + NS) == fl.HOLDING


# -------------------------------------------------------------------------- cost
def test_the_cost_of_one_message(lab):
    """Decode, validate and put in force one generator-sized message: printed, and bounded."""
    import time
    robot, plan = lab
    starts = np.arange(0.0, 3.0, 0.05)
    msgs = [_bytes(plan_points(robot, plan, message_times(t, 0.5, 1000.0, 0.02,
                                                          plan.end_time)), NOW + round(t * NS))
            for t in starts]
    sizes = [trajectory_cdr.decode(m).time_from_start_ns.size for m in msgs]
    costs = {'decode': [], 'validate': [], 'offer': []}
    for _ in range(3):
        follower = at_rest(robot, plan, NOW - NS)
        for k, data in enumerate(msgs):
            now = NOW + round(starts[k] * NS) + 3_000_000  # 3 ms after its stamp
            t0 = time.perf_counter()
            traj = trajectory_cdr.decode(data)
            t1 = time.perf_counter()
            pts = fl.validate(traj, now, NS, EA)
            t2 = time.perf_counter()
            assert follower.offer(pts, now, now - 1_000_000) is None
            t3 = time.perf_counter()
            for name, cost in zip(costs, (t1 - t0, t2 - t1, t3 - t2)):
                costs[name].append(cost)
    median = {name: 1e3 * float(np.median(c)) for name, c in costs.items()}
    total = sum(median.values())
    print(f'\none message of {min(sizes)}-{max(sizes)} points ({len(msgs[0]) // 1000} kB): '
          + ', '.join(f'{name} {ms:.2f} ms' for name, ms in median.items())
          + f'; {total:.2f} ms in all, {total / 50.0:.1%} of a core at 20 Hz')
    assert total < 10.0  # a fifth of the 50 ms between messages, on a loaded machine


def test_rest_from_a_last_point_that_moves_is_its_own_time(lab):
    """
    Points cut while moving rest from their last point; the follower takes them.

    ``validate`` refuses such a message, but ``offer`` alone does not check: it raised
    IndexError in ``rest_from``.
    """
    robot, plan = lab
    end = plan.segments[1].t_end  # the ramp-up's end, at full speed
    values = plan_points(robot, plan, message_times(0.0, end, 1000.0, 1.0, None))
    cut = points(values, NOW)
    assert fl.rest_from(cut) == int(cut.t_ns[-1])
    follower = at_rest(robot, plan, NOW)
    assert follower.offer(cut, NOW) is None
    assert follower.rest_from_ns == follower.end_ns == int(cut.t_ns[-1])


def test_a_message_handled_late_by_a_lagging_drive_joins_at_the_robots_present(lab):
    """
    A drive whose physics lags the clock joins a late message where the robot is.

    A starved simulator handles its messages late and its physics lags by as much (the
    simulator SIGSTOPped 0.7 s mid-ellipse: the physics 0.72 s behind the clock). Joined at
    the clock's now, the next message met the trajectory in force on its tail, off the
    plan: refused as a jump, and so was every one after it; the robot stopped on the tail
    while the generator went on with the ellipse. Joined at the physics' present
    (``keep_from_ns``, the earliest time the drive still samples), the message continues
    the path the robot is on.
    """
    robot, plan = lab
    t_a = 1.0  # in the ramp-up: moving
    clock = NOW + round(0.75 * NS)  # the drive handles the message 0.75 s after t_a
    present = NOW + round(0.10 * NS)  # its physics is at t_a + 0.1 s

    def horizon_and_tail(start: float) -> Points:
        times = message_times(start, 0.5, 1000.0, 0.04, start + 1.0)
        values = plan_points(robot, plan, times)
        after = np.maximum(values['t'] - (start + 0.5), 0.0)
        values['rho'] = values['rho'] + 10.0 * after[:, None] ** 3  # the tail leaves the plan
        return points(values, NOW - round(t_a * NS))

    follower = at_rest(robot, plan, NOW - round(t_a * NS))
    follower._install(horizon_and_tail(t_a))  # M0 in force: built at t_a, received in time
    late = horizon_and_tail(t_a + 0.05)  # M1: built 50 ms later, handled 0.7 s late
    assert follower.offer(late, clock, keep_from_ns=present) is None
    check = NOW + round(0.3 * NS)
    truth = plan_points(robot, plan, [t_a + 0.3])['rho'][0]
    got = np.array(follower.sample(check).rho)
    print(f'\njoined at the physics present: {np.max(np.abs(got - truth)) * 1e6:.3f} um off the '
          'plan 0.3 s after t_a')
    assert np.max(np.abs(got - truth)) < 1e-9


def test_the_stamp_check_counts_behind_from_a_lagging_drives_present(lab):
    """
    Behind the clock by more than the tolerance, but not behind the robot's present: taken.

    A drive starved 0.7 s handles the messages queued meanwhile 0.7 s late, its physics
    0.72 s behind the clock; those messages are on its timeline (the follower joins them at
    the robot's present), and a clock check against the clock alone refused them, leaving
    the robot on the tail. Ahead of the clock the tolerance is the same; a drive that does
    not lag refuses the same message, saying by how much.
    """
    robot, plan = lab
    tol = NS // 4  # a stamp_tolerance of 0.25 s
    follower = at_rest(robot, plan, NOW)  # plan time 0 at NOW
    assert take(follower, message(robot, plan, NOW, 0.0), NOW, tol, EA, NOW) == NOW
    late = message(robot, plan, NOW + NS // 20, 0.05)  # queued, handled 0.7 s late
    clock, present = NOW + round(0.75 * NS), NOW + round(0.03 * NS)
    fresh = Follower(*((0.0,) * 3,) * 2, NOW, TOL)  # any follower: the check comes first
    refused = take(fresh, late, clock, tol, EA)
    assert isinstance(refused, BadCommand) and refused.kind == 'stamp'
    assert refused.text == ('stamp 0.7 s behind the drive clock (more than stamp_tolerance '
                            '0.25 s)')
    assert take(follower, late, clock, tol, EA, present) == NOW + NS // 20
    # 0.3 s ahead of the clock is refused whatever the drive's lag.
    ahead = take(follower, message(robot, plan, clock + round(0.3 * NS), 0.1), clock, tol,
                 EA, present)
    assert isinstance(ahead, BadCommand) and 'ahead of the drive clock' in ahead.text
    # Further behind than its present by more than the tolerance: another clock.
    old = take(follower, message(robot, plan, present - round(0.3 * NS), 0.0), clock, tol, EA,
               present)
    assert isinstance(old, BadCommand) and old.text.endswith(
        'its physics 0.72 s behind it)'), old
