"""Tests for the normalised motion laws and the profiles built on them."""

import math

from cspr_dynamic_traj.core import laws
from law_profiles import AmplitudeProfile, FrequencyProfile
import numpy as np
import pytest

DENSE = 1_000_001
BLENDS = (0.05, 0.25, 0.4, 0.45, 0.5)
POLY_LAWS = (laws.QUINTIC, laws.SEPTIC)
ALL_LAWS = POLY_LAWS + tuple(laws.LinearParabolicBlendLaw(b) for b in BLENDS)
LAW_IDS = [f'{law.name}-{getattr(law, "blend", "")}' for law in ALL_LAWS]


def _joints(law) -> np.ndarray:
    blend = getattr(law, 'blend', None)
    return np.array([] if blend is None else [blend, 1.0 - blend])


def _dense_grid(law) -> np.ndarray:
    # The blend law peaks on its joints, where a kink would cost O(h) on a plain grid.
    return np.union1d(np.linspace(0.0, 1.0, DENSE), _joints(law))


def _smooth_points(law, count: int = 401) -> np.ndarray:
    """Interior points kept away from the blend joints, where w jumps."""
    xi = np.linspace(0.01, 0.99, count)
    for joint in _joints(law):
        xi = xi[np.abs(xi - joint) > 1e-3]
    return xi


def _gauss_integral(func, upper: float, law) -> float:
    """Gauss-Legendre quadrature of func on [0, upper], split at the blend joints."""
    nodes, weights = np.polynomial.legendre.leggauss(20)
    edges = np.union1d([0.0, upper], _joints(law)[_joints(law) < upper])
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        x = 0.5 * (b - a) * nodes + 0.5 * (a + b)
        total += 0.5 * (b - a) * float(np.dot(weights, func(x)))
    return total


# ------------------------------------------------------------------------------------ laws

@pytest.mark.parametrize('law', POLY_LAWS, ids=[law.name for law in POLY_LAWS])
def test_polynomial_boundary_conditions(law):
    assert law.u(0.0) == 0.0
    assert law.u(1.0) == pytest.approx(1.0, abs=1e-14)
    for func in (law.v, law.w):
        assert func(0.0) == 0.0
        assert func(1.0) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('blend', BLENDS)
def test_blend_boundary_conditions(blend):
    law = laws.LinearParabolicBlendLaw(blend)
    assert law.u(0.0) == 0.0
    assert law.u(1.0) == 1.0
    assert law.v(0.0) == 0.0
    assert law.v(1.0) == 0.0


@pytest.mark.parametrize('law', ALL_LAWS, ids=LAW_IDS)
def test_monotone_and_symmetric(law):
    xi = np.linspace(0.0, 1.0, 10_001)
    assert np.all(law.v(xi) >= 0.0)
    assert np.all(np.diff(law.u(xi)) >= 0.0)
    np.testing.assert_allclose(law.u(xi) + law.u(1.0 - xi), 1.0, atol=1e-13)


@pytest.mark.parametrize('law', ALL_LAWS, ids=LAW_IDS)
def test_extrema_match_dense_evaluation(law):
    xi = _dense_grid(law)
    v, w = law.v(xi), law.w(xi)
    dense = {
        'v_e': np.max(np.abs(v)),
        'w_e': np.max(np.abs(w)),
        'uv_e': np.max(np.abs(law.u(xi) * v)),
        'w_min': np.min(w),
        'w_max': np.max(w),
    }
    for attribute, value in dense.items():
        assert getattr(law, attribute) == pytest.approx(value, abs=1e-9), attribute
    # A sampled extremum can only fall short of the exact one.
    assert law.v_e >= dense['v_e'] - 1e-14
    assert law.uv_e >= dense['uv_e'] - 1e-14


