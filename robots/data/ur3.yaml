# Universal Robots UR3 with the same WSG-50-like parallel-jaw gripper and wrist RGB-D camera.
name: ur3
model:
  source: example-robot-data     # the UR3 URDF itself (load('ur3') in the loaders returns a UR5)
  urdf: robots/ur_description/urdf/ur3_robot.urdf
  flange_link: tool0
  flange_offset: [0.0, 0.0, 0.0]
joints:
  names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
  # UR3 data sheet: +-360 deg on every joint; the elbow is limited to +-180 deg to avoid self-collision.
  lower: [-6.2832, -6.2832, -3.1416, -6.2832, -6.2832, -6.2832]
  upper: [6.2832, 6.2832, 3.1416, 6.2832, 6.2832, 6.2832]
  # UR3 data sheet: base, shoulder, elbow 180 deg/s; wrists 360 deg/s.
  max_velocity: [3.1416, 3.1416, 3.1416, 6.2832, 6.2832, 6.2832]
  # Not in the data sheet; conservative values (URScript's default joint acceleration is 1.4 rad/s^2).
  max_acceleration: [4.0, 4.0, 4.0, 8.0, 8.0, 8.0]
  max_jerk: [40.0, 40.0, 40.0, 80.0, 80.0, 80.0]
  max_effort: [56, 56, 28, 12, 12, 12]
  # TCP at (0.30, -0.05, 0.25) m pointing down, tool x along -world x (as the iiwa, see iiwa.yaml).
  home: [-0.5435, -1.6233, 1.4505, -1.3979, -1.5708, 1.0273]
gripper: wsg50
tcp_offset:
  xyz: [0.0, 0.0, 0.10]
  rpy: [0.0, 0.0, 0.0]
camera:
  xyz: [0.0, -0.045, -0.09]
  rpy: [0.0, 0.0, 0.0]
  width: 256
  height: 256
  vertical_fov_deg: 42.8
  near: 0.02
  far: 2.0
workspace:
  object_center: [0.30, -0.05]
  target_center: [0.28, 0.17]
