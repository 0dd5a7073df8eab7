"""
Physics of the simulated three-cable winch driver (ROS-free, numpy only).

A point mass hangs from three elastic cables whose unstretched lengths are paid out by
three position-servoed winches.  The driver receives cable setpoints (rho_ref, rho_dot_ref,
tau_ref) and the simulator integrates the real dynamics, so a setpoint stream that is not
dynamically feasible shows up as slack cables and tracking error instead of being copied.

Model (SI units, REP 103, z up):

* mass ``m`` at ``p`` with velocity ``v``; gravity ``g`` is (0, 0, -g) or any 3-vector;
* cable ``i`` runs from the point to the anchor ``a_i``; geometric length
  ``rho_i = |a_i - p|``; unit vector ``u_i = (a_i - p) / rho_i``;
* tension ``tau_i = EA (rho_i - L_i) / L_i + c (rho_dot_i - L_dot_i)`` when
  ``rho_i > L_i``, clamped at 0 (a cable pulls, never pushes, and damping must not make
  it push either), and exactly 0 when ``rho_i <= L_i``;
* ``m dv/dt = m g + sum_i tau_i u_i``;
* winch ``i`` is a first-order position loop with velocity feed-forward and a speed
  limit: ``L_dot_i = sat(L_dot_cmd_i + bandwidth (L_cmd_i(t) - L_i), speed_max)``, with
  ``L_cmd = rho_ref EA / (EA + tau_ref)`` (the setpoint length less the stretch the
  setpoint tension implies) held as ``L_cmd(t0) + L_dot_cmd (t - t0)`` within a period
  (``step``), or following the cubic Hermite curve between two known setpoints
  (``step_hermite``, what a drive with one sample of look-ahead does).

Why a first-order servo: it is what a velocity-controlled winch drive under a proportional
position loop looks like when its inner speed loop is much faster than the position loop
(the usual industrial arrangement).  With velocity feed-forward its tracking error of a
ramp is zero, so the lag is only the correction of the piecewise-linear command, about
``L_ddot dt / (2 bandwidth)``; a second-order loop with only velocity feed-forward would
lag by ``L_ddot / bandwidth**2``, five times more at 500 Hz and 200 rad/s.

Why velocity Verlet: the dynamics mix a stiff axial mode (up to a few thousand rad/s),
viscous damping on the stretch rate and the servo state.  Stability, not accuracy, sets
the substep, and the budget is tight (a 1 kHz stream, at least ten substeps a period, in
Python).  Verlet needs one force evaluation a substep where RK4 needs four; it is second
order, stable for ``|lambda| h < 2`` and, for an undamped cable, symplectic: the elastic
energy's error stays bounded, about ``(lambda h)**2 / 8`` of the vibration's energy, and
never drifts, where RK4 slowly damps the stiffest mode.  The automatic substep keeps
``|lambda|_max h <= 0.1`` (and at least ten substeps per control period).  RK4 stays
available (``integrator='rk4'``, ``|lambda| h <= 0.3``) as the reference the tests compare
Verlet with.  The core runs on plain floats: a numpy call costs microseconds, which is the
whole budget of a substep for three cables.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Callable, Deque, List, Optional, Sequence, Tuple

import numpy as np

Vec3 = Tuple[float, float, float]
isfinite = math.isfinite

# |lambda|_max * h bound for the automatic substep.  RK4 is stable up to ~2.8 and damps
# the stiffest mode by (lambda h)**6 / 144 a step; Verlet is stable up to 2 and its energy
# error, bounded and without drift, is about (lambda h)**2 / 8 of the vibration's energy.
_STEP_BOUND = {'rk4': 0.3, 'verlet': 0.1}
# At least ten substeps per control period, however large a step stability allows.
_MIN_SUBSTEPS = 10
# Static tensions below this fraction of m|g| count as zero (boundary of the workspace).
_STATIC_TENSION_TOL = 1e-9
_SINGULAR_COND = 1e10
INTEGRATORS = ('verlet', 'rk4')
# Slack events kept for read-out; the count and slack times cover every event.
EVENT_HISTORY = 1000


def _gravity_vector(gravity) -> np.ndarray:
    """Accept g > 0 (along -z) or a finite 3-vector."""
    if np.ndim(gravity) == 0:
        _require_positive('gravity', gravity,
                          'the magnitude g in m/s^2 acting along -z, or a 3-vector')
        return np.array([0.0, 0.0, -float(gravity)])
    return _as_array('gravity', gravity, (3,), 'm/s^2, or a scalar g > 0 along -z')


def _as_array(name: str, value, shape: Tuple[int, ...], accepted: str) -> np.ndarray:
    """Return ``value`` as a float array of ``shape``; ValueError saying what is accepted."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be an array of shape {shape} ({accepted}); '
                         f'got {value!r}') from None
    if arr.shape != shape:
        raise ValueError(f'{name} must have shape {shape} ({accepted}); got shape '
                         f'{arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} must be finite ({accepted}); got {arr.tolist()}')
    return arr


