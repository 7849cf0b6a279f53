"""The in-memory demonstration: per-frame robot state plus the keyframes the servo follows.

Construction checks shapes, dtypes and allowed labels cheaply so a programming error surfaces at once;
content checks that need arithmetic (finite values, rotations, non-empty masks) live in checks.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCHEMA_VERSION = 1
KEYFRAME_KINDS = ("servo", "skip")
GRIPPER_ACTIONS = ("none", "open", "close")


class FieldError(ValueError):
    """A schema violation that knows which field it is about, so file readers can name it."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"field {field} {problem}")
        self.field = field
        self.problem = problem


def _check_array(field: str, value: object, dtype: type, shape: tuple[int | None, ...]) -> np.ndarray:
    """Require an ndarray of exactly this dtype and shape (None matches any length)."""
    if not isinstance(value, np.ndarray):
        raise FieldError(field, f"must be a numpy array, got {type(value).__name__}")
    if value.dtype != np.dtype(dtype):
        raise FieldError(field, f"has dtype {value.dtype}; expected {np.dtype(dtype)}")
    ok = value.ndim == len(shape) and all(e is None or e == s for e, s in zip(shape, value.shape))
    if not ok:
        want = "(" + ", ".join("*" if e is None else str(e) for e in shape) + ")"
        raise FieldError(field, f"has shape {value.shape}; expected {want}")
    return value


@dataclass
class Keyframe:
    """One frame the executor must reach: servoed to (align the live view) or skipped (dead-reckoned)."""

    frame: int  # index into the demo's per-frame arrays
    name: str  # waypoint name, e.g. "locate_high", "over_target"
    kind: str  # "servo" or "skip"
    gripper_action: str  # run when this keyframe is reached
    rel_motion: np.ndarray  # 4x4 float64 T_tcpprev_tcpthis (identity for the first keyframe)
    rgb: np.ndarray  # (H,W,3) uint8
    depth: np.ndarray  # (H,W) float32 metres; 0 (or non-finite) = invalid
    mask: np.ndarray  # (H,W) bool foreground: the object the robot moves relative to
    mask_label: str  # what the mask shows, e.g. "target_shape", "sorter", "surface"

    def __post_init__(self) -> None:
        if isinstance(self.frame, bool) or not isinstance(self.frame, (int, np.integer)):
            raise FieldError("frame", f"must be an int, got {type(self.frame).__name__}")
        self.frame = int(self.frame)
        for field in ("name", "mask_label"):
            if not isinstance(getattr(self, field), str) or not getattr(self, field):
                raise FieldError(field, "must be a non-empty string")
        if self.kind not in KEYFRAME_KINDS:
            raise FieldError("kind", f"is {self.kind!r}; expected one of {KEYFRAME_KINDS}")
        if self.gripper_action not in GRIPPER_ACTIONS:
            raise FieldError("gripper_action", f"is {self.gripper_action!r}; expected one of {GRIPPER_ACTIONS}")
        _check_array("rel_motion", self.rel_motion, np.float64, (4, 4))
        _check_array("rgb", self.rgb, np.uint8, (None, None, 3))
        h, w = self.rgb.shape[:2]
        _check_array("depth", self.depth, np.float32, (h, w))
        _check_array("mask", self.mask, np.bool_, (h, w))

    @property
    def image_size(self) -> tuple[int, int]:
        return self.rgb.shape[0], self.rgb.shape[1]


