"""The real cell's data: robots/data/ur3_real.yaml (controller, gripper, camera, motion, workspace box).

The arm's kinematics, joint limits and home come from the simulated arm's data file (`arm: ur3`): the method
plans with the same model it was developed on. The calibration file `compservo calibrate --write` writes
(`$COMPSERVO_HOME/calibration/ROBOT.yaml`) overrides the camera mount when it exists.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from robots.calibration import calibration_file, pose
from robots.config import DATA_DIR, RobotSpec, load_robot_spec, pose_from_xyz_rpy
from robots.errors import CompservoError

REAL_ROBOTS = ("ur3-real",)


@dataclass(frozen=True)
class RealCellSpec:
    name: str
    arm: RobotSpec                  # kinematics, limits, home, TCP, camera size (the bank's frame size)
    host: str
    rtde_frequency_hz: float
    T_base_controller: np.ndarray   # the controller's base frame in the URDF's base_link frame
    gripper_port: int
    gripper_max_opening: float
    camera_serial: str
    camera_fps: int
    joint_speed: float              # moveJ, rad/s
    joint_acceleration: float       # rad/s^2
    linear_speed: float             # moveL, m/s
    linear_acceleration: float      # m/s^2
    stop_acceleration: float        # stopJ / stopL on a halt
    workspace_min: np.ndarray       # the TCP box motions must stay in (base_link frame, metres)
    workspace_max: np.ndarray
    connect_timeout_s: float

    def with_host(self, host: str | None) -> "RealCellSpec":
        return self if not host else replace(self, host=host)

    def in_workspace(self, T_world_tcp: np.ndarray) -> bool:
        p = T_world_tcp[:3, 3]
        return bool(np.all(p >= self.workspace_min) and np.all(p <= self.workspace_max))


def load_cell(name: str = "ur3-real") -> RealCellSpec:
    """robots/data/ur3_real.yaml, with the camera mount of a written calibration when there is one."""
    if name not in REAL_ROBOTS:
        raise CompservoError(f"unknown real robot '{name}'; choose one of: {', '.join(REAL_ROBOTS)}")
    path = DATA_DIR / f"{name.replace('-', '_')}.yaml"
    try:
        d = yaml.safe_load(path.read_text())
        arm = load_robot_spec(d["arm"])
        mount = calibration_file(name)
        if mount.exists():
            c = yaml.safe_load(mount.read_text())["camera"]
            arm = replace(arm, camera=replace(arm.camera, T_tcp_cam=pose_from_xyz_rpy(c["xyz"], c["rpy"])))
        g, cam, m, w = d["gripper"], d["camera"], d["motion"], d["workspace_box"]
        return RealCellSpec(
            name=d["name"], arm=arm, host=str(d["host"]), rtde_frequency_hz=float(d["rtde_frequency_hz"]),
            T_base_controller=pose_from_xyz_rpy([0, 0, 0], d["controller_base_rpy"]),
            gripper_port=int(g["port"]), gripper_max_opening=float(g["max_opening"]),
            camera_serial=str(cam.get("serial") or ""), camera_fps=int(cam["fps"]),
            joint_speed=float(m["joint_speed"]), joint_acceleration=float(m["joint_acceleration"]),
            linear_speed=float(m["linear_speed"]), linear_acceleration=float(m["linear_acceleration"]),
            stop_acceleration=float(m["stop_acceleration"]),
            workspace_min=np.asarray(w["min"], dtype=float), workspace_max=np.asarray(w["max"], dtype=float),
            connect_timeout_s=float(d["connect_timeout_s"]))
    except (OSError, yaml.YAMLError) as e:
        raise CompservoError(f"real cell data {path}: {e}") from None
    except (KeyError, TypeError) as e:
        raise CompservoError(f"real cell data {path} lacks field {e}") from None


def pose_vector(T: np.ndarray) -> list[float]:
    """UR's pose convention: [x, y, z, rx, ry, rz], metres and an axis-angle rotation vector in radians."""
    return [*map(float, T[:3, 3]), *map(float, Rotation.from_matrix(T[:3, :3]).as_rotvec())]


def pose_matrix(v) -> np.ndarray:
    """The 4x4 of a UR pose vector."""
    return pose(v[3:6], np.asarray(v[:3], dtype=float))
