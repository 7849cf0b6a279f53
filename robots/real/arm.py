"""The real UR arm behind the `Robot` protocol: ur-rtde for the arm, a gripper and a wrist camera.

Motion uses the controller's own asynchronous `moveJ` (joint goals from the project's IK, so the TCP pose the
method reads back comes from the same kinematics it planned with) and `moveL` for straight lines, with the data
file's speeds and accelerations; `getAsyncOperationProgress()` < 0 says a move is done and `stopJ` / `stopL`
halt it. Every poll of the motion also checks the controller: a protective or emergency stop, or a lost RTDE
connection, ends the running motion with that reason (MotionState.error), which fails the node that started it;
a goal outside the data file's workspace box is refused the same way before anything moves. Nothing here waits
for long: every call to the controller, the gripper and the camera has a time-out.

`control` and `receive` are `rtde_control.RTDEControlInterface` and `rtde_receive.RTDEReceiveInterface` (or the
simulator's stand-ins in robots/real/standin.py, same method names, units and pose convention); `clock` says
what time is and lets it pass (`time.monotonic` / `time.sleep` on the cell).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from robots.errors import CompservoError
from robots.kinematics import Kinematics
from robots.protocol import BlockingMotion, MotionState, Observation
from robots.real.cell import RealCellSpec, pose_vector


@dataclass(frozen=True)
class WallClock:
    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))


class URRobot(BlockingMotion):
    """A UR arm with a parallel gripper and a wrist camera, on the cell described by `cell`."""

    poll_seconds = 0.02

    def __init__(self, cell: RealCellSpec, control, receive, camera, gripper, clock=None):
        self.cell, self.spec = cell, cell.arm
        self.name = cell.name
        self.control, self.receive, self.camera, self.gripper = control, receive, camera, gripper
        self.clock = clock or WallClock()
        self.max_gripper_opening = float(gripper.max_opening_m)
        self.kin = Kinematics(self.spec)
        self._arm = ""              # "joint" or "linear" while a controller move runs
        self._gripper_moving = False
        self._error = ""            # why the last motion ended early
        self._call("setTcp", pose_vector(self.spec.T_flange_tcp))

    # --- the controller ------------------------------------------------------------------------------------------
    def _call(self, name: str, *args, interface=None):
        """One call to the controller; a dropped connection or a refused command is a CompservoError."""
        target = self.control if interface is None else interface
        try:
            return getattr(target, name)(*args)
        except RuntimeError as e:
            raise CompservoError(f"UR controller {self.cell.host}: {name} failed: {e}") from None

    def _health(self) -> str:
        """Why the arm cannot move now ("" when it can)."""
        if not (self._call("isConnected", interface=self.receive) and self._call("isConnected")):
            return f"lost the RTDE connection to the UR controller at {self.cell.host}"
        if self._call("isEmergencyStopped", interface=self.receive):
            return "emergency stop on the UR controller"
        if self._call("isProtectiveStopped", interface=self.receive):
            return "protective stop on the UR controller"
        return ""

    # --- state ---------------------------------------------------------------------------------------------------
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(self._call("getActualQ", interface=self.receive), dtype=float),
                np.asarray(self._call("getActualQd", interface=self.receive), dtype=float))

    def tcp_pose(self) -> np.ndarray:
        return self.kin.fk(self.joint_state()[0])

    def joint_positions(self) -> np.ndarray:
        return self.joint_state()[0]

    def gripper_opening(self) -> float:
        return float(self.gripper.opening_m())

    def now(self) -> float:
        return self.clock.now()

    def observe(self) -> Observation:
        stamped = self.camera.read()          # CameraError on a missing or stale frame: the servo sees it
        q, dq = self.joint_state()
        f = stamped.frame
        return Observation(rgb=f.rgb, depth=f.depth, T_world_tcp=self.kin.fk(q), gripper_opening=self.gripper_opening(),
                           joint_positions=q, joint_velocities=dq, intrinsics=f.K.copy(),
                           T_tcp_cam=self.spec.camera.T_tcp_cam.copy())

    # --- motion --------------------------------------------------------------------------------------------------
    def start_move(self, T_world_tcp: np.ndarray, linear: bool = False) -> bool:
        if not self.cell.in_workspace(T_world_tcp):
            p = np.round(T_world_tcp[:3, 3], 3).tolist()
            self._error = (f"target {p} outside the workspace box {self.cell.workspace_min.tolist()}-"
                           f"{self.cell.workspace_max.tolist()}")
            return True                       # nothing moves; the motion ends at once with the reason
        q_now = self.joint_state()[0]
        res = self.kin.ik_here_or_from_home(T_world_tcp, q_now, self.spec.home)
        if not res.success:
            return False
        self._error = ""
        if linear:
            pose = pose_vector(np.linalg.inv(self.cell.T_base_controller) @ T_world_tcp)
            ok = self._call("moveL", pose, self.cell.linear_speed, self.cell.linear_acceleration, True)
        else:
            ok = self._call("moveJ", res.q.tolist(), self.cell.joint_speed, self.cell.joint_acceleration, True)
        if ok is False:
            self._error = f"the UR controller refused the {'moveL' if linear else 'moveJ'}"
            return True
        self._arm = "linear" if linear else "joint"
        return True

    def start_home(self) -> None:
        self._error = ""
        if self._call("moveJ", self.spec.home.tolist(), self.cell.joint_speed, self.cell.joint_acceleration, True) \
                is False:
            self._error = "the UR controller refused the moveJ home"
            return
        self._arm = "joint"

    def start_gripper(self, close: bool) -> None:
        self.gripper.start(close=close)
        self._gripper_moving = True

    def motion_state(self) -> MotionState:
        if self._arm or self._gripper_moving:
            problem = self._health()
            if problem:
                self._halt()
                self._error = problem
        if self._arm and self._call("getAsyncOperationProgress") < 0:
            self._arm = ""
        if self._gripper_moving:
            g = self.gripper.state()
            if g.fault:
                self._gripper_moving, self._error = False, f"gripper: {g.fault}"
            elif not g.moving:
                self._gripper_moving = False
        return MotionState(moving=bool(self._arm or self._gripper_moving), error=self._error)

    def _halt(self) -> None:
        if self._arm:
            try:
                self._call("stopL" if self._arm == "linear" else "stopJ", self.cell.stop_acceleration)
            except CompservoError:
                pass                          # the controller already stopped (or is gone): nothing to halt
        if self._gripper_moving:
            self.gripper.stop()
        self._arm, self._gripper_moving = "", False

    def stop(self) -> None:
        self._halt()

    def advance(self, seconds: float) -> None:
        self.clock.sleep(seconds)

    def close(self) -> None:
        for target, name in ((self.control, "stopScript"), (self.control, "disconnect"),
                             (self.receive, "disconnect")):
            try:
                getattr(target, name)()
            except (RuntimeError, AttributeError):
                pass
        for part in (self.gripper, self.camera):
            part.close()
