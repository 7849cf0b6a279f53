# Parallel-jaw gripper sized like a Weiss WSG 50 (110 mm stroke), built from boxes so that it is
# part of the arm's multibody (rigid, no constraint) and has clean collision geometry.
name: wsg50
palm_size: [0.146, 0.05, 0.06]        # x (closing axis), y, z (tool axis)
finger_size: [0.012, 0.022, 0.05]     # thickness along closing axis, width, length along tool axis
max_opening: 0.11                     # distance between the finger pads, metres
finger_force: 60.0                    # N per finger
finger_speed: 0.15                    # m/s per finger
finger_friction: 1.6
