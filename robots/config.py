"""Per-robot data (URDF source, TCP offset, camera mount, joint limits, home) read from robots/data/*.yaml."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from robots.errors import CompservoError

DATA_DIR = Path(__file__).resolve().parent / "data"
ROBOTS = ("iiwa", "ur3")


def pose_from_xyz_rpy(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


@dataclass(frozen=True)
class CameraSpec:
    T_tcp_cam: np.ndarray
    width: int
    height: int
    vertical_fov_deg: float
    near: float
    far: float

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise CompservoError(f"camera size must be positive, got {self.width}x{self.height}")
        if not 1.0 < self.vertical_fov_deg < 170.0:
            raise CompservoError(f"camera vertical_fov_deg {self.vertical_fov_deg} out of range (1, 170)")
        if not 0 < self.near < self.far:
            raise CompservoError(f"camera near/far must satisfy 0 < near < far, got {self.near}/{self.far}")


@dataclass(frozen=True)
class GripperSpec:
    name: str
    palm_size: tuple[float, float, float]
    finger_size: tuple[float, float, float]
    max_opening: float
    finger_force: float
    finger_speed: float
    finger_friction: float

    def __post_init__(self):
        if self.max_opening <= 0 or self.finger_force <= 0 or self.finger_speed <= 0:
            raise CompservoError(f"gripper {self.name}: opening, force and speed must be positive")


@dataclass(frozen=True)
class RobotSpec:
    """One robot. Its base frame is the world frame: scenes are laid out relative to the robot."""

    name: str
    model_source: str
    urdf: str
    flange_link: str
    flange_offset: np.ndarray
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray
    max_effort: np.ndarray
    home: np.ndarray
    T_flange_tcp: np.ndarray
    camera: CameraSpec
    gripper: GripperSpec
    object_center: np.ndarray
    target_center: np.ndarray
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.joint_names)
        for key in ("lower", "upper", "max_velocity", "max_acceleration", "max_jerk", "max_effort", "home"):
            if len(getattr(self, key)) != n:
                raise CompservoError(f"robot {self.name}: joints.{key} has {len(getattr(self, key))} values, "
                                     f"expected {n} (one per joint)")
        if np.any(self.lower >= self.upper):
            raise CompservoError(f"robot {self.name}: every joint lower limit must be below its upper limit")
        if np.any(self.home < self.lower) or np.any(self.home > self.upper):
            raise CompservoError(f"robot {self.name}: home pose lies outside the joint limits")
        for key in ("max_velocity", "max_acceleration", "max_jerk", "max_effort"):
            if np.any(getattr(self, key) <= 0):
                raise CompservoError(f"robot {self.name}: joints.{key} must be positive")

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def view_fingerprint(self) -> str:
        """A short hash of what a recorded demo's views depend on: home pose, TCP, camera, gripper, workspace.

        A bank records it; a bank recorded under another setup (say, an earlier home pose) would otherwise be
        used silently, with every demo seen from where the robot no longer starts.
        """
        c = self.camera
        parts = [self.home, self.T_flange_tcp, c.T_tcp_cam, [c.width, c.height, c.vertical_fov_deg],
                 self.object_center, self.target_center]
        text = ";".join(",".join(f"{v:.6g}" for v in np.ravel(p)) for p in parts) + ";" + self.gripper.name
        return hashlib.sha1(text.encode()).hexdigest()[:12]


def _read_yaml(path: Path) -> dict:
    try:
        with open(path) as f:
            return yaml.safe_load(f)
    except FileNotFoundError:
        raise CompservoError(f"robot data file {path} not found") from None
    except yaml.YAMLError as e:
        raise CompservoError(f"robot data file {path} is not valid YAML: {e}") from None


def load_gripper_spec(name: str) -> GripperSpec:
    d = _read_yaml(DATA_DIR / f"{name}.yaml")
    return GripperSpec(name=d["name"], palm_size=tuple(d["palm_size"]), finger_size=tuple(d["finger_size"]),
                       max_opening=float(d["max_opening"]), finger_force=float(d["finger_force"]),
                       finger_speed=float(d["finger_speed"]), finger_friction=float(d["finger_friction"]))


def load_robot_spec(name: str) -> RobotSpec:
    """Read robots/data/NAME.yaml; an unknown robot name is a user error."""
    if name not in ROBOTS:
        raise CompservoError(f"unknown robot '{name}'; choose one of: {', '.join(ROBOTS)}")
    d = _read_yaml(DATA_DIR / f"{name}.yaml")
    try:
        j, cam = d["joints"], d["camera"]
        arr = lambda v: np.asarray(v, dtype=float)  # noqa: E731
        return RobotSpec(
            name=d["name"], model_source=d["model"]["source"], urdf=d["model"]["urdf"],
            flange_link=d["model"]["flange_link"], flange_offset=arr(d["model"]["flange_offset"]),
            joint_names=tuple(j["names"]),
            lower=arr(j["lower"]), upper=arr(j["upper"]), max_velocity=arr(j["max_velocity"]),
            max_acceleration=arr(j["max_acceleration"]), max_jerk=arr(j["max_jerk"]),
            max_effort=arr(j["max_effort"]), home=arr(j["home"]),
            T_flange_tcp=pose_from_xyz_rpy(d["tcp_offset"]["xyz"], d["tcp_offset"]["rpy"]),
            camera=CameraSpec(T_tcp_cam=pose_from_xyz_rpy(cam["xyz"], cam["rpy"]), width=int(cam["width"]),
                              height=int(cam["height"]), vertical_fov_deg=float(cam["vertical_fov_deg"]),
                              near=float(cam["near"]), far=float(cam["far"])),
            gripper=load_gripper_spec(d["gripper"]),
            object_center=arr(d["workspace"]["object_center"]),
            target_center=arr(d["workspace"]["target_center"]),
        )
    except KeyError as e:
        raise CompservoError(f"robot data file {DATA_DIR / (name + '.yaml')} lacks field {e}") from None
