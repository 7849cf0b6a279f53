"""Stand-ins for the real cell's drivers on the simulator, so the real-robot code path runs without hardware.

`SimControl` and `SimReceive` answer as ur-rtde's `RTDEControlInterface` and `RTDEReceiveInterface` do (same
method names, joint angles in radians, poses [x, y, z, rx, ry, rz] in metres and axis-angle radians in the
controller's base frame) and move the PyBullet UR3; `SimGripper` answers as robots/real/robotiq.py's gripper,
`SimCamera` as the RealSense camera (stamped frames, delivered late), `SimClock` lets simulated time pass. A protective
stop can be triggered mid-move, as `RTDEControlInterface.triggerProtectiveStop()` does on the controller.
"""
from __future__ import annotations

import math

import numpy as np

from robots.protocol import gripper_holding
from robots.real.cell import RealCellSpec, pose_matrix, pose_vector
from robots.real.realsense import StampedFrame
from robots.real.robotiq import GripperState
from robots.sim.arm import SimRobot
from robots.smoothing import Limits


class SimControl:
    """rtde_control.RTDEControlInterface on a simulated UR3."""

    def __init__(self, robot: SimRobot, cell: RealCellSpec):
        self.robot, self.cell = robot, cell
        self.protective_stop = False
        self.connected = True
        self.tcp = [0.0] * 6
        self.calls: list[str] = []

    def _check(self, name: str) -> None:
        self.calls.append(name)
        if not self.connected:
            raise RuntimeError("RTDE control interface is not connected")

    def isConnected(self) -> bool:
        return self.connected

    def setTcp(self, pose) -> bool:
        self._check("setTcp")
        self.tcp = list(pose)
        return True

    def moveJ(self, q, speed: float, acceleration: float, asynchronous: bool = False) -> bool:
        self._check("moveJ")
        if self.protective_stop:
            return False
        n = self.robot.spec.dof
        # The controller limits every joint to the speed and acceleration given, with its own (high) jerk.
        self.robot.start_joints(q, Limits(np.full(n, speed), np.full(n, acceleration), np.full(n, 50.0 * acceleration)))
        return True

    def moveL(self, pose, speed: float, acceleration: float, asynchronous: bool = False) -> bool:
        self._check("moveL")
        if self.protective_stop:
            return False
        return self.robot.start_move(self.cell.T_base_controller @ pose_matrix(pose), linear=True)

    def getAsyncOperationProgress(self) -> int:
        self._check("getAsyncOperationProgress")
        return 0 if self.robot.arm_moving else -1

    def stopJ(self, acceleration: float = 2.0) -> None:
        self._check("stopJ")
        self.robot.stop()

    def stopL(self, acceleration: float = 10.0) -> None:
        self._check("stopL")
        self.robot.stop()

    def triggerProtectiveStop(self) -> bool:
        self.protective_stop = True
        self.robot.stop()
        return True

    def stopScript(self) -> None:
        self.calls.append("stopScript")

    def disconnect(self) -> None:
        self.connected = False


class SimReceive:
    """rtde_receive.RTDEReceiveInterface on a simulated UR3."""

    def __init__(self, robot: SimRobot, cell: RealCellSpec, control: SimControl):
        self.robot, self.cell, self.control = robot, cell, control

    def isConnected(self) -> bool:
        return self.control.connected

    def _check(self) -> None:
        if not self.control.connected:
            raise RuntimeError("RTDE receive interface is not connected")

    def getActualQ(self) -> list[float]:
        self._check()
        return self.robot.joint_state()[0].tolist()

    def getActualQd(self) -> list[float]:
        self._check()
        return self.robot.joint_state()[1].tolist()

    def getActualTCPPose(self) -> list[float]:
        self._check()
        return pose_vector(np.linalg.inv(self.cell.T_base_controller) @ self.robot.tcp_pose())

    def isProtectiveStopped(self) -> bool:
        return self.control.protective_stop

    def isEmergencyStopped(self) -> bool:
        return False

    def disconnect(self) -> None:
        pass


class SimGripper:
    """The simulated gripper as robots/real/robotiq.py's gripper answers."""

    def __init__(self, robot: SimRobot):
        self.robot = robot
        self.max_opening_m = robot.max_gripper_opening

    def start(self, close: bool) -> None:
        self.robot.start_gripper(close)

    def state(self) -> GripperState:
        opening = self.robot.gripper_opening()
        return GripperState(self.robot.gripper_moving, gripper_holding(opening, self.max_opening_m), opening)

    def stop(self) -> None:
        self.robot.stop()

    def opening_m(self) -> float:
        return self.robot.gripper_opening()

    def close(self) -> None:
        pass


class SimCamera:
    """The simulated wrist camera as robots/real/realsense.py's camera answers, late as a D435's colour stream is.

    Frame k is captured at k / fps on the simulator's clock and delivered the realism profile's colour latency later
    (robots/sim/realism.py: `image_latency`); it shows the world as it was at its capture and is stamped with it.
    A read returns the newest frame delivered and not read yet, waiting (the simulator's time passes) for the next
    one when there is none, as librealsense's one-frame queue does; `captured_after` skips older frames.
    """

    def __init__(self, robot: SimRobot, fps: float = 30.0):
        self.robot, self.period = robot, 1.0 / fps
        self.latency = robot.realism.image_latency
        self.frames = 0         # the number of the last frame read

    def now(self) -> float:
        return self.robot.now()

    def read(self, timeout_s: float | None = None, captured_after: float | None = None) -> StampedFrame:
        # `timeout_s` as the camera's: a stand-in frame always comes, within a latency and a frame period.
        dt = self.robot.world.dt
        delivered = math.floor((self.now() - self.latency) / self.period + 1e-9)     # the newest delivered
        k = max(delivered, self.frames + 1)
        if captured_after is not None:
            k = max(k, math.floor(captured_after / self.period + 1e-9) + 1)
        wait = k * self.period + self.latency - self.now()
        if wait > 0:
            self.robot.advance(math.ceil(wait / dt - 1e-9) * dt)
        self.frames = k
        captured = k * self.period
        frame = self.robot.render(age_s=self.now() - captured).frame
        return StampedFrame(frame, captured, k, captured)

    def close(self) -> None:
        pass


class SimClock:
    def __init__(self, robot: SimRobot):
        self.robot = robot

    def now(self) -> float:
        return self.robot.now()

    def sleep(self, seconds: float) -> None:
        self.robot.advance(seconds)


def standin_robot(robot: SimRobot, cell: RealCellSpec):
    """The real cell's URRobot driving the simulated UR3 through the stand-ins."""
    from robots.real.arm import URRobot
    control = SimControl(robot, cell)
    return URRobot(cell, control, SimReceive(robot, cell, control), SimCamera(robot), SimGripper(robot),
                   SimClock(robot))