def test_quintic_closed_form_extrema():
    law = laws.QUINTIC
    assert law.v_e == pytest.approx(15.0 / 8.0, rel=1e-15)
    assert law.w_e == pytest.approx(10.0 * math.sqrt(3.0) / 3.0, rel=1e-15)
    assert law.w_max == pytest.approx(-law.w_min, rel=1e-15)
    # d(UV)/dxi = 0 reduces to 27 y^3 - y + 1 = 0 with y = xi - 1 (Cardano).
    root29 = 5.0 * math.sqrt(29.0)
    y = (np.cbrt((root29 - 27.0) / 2.0) - np.cbrt((root29 + 27.0) / 2.0)) / 9.0
    assert 27.0 * y ** 3 - y + 1.0 == pytest.approx(0.0, abs=1e-14)
    x_star = 1.0 + y
    assert law.uv_e == pytest.approx(law.u(x_star) * law.v(x_star), rel=1e-14)


def test_septic_closed_form_extrema():
    law = laws.SEPTIC
    assert law.v_e == pytest.approx(35.0 / 16.0, rel=1e-15)
    assert law.w_e == pytest.approx(84.0 * math.sqrt(5.0) / 25.0, rel=1e-15)
    assert law.w_max == pytest.approx(-law.w_min, rel=1e-15)
    # d(UV)/dxi = 0 reduces to this quartic on (0, 1).
    quartic = [245.0, -1022.0, 1554.0, -1040.0, 260.0]
    roots = np.polynomial.polynomial.polyroots(quartic)
    real = [r.real for r in roots if abs(r.imag) < 1e-9 and 0.0 < r.real < 1.0]
    assert len(real) == 1
    assert law.uv_e == pytest.approx(law.u(real[0]) * law.v(real[0]), rel=1e-14)


@pytest.mark.parametrize('blend', BLENDS)
def test_blend_closed_form_extrema(blend):
    law = laws.LinearParabolicBlendLaw(blend)
    assert law.v_e == pytest.approx(1.0 / (1.0 - blend), rel=1e-15)
    assert law.w_e == pytest.approx(1.0 / (blend * (1.0 - blend)), rel=1e-15)
    assert (law.w_min, law.w_max) == (-law.w_e, law.w_e)


@pytest.mark.parametrize('law', ALL_LAWS, ids=LAW_IDS)
def test_derivatives_match_finite_differences(law):
    xi = _smooth_points(law)
    h = 1e-5
    for func, derivative in ((law.u, law.v), (law.v, law.w), (law.w, law.j)):
        central = (func(xi + h) - func(xi - h)) / (2.0 * h)
        exact = derivative(xi)
        # Truncation error grows with the size of the higher derivatives (septic j ~ 1e2).
        scale = max(1.0, float(np.max(np.abs(exact))))
        np.testing.assert_allclose(central, exact, rtol=0.0, atol=1e-8 * scale)
    central = (law.integral(xi + h) - law.integral(xi - h)) / (2.0 * h)
    np.testing.assert_allclose(central, law.u(xi), rtol=0.0, atol=1e-8)


@pytest.mark.parametrize('law', ALL_LAWS, ids=LAW_IDS)
def test_integral_matches_quadrature(law):
    for upper in (0.0, 0.03, 0.2, 0.5, 0.61, 0.8, 0.97, 1.0):
        expected = _gauss_integral(law.u, upper, law)
        assert law.integral(upper) == pytest.approx(expected, abs=1e-12), upper
    assert law.integral_total == pytest.approx(law.integral(1.0), abs=1e-15)


@pytest.mark.parametrize('law', ALL_LAWS, ids=LAW_IDS)
def test_constant_continuation_outside(law):
    outside = np.array([-2.0, -1e-9, 1.0 + 1e-9, 3.0])
    np.testing.assert_array_equal(law.u(outside), [0.0, 0.0, 1.0, 1.0])
    for func in (law.v, law.w, law.j):
        np.testing.assert_array_equal(func(outside), 0.0)
    assert law.integral(-1.0) == 0.0
    assert law.integral(2.5) == pytest.approx(law.integral_total + 1.5, abs=1e-14)


