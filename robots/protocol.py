"""What the skills may know about a robot: the `Robot` protocol and its `Observation`.

No segmentation and no object poses here: the method works from the wrist camera and proprioception only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


# The executive's control period: trees tick at 20 Hz and the robot's time advances this much per tick (in the
# simulator, 12 physics steps), so ticks are time and a running motion can be halted within one tick.
CONTROL_PERIOD_S = 0.05
DEFAULT_MAX_TICKS = 6000          # an episode's default tick budget: 300 s at the control rate

# The gripper from its opening alone: nearly fully open holds nothing; closed on something is neither that nor shut.
OPEN_FRACTION = 0.9               # of fully open, from which the fingers count as open
MIN_HOLD_OPENING = 0.004          # metres between the pads below which the fingers closed on nothing


def gripper_open(opening: float, max_opening: float) -> bool:
    """The fingers are (nearly) fully open: nothing is held."""
    return opening > OPEN_FRACTION * max_opening


def gripper_holding(opening: float, max_opening: float, min_opening: float = MIN_HOLD_OPENING) -> bool:
    """The fingers closed on something: above `min_opening` and below the open fraction."""
    return min_opening < opening < OPEN_FRACTION * max_opening


@dataclass
class Observation:
    rgb: np.ndarray            # (H, W, 3) uint8
    depth: np.ndarray          # (H, W) float32, metres along the optical axis; 0 where invalid
    T_world_tcp: np.ndarray    # (4, 4) float64
    gripper_opening: float     # metres between the finger pads
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    intrinsics: np.ndarray     # (3, 3) float64, OpenCV convention
    T_tcp_cam: np.ndarray      # (4, 4) float64
    # When the image was exposed, in seconds on the robot's `now()` clock; NaN: unknown. Two observations with the
    # same capture time are one frame (a driver that handed the last frame out again): no new evidence.
    captured_at: float = float("nan")

    def __post_init__(self):
        h, w = self.depth.shape
        if self.rgb.shape != (h, w, 3) or self.rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be ({h}, {w}, 3) uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.depth.dtype != np.float32:
            raise ValueError(f"depth must be float32, got {self.depth.dtype}")

    @property
    def T_world_cam(self) -> np.ndarray:
        return self.T_world_tcp @ self.T_tcp_cam


@dataclass(frozen=True)
class MotionState:
    """Where the last started arm or gripper motion is: still `moving`, or ended (`error` says why it did not finish)."""
    moving: bool
    error: str = ""         # empty when the motion reached its goal; else the reason (protective stop, lost link)

    @property
    def done(self) -> bool:
        return not self.moving


@runtime_checkable
class Robot(Protocol):
    """An arm with a parallel-jaw gripper and a wrist RGB-D camera.

    Motion is non-blocking, as in a behaviour-tree executive: `start_*` begins a motion and returns at once,
    `motion_state()` says whether it still runs, `stop()` halts it, and `advance(seconds)` lets time pass (the
    simulator steps its physics; a real arm's driver streams set points until then). One motion at a time: a
    new start replaces the running one, continuing smoothly from the commanded state.
    """

    name: str
    max_gripper_opening: float     # metres between the finger pads, fully open

    def observe(self) -> Observation:
        """Current camera frame and proprioception."""

    def tcp_pose(self) -> np.ndarray:
        """T_world_tcp from proprioception alone (no camera frame)."""

    def gripper_opening(self) -> float:
        """Metres between the finger pads, from proprioception alone (no camera frame)."""

    def joint_positions(self) -> np.ndarray:
        """Joint angles (radians), from proprioception alone (no camera frame)."""

    def now(self) -> float:
        """Seconds on the robot's clock (simulated time in the simulator): what timeouts count."""

    def start_move(self, T_world_tcp: np.ndarray, linear: bool = False) -> bool:
        """Start a jerk-limited joint motion (or, `linear`, a straight Cartesian TCP line) to an absolute TCP goal;
        False, and no motion, when the goal (or the line) is not reachable."""

    def start_home(self) -> None:
        """Start a jerk-limited joint motion to the home configuration."""

    def start_gripper(self, close: bool) -> None:
        """Start closing (until the fingers meet or grip something) or opening the gripper."""

    def motion_state(self) -> MotionState:
        """The running motion's state (not moving, no error, when nothing was started)."""

    def stop(self) -> None:
        """Halt the running motion now: the arm brakes to rest within its limits, the gripper holds where it is."""

    def advance(self, seconds: float) -> None:
        """Let `seconds` of robot time pass while the running motion goes on (the control loop's period)."""


class BlockingMotion:
    """One-call motions on top of the non-blocking protocol, for scripts that do one thing at a time (scripted
    experts, calibration, checks). Tree nodes never block; they start a motion and poll it across ticks."""

    poll_seconds: float = 0.01      # how much time passes between polls (the simulator: one physics step)

    def wait_motion(self) -> MotionState:
        while (state := self.motion_state()).moving:
            self.advance(self.poll_seconds)
        return state

    def move_to(self, T_world_tcp: np.ndarray) -> bool:
        return self.start_move(T_world_tcp) and not self.wait_motion().error

    def move_linear(self, T_world_tcp: np.ndarray) -> bool:
        return self.start_move(T_world_tcp, linear=True) and not self.wait_motion().error

    def go_home(self) -> bool:
        self.start_home()
        return not self.wait_motion().error

    def open_gripper(self) -> bool:
        self.start_gripper(close=False)
        return not self.wait_motion().error

    def close_gripper(self) -> bool:
        self.start_gripper(close=True)
        return not self.wait_motion().error
