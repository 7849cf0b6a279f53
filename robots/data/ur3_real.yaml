# The paper's real cell: a UR3 over RTDE (ur-rtde), a Robotiq 2F-85 on its URCap socket, a RealSense D435 on the
# wrist. Used by --robot ur3-real (robots/real/); --host overrides the controller's address.
name: ur3-real
arm: ur3                      # kinematics, joint limits, home, TCP and camera size: robots/data/ur3.yaml
host: 192.168.1.10            # the controller (a placeholder address: give yours with --host)
rtde_frequency_hz: 125        # CB3 controllers stream RTDE at 125 Hz (e-Series: 500)
# The controller's `base` frame is the URDF base_link turned half a turn about z (Universal Robots' convention).
controller_base_rpy: [0.0, 0.0, 3.14159265358979]
gripper:
  port: 63352                 # the Robotiq URCap's socket server on the controller
  max_opening: 0.085          # 2F-85 stroke, metres
camera:
  serial: ""                  # empty: the one RealSense connected
  fps: 30
motion:
  # URScript's defaults for moveJ (1.05 rad/s, 1.4 rad/s^2) and moveL (0.25 m/s, 1.2 m/s^2), slowed for a lab
  # cell where a person stands next to the arm.
  joint_speed: 0.5
  joint_acceleration: 1.4
  linear_speed: 0.10
  linear_acceleration: 0.5
  stop_acceleration: 2.0      # stopJ / stopL deceleration on a halt, rad/s^2 (m/s^2)
workspace_box:                # TCP positions motions may go to, in the base_link frame (metres)
  min: [0.10, -0.35, 0.005]     # the TCP (between the finger pads) grasps 1-2 cm above the table
  max: [0.50, 0.35, 0.45]
connect_timeout_s: 3.0
