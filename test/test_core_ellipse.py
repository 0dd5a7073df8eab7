"""Both ellipse forms and the conversions between them (App. A)."""

import math

from cspr_dynamic_traj.core import Ellipse, InvalidInput
import numpy as np
import pytest


def _random_geometric(rng):
    big = rng.uniform(0.1, 2.0)
    small = big * rng.choice([rng.uniform(0, 1), 1.0, 0.0])
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 2] *= -1
    return rng.normal(size=3), big, small, q


def test_geometric_to_sinusoid_traces_the_same_points():
    """eq. (55): the sinusoid form at psi is R [A cos psi, B sin psi, 0] + C."""
    rng = np.random.default_rng(0)
    psi = np.linspace(0, 2 * np.pi, 37)
    for _ in range(200):
        center, big, small, rot = _random_geometric(rng)
        ellipse = Ellipse.from_geometric(center, [big, small], rotation=rot)
        expected = center + (rot[:, :2] @ np.array([big * np.cos(psi), small * np.sin(psi)])).T
        np.testing.assert_allclose(ellipse.position(psi), expected, atol=1e-12)


def test_round_trip_both_ways():
    """Round trips: sinusoid -> geometric -> sinusoid, geometric -> sinusoid -> geometric."""
    rng = np.random.default_rng(1)
    psi = np.linspace(0, 2 * np.pi, 29)
    for _ in range(300):
        ellipse = Ellipse(rng.normal(size=3), rng.uniform(0, 2, 3) * rng.choice([0, 1], 3)
                          + np.array([0.1, 0, 0]), rng.uniform(-4, 4, 3))
        geo = ellipse.to_geometric()
        assert geo.semi_major >= geo.semi_minor >= 0.0
        np.testing.assert_allclose(geo.rotation.T @ geo.rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(geo.rotation) == pytest.approx(1.0)
        back = geo.to_sinusoid()
        np.testing.assert_allclose(back.position(psi), ellipse.position(psi), atol=1e-11)
        center, big, small, rot = _random_geometric(rng)
        geo2 = Ellipse.from_geometric(center, [big, small], rotation=rot).to_geometric()
        assert geo2.semi_major == pytest.approx(big, abs=1e-12)
        assert geo2.semi_minor == pytest.approx(small, abs=1e-12)
        if big - small > 1e-6:
            assert abs(geo2.major_axis @ rot[:, 0]) == pytest.approx(1.0, abs=1e-9)
        if small > 1e-6:
            assert abs(geo2.normal @ rot[:, 2]) == pytest.approx(1.0, abs=1e-9)


def test_circle_from_normal_only():
    """Fig. 2's circle needs only its normal: radius 1.2 in the plane normal to (1, 2, -3)."""
    ellipse = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    d = ellipse.displacement(np.linspace(0, 6.28, 50))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.2, rtol=1e-12)
    np.testing.assert_allclose(d @ np.array([1, 2, -3]), 0.0, atol=1e-12)


def test_line_segment_is_an_ellipse():
    """B = 0: a segment, same code path; n_e vanishes."""
    ellipse = Ellipse([0, 0, 1], [0.5, 0.5, 0.0], [0.3, 0.3, 0.0])
    assert np.allclose(ellipse.normal, 0.0)
    geo = ellipse.to_geometric()
    assert geo.semi_minor == 0.0
    assert geo.semi_major == pytest.approx(math.sqrt(0.5))


@pytest.mark.parametrize('kwargs, field', [
    ({'center': [0, 0], 'amplitude': [1, 1, 1], 'phase': [0, 0, 0]}, 'center'),
    ({'center': [0, 0, math.nan], 'amplitude': [1, 1, 1], 'phase': [0, 0, 0]}, 'center'),
    ({'center': [0, 0, 0], 'amplitude': [0, 0, 0], 'phase': [0, 0, 0]}, 'amplitude'),
    ({'center': [0, 0, 0], 'amplitude': [-1, 0, 0], 'phase': [0, 0, 0]}, 'amplitude'),
    ({'center': [0, 0, 0], 'amplitude': [1, 0, 0], 'phase': [0, math.inf, 0]}, 'phase'),
    ({'center': 'x', 'amplitude': [1, 0, 0], 'phase': [0, 0, 0]}, 'center'),
])
def test_bad_sinusoid_input(kwargs, field):
    """Malformed vectors raise InvalidInput naming the field."""
    with pytest.raises(InvalidInput) as err:
        Ellipse(**kwargs)
    assert err.value.field == field
    assert isinstance(err.value, ValueError)


def test_bad_geometric_input():
    """Semi-axes out of order, a missing major axis, a bad rotation."""
    with pytest.raises(InvalidInput, match='semi_axes'):
        Ellipse.from_geometric([0, 0, 0], [1, 2], normal=[0, 0, 1], major_axis=[1, 0, 0])
    with pytest.raises(InvalidInput, match='major_axis'):
        Ellipse.from_geometric([0, 0, 0], [2, 1], normal=[0, 0, 1])
    with pytest.raises(InvalidInput, match='rotation'):
        Ellipse.from_geometric([0, 0, 0], [2, 1], rotation=np.ones((3, 3)))
    with pytest.raises(InvalidInput, match='parallel'):
        Ellipse.from_geometric([0, 0, 0], [2, 1], normal=[0, 0, 1], major_axis=[0, 0, 2])
