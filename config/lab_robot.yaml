# A lab-sized three-cable robot: anchors on a 3 m frame at different heights (z up, metres),
# a 2 kg end effector. Cables keep a 2 N preload (tension_min) as a real robot would, and
# every transition keeps 0.5 N more (tension_margin) for every duration up to 10 % longer
# than the one planned (duration_tolerance). The drive accelerates the end effector by at
# most 20 m/s^2 (accel_max; the demo's ellipse needs 10.4 m/s^2 at the top of its range).
# Shared by trajectory_generator and winch_simulator:
#   --ros-args --params-file config/lab_robot.yaml
/**:
  ros__parameters:
    frame_id: world
    anchors: [1.6, 0.0, 3.0,  -0.8, 1.4, 2.9,  -0.8, -1.4, 3.1]
    mass: 2.0
    gravity: 9.81
    tension_min: 2.0
    tension_max: 200.0
    cable_speed_max: 4.0
    accel_max: 20.0
    # trajectory_generator only: how durations are chosen (msg_docs/interfaces.md)
    tension_margin: 0.5
    duration_tolerance: 0.1
    # winch_simulator only (the generator ignores these): a thin polymer cable for this 2 kg
    # robot, EA = 5e4 N with ~2 % axial damping (10 N s/m). With the contract defaults (EA 2e5,
    # 50 N s/m) the ZOH rate steps of a 500 Hz stream show as ~1 N tension ripple, ~18 % of the
    # smallest planned tension; see msg_docs/interfaces.md.
    cable_ea: 50000.0
    cable_damping: 10.0
