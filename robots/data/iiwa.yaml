# KUKA LBR iiwa 14 R820 with a WSG-50-like parallel-jaw gripper and a wrist RGB-D camera.
name: iiwa
model:
  source: pybullet_data          # the URDF PyBullet ships; Pinocchio loads the same composed file
  urdf: kuka_iiwa/model.urdf
  flange_link: lbr_iiwa_link_7
  # Media flange face in the link-7 frame (the URDF's link 7 origin sits 45 mm behind it).
  flange_offset: [0.0, 0.0, 0.045]
joints:
  names: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4,
          lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
  # KUKA data sheet (LBR iiwa 14 R820): +-170, 120, 170, 120, 170, 120, 175 deg.
  lower: [-2.9671, -2.0944, -2.9671, -2.0944, -2.9671, -2.0944, -3.0543]
  upper: [2.9671, 2.0944, 2.9671, 2.0944, 2.9671, 2.0944, 3.0543]
  # KUKA data sheet speeds 85, 85, 100, 75, 130, 135, 135 deg/s (the pybullet URDF's 10 rad/s is not real).
  max_velocity: [1.4835, 1.4835, 1.7453, 1.3090, 2.2689, 2.3562, 2.3562]
  # Not in the data sheet; conservative values in line with common iiwa motion-planning configs.
  max_acceleration: [4.0, 4.0, 5.0, 5.0, 8.0, 8.0, 8.0]
  max_jerk: [40.0, 40.0, 50.0, 50.0, 80.0, 80.0, 80.0]
  max_effort: [320, 320, 176, 176, 110, 40, 40]
  # TCP at (0.55, 0, 0.25) m pointing down, tool x along -world x: the wrist camera sees the whole object area
  # from 0.34 m, close enough for the similarity functions (from 0.49 m a shape was ~750 px and keypoints failed).
  home: [0.0, 0.5730, 0.0, -1.6317, 0.0, 0.9369, 0.0]
gripper: wsg50
# TCP: between the finger pads, 10 cm in front of the flange along the tool axis (z).
tcp_offset:
  xyz: [0.0, 0.0, 0.10]
  rpy: [0.0, 0.0, 0.0]
# Wrist camera in the TCP frame: looks along the tool axis (camera z = tool z), mounted beside the palm.
camera:
  xyz: [0.0, -0.045, -0.09]
  rpy: [0.0, 0.0, 0.0]
  width: 256
  height: 256
  vertical_fov_deg: 42.8
  near: 0.02
  far: 2.0
workspace:
  object_center: [0.55, 0.0]
  target_center: [0.55, 0.22]