@dataclass
class Demonstration:
    """One recorded expert run: N frames of state and action, and the keyframes cut from them."""

    robot: str
    task: str
    target_object: str
    seed: int
    control_rate_hz: float
    intrinsics: np.ndarray  # 3x3 float64 K
    T_tcp_cam: np.ndarray  # 4x4 float64
    tcp_poses: np.ndarray  # (N,4,4) float64 T_world_tcp per frame
    gripper_opening: np.ndarray  # (N,) float64 metres
    joint_positions: np.ndarray  # (N,dof) float64
    action_tcp_goal: np.ndarray  # (N,4,4) float64 commanded TCP goal per frame
    action_gripper: np.ndarray  # (N,) float64 commanded gripper: 1.0 open, 0.0 closed
    keyframes: list[Keyframe]
    frame_rgb: np.ndarray | None = None  # optional (N,H,W,3) uint8
    frame_depth: np.ndarray | None = None  # optional (N,H,W) float32
    frame_mask: np.ndarray | None = None  # optional (N,H,W) bool
    software_version: str = ""
    schema_version: int = SCHEMA_VERSION
    attempts: int = 1  # expert attempts it took (for reporting)

    def __post_init__(self) -> None:
        for field in ("robot", "task", "target_object"):
            if not isinstance(getattr(self, field), str) or not getattr(self, field):
                raise FieldError(field, "must be a non-empty string")
        for field in ("seed", "schema_version", "attempts"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise FieldError(field, f"must be an int, got {type(value).__name__}")
            setattr(self, field, int(value))
        if self.attempts < 1:
            raise FieldError("attempts", f"is {self.attempts}; expected >= 1")
        self.control_rate_hz = float(self.control_rate_hz)
        if not self.control_rate_hz > 0:
            raise FieldError("control_rate_hz", f"is {self.control_rate_hz}; expected > 0")
        if not isinstance(self.software_version, str):
            raise FieldError("software_version", "must be a string")

        _check_array("intrinsics", self.intrinsics, np.float64, (3, 3))
        _check_array("T_tcp_cam", self.T_tcp_cam, np.float64, (4, 4))
        _check_array("tcp_poses", self.tcp_poses, np.float64, (None, 4, 4))
        n = self.tcp_poses.shape[0]
        if n < 1:
            raise FieldError("tcp_poses", "has no frames")
        _check_array("gripper_opening", self.gripper_opening, np.float64, (n,))
        _check_array("joint_positions", self.joint_positions, np.float64, (n, None))
        if self.joint_positions.shape[1] < 1:
            raise FieldError("joint_positions", "has zero joints per frame")
        _check_array("action_tcp_goal", self.action_tcp_goal, np.float64, (n, 4, 4))
        _check_array("action_gripper", self.action_gripper, np.float64, (n,))

        if not isinstance(self.keyframes, list) or not self.keyframes:
            raise FieldError("keyframes", "must be a non-empty list of Keyframe")
        h, w = self.keyframes[0].image_size
        previous = 0
        for i, kf in enumerate(self.keyframes):
            if not isinstance(kf, Keyframe):
                raise FieldError(f"keyframes/{i}", f"must be a Keyframe, got {type(kf).__name__}")
            if not 0 <= kf.frame < n:
                raise FieldError(f"keyframes/{i}/frame", f"is {kf.frame}; out of range [0, {n})")
            # Equal frames are allowed: a gripper change can be its own keyframe at the waypoint's frame.
            if kf.frame < previous:
                raise FieldError(f"keyframes/{i}/frame", f"is {kf.frame}; keyframes must not go back in time")
            previous = kf.frame
            if kf.image_size != (h, w):
                raise FieldError(f"keyframes/{i}/rgb", f"is {kf.image_size}; other keyframes are {(h, w)}")

        if self.frame_rgb is not None:
            _check_array("frames/rgb", self.frame_rgb, np.uint8, (n, h, w, 3))
        if self.frame_depth is not None:
            _check_array("frames/depth", self.frame_depth, np.float32, (n, h, w))
        if self.frame_mask is not None:
            _check_array("frames/mask", self.frame_mask, np.bool_, (n, h, w))

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W) of every image in the demo."""
        return self.keyframes[0].image_size

    @property
    def num_frames(self) -> int:
        return int(self.tcp_poses.shape[0])

    @property
    def keyframe_names(self) -> list[str]:
        return [kf.name for kf in self.keyframes]