@pytest.mark.parametrize('law', ALL_LAWS, ids=LAW_IDS)
def test_scalar_and_array_shapes(law):
    grid = np.linspace(0.0, 1.0, 6).reshape(2, 3)
    for func in (law.u, law.v, law.w, law.j, law.integral):
        assert isinstance(func(0.3), float)
        values = func(grid)
        assert isinstance(values, np.ndarray) and values.shape == (2, 3)
        np.testing.assert_array_equal(values.ravel(), [func(x) for x in grid.ravel()])


def test_registries():
    assert set(laws.LAWS) == {'quintic', 'septic'}
    assert laws.get_law('quintic') is laws.QUINTIC
    assert laws.get_frequency_law('septic') is laws.SEPTIC
    lspb = laws.get_frequency_law('lspb', blend=0.3)
    assert isinstance(lspb, laws.LinearParabolicBlendLaw) and lspb.blend == 0.3
    assert laws.get_frequency_law('lspb').blend == laws.DEFAULT_BLEND


# -------------------------------------------------------------------------------- profiles

FREQUENCY_CASES = [
    ('quintic', 2.0, 5.0), ('septic', 6.0, 1.5), ('lspb', -1.0, 3.0), ('lspb', 4.0, 4.0),
]


@pytest.mark.parametrize('name, omega_i, omega_f', FREQUENCY_CASES)
def test_frequency_profile_continuity(name, omega_i, omega_f):
    duration, psi0 = 2.5, 0.7
    profile = FrequencyProfile(name, omega_i, omega_f, duration, psi0=psi0)
    eps = 1e-9
    for t in (0.0, duration):
        for func in (profile.psi, profile.psi_dot, profile.psi_ddot):
            assert func(t - eps) == pytest.approx(func(t + eps), abs=1e-7)
    assert profile.psi(0.0) == psi0
    assert profile.psi_dot(-1.0) == omega_i
    assert profile.psi_dot(duration + 1.0) == pytest.approx(omega_f, abs=1e-14)
    assert profile.psi_ddot(0.0) == 0.0
    assert profile.psi_ddot(duration) == pytest.approx(0.0, abs=1e-12)
    # Phase is linear outside the transition.
    assert profile.psi(-2.0) == pytest.approx(psi0 - 2.0 * omega_i, abs=1e-14)
    after = profile.psi_final + omega_f * 3.0
    assert profile.psi(duration + 3.0) == pytest.approx(after, abs=1e-12)


@pytest.mark.parametrize('name, omega_i, omega_f', FREQUENCY_CASES)
def test_frequency_profile_derivatives(name, omega_i, omega_f):
    duration = 2.5
    profile = FrequencyProfile(name, omega_i, omega_f, duration, psi0=-1.2)
    t = np.linspace(-0.5, duration + 0.5, 3001)
    h = 1e-5
    pairs = ((profile.psi, profile.psi_dot), (profile.psi_dot, profile.psi_ddot))
    for func, derivative in pairs:
        central = (func(t + h) - func(t - h)) / (2.0 * h)
        np.testing.assert_allclose(central, derivative(t), rtol=0.0, atol=1e-6)
    speeds = profile.psi_dot(t)
    steps = np.diff(speeds) * np.sign(omega_f - omega_i)
    assert np.all(steps >= -1e-15)
    # The phase equals the quadrature of the rate over the whole transition.
    nodes, weights = np.polynomial.legendre.leggauss(40)
    pieces = np.linspace(0.0, duration, 41)
    gained = 0.0
    for a, b in zip(pieces[:-1], pieces[1:]):
        rates = profile.psi_dot(0.5 * (b - a) * nodes + 0.5 * (a + b))
        gained += 0.5 * (b - a) * float(np.dot(weights, rates))
    assert profile.psi_final - profile.psi0 == pytest.approx(gained, abs=1e-10)


