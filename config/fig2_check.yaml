# The paper's Fig. 2 example in a z-up frame: a circle of radius 1.2 about (-1, 1, -2) in the
# plane with normal (1, 2, -3). Expected: omega_n = sqrt(g/2) = 2.2147 rad/s and the range
# about [1.366, 2.713] rad/s (the paper prints [1.387, 2.75], which the caption's data do
# not reproduce).
robot: fig2_robot.yaml
ellipse:
  center: [-1.0, 1.0, -2.0]
  semi_axes: [1.2, 1.2]
  normal: [1.0, 2.0, -3.0]
omega: 2.0
