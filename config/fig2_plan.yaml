# The issue's example sequence on the paper's Fig. 2 robot and circle (z up).
robot: fig2_robot.yaml
ellipse:
  center: [-1.0, 1.0, -2.0]
  semi_axes: [1.2, 1.2]
  normal: [1.0, 2.0, -3.0]
omega: 2.0
tension_margin: 0.5        # N above tension_min during every transition (the default)
duration_tolerance: 0.1    # ... for every duration up to 10 % longer (the default)
sequence:
  - start: {}                          # rest -> ellipse at omega
  - hold: {periods: 3}
  - change_frequency: {omega: 2.5}
  - rescale: {factor: 1.2}
  - move_center: {center: [-0.8, 1.1, -2.1]}
  - stop: {}                           # ellipse -> rest at the centre
