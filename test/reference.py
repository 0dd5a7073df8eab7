"""Independent references for the tests: tensions solved from Newton's law, nothing else."""

import numpy as np


def solve_tensions(anchors: np.ndarray, mass: float, gravity: float, p: np.ndarray,
                   acc: np.ndarray) -> np.ndarray:
    """Solve sum_i tau_i u_i = m (acc - g) at each sample, g = (0, 0, -gravity)."""
    u = anchors[None, :, :] - p[:, None, :]
    u = u / np.linalg.norm(u, axis=2, keepdims=True)
    rhs = mass * (acc - np.array([0.0, 0.0, -gravity]))
    return np.linalg.solve(np.transpose(u, (0, 2, 1)), rhs[:, :, None])[:, :, 0]


def ellipse_points(center, amplitude, phase, psi):
    """p(psi) and d^2 p / d psi^2 for eq. (1)."""
    psi = np.asarray(psi)[:, None]
    amp, ph = np.asarray(amplitude), np.asarray(phase)
    d = amp * np.sin(psi + ph)
    return np.asarray(center) + d, -d


def omega_interval(anchors, mass, gravity, center, amplitude, phase, level=0.0, n=4096):
    """
    [w_lo, w_hi] with tau_i >= level everywhere: tensions are affine in w = omega^2.

    Dense direct solves at two values of w give slope and offset at every sample; the
    extreme sample is then refined by golden-section search on the same direct solve.
    """
    def parts(psi):
        p, d2 = ellipse_points(center, amplitude, phase, psi)
        offset = solve_tensions(anchors, mass, gravity, p, 0.0 * p)
        slope = solve_tensions(anchors, mass, gravity, p, d2) - offset
        return slope, offset

    def lower(psi):
        slope, offset = parts(psi)
        with np.errstate(divide='ignore', invalid='ignore'):
            r = (level - offset) / slope
        return np.max(np.where(slope > 0, r, -np.inf), axis=1)

    def upper(psi):
        slope, offset = parts(psi)
        with np.errstate(divide='ignore', invalid='ignore'):
            r = (level - offset) / slope
        return -np.min(np.where(slope < 0, r, np.inf), axis=1)

    psi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    step = 2.0 * np.pi / n
    return _golden_max(lower, psi, step), -_golden_max(upper, psi, step)


def _golden_max(func, psi, step):
    values = func(psi)
    best = -np.inf
    for k in np.argsort(values)[::-1][:6]:
        if not np.isfinite(values[k]):
            return values[k] if values[k] > 0 else best if best > -np.inf else values[k]
        lo, hi = psi[k] - step, psi[k] + step
        ratio = (np.sqrt(5.0) - 1.0) / 2.0
        for _ in range(60):
            a = hi - ratio * (hi - lo)
            b = lo + ratio * (hi - lo)
            fa, fb = func(np.array([a, b]))
            if fa > fb:
                hi = b
            else:
                lo = a
        best = max(best, float(func(np.array([0.5 * (lo + hi)]))[0]), float(values[k]))
    return best


def random_robot(rng):
    """Anchors at different heights, in random order, a random mass."""
    while True:
        xy = rng.uniform(-3.0, 3.0, (3, 2))
        e1, e2 = xy[1] - xy[0], xy[2] - xy[0]
        area = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
        if area > 1.0:
            break
    z = rng.uniform(2.0, 4.0, 3)
    anchors = np.column_stack([xy, z])
    return anchors, float(rng.uniform(0.5, 5.0)), float(rng.choice([9.81, 9.80665, 3.71]))


def random_center(rng, anchors, depth=(0.5, 3.0)):
    """Return a centre below the anchor plane, projecting inside the anchor triangle."""
    weights = rng.dirichlet([2.0, 2.0, 2.0])
    point = weights @ anchors
    point[2] -= rng.uniform(*depth)
    return point