def _vec3(name: str, value, accepted: str) -> Vec3:
    """Return a finite 3-vector as floats; ValueError saying what is accepted."""
    if type(value) is tuple and len(value) == 3:  # the hot path: a setpoint's own tuple
        x, y, z = value
        if type(x) is float and type(y) is float and type(z) is float and \
                isfinite(x) and isfinite(y) and isfinite(z):
            return value
    if isinstance(value, np.ndarray) and value.shape == (3,):
        items = value.tolist()
    elif isinstance(value, (list, tuple)) and len(value) == 3:
        items = value
    else:
        items = _as_array(name, value, (3,), accepted).tolist()
    try:
        out = (float(items[0]), float(items[1]), float(items[2]))
    except (TypeError, ValueError):
        out = tuple(_as_array(name, value, (3,), accepted).tolist())
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f'{name} must be finite ({accepted}); got {list(out)}')
    return out


def _lengths(name: str, value) -> Vec3:
    """Return three finite cable lengths > 0 m as floats; ValueError otherwise."""
    out = _vec3(name, value, 'metres, > 0')
    if min(out) <= 0.0:
        raise ValueError(f'{name} must be > 0 m, got {list(out)}')
    return out


def _require_positive(name: str, value, accepted: str) -> None:
    if not _is_real(value) or not value > 0.0:
        raise ValueError(f'{name} must be a finite number > 0 ({accepted}); got {value!r}')


def _require_nonnegative(name: str, value, accepted: str) -> None:
    if not _is_real(value) or not value >= 0.0:
        raise ValueError(f'{name} must be a finite number >= 0 ({accepted}); got {value!r}')


def _is_real(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) \
        and not isinstance(value, bool) and math.isfinite(float(value))


@dataclass(frozen=True)
class CableParams:
    """Axial rigidity and damping of one cable (the three cables are alike)."""

    ea: float = 2.0e5  # N, axial rigidity E*A
    damping: float = 50.0  # N*s/m, on the stretch rate rho_dot - L_dot

    def __post_init__(self) -> None:
        _require_positive('CableParams.ea', self.ea, 'N (axial rigidity E*A)')
        _require_nonnegative('CableParams.damping', self.damping, 'N*s/m')


@dataclass(frozen=True)
class ServoParams:
    """First-order winch position loop: bandwidth and speed limit."""

    bandwidth: float = 200.0  # rad/s, proportional gain of the position loop
    speed_max: float = 5.0  # m/s, saturation of L_dot

    def __post_init__(self) -> None:
        _require_positive('ServoParams.bandwidth', self.bandwidth, 'rad/s')
        _require_positive('ServoParams.speed_max', self.speed_max, 'm/s')


@dataclass(frozen=True)
class SlackEvent:
    """One interval during which cable ``cable`` (1..3) carried no tension."""

    cable: int
    t_start: float
    duration: float
    ongoing: bool = False  # True: still slack, duration is the time so far


@dataclass(frozen=True)
class SimStats:
    """Summary of a run since the last reset."""

    time: float
    min_tension: Vec3  # N, per cable, over every substep (+inf before the first step)
    max_tension: Vec3  # N, per cable, over every substep (-inf before the first step)
    slack_event_count: int
    slack_time: Vec3  # s, per cable, total time slack (open events included)
    max_position_error: float  # m, |p - p_ref|; nan if no p_ref was given
    rms_position_error: float  # m; nan if no p_ref was given
    max_length_error: Vec3  # m, per cable |rho - rho_ref|
    rms_length_error: Vec3  # m
    samples: int  # control periods that contributed to the errors


def static_tensions(anchors: np.ndarray, position: np.ndarray, mass: float,
                    gravity: np.ndarray) -> np.ndarray:
    """Solve sum_i tau_i u_i = -m g at ``position``; ValueError if outside the workspace."""
    anchors = _as_array('anchors', anchors, (3, 3), 'one anchor per row, metres')
    p = _as_array('position', position, (3,), 'metres')
    g = _as_array('gravity', gravity, (3,), 'm/s^2')
    _require_positive('mass', mass, 'kg')
    d = anchors - p
    rho = np.linalg.norm(d, axis=1)
    if np.any(rho <= 0.0):
        raise ValueError(f'position {p.tolist()} coincides with an anchor')
    unit_cols = (d / rho[:, None]).T
    if np.linalg.cond(unit_cols) > _SINGULAR_COND:
        raise ValueError(
            f'position {p.tolist()} is coplanar with the three anchors: the cables cannot '
            'balance a force out of that plane, so no static tensions exist')
    tau = np.linalg.solve(unit_cols, -mass * g)
    if np.any(tau <= _STATIC_TENSION_TOL * mass * max(np.linalg.norm(g), 1.0)):
        raise ValueError(
            f'position {p.tolist()} is outside the static workspace: holding it at rest '
            f'needs tensions {tau.tolist()} N, and cables can only pull (all must be > 0)')
    return tau


