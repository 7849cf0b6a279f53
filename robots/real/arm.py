"""The real UR arm behind the `Robot` protocol: ur-rtde for the arm, a gripper and a wrist camera.

Motion uses the controller's own asynchronous `moveJ` (joint goals from the project's IK, so the TCP pose the
method reads back comes from the same kinematics it planned with) and `moveL` for straight lines, with the data
file's speeds and accelerations; `getAsyncOperationProgress()` < 0 says a move is done and `stopJ` / `stopL`
halt it. Every poll of the motion also checks the controller: a protective or emergency stop, or a lost RTDE
connection, ends the running motion with that reason (MotionState.error), which fails the node that started it;
a goal outside the data file's workspace box is refused the same way before anything moves. Nothing here waits
for long: every call to the controller, the gripper and the camera has a time-out.

A colour frame arrives 60-140 ms after it was captured (robots/data/realism/realistic.yaml, `colour.latency_s`), so
`observe()` pairs a frame with the arm as it was at the frame's capture time: at rest, it waits for a frame captured
after the last motion (arm or gripper) was seen to end, since an older one shows the arm where it was before; while
a motion runs, it pairs the newest frame with the joints of its capture time from a short history sampled from
RTDE (robots/real/pose_history.py). Capture times are on the camera's clock (`camera.now()`).

`control` and `receive` are `rtde_control.RTDEControlInterface` and `rtde_receive.RTDEReceiveInterface` (or the
simulator's stand-ins in robots/real/standin.py, same method names, units and pose convention); `clock` says
what time is and lets it pass (`time.monotonic` / `time.sleep` on the cell).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from robots.errors import CameraError, CompservoError
from robots.kinematics import Kinematics
from robots.protocol import BlockingMotion, MotionState, Observation
from robots.real.cell import RealCellSpec, pose_vector
from robots.real.pose_history import PoseHistory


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
        self._ended_at: float | None = None   # camera clock when a motion was last seen to have ended
        self._poses = PoseHistory()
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
        q = np.asarray(self._call("getActualQ", interface=self.receive), dtype=float)
        dq = np.asarray(self._call("getActualQd", interface=self.receive), dtype=float)
        self._poses.add(self.camera.now(), q, dq)
        return q, dq

    def tcp_pose(self) -> np.ndarray:
        return self.kin.fk(self.joint_state()[0])

    def joint_positions(self) -> np.ndarray:
        return self.joint_state()[0]

    def gripper_opening(self) -> float:
        return float(self.gripper.opening_m())

    def now(self) -> float:
        return self.clock.now()

    def observe(self) -> Observation:
        # CameraError on a missing or stale frame, or none captured after the motion in time: the servo sees it.
        if self.motion_state().moving:
            stamped = self.camera.read()
            q, dq = self.joint_state()
            then = None if stamped.captured_at is None else self._poses.at(stamped.captured_at)
            if then is None:
                raise CameraError(f"camera frame #{stamped.frame_number}: no joint state sampled at its capture "
                                  f"time, so it cannot be paired with the moving arm")
            q, dq = then
        else:
            stamped = self.camera.read(captured_after=self._ended_at)
            q, dq = self.joint_state()
        f = stamped.frame
        return Observation(rgb=f.rgb, depth=f.depth, T_world_tcp=self.kin.fk(q), gripper_opening=self.gripper_opening(),
                           joint_positions=q, joint_velocities=dq, intrinsics=f.K.copy(),
                           T_tcp_cam=self.spec.camera.T_tcp_cam.copy(),
                           captured_at=stamped.captured_at)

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
        was_moving = bool(self._arm or self._gripper_moving)
        if self._arm and self._call("getAsyncOperationProgress") < 0:
            self._arm = ""
        if self._gripper_moving:
            g = self.gripper.state()
            if g.fault:
                self._gripper_moving, self._error = False, f"gripper: {g.fault}"
            elif not g.moving:
                self._gripper_moving = False
        moving = bool(self._arm or self._gripper_moving)
        if was_moving and not moving:
            self._ended_at = self.camera.now()    # it ended before this, so a frame captured after shows it done
        return MotionState(moving=moving, error=self._error)

    def _halt(self) -> None:
        if self._arm:
            try:
                self._call("stopL" if self._arm == "linear" else "stopJ", self.cell.stop_acceleration)
            except CompservoError:
                pass                          # the controller already stopped (or is gone): nothing to halt
        if self._gripper_moving:
            self.gripper.stop()
        if self._arm or self._gripper_moving:
            self._ended_at = self.camera.now()    # stopJ / stopL return once the arm has stopped
        self._arm, self._gripper_moving = "", False

    def stop(self) -> None:
        self._halt()

    def advance(self, seconds: float) -> None:
        # In steps of one RTDE period, sampling the joints after each, for observe() to look a frame's pose up in.
        end = self.clock.now() + seconds
        period = 1.0 / self.cell.rtde_frequency_hz
        while (left := end - self.clock.now()) > 1e-6:
            self.clock.sleep(min(left, period))
            try:
                self.joint_state()
            except CompservoError:
                pass                          # a lost connection: the next motion_state() says so, and ends the motion

    def close(self) -> None:
        for target, name in ((self.control, "stopScript"), (self.control, "disconnect"),
                             (self.receive, "disconnect")):
            try:
                getattr(target, name)()
            except (RuntimeError, AttributeError):
                pass
        for part in (self.gripper, self.camera):
            part.close()
