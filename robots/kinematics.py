"""Arm kinematics with Pinocchio on the composed URDF: FK, frame Jacobians, damped-least-squares IK."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robots.config import RobotSpec
from robots.errors import CompservoError
from robots.urdf import CAMERA_LINK, FINGER_JOINTS, TCP_LINK, composed_urdf


@dataclass
class IKResult:
    q: np.ndarray
    success: bool
    position_error: float   # metres
    rotation_error: float   # radians
    iterations: int


class Kinematics:
    """The arm without its finger joints (locked), with frames for the TCP and the wrist camera."""

    def __init__(self, spec: RobotSpec):
        self.spec = spec
        full = pin.buildModelFromUrdf(str(composed_urdf(spec)))
        lock = [full.getJointId(n) for n in FINGER_JOINTS]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.data = self.model.createData()
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        if tuple(names) != spec.joint_names:
            raise CompservoError(f"robot {spec.name}: URDF joints {names} differ from the data file's {spec.joint_names}")
        self.tcp_id = self.model.getFrameId(TCP_LINK)
        self.camera_id = self.model.getFrameId(CAMERA_LINK)
        self.lower = np.asarray(spec.lower, dtype=float)
        self.upper = np.asarray(spec.upper, dtype=float)

    @property
    def dof(self) -> int:
        return self.model.nq

    def frame_id(self, frame: str | int) -> int:
        if isinstance(frame, int):
            return frame
        if not self.model.existFrame(frame):
            names = sorted({f.name for f in self.model.frames})
            raise CompservoError(f"robot {self.spec.name} has no frame '{frame}'; frames: {', '.join(names)}")
        return self.model.getFrameId(frame)

    def frame_pose(self, q: np.ndarray, frame: str | int = TCP_LINK) -> np.ndarray:
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[fid].homogeneous.copy()

    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_world_tcp (the robot base is at the world origin)."""
        return self.frame_pose(q, self.tcp_id)

    def jacobian(self, q: np.ndarray, frame: str | int = TCP_LINK,
                 reference: pin.ReferenceFrame = pin.LOCAL) -> np.ndarray:
        fid = self.frame_id(frame)
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, fid, reference)

    def ik(self, T_goal: np.ndarray, q_start: np.ndarray, *, max_iterations: int = 200, tol_pos: float = 1e-5,
           tol_rot: float = 1e-4, damping: float = 1e-4, max_step: float = 0.3,
           q_posture: np.ndarray | None = None, posture_gain: float = 0.0) -> IKResult:
        """Damped least squares on the SE(3) error (log6), clamped to the joint limits each iteration.

        `q_posture`/`posture_gain` pull redundant arms (the 7-DoF iiwa) towards a posture in the null space.
        """
        oMgoal = pin.SE3(np.asarray(T_goal, dtype=float))
        q = np.clip(np.asarray(q_start, dtype=float).copy(), self.lower, self.upper)
        err = np.full(6, np.inf)
        for it in range(1, max_iterations + 1):
            pin.framesForwardKinematics(self.model, self.data, q)
            oMf = self.data.oMf[self.tcp_id]
            err = pin.log6(oMf.actInv(oMgoal)).vector    # goal seen from the current TCP, local frame
            if np.linalg.norm(err[:3]) < tol_pos and np.linalg.norm(err[3:]) < tol_rot:
                return IKResult(q, True, *self._errors(oMf, oMgoal), it)
            pin.computeJointJacobians(self.model, self.data, q)
            J = pin.getFrameJacobian(self.model, self.data, self.tcp_id, pin.LOCAL)
            J = pin.Jlog6(oMf.actInv(oMgoal)) @ J
            JJt = J @ J.T + damping * np.eye(6)
            dq = J.T @ np.linalg.solve(JJt, err)
            if q_posture is not None and posture_gain > 0:
                # Exact null-space projector: the damped one would leak the posture pull into the TCP.
                null = np.eye(self.dof) - np.linalg.pinv(J) @ J
                dq += posture_gain * null @ (np.asarray(q_posture) - q)
            norm = np.linalg.norm(dq)
            if norm > max_step:
                dq *= max_step / norm
            q = np.clip(pin.integrate(self.model, q, dq), self.lower, self.upper)
        pin.framesForwardKinematics(self.model, self.data, q)
        return IKResult(q, False, *self._errors(self.data.oMf[self.tcp_id], oMgoal), max_iterations)

    def ik_here_or_from_home(self, T_goal: np.ndarray, q_now: np.ndarray, q_home: np.ndarray, **kwargs) -> IKResult:
        """IK from the current joints; when that fails, once more from the home posture.

        The solver is local: from the current joints a goal turned the other way round can drive a wrist joint
        into its limit (the iiwa's last joint, +-175 deg) and stall there, while from home it is reached the other
        way. The first solution is kept whenever it exists, so the arm never swings round when it need not."""
        res = self.ik(T_goal, q_now, **kwargs)
        return res if res.success else self.ik(T_goal, q_home, **kwargs)

    @staticmethod
    def _errors(oMf: pin.SE3, oMgoal: pin.SE3) -> tuple[float, float]:
        """Euclidean TCP distance (m) and rotation angle (rad) between the reached and the goal pose."""
        dist = float(np.linalg.norm(oMf.translation - oMgoal.translation))
        return dist, float(np.linalg.norm(pin.log3(oMf.rotation.T @ oMgoal.rotation)))