class SlackDetector:
    """Debounced slack events of three cables: open at zero tension, close when re-taut."""

    def __init__(self, threshold: float, dwell: float, history: int = EVENT_HISTORY) -> None:
        """
        Open an event when a tension is 0; close it once the tension stays > threshold.

        The event closes after the tension has stayed above ``threshold`` (N) for ``dwell``
        seconds; its end time is when it first rose above the threshold.  The band and the
        dwell keep numerical chatter around zero tension from making thousands of events.
        The last ``history`` events are kept; the count and slack time cover them all, so a
        long run that keeps going slack does not grow without bound.
        """
        _require_nonnegative('slack threshold', threshold, 'N')
        _require_nonnegative('slack dwell', dwell, 's')
        if not isinstance(history, int) or isinstance(history, bool) or history < 1:
            raise ValueError(f'slack history must be an integer >= 1 (events kept); '
                             f'got {history!r}')
        self.threshold = float(threshold)
        self.dwell = float(dwell)
        self.count = 0  # events ever opened
        self._events: Deque[List[float]] = deque(maxlen=history)  # [cable, start, end|nan]
        self._changes: Deque[List[float]] = deque(maxlen=2 * history)  # opened, closed
        self._closed_time = [0.0, 0.0, 0.0]
        self._open: List[Optional[List[float]]] = [None, None, None]
        self._taut_since: List[Optional[float]] = [None, None, None]

    @property
    def any_open(self) -> bool:
        """Return True while at least one cable has an open event."""
        return self._open[0] is not None or self._open[1] is not None \
            or self._open[2] is not None

    @property
    def is_open(self) -> Tuple[bool, bool, bool]:
        """Per cable: True while its slack event is open."""
        return tuple(event is not None for event in self._open)

    @property
    def changed(self) -> bool:
        """Return True if an event opened or closed since the last ``take_changes``."""
        return bool(self._changes)

    def update(self, t: float, *tensions: float) -> bool:
        """Feed the three tensions at time ``t``; return True if any event is open."""
        for i, tau in enumerate(tensions):
            event = self._open[i]
            if tau <= 0.0:
                self._taut_since[i] = None
                if event is None:
                    event = [i + 1, t, math.nan]
                    self._events.append(event)
                    self._changes.append(event)
                    self._open[i] = event
                    self.count += 1
            elif event is not None:
                if tau <= self.threshold:
                    self._taut_since[i] = None  # inside the band: not re-tensioned yet
                elif self._taut_since[i] is None:
                    self._taut_since[i] = t
                elif t - self._taut_since[i] >= self.dwell:
                    event[2] = self._taut_since[i]
                    self._closed_time[i] += event[2] - event[1]
                    self._changes.append(event)
                    self._open[i] = None
                    self._taut_since[i] = None
        return self.any_open

    def events(self, now: float) -> List[SlackEvent]:
        """Kept events in start order; an open one reports its duration up to ``now``."""
        return [_slack_event(event, now) for event in self._events]

    def take_changes(self, now: float) -> List[SlackEvent]:
        """Return the events opened or closed since the last call, in start order, once each."""
        seen, out = set(), []
        for event in self._changes:
            if id(event) not in seen:
                seen.add(id(event))
                out.append(event)
        self._changes.clear()
        return [_slack_event(event, now) for event in sorted(out, key=lambda e: e[1])]

    def slack_time(self, now: float) -> Vec3:
        """Total time each cable has been slack (s), open events up to ``now`` included."""
        total = list(self._closed_time)
        for i, event in enumerate(self._open):
            if event is not None:
                total[i] += now - event[1]
        return tuple(total)


def _slack_event(event: List[float], now: float) -> SlackEvent:
    """Return the SlackEvent of a stored [cable, start, end or nan] record."""
    cable, start, end = event
    ongoing = math.isnan(end)
    return SlackEvent(int(cable), start, (now if ongoing else end) - start, ongoing)