@pytest.mark.parametrize('name, omega_i, omega_f', FREQUENCY_CASES)
def test_frequency_profile_peaks(name, omega_i, omega_f):
    duration = 1.7
    profile = FrequencyProfile(name, omega_i, omega_f, duration)
    t = duration * _dense_grid(profile.law)
    assert profile.psi_ddot_peak == pytest.approx(
        np.max(np.abs(profile.psi_ddot(t))), abs=1e-9)
    assert profile.psi_dddot_peak == pytest.approx(
        np.max(np.abs(profile.psi_dddot(t))), abs=1e-9)
    expected = abs(omega_f - omega_i) * profile.law.v_e / duration
    assert profile.psi_ddot_peak == pytest.approx(expected, rel=1e-15)


def test_frequency_profile_polynomial_formulas():
    omega_i, omega_f, duration, psi0 = 1.0, 3.0, 4.0, 0.5
    profile = FrequencyProfile(laws.QUINTIC, omega_i, omega_f, duration, psi0)
    t = np.linspace(0.0, duration, 17)
    xi = t / duration
    delta = omega_f - omega_i
    np.testing.assert_allclose(profile.psi_dot(t), omega_i + delta * laws.QUINTIC.u(xi))
    np.testing.assert_allclose(profile.psi_ddot(t), delta * laws.QUINTIC.v(xi) / duration)
    expected = psi0 + omega_i * t + delta * duration * laws.QUINTIC.integral(xi)
    np.testing.assert_allclose(profile.psi(t), expected)
    assert profile.psi_final == pytest.approx(psi0 + 0.5 * (omega_i + omega_f) * duration)


AMPLITUDE_CASES = [('quintic', 0.0, 1.0), ('septic', 1.0, 0.0), ('quintic', 1.0, 0.35)]


@pytest.mark.parametrize('name, u0, u1', AMPLITUDE_CASES)
def test_amplitude_profile(name, u0, u1):
    duration = 3.0
    profile = AmplitudeProfile(name, u0, u1, duration)
    assert profile.value(0.0) == u0
    assert profile.value(duration) == pytest.approx(u1, abs=1e-14)
    assert profile.value(-1.0) == u0
    assert profile.value(duration + 1.0) == pytest.approx(u1, abs=1e-14)
    for t in (0.0, duration, -1.0, duration + 1.0):
        assert profile.first(t) == pytest.approx(0.0, abs=1e-12)
        assert profile.second(t) == pytest.approx(0.0, abs=1e-12)
    t = np.linspace(0.01, duration - 0.01, 301)
    h = 1e-5
    funcs = (profile.value, profile.first, profile.second, profile.third)
    for func, derivative in zip(funcs[:-1], funcs[1:]):
        central = (func(t + h) - func(t - h)) / (2.0 * h)
        np.testing.assert_allclose(central, derivative(t), rtol=0.0, atol=1e-7)
    values = profile.evaluate(t)
    for func, value in zip(funcs, values):
        np.testing.assert_array_equal(func(t), value)
    dense = duration * np.linspace(0.0, 1.0, DENSE)
    assert profile.first_peak == pytest.approx(np.max(np.abs(profile.first(dense))), abs=1e-9)
    assert profile.second_peak == pytest.approx(np.max(np.abs(profile.second(dense))), abs=1e-9)


# ------------------------------------------------------------------------------- bad input

def test_unknown_law_names():
    with pytest.raises(laws.UnknownLawError, match='accepted: quintic, septic'):
        laws.get_law('cubic')
    with pytest.raises(ValueError, match='lspb, quintic, septic'):
        laws.get_frequency_law('trapezoid')
    with pytest.raises(ValueError, match='unknown motion law'):
        laws.get_law('lspb')
    with pytest.raises(ValueError, match='unknown motion law'):
        AmplitudeProfile('nope', 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match='unknown frequency law'):
        FrequencyProfile('nope', 1.0, 2.0, 1.0)
    assert issubclass(laws.UnknownLawError, ValueError)


