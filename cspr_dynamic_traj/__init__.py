"""
Dynamically feasible elliptical trajectories for three-cable suspended parallel robots.

Implements Mottola, Gosselin and Carricato, "Dynamically feasible periodic trajectories for
generic spatial three-degree-of-freedom cable-suspended parallel robots", ASME Journal of
Mechanisms and Robotics 10(3), 031004, 2018.
"""

__version__ = '0.1.0'
