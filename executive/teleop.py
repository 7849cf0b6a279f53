"""Demonstrations by hand: a 3D mouse (SpaceMouse) jogs the TCP and a button press takes the next keyframe.

At the control rate (20 Hz) the mouse's translation axes and its twist move the TCP (tool pointing down, as the
demonstrations and the servo expect; tilting is ignored) by a velocity goal the arm follows non-blockingly, and every
tick's proprioception is a row of the demonstration. Button 0 takes the next keyframe of the task in the order the
scripted expert records them (skills/memory/parts.expert_keyframes: names, kinds, gripper actions, mask labels), running its gripper
action first (at gripper_close / gripper_open). The recording ends after the last keyframe (retreat) and goes into
the bank's HDF5 format; masks come from `masker` (on the cell: from depth, see skills/vision/depth_masks.py,
then reviewed with `compservo bank mask`).

`PySpaceMouse` reads a real device with the `pyspacemouse` package; `ScriptedSpaceMouse` is a stand-in that
pushes the axes towards the scripted expert's waypoints in a simulated scene (a person who knows where to go),
for tests and for trying the verb without a device.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from robots.camera import CameraFrame
from robots.errors import CompservoError
from robots.protocol import CONTROL_PERIOD_S
from skills.memory import Demonstration, Keyframe
from skills.memory.parts import expert_keyframes

@dataclass(frozen=True)
class MouseState:
    """Axes in [-1, 1] (x, y, z forward/left/up in the robot's base frame; yaw about the tool) and buttons."""
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    buttons: tuple[int, ...] = (0, 0)


class PySpaceMouse:
    """A 3Dconnexion SpaceMouse through `pyspacemouse` (HID; the user needs read access to the device)."""

    def __init__(self):
        try:
            import pyspacemouse
        except ImportError:
            raise CompservoError("teleop needs the pyspacemouse package: pip install pyspacemouse") from None
        self._mouse = pyspacemouse
        if not pyspacemouse.open():
            raise CompservoError("no SpaceMouse found (is it plugged in, and may this user read its HID device?)")

    def read(self) -> MouseState:
        s = self._mouse.read()
        return MouseState(float(s.x), float(s.y), float(s.z), float(s.yaw), tuple(int(b) for b in s.buttons))


@dataclass(frozen=True)
class JogLimits:
    linear: float = 0.06          # m/s at full deflection
    angular: float = 0.6          # rad/s
    deadband: float = 0.05        # deflection below which an axis counts as zero


class TeleopRecorder:
    """Record one demonstration of `task` on `robot` (any Robot protocol implementation) driven by `mouse`.

    `masker(frame, label, observation) -> mask` gives each keyframe its mask; `robot_name`, `target` and `seed`
    are what the demonstration says it shows.
    """

    def __init__(self, robot, task: str, mouse, masker: Callable, robot_name: str, target: str, seed: int = 0,
                 limits: JogLimits = JogLimits(), software_version: str = ""):
        self.robot, self.task, self.mouse, self.masker = robot, task, mouse, masker
        self.sequence = expert_keyframes(task)
        self.robot_name, self.target, self.seed, self.limits = robot_name, target, seed, limits
        self.software_version = software_version
        self.rows: dict[str, list] = {k: [] for k in ("tcp", "grip", "q", "goal", "cmd")}
        self.keyframes: list[Keyframe] = []
        self.gripper_cmd = 1.0
        self.goal = robot.tcp_pose()
        self.pressed = False

    def _row(self) -> None:
        obs_T = self.robot.tcp_pose()
        r = self.rows
        r["tcp"].append(obs_T)
        r["grip"].append(self.robot.gripper_opening())
        r["q"].append(np.asarray(self.robot.joint_positions(), dtype=float))
        r["goal"].append(self.goal.copy())
        r["cmd"].append(self.gripper_cmd)

    def _jog(self, s: MouseState) -> None:
        lim = self.limits
        axes = np.array([s.x, s.y, s.z, s.yaw])
        axes[np.abs(axes) < lim.deadband] = 0.0
        if not axes.any():
            return
        T = self.robot.tcp_pose()
        goal = T.copy()
        goal[:3, 3] += np.clip(axes[:3], -1, 1) * lim.linear * CONTROL_PERIOD_S
        goal[:3, :3] = T[:3, :3] @ Rotation.from_euler("z", np.clip(axes[3], -1, 1) * lim.angular
                                                       * CONTROL_PERIOD_S).as_matrix()
        if self.robot.start_move(goal):
            self.goal = goal

    def _keyframe(self) -> None:
        name, kind, gripper, label = self.sequence[len(self.keyframes)]
        if gripper != "none":
            self.robot.stop()
            self.robot.start_gripper(close=gripper == "close")
            self.gripper_cmd = 0.0 if gripper == "close" else 1.0
            while self.robot.motion_state().moving:
                self.robot.advance(CONTROL_PERIOD_S)
                self._row()
        obs = self.robot.observe()
        frame = CameraFrame(obs.rgb, obs.depth, obs.intrinsics)
        T = self.rows["tcp"][-1]
        prev = self.rows["tcp"][self.keyframes[-1].frame] if self.keyframes else None
        rel = np.eye(4) if prev is None else np.linalg.inv(prev) @ T
        self.keyframes.append(Keyframe(frame=len(self.rows["tcp"]) - 1, name=name, kind=kind, gripper_action=gripper,
                                       rel_motion=rel, rgb=obs.rgb, depth=obs.depth,
                                       mask=self.masker(frame, label, obs), mask_label=label))
        self.intrinsics, self.T_tcp_cam = obs.intrinsics, obs.T_tcp_cam

    def record(self, max_seconds: float = 600.0, on_keyframe: Callable[[str], None] | None = None) -> Demonstration:
        """Jog and take keyframes until the last one; CompservoError when `max_seconds` pass first."""
        self._row()
        t0 = self.robot.now()
        while len(self.keyframes) < len(self.sequence):
            if self.robot.now() - t0 > max_seconds:
                raise CompservoError(f"teleop: {max_seconds:.0f} s passed with {len(self.keyframes)} of "
                                     f"{len(self.sequence)} keyframes taken (next: {self.sequence[len(self.keyframes)][0]})")
            s = self.mouse.read()
            press = bool(s.buttons and s.buttons[0])
            if press and not self.pressed:
                self._keyframe()
                if on_keyframe is not None:
                    on_keyframe(self.keyframes[-1].name)
            else:
                self._jog(s)
            self.pressed = press
            self.robot.advance(CONTROL_PERIOD_S)
            self._row()
        r = self.rows
        return Demonstration(
            robot=self.robot_name, task=self.task, target_object=self.target, seed=int(self.seed),
            control_rate_hz=1.0 / CONTROL_PERIOD_S, intrinsics=np.asarray(self.intrinsics, dtype=float),
            T_tcp_cam=np.asarray(self.T_tcp_cam, dtype=float), tcp_poses=np.array(r["tcp"]),
            gripper_opening=np.array(r["grip"], dtype=float), joint_positions=np.array(r["q"]),
            action_tcp_goal=np.array(r["goal"]), action_gripper=np.array(r["cmd"], dtype=float),
            keyframes=self.keyframes, software_version=self.software_version)


class ScriptedSpaceMouse:
    """A stand-in hand on a simulated scene: pushes the axes towards each of the scripted expert's waypoints in
    turn (proportionally, saturating), and presses button 0 once it is there (within 1.5 mm and 1 degree) or at a
    waypoint without a pose (a gripper action, the start)."""

    def __init__(self, env, gain: float = 40.0):
        from robots.sim.experts import ScriptedExpert
        self.env, self.gain = env, gain
        self.waypoints = ScriptedExpert(env).waypoints()
        self.current = next(self.waypoints)
        self.release = False

    def read(self) -> MouseState:
        if self.release:                     # a press is one tick; the next read lets the button go
            self.release = False
            return MouseState()
        wp = self.current
        if wp is None:
            return MouseState()
        if wp.tcp_pose is not None:
            T, goal = self.env.robot.tcp_pose(), np.asarray(wp.tcp_pose)
            d = goal[:3, 3] - T[:3, 3]
            yaw = Rotation.from_matrix(T[:3, :3].T @ goal[:3, :3]).as_rotvec()[2]
            if np.linalg.norm(d) > 0.0015 or abs(yaw) > np.deg2rad(1.0):
                v = np.clip(np.append(d, yaw) * self.gain, -1.0, 1.0)
                # Near the goal a hand still pushes past the mouse's dead band.
                v *= max(1.0, 1.5 * JogLimits().deadband / np.abs(v).max())
                return MouseState(*map(float, np.clip(v, -1.0, 1.0)))
        self.release = True
        self.current = next(self.waypoints, None)
        return MouseState(buttons=(1, 0))


def sim_masker(env) -> Callable:
    """Keyframe masks from the simulator's segmentation (a demonstration in the simulator, as the expert's)."""
    def mask(frame: CameraFrame, label: str, obs) -> np.ndarray:
        return env.foreground_mask(env.robot.render().segmentation, label)
    return mask


def depth_masker(min_range: float | None = None) -> Callable:
    """Keyframe masks on the cell: from depth (skills/vision/depth_masks.py); where depth sees nothing (a close-up
    nearer than the camera's range), the last keyframe's mask of the same object, to review with `bank mask`."""
    from skills.vision.depth_masks import depth_mask
    last: dict[str, np.ndarray] = {}

    def mask(frame: CameraFrame, label: str, obs) -> np.ndarray:
        try:
            m = depth_mask(frame, None, min_range=min_range)
        except CompservoError:
            m = last.get(label, np.ones(frame.size, bool))
        last[label] = m
        return m
    return mask