@pytest.mark.parametrize('blend', [0.0, -0.1, 0.5000001, 0.6, 1.0, math.nan, math.inf, 'x'])
def test_bad_blend(blend):
    with pytest.raises(ValueError, match='blend'):
        laws.LinearParabolicBlendLaw(blend)


@pytest.mark.parametrize('duration', [0.0, -1.0, math.nan, math.inf, None])
def test_bad_duration(duration):
    with pytest.raises(ValueError, match='duration'):
        FrequencyProfile('quintic', 1.0, 2.0, duration)
    with pytest.raises(ValueError, match='duration'):
        AmplitudeProfile('quintic', 0.0, 1.0, duration)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_parameters(bad):
    with pytest.raises(ValueError, match='omega_i'):
        FrequencyProfile('lspb', bad, 2.0, 1.0)
    with pytest.raises(ValueError, match='omega_f'):
        FrequencyProfile('lspb', 1.0, bad, 1.0)
    with pytest.raises(ValueError, match='psi0'):
        FrequencyProfile('lspb', 1.0, 2.0, 1.0, psi0=bad)
    with pytest.raises(ValueError, match='u0'):
        AmplitudeProfile('septic', bad, 1.0, 1.0)
    with pytest.raises(ValueError, match='u1'):
        AmplitudeProfile('septic', 0.0, bad, 1.0)


@pytest.mark.parametrize('bad', [math.nan, [0.1, math.inf]])
def test_non_finite_samples(bad):
    with pytest.raises(ValueError, match='xi must be finite'):
        laws.QUINTIC.u(bad)
    with pytest.raises(ValueError, match='xi must be finite'):
        laws.LinearParabolicBlendLaw().integral(bad)
    with pytest.raises(ValueError, match='t must be finite'):
        FrequencyProfile('quintic', 1.0, 2.0, 1.0).psi(bad)
    with pytest.raises(ValueError, match='t must be finite'):
        AmplitudeProfile('quintic', 0.0, 1.0, 1.0).value(bad)


@pytest.mark.parametrize('coefficients', [(0, 1), (0, 0, 3, -2), (0, 0, 0, 0, 0, 1)])
def test_bad_polynomial_law(coefficients):
    with pytest.raises(ValueError, match='U\\(0\\)=0'):
        laws.PolynomialLaw('bad', coefficients)


def test_non_monotone_polynomial_law():
    # U = 10x^3 - 15x^4 + 6x^5 plus a symmetric bump with flat ends that makes U dip.
    bump = np.polynomial.polynomial.polymul([0, 0, 0, 1], [1, -3, 3, -1])
    bump = np.polynomial.polynomial.polymul(bump, [1, -2])
    coefficients = np.polynomial.polynomial.polyadd([0, 0, 0, 10, -15, 6], 400 * bump)
    with pytest.raises(ValueError, match='monotone'):
        laws.PolynomialLaw('wiggly', [int(c) for c in coefficients])


@pytest.mark.parametrize('law', ALL_LAWS, ids=LAW_IDS)
def test_table_matches_the_law(law):
    """The fast table gives u, v, w and the integral of the checked functions, at joints too."""
    xi = np.union1d(np.linspace(0.0, 1.0, 2001), _joints(law))
    xi = np.union1d(xi, [np.nextafter(j, side) for j in _joints(law) for side in (0.0, 1.0)])
    expected = np.stack([law.u(xi), law.v(xi), law.w(xi), law.integral(xi)], axis=1)
    # the polynomial table sums powers: it rounds near xi = 1 a little more than Horner
    np.testing.assert_allclose(law.table(xi), expected, rtol=0.0, atol=1e-12 * law.w_e)
    # the ends exactly: segments join there
    ends = law.table(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(ends[:, 0], [0.0, 1.0])
    np.testing.assert_array_equal(ends[:, 1], [0.0, 0.0])
