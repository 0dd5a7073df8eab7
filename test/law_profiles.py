"""
Profiles over the motion laws, for the law tests: psi(t) of a frequency change, u(t) of a ramp.

The planners evaluate the laws through ``Law.table`` (core/segments.py); these profiles are
the laws' continuous-time reading, checked against numerical derivatives and quadrature.
"""

from cspr_dynamic_traj.core.laws import _finite_array, _finite_scalar, _output
from cspr_dynamic_traj.core.laws import FloatOrArray, get_frequency_law, get_law, MotionLaw
import numpy as np
import numpy.typing as npt


def _positive_duration(value: object) -> float:
    duration = _finite_scalar(value, 'duration')
    if duration <= 0.0:
        raise ValueError(f'duration must be positive, got {duration!r}')
    return duration


class FrequencyProfile:
    """Phase psi(t) whose rate goes from omega_i to omega_f over [0, duration] along a law."""

    def __init__(self, law: MotionLaw | str, omega_i: float, omega_f: float,
                 duration: float, psi0: float = 0.0) -> None:
        """Build the profile; a law name is resolved with get_frequency_law."""
        self.law = get_frequency_law(law) if isinstance(law, str) else law
        self.omega_i = _finite_scalar(omega_i, 'omega_i')
        self.omega_f = _finite_scalar(omega_f, 'omega_f')
        self.duration = _positive_duration(duration)
        self.psi0 = _finite_scalar(psi0, 'psi0')
        self.delta_omega = self.omega_f - self.omega_i
        self.psi_ddot_peak = abs(self.delta_omega) * self.law.v_e / self.duration
        self.psi_dddot_peak = abs(self.delta_omega) * self.law.w_e / self.duration ** 2
        self.psi_final = self.psi(self.duration)

    def __repr__(self) -> str:
        return (f'FrequencyProfile({self.law!r}, omega_i={self.omega_i!r}, '
                f'omega_f={self.omega_f!r}, duration={self.duration!r}, psi0={self.psi0!r})')

    def _times(self, t: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        times = _finite_array(t, 't')
        return times, times / self.duration

    def psi(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return the phase; linear in t with slope omega_i before 0 and omega_f after T."""
        times, xi = self._times(t)
        shaped = self.delta_omega * self.duration * np.asarray(self.law.integral(xi))
        return _output(self.psi0 + self.omega_i * times + shaped)

    def psi_dot(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return the instantaneous frequency."""
        _, xi = self._times(t)
        return _output(self.omega_i + self.delta_omega * np.asarray(self.law.u(xi)))

    def psi_ddot(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return the phase acceleration."""
        _, xi = self._times(t)
        return _output(self.delta_omega / self.duration * np.asarray(self.law.v(xi)))

    def psi_dddot(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return the phase jerk."""
        _, xi = self._times(t)
        return _output(self.delta_omega / self.duration ** 2 * np.asarray(self.law.w(xi)))


class AmplitudeProfile:
    """Scalar u(t) going from u0 to u1 over [0, duration] along a law, held constant outside."""

    def __init__(self, law: MotionLaw | str, u0: float, u1: float, duration: float) -> None:
        """Build the profile; a law name is resolved with get_law."""
        self.law = get_law(law) if isinstance(law, str) else law
        self.u0 = _finite_scalar(u0, 'u0')
        self.u1 = _finite_scalar(u1, 'u1')
        self.duration = _positive_duration(duration)
        self.delta = self.u1 - self.u0
        self.first_peak = abs(self.delta) * self.law.v_e / self.duration
        self.second_peak = abs(self.delta) * self.law.w_e / self.duration ** 2

    def __repr__(self) -> str:
        return (f'AmplitudeProfile({self.law!r}, u0={self.u0!r}, u1={self.u1!r}, '
                f'duration={self.duration!r})')

    def _xi(self, t: npt.ArrayLike) -> np.ndarray:
        return _finite_array(t, 't') / self.duration

    def value(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return u(t)."""
        return _output(self.u0 + self.delta * np.asarray(self.law.u(self._xi(t))))

    def first(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return du/dt."""
        return _output(self.delta / self.duration * np.asarray(self.law.v(self._xi(t))))

    def second(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return d2u/dt2."""
        scale = self.delta / self.duration ** 2
        return _output(scale * np.asarray(self.law.w(self._xi(t))))

    def third(self, t: npt.ArrayLike) -> FloatOrArray:
        """Return d3u/dt3."""
        scale = self.delta / self.duration ** 3
        return _output(scale * np.asarray(self.law.j(self._xi(t))))

    def evaluate(self, t: npt.ArrayLike) -> tuple[FloatOrArray, ...]:
        """Return (value, first, second, third) at t."""
        return self.value(t), self.first(t), self.second(t), self.third(t)
