# An ellipse on the lab robot that leaves the static workspace: its centre is inside, its
# far points are outside the anchors' footprint.
robot: lab_robot.yaml
ellipse:
  center: [0.0, 0.0, 1.5]
  amplitude: [1.1, 0.9, 0.25]
  phase: [0.0, 1.5707963267948966, 0.6]
omega: 2.6
