"""Tests of the simulated winch driver physics: statics, energy, slack and tracking."""

import os
import subprocess
import sys

from cspr_dynamic_traj.sim.physics import CableParams
from cspr_dynamic_traj.sim.physics import ServoParams
from cspr_dynamic_traj.sim.physics import SlackDetector
from cspr_dynamic_traj.sim.physics import WinchSimulator
import numpy as np
import pytest

# Anchors all at z = 0: the natural frequency of a horizontal circle is sqrt(g / depth).
ANCHORS = np.array([[2.0, 1.0, 0.0], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.0]])
# Anchors at different heights and in another order.
ANCHORS_UNEVEN = np.array([[-1.0, 3.0, 1.0], [2.0, 1.0, 0.5], [-3.0, -2.0, -0.3]])
CENTRE = np.array([-1.0, 1.0, -2.0])
G = 9.81
GVEC = np.array([0.0, 0.0, -G])
DT = 1.0 / 500.0
ZERO = np.zeros(3)


# ------------------------------------------------------------------ references
def _solve_tensions(anchors: np.ndarray, p: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Solve sum_i tau_i u_i = force, independently of the code under test."""
    d = anchors - p
    units = d / np.linalg.norm(d, axis=1)[:, None]
    return np.linalg.solve(units.T, force)


def _reference_tensions(p, v, lengths, rates, ea, damping, anchors=ANCHORS) -> np.ndarray:
    """Apply the unilateral Kelvin-Voigt law with numpy."""
    d = anchors - p
    rho = np.linalg.norm(d, axis=1)
    rho_dot = -(d @ v) / rho
    tau = ea * (rho - lengths) / lengths + damping * (rho_dot - rates)
    return np.where(rho > lengths, np.maximum(tau, 0.0), 0.0)


def _circle_plan(radius, omega, ramp, duration, mass):
    """
    Plan a horizontal circle about CENTRE with a quintic amplitude ramp, at DT.

    Return times, positions, cable lengths, length rates and the inverse-dynamics
    tensions solving sum_i tau_i u_i = m (p_ddot - g) (negative where infeasible).
    """
    t = np.arange(int(round(duration / DT))) * DT
    x = np.clip(t / ramp, 0.0, 1.0)
    amp = radius * (10 * x**3 - 15 * x**4 + 6 * x**5)
    amp_d = radius / ramp * (30 * x**2 - 60 * x**3 + 30 * x**4)
    amp_dd = radius / ramp**2 * (60 * x - 180 * x**2 + 120 * x**3)
    radial = np.stack([np.cos(omega * t), np.sin(omega * t), 0.0 * t], axis=1)
    tangent = np.stack([-np.sin(omega * t), np.cos(omega * t), 0.0 * t], axis=1)
    p = CENTRE + amp[:, None] * radial
    p_d = amp_d[:, None] * radial + (amp * omega)[:, None] * tangent
    p_dd = ((amp_dd - amp * omega**2)[:, None] * radial
            + (2.0 * amp_d * omega)[:, None] * tangent)
    d = ANCHORS[None, :, :] - p[:, None, :]
    rho = np.linalg.norm(d, axis=2)
    rho_dot = -np.einsum('nij,nj->ni', d, p_d) / rho
    units = np.transpose(d / rho[:, :, None], (0, 2, 1))
    tau = np.linalg.solve(units, (mass * (p_dd - GVEC))[:, :, None])[:, :, 0]
    return t, p, rho, rho_dot, tau


def _kick_run(sim, v0, seconds):
    """Start at CENTRE with velocity v0, winches locked; return (E0, max rise, max drop)."""
    lengths = sim.unstretched_lengths
    sim.reset_state(CENTRE * 1.0, v0, lengths)
    e0 = sim.energy
    rise = drop = 0.0
    for _ in range(int(round(seconds / DT))):
        # rho_ref = L and tau_ref = 0 make L_cmd = L: the winches hold still.
        sim.step(DT, lengths, ZERO, ZERO)
        rise = max(rise, sim.energy - e0)
        drop = max(drop, e0 - sim.energy)
    return e0, rise, drop


# ---------------------------------------------------------------------- statics
@pytest.mark.parametrize('anchors', [ANCHORS, ANCHORS_UNEVEN])
def test_static_hold_stays_put_with_static_tensions(anchors):
    mass = 5.0
    sim = WinchSimulator(anchors, mass, G)
    expected = _solve_tensions(anchors, CENTRE, -mass * GVEC)
    assert np.all(expected > 0.0)
    tau = sim.reset_at_rest(CENTRE, tau_ref=expected)
    np.testing.assert_allclose(tau, expected, rtol=1e-9)
    rho = np.linalg.norm(anchors - CENTRE, axis=1)
    for _ in range(int(5.0 / DT)):
        sim.step(DT, rho, ZERO, expected, p_ref=CENTRE)
    assert sim.time == pytest.approx(5.0)
    assert np.linalg.norm(sim.position - CENTRE) < 1e-4
    assert sim.stats.max_position_error < 1e-4
    np.testing.assert_allclose(sim.tensions, expected, rtol=1e-3)
    np.testing.assert_allclose(sim.stats.min_tension, expected, rtol=1e-3)
    np.testing.assert_allclose(sim.stats.max_tension, expected, rtol=1e-3)
    assert sim.slack_events == []
    assert not sim.is_slack.any()


@pytest.mark.parametrize('p0, message', [
    (CENTRE + [4.0, 0.0, 0.0], 'outside the static workspace'),
    (CENTRE * [1.0, 1.0, -1.0], 'outside the static workspace'),
    ([-1.0, 1.0, 0.0], 'coplanar'),
])
def test_reset_at_rest_outside_static_workspace_raises(p0, message):
    sim = WinchSimulator(ANCHORS, 5.0, G)
    with pytest.raises(ValueError, match=message):
        sim.reset_at_rest(np.array(p0))


def test_reset_at_rest_rejects_inconsistent_tau_ref():
    sim = WinchSimulator(ANCHORS, 5.0, G)
    with pytest.raises(ValueError, match='cannot hold the mass at rest'):
        sim.reset_at_rest(CENTRE, tau_ref=[10.0, 10.0, 10.0])


# ----------------------------------------------------------------- cable model
def test_tensions_and_force_follow_the_unilateral_law():
    cable = CableParams(ea=2.0e5, damping=50.0)
    mass = 5.0
    sim = WinchSimulator(ANCHORS, mass, G, cable=cable)
    p = CENTRE + [0.01, -0.02, 0.005]
    rho = np.linalg.norm(ANCHORS - p, axis=1)
    u2 = (ANCHORS[1] - p) / rho[1]
    # Cable 1 slack by 1 cm; cable 2 stretched 0.1 mm but shortening at 0.5 m/s, so its
    # damping term would push: it must read 0; cable 3 plainly taut.
    lengths = np.array([rho[0] + 0.01, rho[1] - 1e-4, rho[2] - 5e-4])
    v = 0.5 * u2
    sim.reset_state(p, v, lengths)
    expected = _reference_tensions(p, v, lengths, ZERO, cable.ea, cable.damping)
    assert expected[0] == 0.0 and expected[1] == 0.0 and expected[2] > 0.0
    np.testing.assert_allclose(sim.tensions, expected, rtol=1e-12, atol=0.0)
    assert sim.tensions[0] == 0.0 and sim.tensions[1] == 0.0
    # The net force is sum tau_i u_i + m g: compare with the velocity change over 1 us.
    units = (ANCHORS - p) / rho[:, None]
    accel = GVEC + expected @ units / mass
    sim.step(1e-6, lengths, ZERO, ZERO)
    np.testing.assert_allclose((sim.velocity - v) / 1e-6, accel, rtol=1e-3)


def test_tension_damping_uses_the_winch_rate():
    cable = CableParams(ea=2.0e5, damping=50.0)
    sim = WinchSimulator(ANCHORS, 5.0, G, cable=cable)
    tau0 = sim.reset_at_rest(CENTRE)
    rho = sim.lengths
    rates = np.array([0.1, -0.1, 0.0])  # m/s, feed-forward makes the winches move now
    sim.step(DT, rho, rates, tau0)
    expected = _reference_tensions(sim.position, sim.velocity, sim.unstretched_lengths,
                                   sim.unstretched_rates, cable.ea, cable.damping)
    np.testing.assert_allclose(sim.tensions, expected, rtol=1e-9)
    np.testing.assert_allclose(sim.unstretched_rates, rates * cable.ea / (cable.ea + tau0),
                               rtol=1e-3)


def test_servo_saturates_at_speed_max():
    servo = ServoParams(bandwidth=200.0, speed_max=1.5)
    sim = WinchSimulator(ANCHORS, 5.0, G, servo=servo)
    tau0 = sim.reset_at_rest(CENTRE)
    l0 = sim.unstretched_lengths
    jump = sim.lengths + [0.5, 0.0, 0.0]  # a 0.5 m step on cable 1, no feed-forward
    for _ in range(25):
        sim.step(DT, jump, ZERO, tau0)
        assert abs(sim.unstretched_rates[0]) <= servo.speed_max
    assert sim.unstretched_rates[0] == servo.speed_max
    assert sim.unstretched_lengths[0] - l0[0] == pytest.approx(1.5 * 25 * DT, rel=1e-9)


# ---------------------------------------------------------- energy and stability
def _assert_energy(integrator, rise, drop, kinetic):
    """RK4 below its stability limit only dissipates; Verlet's error is bounded, both ways."""
    if integrator == 'rk4':
        assert rise < 1e-6 * kinetic
        assert drop < 0.03 * kinetic
    else:
        # (lambda h)**2 / 8 of the vibration's energy at the automatic bound lambda h <= 0.1.
        assert max(rise, drop) < 2e-3 * kinetic


@pytest.mark.parametrize('integrator', ['verlet', 'rk4'])
def test_energy_conserved_without_damping(integrator):
    mass = 5.0
    sim = WinchSimulator(ANCHORS, mass, G, cable=CableParams(ea=2.0e5, damping=0.0),
                         integrator=integrator)
    sim.reset_at_rest(CENTRE)
    v0 = np.array([0.02, 0.01, 0.0])  # elastic vibration of ~0.1 mm: cables stay taut
    e0, rise, drop = _kick_run(sim, v0, 3.0)
    kinetic = 0.5 * mass * v0 @ v0
    assert sim.stats.slack_event_count == 0
    bound = 1e-6 if integrator == 'rk4' else 1e-3
    assert max(rise, drop) < bound * kinetic
    assert np.linalg.norm(sim.position - CENTRE) < 1e-3


def test_verlet_energy_error_does_not_drift():
    mass = 5.0
    sim = WinchSimulator(ANCHORS, mass, G, cable=CableParams(ea=2.0e5, damping=0.0))
    sim.reset_at_rest(CENTRE)
    lengths = sim.unstretched_lengths
    v0 = np.array([0.02, 0.01, 0.0])
    sim.reset_state(CENTRE * 1.0, v0, lengths)
    e0 = sim.energy
    errors = []
    for _ in range(int(round(20.0 / DT))):
        sim.step(DT, lengths, ZERO, ZERO)
        errors.append(abs(sim.energy - e0))
    third = len(errors) // 3
    first, last = max(errors[:third]), max(errors[-third:])
    # Symplectic: the error oscillates; a drift would grow it over 20 s (100 000 substeps).
    assert last < 1.5 * first
    assert last < 1e-3 * 0.5 * mass * v0 @ v0


@pytest.mark.parametrize('integrator', ['verlet', 'rk4'])
@pytest.mark.parametrize('ea', [1.0e3, 1.0e6])
@pytest.mark.parametrize('mass', [0.5, 20.0])
@pytest.mark.parametrize('scale', [0.18, 1.2])  # cable lengths 0.5-0.74 m or 3.4-4.9 m
def test_integrator_stable_over_stiffness_mass_and_length_range(ea, mass, scale, integrator):
    anchors, centre = ANCHORS * scale, CENTRE * scale
    sim = WinchSimulator(anchors, mass, G, cable=CableParams(ea=ea, damping=0.0),
                         integrator=integrator)
    sim.reset_at_rest(centre)
    lengths = sim.unstretched_lengths
    assert 0.5 <= sim.lengths.min() and sim.lengths.max() <= 5.0
    # Kick to an elastic vibration of 30 % of the smallest static stretch: stays taut.
    omega = np.sqrt(ea * np.sum(1.0 / lengths) / mass)
    v0 = 0.3 * np.min(sim.lengths - lengths) * omega * np.array([0.6, 0.48, 0.64])
    sim.reset_state(centre, v0, lengths)
    e0, kinetic = sim.energy, 0.5 * mass * v0 @ v0
    rise = drop = 0.0
    for _ in range(int(1.0 / DT)):
        sim.step(DT, lengths, ZERO, ZERO)
        rise, drop = max(rise, sim.energy - e0), max(drop, e0 - sim.energy)
    assert sim.stats.slack_event_count == 0
    assert sim.last_substep <= DT / 10
    _assert_energy(integrator, rise, drop, kinetic)
    assert np.linalg.norm(sim.position - centre) < 10 * np.linalg.norm(v0) / omega


@pytest.mark.parametrize('integrator', ['verlet', 'rk4'])
def test_no_blow_up_stiff_light_with_slack_bounces(integrator):
    mass = 0.5
    v0 = np.array([0.5, 0.3, 0.2])  # far beyond the 10 um static stretch: cables go slack
    sim = WinchSimulator(ANCHORS, mass, G, cable=CableParams(ea=1.0e6, damping=0.0),
                         integrator=integrator)
    sim.reset_at_rest(CENTRE)
    e0, rise, drop = _kick_run(sim, v0, 2.0)
    assert sim.stats.slack_event_count > 0
    assert max(rise, drop) < 0.01 * 0.5 * mass * v0 @ v0  # kinks at slack cost accuracy
    assert np.linalg.norm(sim.position - CENTRE) < 0.1
    # With damping the same rattle only loses energy.
    damped = WinchSimulator(ANCHORS, mass, G, cable=CableParams(ea=1.0e6, damping=50.0),
                            integrator=integrator)
    damped.reset_at_rest(CENTRE)
    e0, rise, drop = _kick_run(damped, v0, 2.0)
    assert rise < 1e-12 * abs(e0)
    assert drop > 0.9 * 0.5 * mass * v0 @ v0


# ------------------------------------------------------------------------ slack
def test_fast_payout_goes_slack_and_never_pushes():
    mass, speed, payout = 5.0, 2.0, 0.05
    sim = WinchSimulator(ANCHORS, mass, G)
    tau0 = sim.reset_at_rest(CENTRE)
    rho0 = sim.lengths
    for k in range(int(1.0 / DT)):
        t = k * DT
        rho, rate = rho0.copy(), np.zeros(3)
        rho[0] += min(speed * t, payout)
        rate[0] = speed if speed * t < payout else 0.0
        sim.step(DT, rho, rate, tau0)
        assert np.all(sim.tensions >= 0.0)
        if k < 50:
            assert sim.is_slack[0] and sim.tensions[0] == 0.0
    first = sim.slack_events[0]
    assert first.cable == 1 and first.t_start < 0.01 and not first.ongoing
    # Once cable 1 lets go the mass accelerates away from its anchor at tau1 / m, so the
    # cable is taut again after about sqrt(2 payout m / tau1).
    t_catch = np.sqrt(2.0 * payout * mass / tau0[0])
    assert 0.8 * t_catch < first.duration < 1.5 * t_catch
    assert sim.stats.min_tension[0] == 0.0
    assert min(sim.stats.min_tension) >= 0.0


def test_slack_detector_debounces_chatter():
    detector = SlackDetector(threshold=0.05, dwell=2e-3)
    h = 1e-4
    times = np.arange(600) * h
    tensions = np.full(600, 10.0)
    tensions[100:200] = 0.0                     # slack
    tensions[200:300:2] = 0.01                  # chatter inside the band
    tensions[300:310] = 5.0                     # re-tensioned, shorter than the dwell
    tensions[310] = 0.0                         # ... and slack again
    # From 3.11 ms on it stays at 10 N: the event closes there.
    for t, tau in zip(times, tensions):
        detector.update(t, tau, 10.0, 10.0)
    events = detector.events(times[-1])
    assert len(events) == 1
    assert events[0].cable == 1
    assert events[0].t_start == pytest.approx(100 * h)
    assert events[0].duration == pytest.approx(211 * h)
    assert not events[0].ongoing and not detector.any_open


# --------------------------------------------------------------------- tracking
def test_tracks_a_dynamic_circle_outside_the_static_workspace():
    mass, radius, ramp = 10.0, 1.5, 4.0
    omega = np.sqrt(G / 2.0)  # natural frequency at 2 m below the anchor plane
    duration = ramp + 2 * 2 * np.pi / omega
    t, p, rho, rho_dot, tau = _circle_plan(radius, omega, ramp, duration, mass)
    # Outside the static workspace: holding those points at rest would need a push.
    static = np.array([_solve_tensions(ANCHORS, q, -mass * GVEC) for q in p[t > ramp]])
    assert np.any(static < 0.0)
    assert tau.min() > 5.0  # the plan itself keeps every cable taut
    sim = WinchSimulator(ANCHORS, mass, G)
    sim.reset_at_rest(CENTRE, tau_ref=tau[0])
    worst = 0.0
    for k in range(len(t)):
        if k > 0:
            worst = max(worst, np.max(np.abs(sim.tensions - tau[k]) / tau[k]))
        sim.step(DT, rho[k], rho_dot[k], tau[k], p_ref=p[k])
    stats = sim.stats
    assert stats.max_position_error < 2e-3
    assert max(stats.max_length_error) < 2e-3
    assert stats.slack_event_count == 0 and min(stats.min_tension) > 0.0
    assert worst < 0.10


def _circle_run(integrator, hermite, mass=10.0):
    """Follow the circle of test_tracks_a_dynamic_circle...; return (sim, tensions[k])."""
    radius, ramp = 1.5, 4.0
    omega = np.sqrt(G / 2.0)
    t, p, rho, rho_dot, tau = _circle_plan(radius, omega, ramp, ramp + 4.0, mass)
    sim = WinchSimulator(ANCHORS, mass, G, integrator=integrator)
    sim.reset_at_rest(CENTRE, tau_ref=tau[0])
    out = np.zeros_like(tau)
    for k in range(len(t) - 1):
        out[k] = sim.tensions
        if hermite:
            sim.step_hermite(DT, (rho[k], rho_dot[k], tau[k]),
                             (rho[k + 1], rho_dot[k + 1], tau[k + 1]), p_ref=p[k])
        else:
            sim.step(DT, rho[k], rho_dot[k], tau[k], p_ref=p[k])
    out[-1] = sim.tensions
    return sim, out, tau


@pytest.mark.parametrize('hermite', [False, True])
def test_verlet_agrees_with_rk4(hermite):
    fast, tau_fast, _ = _circle_run('verlet', hermite)
    ref, tau_ref, planned = _circle_run('rk4', hermite)
    # The two integrators of the same model: tensions within 0.5 % of the planned ones,
    # positions within 10 um over 8 s (about 4 periods of the circle).
    assert np.max(np.abs(tau_fast - tau_ref) / planned) < 5e-3
    assert np.linalg.norm(fast.position - ref.position) < 1e-5


def test_hermite_command_beats_the_zero_order_hold():
    _, held, planned = _circle_run('verlet', hermite=False)
    _, smooth, _ = _circle_run('verlet', hermite=True)
    worst_held = np.max(np.abs(held[1:] - planned[1:]) / planned[1:])
    worst_smooth = np.max(np.abs(smooth[1:] - planned[1:]) / planned[1:])
    # Knowing both ends of the period, the winch command carries no 0.5 rho_ddot dt^2
    # lag into the stiff cable.
    assert worst_smooth < 0.05
    assert worst_smooth < 0.5 * worst_held


@pytest.mark.parametrize('start, end, message', [
    ([3.6, 4.1, 2.8], None, 'start rho must have shape'),
    (([3.6, 4.1, 2.8], ZERO), None, r'start must be \(rho, rho_dot, tau\)'),
    (([3.6, 4.1, 2.8], ZERO, ZERO), ([3.6, 0.0, 2.8], ZERO, ZERO), 'end rho must be > 0'),
    (([3.6, 4.1, 2.8], [np.inf, 0.0, 0.0], ZERO), None, 'start rho_dot must be finite'),
])
def test_step_hermite_rejects_bad_setpoints(start, end, message):
    sim = WinchSimulator(ANCHORS, 5.0, G)
    sim.reset_at_rest(CENTRE)
    before = sim.position
    good = ([3.6, 4.1, 2.8], ZERO, ZERO)
    with pytest.raises(ValueError, match=message):
        sim.step_hermite(DT, start, good if end is None else end)
    assert sim.time == 0.0 and np.all(sim.position == before)


def test_step_hermite_in_pieces_equals_one_step():
    whole, pieces = (WinchSimulator(ANCHORS, 5.0, G, substep=1e-4) for _ in range(2))
    for sim in (whole, pieces):
        sim.reset_at_rest(CENTRE)
    rho = whole.lengths
    start = (rho, ZERO, whole.tensions)
    end = (rho + [2e-4, -1e-4, 3e-4], np.array([0.05, -0.02, 0.1]), whole.tensions * 1.01)
    whole.step_hermite(4 * DT, start, end)
    for k in range(4):
        pieces.step_hermite(4 * DT, start, end, span=(k * DT, (k + 1) * DT))
    assert pieces.time == pytest.approx(whole.time)
    # The same curve on the same substep grid, in four calls: equal to rounding.
    np.testing.assert_allclose(pieces.position, whole.position, atol=1e-12)
    np.testing.assert_allclose(pieces.unstretched_lengths, whole.unstretched_lengths,
                               atol=1e-12)
    with pytest.raises(ValueError, match='span must satisfy'):
        pieces.step_hermite(DT, start, end, span=(0.5 * DT, 0.25 * DT))


def test_slack_history_is_bounded_and_totals_cover_every_event():
    detector = SlackDetector(threshold=0.05, dwell=0.0, history=5)
    t = 0.0
    for _ in range(20):  # 20 slack phases of 1 ms on cable 2
        detector.update(t, 10.0, 0.0, 10.0)
        detector.update(t + 1e-3, 10.0, 10.0, 10.0)
        detector.update(t + 2e-3, 10.0, 10.0, 10.0)
        t += 1e-2
    assert detector.count == 20
    events = detector.events(t)
    assert len(events) == 5 and [e.cable for e in events] == [2] * 5
    assert detector.slack_time(t) == pytest.approx((0.0, 20 * 1e-3, 0.0))
    changes = detector.take_changes(t)
    assert len(changes) == 5 and not any(e.ongoing for e in changes)
    assert detector.take_changes(t) == [] and not detector.changed
    detector.update(t, 0.0, 10.0, 10.0)
    assert detector.changed
    assert detector.take_changes(t + 0.5)[0].duration == pytest.approx(0.5)
    assert detector.slack_time(t + 0.5)[0] == pytest.approx(0.5)


def test_infeasible_stream_goes_slack():
    mass, radius, ramp = 10.0, 1.5, 4.0
    omega = 2.0 * np.sqrt(G / 2.0)  # twice the natural frequency
    t, p, rho, rho_dot, tau = _circle_plan(radius, omega, ramp, 3.0, mass)
    negative = np.flatnonzero(tau.min(axis=1) < 0.0)
    assert negative.size > 0
    t_neg, cable_neg = t[negative[0]], int(np.argmin(tau[negative[0]])) + 1
    sim = WinchSimulator(ANCHORS, mass, G)
    sim.reset_at_rest(CENTRE)
    for k in range(len(t)):
        # A real driver cannot command a push: clamp at 0.
        sim.step(DT, rho[k], rho_dot[k], np.maximum(tau[k], 0.0), p_ref=p[k])
        assert np.all(sim.tensions >= 0.0)
    events = sim.slack_events
    assert events, 'an infeasible stream must slacken a cable'
    assert events[0].cable == cable_neg
    assert abs(events[0].t_start - t_neg) < 0.05
    assert len(events) < 50  # physical slack phases, not numerical chatter
    assert sim.stats.slack_event_count == len(events)
    assert min(sim.stats.min_tension) == 0.0
    assert sim.stats.max_position_error > 0.01


# ------------------------------------------------------------------- validation
@pytest.mark.parametrize('kwargs, message', [
    ({'anchors': np.zeros((2, 3))}, r'anchors must have shape \(3, 3\)'),
    ({'anchors': np.full((3, 3), np.nan)}, 'anchors must be finite'),
    ({'mass': 0.0}, 'mass must be a finite number > 0'),
    ({'mass': float('inf')}, 'mass must be a finite number > 0'),
    ({'gravity': -9.81}, 'gravity must be a finite number > 0'),
    ({'gravity': [0.0, -9.81]}, r'gravity must have shape \(3,\)'),
    ({'substep': 0.0}, 'substep must be a finite number > 0'),
    ({'integrator': 'euler'}, 'integrator must be one of verlet, rk4'),
    ({'slack_dwell': -1.0}, 'slack dwell must be a finite number >= 0'),
    ({'cable': 2.0e5}, 'cable must be a CableParams'),
])
def test_constructor_rejects_bad_input(kwargs, message):
    args = {'anchors': ANCHORS, 'mass': 5.0, 'gravity': G, **kwargs}
    with pytest.raises(ValueError, match=message):
        WinchSimulator(**args)


@pytest.mark.parametrize('make, message', [
    (lambda: CableParams(ea=0.0), 'CableParams.ea must be a finite number > 0'),
    (lambda: CableParams(damping=-1.0), 'CableParams.damping must be a finite number >= 0'),
    (lambda: ServoParams(bandwidth=0.0), 'ServoParams.bandwidth must be'),
    (lambda: ServoParams(speed_max=float('nan')), 'ServoParams.speed_max must be'),
])
def test_params_reject_bad_values(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize('args, message', [
    ((0.0, [3.6, 4.1, 2.8], ZERO, ZERO), 'dt must be a finite number > 0'),
    ((DT, [3.6, 4.1], ZERO, ZERO), r'rho_ref must have shape \(3,\)'),
    ((DT, [3.6, -4.1, 2.8], ZERO, ZERO), 'rho_ref must be > 0'),
    ((DT, [3.6, 4.1, 2.8], [0.0, np.nan, 0.0], ZERO), 'rho_dot_ref must be finite'),
    ((DT, [3.6, 4.1, 2.8], ZERO, 'abc'), 'tau_ref must'),
])
def test_step_rejects_bad_setpoints(args, message):
    sim = WinchSimulator(ANCHORS, 5.0, G)
    sim.reset_at_rest(CENTRE)
    with pytest.raises(ValueError, match=message):
        sim.step(*args)


def test_use_before_reset_and_bad_state_raise():
    sim = WinchSimulator(ANCHORS, 5.0, G)
    with pytest.raises(RuntimeError, match='reset_at_rest'):
        sim.step(DT, [3.6, 4.1, 2.8], ZERO, ZERO)
    with pytest.raises(ValueError, match='unstretched lengths must be > 0'):
        sim.reset_state(CENTRE, ZERO, [3.6, 0.0, 2.8])


def test_physics_is_ros_free():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    code = ('import sys, cspr_dynamic_traj.sim.physics; '
            'sys.exit(any(m.split(".")[0] == "rclpy" for m in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code], cwd=root).returncode == 0
