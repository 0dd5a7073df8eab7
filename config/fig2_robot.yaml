# The robot of the paper's Fig. 2 (Mottola, Gosselin, Carricato 2018), converted to a z-up
# frame (REP 103): anchors all at z = 0, unit mass, g = 9.81 m/s^2. A ROS 2 parameter file:
# `--ros-args --params-file config/fig2_robot.yaml`, or `robot: fig2_robot.yaml` in a request.
/**:
  ros__parameters:
    frame_id: world
    anchors: [2.0, 1.0, 0.0,  -3.0, -2.0, 0.0,  -1.0, 3.0, 0.0]
    mass: 1.0
    gravity: 9.81
    tension_min: 0.0
    accel_max: 50.0         # m/s^2, the default: the circle needs 8.8 at omega_max
    # trajectory_generator only: how durations are chosen (msg_docs/interfaces.md)
    tension_margin: 0.5     # N above tension_min during every transition
    duration_tolerance: 0.1 # ... for every duration up to 10 % longer than the one planned
