"""The robots and ellipses the core and transitions sections time: Fig. 2 and random ones."""

import math
from typing import List, Tuple

import numpy as np

from ..core.ellipse import Ellipse
from ..core.periodic import check_periodic
from ..core.robot import Robot


def fig2_example() -> Tuple[Robot, Ellipse, float]:
    """Return the paper's Fig. 2 robot and circle in a z-up frame, at omega = 2 rad/s."""
    robot = Robot([[2.0, 1.0, 0.0], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.0]], 1.0, 9.81)
    return robot, Ellipse.from_geometric([-1.0, 1.0, -2.0], [1.2, 1.2], normal=[1, 2, -3]), 2.0


def random_robot(rng: np.random.Generator) -> Robot:
    """Anchors at different heights in random order (triangle area > 1 m^2), random mass."""
    while True:
        xy = rng.uniform(-3.0, 3.0, (3, 2))
        e1, e2 = xy[1] - xy[0], xy[2] - xy[0]
        if 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0]) > 1.0:
            break
    anchors = np.column_stack([xy, rng.uniform(2.0, 4.0, 3)])
    return Robot(anchors, float(rng.uniform(0.5, 5.0)), float(rng.choice([9.81, 3.71])))


def random_center(rng: np.random.Generator, anchors: np.ndarray,
                  depth: Tuple[float, float] = (0.5, 3.0)) -> np.ndarray:
    """Return a point below the anchor plane that projects inside the anchor triangle."""
    point = rng.dirichlet([2.0, 2.0, 2.0]) @ anchors
    point[2] -= rng.uniform(*depth)
    return point


def random_check_cases(rng: np.random.Generator, count: int) -> List[tuple]:
    """(robot, ellipse, omega) like the core tests: mostly feasible, some not, omega anywhere."""
    cases = []
    while len(cases) < count:
        robot = random_robot(rng)
        center = random_center(rng, robot.anchors)
        if rng.uniform() < 0.12:
            center[:2] += 1.5 * (robot.anchors[int(rng.integers(3)), :2]
                                 - robot.anchors[:, :2].mean(0))
        amplitude = rng.uniform(0.0, 1.8, 3) * rng.choice([0.0, 1.0, 1.0, 1.0], 3)
        if not amplitude.any():
            amplitude[0] = 0.7
        ellipse = Ellipse(center, amplitude, rng.uniform(-math.pi, math.pi, 3))
        free = check_periodic(robot, ellipse)
        if free.range_ok and math.isfinite(free.omega_max):
            # inside the range most of the time, outside (the slack explanation) sometimes
            omega = rng.uniform(0.8 * free.omega_min, 1.2 * free.omega_max)
            omega = max(omega, 0.05 * free.omega_max)
        else:
            omega = free.omega_n if free.omega_n else 2.0
        cases.append((robot, ellipse, float(omega)))
    return cases