class WinchSimulator:
    """Point mass on three elastic cables driven by three speed-limited winch servos."""

    def __init__(self, anchors: np.ndarray, mass: float, gravity,
                 cable: CableParams = CableParams(), servo: ServoParams = ServoParams(),
                 substep: Optional[float] = None, slack_hysteresis: Optional[float] = None,
                 slack_dwell: float = 2.0e-3, integrator: str = 'verlet') -> None:
        """
        Build the simulator; the state is undefined until a ``reset_*`` call.

        ``gravity`` is either the magnitude g > 0 (acting along -z) or a 3-vector.
        ``substep`` fixes the integration step (s); None picks it per control period from
        the axial natural frequency (at least ten substeps per period).  Slack events use
        a ``SlackDetector`` with threshold ``slack_hysteresis`` (N, default 1e-3 m|g|) and
        ``slack_dwell`` (s).  ``integrator`` is ``verlet`` (one force evaluation a substep)
        or ``rk4`` (four; the reference the fast one is tested against).
        """
        self._anchors = _as_array('anchors', anchors, (3, 3), 'one anchor per row, metres')
        self._anchor_rows = [tuple(row) for row in self._anchors.tolist()]
        _require_positive('mass', mass, 'kg')
        self._mass = float(mass)
        self._gravity = _gravity_vector(gravity)
        if not isinstance(cable, CableParams):
            raise ValueError(f'cable must be a CableParams, got {type(cable).__name__}')
        if not isinstance(servo, ServoParams):
            raise ValueError(f'servo must be a ServoParams, got {type(servo).__name__}')
        self._cable = cable
        self._servo = servo
        if substep is not None:
            _require_positive('substep', substep, 's, or None to choose it automatically')
        self._substep = None if substep is None else float(substep)
        weight = self._mass * float(np.linalg.norm(self._gravity))
        if slack_hysteresis is None:
            slack_hysteresis = 1e-3 * weight if weight > 0.0 else 1e-6
        # Built once here to validate the two settings; rebuilt on every reset.
        self._slack = SlackDetector(slack_hysteresis, slack_dwell)
        if integrator not in INTEGRATORS:
            raise ValueError(f'integrator must be one of {", ".join(INTEGRATORS)}; '
                             f'got {integrator!r}')
        self.integrator = integrator
        self._rhs = self._make_rhs()
        self._powers_key: Optional[Tuple[int, float]] = None
        self._powers = np.zeros((0, 4))
        self._ready = False

    # ----------------------------------------------------------------- reset
    def reset_at_rest(self, p0: np.ndarray, tau_ref: Optional[np.ndarray] = None
                      ) -> np.ndarray:
        """
        Put the mass at rest at ``p0`` held statically; return the static tensions (N).

        The unstretched lengths are set so the elastic tensions equal the static solution
        and the winches hold them.  With three cables the static tensions are unique, so
        ``tau_ref`` (the tensions the caller will command) is only checked against them:
        ValueError if they differ by more than 1e-3 relative.
        """
        tau = static_tensions(self._anchors, p0, self._mass, self._gravity)
        p = np.asarray(p0, dtype=float)
        if tau_ref is not None:
            ref = _as_array('tau_ref', tau_ref, (3,), 'N')
            if np.any(np.abs(ref - tau) > 1e-3 * np.abs(tau)):
                raise ValueError(f'tau_ref {ref.tolist()} N cannot hold the mass at rest at '
                                 f'{p.tolist()}: the static tensions are {tau.tolist()} N')
        rho = np.linalg.norm(self._anchors - p, axis=1)
        ea = self._cable.ea
        self.reset_state(p, np.zeros(3), rho * ea / (ea + tau))
        return tau

    def reset_state(self, position: np.ndarray, velocity: np.ndarray,
                    unstretched: np.ndarray) -> None:
        """Set an arbitrary state; the winches then hold ``unstretched`` until commanded."""
        p = _as_array('position', position, (3,), 'metres')
        v = _as_array('velocity', velocity, (3,), 'm/s')
        lengths = _as_array('unstretched', unstretched, (3,), 'metres, > 0')
        if np.any(lengths <= 0.0):
            raise ValueError(f'unstretched lengths must be > 0 m, got {lengths.tolist()}')
        if np.any(np.linalg.norm(self._anchors - p, axis=1) <= 0.0):
            raise ValueError(f'position {p.tolist()} coincides with an anchor')
        self._state = [float(x) for x in (*p, *v, *lengths)]
        self._time = 0.0
        self._t0 = 0.0
        # Hold: L_cmd = L, no feed-forward.
        self._coeffs = [(float(x), 0.0, 0.0, 0.0) for x in lengths]
        self._last_substep = math.nan
        self._reset_records()
        self._ready = True

    def _reset_records(self) -> None:
        self._slack = SlackDetector(self._slack.threshold, self._slack.dwell)
        self._tmin = [math.inf] * 3
        self._tmax = [-math.inf] * 3
        self._pos_err_max = 0.0
        self._pos_err_sq = 0.0
        self._pos_samples = 0
        self._len_err_max = [0.0] * 3
        self._len_err_sq = [0.0] * 3
        self._samples = 0

    # ------------------------------------------------------------------ step
    def step(self, dt: float, rho_ref: np.ndarray, rho_dot_ref: np.ndarray,
             tau_ref: np.ndarray, p_ref: Optional[np.ndarray] = None) -> None:
        """
        Advance one control period ``dt`` with the setpoint held over it.

        The commanded length is ``rho_ref + rho_dot_ref (t - t0)`` within the period
        (zero-order hold plus the commanded rate) and the commanded tension is held.  A
        negative ``tau_ref`` is treated as 0: a driver cannot ask a cable to push.
        Tracking errors are sampled at the start of the period, where the setpoint (and
        ``p_ref``, if given) is defined.
        """
        self._require_ready()
        _require_positive('dt', dt, 's (one control period)')
        # Plain-float validation: numpy here would cost as much as several substeps.
        rho_r = _lengths('rho_ref', rho_ref)
        rate_r = _vec3('rho_dot_ref', rho_dot_ref, 'm/s')
        tau_r = _vec3('tau_ref', tau_ref, 'N')
        self._record_errors(rho_r, None if p_ref is None else _vec3('p_ref', p_ref, 'metres'))
        ea = self._cable.ea
        scale = [ea / (ea + max(tau, 0.0)) for tau in tau_r]
        # d/dt of rho EA/(EA + tau) less the tau_dot term, which the setpoint does not
        # carry and which is ~1e-3 of the rho_dot term for a stiff cable.
        self._advance(float(dt), [(r * k, v * k, 0.0, 0.0)
                                  for r, v, k in zip(rho_r, rate_r, scale)])

    def step_hermite(self, dt: float, start: Sequence, end: Sequence,
                     p_ref: Optional[np.ndarray] = None,
                     span: Optional[Tuple[float, float]] = None) -> None:
        """
        Advance ``dt`` from setpoint ``start`` to setpoint ``end``, both known in advance.

        Each is ``(rho, rho_dot, tau)``.  The winch command is the cubic Hermite curve of the
        unstretched length ``L_cmd = rho EA / (EA + tau)`` through its values and rates at
        both ends (the tension taken linear in between), as a drive with one sample of
        look-ahead follows it: no zero-order-hold error ``0.5 rho_ddot dt^2`` reaches the
        stiff cable as tension.  ``span`` = (s0, s1) advances only the part of the interval
        from s0 to s1 (0 <= s0 < s1 <= dt), for a caller that reaches ``end`` in pieces;
        tracking errors are sampled at ``start`` when s0 is 0.
        """
        self._require_ready()
        _require_positive('dt', dt, 's (the time from start to end)')
        ends = []
        for label, setpoint in (('start', start), ('end', end)):
            if not isinstance(setpoint, (list, tuple)) or len(setpoint) != 3:
                raise ValueError(f'{label} must be (rho, rho_dot, tau), three 3-vectors; '
                                 f'got {setpoint!r}')
            ends.append((_lengths(f'{label} rho', setpoint[0]),
                         _vec3(f'{label} rho_dot', setpoint[1], 'm/s'),
                         _vec3(f'{label} tau', setpoint[2], 'N')))
        (rho_a, rate_a, tau_a), (rho_b, rate_b, tau_b) = ends
        dt, ea = float(dt), self._cable.ea
        s0, s1 = (0.0, dt) if span is None else (float(span[0]), float(span[1]))
        if not 0.0 <= s0 < s1 <= dt * (1.0 + 1e-12):
            raise ValueError(f'span must satisfy 0 <= s0 < s1 <= dt = {dt:g} s; got {span!r}')
        if s0 == 0.0:
            ref = None if p_ref is None else _vec3('p_ref', p_ref, 'metres')
            self._record_errors(rho_a, ref)
        coeffs = []
        for i in range(3):
            ta, tb = max(tau_a[i], 0.0), max(tau_b[i], 0.0)
            tau_dot = (tb - ta) / dt
            ka, kb = ea / (ea + ta), ea / (ea + tb)
            # L = rho k(tau): dL/dt = rho_dot k - rho k^2 tau_dot / EA.
            la, lb = rho_a[i] * ka, rho_b[i] * kb
            ma = rate_a[i] * ka - rho_a[i] * ka * ka * tau_dot / ea
            mb = rate_b[i] * kb - rho_b[i] * kb * kb * tau_dot / ea
            slope = (lb - la) / dt
            c2, c3 = (3.0 * slope - 2.0 * ma - mb) / dt, (ma + mb - 2.0 * slope) / (dt * dt)
            # The same cubic in s - s0 (a Taylor shift), so the integration starts at 0.
            coeffs.append((la + s0 * (ma + s0 * (c2 + s0 * c3)),
                           ma + s0 * (2.0 * c2 + 3.0 * c3 * s0), c2 + 3.0 * c3 * s0, c3))
        self._advance(s1 - s0, coeffs)

    def _advance(self, dt: float, coeffs: List[Tuple[float, float, float, float]]) -> None:
        """Integrate ``dt`` under the cubic winch commands ``coeffs`` (one per cable, in s)."""
        self._t0 = self._time
        self._coeffs = coeffs
        n = self._substeps_for(dt)
        if self.integrator == 'rk4':
            self._integrate(n, dt / n)
        else:
            self._integrate_verlet(n, dt / n)
        self._time = self._t0 + dt
        px, py, pz, vx, vy, vz, l1, l2, l3 = self._state
        if not (isfinite(px) and isfinite(py) and isfinite(pz) and isfinite(vx)
                and isfinite(vy) and isfinite(vz) and isfinite(l1) and isfinite(l2)
                and isfinite(l3)):
            raise RuntimeError(f'simulation diverged at t = {self._time:.6f} s; '
                               'pass a smaller substep')

    def substep_for(self, dt: float) -> float:
        """Return the substep (s) that ``step(dt, ...)`` would use in the current state."""
        self._require_ready()
        _require_positive('dt', dt, 's')
        return float(dt) / self._substeps_for(float(dt))

    def _substeps_for(self, dt: float) -> int:
        if self._substep is not None:
            return max(1, math.ceil(dt / self._substep - 1e-9))
        return max(_MIN_SUBSTEPS,
                   math.ceil(dt * self._max_rate() / _STEP_BOUND[self.integrator]))

    def _max_rate(self) -> float:
        """Bound the largest |eigenvalue| of the linearised dynamics (1/s)."""
        ea, c, m = self._cable.ea, self._cable.damping, self._mass
        # Stiffness matrix sum (EA/L_i) u_i u_i^T: its largest eigenvalue <= its trace.
        stiff = ea * sum(1.0 / length for length in self._state[6:9])
        omega = math.sqrt(stiff / m)
        # Damped pair: |lambda| <= zeta*omega + omega = c_total/(2m) + omega.
        return max(omega + 3.0 * c / (2.0 * m), self._servo.bandwidth)

    def _command_table(self, n: int, h: float) -> List[List[float]]:
        """
        Rows ``[L_cmd_1..3, L_dot_cmd_1..3]`` at the 2n + 1 half-substep times of a period.

        One matrix product for the whole period: RK4 needs the command at every stage, and
        evaluating three cubics there in Python would cost as much as the stages.
        """
        if self._powers_key != (n, h):
            s = np.arange(2 * n + 1) * (0.5 * h)
            self._powers = np.stack([np.ones_like(s), s, s * s, s * s * s], axis=1)
            self._powers_key = (n, h)
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = self._coeffs
        k = np.array([[a0, b0, c0, a1, b1, c1],
                      [a1, b1, c1, 2.0 * a2, 2.0 * b2, 2.0 * c2],
                      [a2, b2, c2, 3.0 * a3, 3.0 * b3, 3.0 * c3],
                      [a3, b3, c3, 0.0, 0.0, 0.0]])
        return (self._powers @ k).tolist()

    def _integrate(self, n: int, h: float) -> None:
        """Classical RK4 over ``n`` substeps of ``h``; plain floats, see the module doc."""
        rhs = self._rhs
        table = self._command_table(n, h)
        px, py, pz, vx, vy, vz, l1, l2, l3 = self._state
        lo1, lo2, lo3 = self._tmin
        hi1, hi2, hi3 = self._tmax
        thr = self._slack.threshold
        note = self._slack.update
        watch = self._slack.any_open
        t0 = self._time
        h2, h6 = 0.5 * h, h / 6.0
        for k in range(n):
            cmd, mid = table[2 * k], table[2 * k + 1]
            a1x, a1y, a1z, d1, d2, d3, t1, t2, t3 = rhs(px, py, pz, vx, vy, vz, l1, l2, l3, cmd)
            # Extremes and slack are sampled at every substep start (the k1 stage);
            # if-statements because min()/max() calls cost ~1 us a substep here.
            if t1 < lo1:
                lo1 = t1
            if t2 < lo2:
                lo2 = t2
            if t3 < lo3:
                lo3 = t3
            if t1 > hi1:
                hi1 = t1
            if t2 > hi2:
                hi2 = t2
            if t3 > hi3:
                hi3 = t3
            if watch or t1 <= thr or t2 <= thr or t3 <= thr:
                watch = note(t0 + k * h, t1, t2, t3)
            w2x, w2y, w2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
            a2x, a2y, a2z, e1, e2, e3, _, _, _ = rhs(
                px + h2 * vx, py + h2 * vy, pz + h2 * vz, w2x, w2y, w2z,
                l1 + h2 * d1, l2 + h2 * d2, l3 + h2 * d3, mid)
            w3x, w3y, w3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
            a3x, a3y, a3z, f1, f2, f3, _, _, _ = rhs(
                px + h2 * w2x, py + h2 * w2y, pz + h2 * w2z, w3x, w3y, w3z,
                l1 + h2 * e1, l2 + h2 * e2, l3 + h2 * e3, mid)
            w4x, w4y, w4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
            a4x, a4y, a4z, g1, g2, g3, _, _, _ = rhs(
                px + h * w3x, py + h * w3y, pz + h * w3z, w4x, w4y, w4z,
                l1 + h * f1, l2 + h * f2, l3 + h * f3, table[2 * k + 2])
            px += h6 * (vx + 2.0 * (w2x + w3x) + w4x)
            py += h6 * (vy + 2.0 * (w2y + w3y) + w4y)
            pz += h6 * (vz + 2.0 * (w2z + w3z) + w4z)
            vx += h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
            vy += h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
            vz += h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
            l1 += h6 * (d1 + 2.0 * (e1 + f1) + g1)
            l2 += h6 * (d2 + 2.0 * (e2 + f2) + g2)
            l3 += h6 * (d3 + 2.0 * (e3 + f3) + g3)
        self._state = [px, py, pz, vx, vy, vz, l1, l2, l3]
        self._tmin = [lo1, lo2, lo3]
        self._tmax = [hi1, hi2, hi3]
        self._last_substep = h

    def _integrate_verlet(self, n: int, h: float) -> None:
        """
        Velocity Verlet over ``n`` substeps of ``h``, one force evaluation a substep.

        Positions advance with the acceleration at the substep start; the force at the end
        uses the new position, a predicted velocity ``v + h a`` (cable damping is the only
        velocity-dependent force) and a predicted winch length ``L + h L_dot``; velocity
        and winch length then take the trapezoidal mean of both ends.  Second order; for
        an undamped cable symplectic, so the elastic energy neither drifts nor decays.
        """
        rhs = self._rhs
        table = self._command_table(n, h)
        px, py, pz, vx, vy, vz, l1, l2, l3 = self._state
        lo1, lo2, lo3 = self._tmin
        hi1, hi2, hi3 = self._tmax
        thr = self._slack.threshold
        note = self._slack.update
        watch = self._slack.any_open
        t0 = self._time
        h2, hh2 = 0.5 * h, 0.5 * h * h
        ax, ay, az, d1, d2, d3, t1, t2, t3 = rhs(px, py, pz, vx, vy, vz, l1, l2, l3, table[0])
        for k in range(n):
            if t1 < lo1:
                lo1 = t1
            if t2 < lo2:
                lo2 = t2
            if t3 < lo3:
                lo3 = t3
            if t1 > hi1:
                hi1 = t1
            if t2 > hi2:
                hi2 = t2
            if t3 > hi3:
                hi3 = t3
            if watch or t1 <= thr or t2 <= thr or t3 <= thr:
                watch = note(t0 + k * h, t1, t2, t3)
            px += h * vx + hh2 * ax
            py += h * vy + hh2 * ay
            pz += h * vz + hh2 * az
            bx, by, bz, e1, e2, e3, t1, t2, t3 = rhs(
                px, py, pz, vx + h * ax, vy + h * ay, vz + h * az,
                l1 + h * d1, l2 + h * d2, l3 + h * d3, table[2 * k + 2])
            vx += h2 * (ax + bx)
            vy += h2 * (ay + by)
            vz += h2 * (az + bz)
            l1 += h2 * (d1 + e1)
            l2 += h2 * (d2 + e2)
            l3 += h2 * (d3 + e3)
            ax, ay, az, d1, d2, d3 = bx, by, bz, e1, e2, e3
        self._state = [px, py, pz, vx, vy, vz, l1, l2, l3]
        self._tmin = [lo1, lo2, lo3]
        self._tmax = [hi1, hi2, hi3]
        self._last_substep = h

    def _make_rhs(self) -> Callable[..., tuple]:
        """
        Return the right-hand side, closed over the model's constants as plain floats.

        rhs(p, v, L, cmd) -> (p_ddot, L_dot, tau), ``cmd`` being a command-table row.
        The three cables are unrolled by hand: a helper call or a loop per cable costs a
        quarter of the substep.
        """
        (a1x, a1y, a1z), (a2x, a2y, a2z), (a3x, a3y, a3z) = self._anchor_rows
        ea, c = self._cable.ea, self._cable.damping
        inv_m = 1.0 / self._mass
        gx, gy, gz = self._gravity.tolist()
        bw, vmax = self._servo.bandwidth, self._servo.speed_max
        sqrt = math.sqrt

        def rhs(px, py, pz, vx, vy, vz, l1, l2, l3, cmd):
            c1, c2, c3, f1, f2, f3 = cmd
            fx = fy = fz = 0.0
            # Cable 1: servo rate, then tension (rho_dot = -(d . v) / rho, d = a - p).
            d1 = f1 + bw * (c1 - l1)
            d1 = vmax if d1 > vmax else (-vmax if d1 < -vmax else d1)
            dx, dy, dz = a1x - px, a1y - py, a1z - pz
            r = sqrt(dx * dx + dy * dy + dz * dz)
            t1 = 0.0
            if r > l1:
                q = 1.0 / r
                t1 = ea * (r - l1) / l1 - c * ((dx * vx + dy * vy + dz * vz) * q + d1)
                if t1 > 0.0:
                    k = t1 * q
                    fx, fy, fz = fx + k * dx, fy + k * dy, fz + k * dz
                else:
                    t1 = 0.0  # damping must not make a taut cable push
            # Cable 2.
            d2 = f2 + bw * (c2 - l2)
            d2 = vmax if d2 > vmax else (-vmax if d2 < -vmax else d2)
            dx, dy, dz = a2x - px, a2y - py, a2z - pz
            r = sqrt(dx * dx + dy * dy + dz * dz)
            t2 = 0.0
            if r > l2:
                q = 1.0 / r
                t2 = ea * (r - l2) / l2 - c * ((dx * vx + dy * vy + dz * vz) * q + d2)
                if t2 > 0.0:
                    k = t2 * q
                    fx, fy, fz = fx + k * dx, fy + k * dy, fz + k * dz
                else:
                    t2 = 0.0
            # Cable 3.
            d3 = f3 + bw * (c3 - l3)
            d3 = vmax if d3 > vmax else (-vmax if d3 < -vmax else d3)
            dx, dy, dz = a3x - px, a3y - py, a3z - pz
            r = sqrt(dx * dx + dy * dy + dz * dz)
            t3 = 0.0
            if r > l3:
                q = 1.0 / r
                t3 = ea * (r - l3) / l3 - c * ((dx * vx + dy * vy + dz * vz) * q + d3)
                if t3 > 0.0:
                    k = t3 * q
                    fx, fy, fz = fx + k * dx, fy + k * dy, fz + k * dz
                else:
                    t3 = 0.0
            return (gx + fx * inv_m, gy + fy * inv_m, gz + fz * inv_m,
                    d1, d2, d3, t1, t2, t3)

        return rhs

    def _command_now(self) -> List[float]:
        """Return the command-table row at the current time (the last command, extrapolated)."""
        s = self._time - self._t0
        values = [a0 + s * (a1 + s * (a2 + s * a3)) for a0, a1, a2, a3 in self._coeffs]
        rates = [a1 + s * (2.0 * a2 + 3.0 * a3 * s) for _, a1, a2, a3 in self._coeffs]
        return values + rates

    def _record_errors(self, rho_ref: Vec3, p_ref: Optional[Vec3]) -> None:
        px, py, pz = self._state[0:3]
        for i, (ax, ay, az) in enumerate(self._anchor_rows):
            err = abs(math.sqrt((ax - px) ** 2 + (ay - py) ** 2 + (az - pz) ** 2)
                      - rho_ref[i])
            self._len_err_max[i] = max(self._len_err_max[i], err)
            self._len_err_sq[i] += err * err
        self._samples += 1
        if p_ref is not None:
            err = math.sqrt((px - p_ref[0]) ** 2 + (py - p_ref[1]) ** 2
                            + (pz - p_ref[2]) ** 2)
            self._pos_err_max = max(self._pos_err_max, err)
            self._pos_err_sq += err * err
            self._pos_samples += 1

    # ------------------------------------------------------------- read-out
    @property
    def time(self) -> float:
        """Return the time simulated since the last reset (s)."""
        self._require_ready()
        return self._time

    @property
    def position(self) -> np.ndarray:
        """Position of the mass (m)."""
        self._require_ready()
        return np.array(self._state[0:3])

    @property
    def velocity(self) -> np.ndarray:
        """Velocity of the mass (m/s)."""
        self._require_ready()
        return np.array(self._state[3:6])

    @property
    def lengths(self) -> np.ndarray:
        """Geometric cable lengths rho = |a_i - p| (m)."""
        return np.linalg.norm(self._anchors - self.position, axis=1)

    @property
    def unstretched_lengths(self) -> np.ndarray:
        """Unstretched cable lengths L paid out by the winches (m)."""
        self._require_ready()
        return np.array(self._state[6:9])

    @property
    def unstretched_rates(self) -> np.ndarray:
        """Winch rates L_dot under the current command (m/s)."""
        return np.array(self._evaluate()[3:6])

    @property
    def tensions(self) -> np.ndarray:
        """Cable tensions in the current state under the current command (N)."""
        return np.array(self._evaluate()[6:9])

    @property
    def is_slack(self) -> np.ndarray:
        """Per cable: True while a slack event is open (tension 0, not yet re-tensioned)."""
        self._require_ready()
        return np.array(self._slack.is_open)

    def measured(self) -> Tuple[List[float], List[float], List[float]]:
        """Return position, velocity and tensions as plain floats (a per-period read-out)."""
        self._require_ready()
        tensions = self._rhs(*self._state, self._command_now())[6:9]
        return self._state[0:3], self._state[3:6], list(tensions)

    @property
    def any_slack(self) -> bool:
        """Return True while any cable has an open slack event (cheap: no array)."""
        self._require_ready()
        return self._slack.any_open

    @property
    def slack_events(self) -> List[SlackEvent]:
        """
        Slack events in start order; an open event reports its duration so far.

        The last ``EVENT_HISTORY`` events; ``stats`` counts and times them all.
        """
        self._require_ready()
        return self._slack.events(self._time)

    @property
    def slack_changed(self) -> bool:
        """Return True if a slack event opened or closed since ``take_slack_changes``."""
        self._require_ready()
        return self._slack.changed

    def take_slack_changes(self) -> List[SlackEvent]:
        """Return the slack events opened or closed since the last call, once each."""
        self._require_ready()
        return self._slack.take_changes(self._time)

    @property
    def energy(self) -> float:
        """Kinetic + gravitational (zero at p = 0) + elastic energy of the cables (J)."""
        self._require_ready()
        p, v, lengths = self.position, self.velocity, self.unstretched_lengths
        stretch = np.maximum(np.linalg.norm(self._anchors - p, axis=1) - lengths, 0.0)
        elastic = 0.5 * self._cable.ea * float(np.sum(stretch ** 2 / lengths))
        return 0.5 * self._mass * float(v @ v) - self._mass * float(self._gravity @ p) \
            + elastic

    @property
    def stats(self) -> SimStats:
        """Tension extremes, slack summary and tracking errors since the last reset."""
        self._require_ready()
        n, npos = max(self._samples, 1), self._pos_samples
        return SimStats(
            time=self._time,
            min_tension=tuple(self._tmin),
            max_tension=tuple(self._tmax),
            slack_event_count=self._slack.count,
            slack_time=self._slack.slack_time(self._time),
            max_position_error=self._pos_err_max if npos else math.nan,
            rms_position_error=math.sqrt(self._pos_err_sq / npos) if npos else math.nan,
            max_length_error=tuple(self._len_err_max),
            rms_length_error=tuple(math.sqrt(x / n) for x in self._len_err_sq),
            samples=self._samples)

    @property
    def last_substep(self) -> float:
        """Substep used by the last ``step`` (s); nan before the first step."""
        self._require_ready()
        return self._last_substep

    def _evaluate(self) -> tuple:
        self._require_ready()
        return self._rhs(*self._state, self._command_now())

    def _require_ready(self) -> None:
        if not self._ready:
            raise RuntimeError('call reset_at_rest() or reset_state() before using the '
                               'simulator')
