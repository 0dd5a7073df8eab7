# The paper's experiment (Sec. 7) on the lab robot, run by `cspr-traj demo`.
# Frequencies are given as fractions of the ellipse's admissible range under the robot's
# limits (0 = its lower end, 1 = its upper end), so the demo stays valid if the robot changes.
robot: lab_robot.yaml
ellipse:                 # leaves the static workspace on its -x side
  center: [0.0, 0.0, 1.5]
  amplitude: [1.1, 0.9, 0.25]
  phase: [0.0, 1.5707963267948966, 0.6]
omega_med: 0.5           # start here, and come back here
omega_sup: 0.8           # frequency up
omega_inf: 0.2           # frequency down
shift_center: [0.1, -0.1, 1.4]
hold_periods: 2.0        # periodic motion between steps
