"""A simulated arm with its gripper and wrist camera: implements the Robot protocol on PyBullet.

Motions are planned by Pinocchio IK + Ruckig when they start and sent to PyBullet's position motors one sample
per physics step while `advance()` lets time pass, so a tree node can start a motion, poll it across ticks and
stop it (Ruckig brakes from the commanded state).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pybullet as p

from robots.camera import CameraFrame
from robots.config import RobotSpec, load_robot_spec
from robots.errors import CompservoError
from robots.kinematics import Kinematics
from robots.protocol import BlockingMotion, MotionState, Observation
from robots.sim.camera import SimRender, WristCamera, projection_from_intrinsics
from robots.sim.image_latency import StateHistory
from robots.sim.realism import Realism
from robots.sim.world import SimWorld
from robots.smoothing import JointState, Limits, Samples, plan_cartesian_line, plan_joint_move, plan_stop
from robots.urdf import CAMERA_LINK, FINGER_JOINTS, TCP_LINK, composed_urdf

log = logging.getLogger(__name__)

SETTLE_TICKS = 12          # physics steps after a motion so the motors catch up with the final set point
GRIPPER_TIMEOUT_S = 1.2
# The past kept beyond the colour latency: a camera stand-in's frames are up to a frame period older still
# (robots/real/standin.py: SimCamera).
HISTORY_MARGIN_S = 0.1


class SimRobot(BlockingMotion):
    """The arm as the method sees it; `realism` (the scene's) decides how it renders, lands and lags."""

    def __init__(self, world: SimWorld, spec: RobotSpec | str, realism: Realism | None = None):
        self.spec = load_robot_spec(spec) if isinstance(spec, str) else spec
        self.name = self.spec.name
        self.max_gripper_opening = float(self.spec.gripper.max_opening)
        self.world, self.client = world, world.client
        self.kin = Kinematics(self.spec)
        self.poll_seconds = world.dt      # blocking motions poll every physics step
        self._last_rgb: np.ndarray | None = None
        self.body = p.loadURDF(str(composed_urdf(self.spec)), basePosition=[0, 0, 0],
                               useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.client)
        names = {p.getJointInfo(self.body, i, physicsClientId=self.client)[1].decode(): i
                 for i in range(p.getNumJoints(self.body, physicsClientId=self.client))}
        links = {p.getJointInfo(self.body, i, physicsClientId=self.client)[12].decode(): i
                 for i in range(p.getNumJoints(self.body, physicsClientId=self.client))}
        self.arm_joints = [names[n] for n in self.spec.joint_names]
        self.finger_joints = [names[n] for n in FINGER_JOINTS]
        self.tcp_link, self.camera_link = links[TCP_LINK], links[CAMERA_LINK]
        self.finger_links = [links["finger_left"], links["finger_right"]]
        self.link_index = links
        self.limits = Limits(self.spec.max_velocity, self.spec.max_acceleration, self.spec.max_jerk)
        self.camera = WristCamera(self.spec.camera, self.client)
        self.camera_mount = self.spec.camera.T_tcp_cam.copy()   # what observations report (nominal until calibrated)
        self.realism = realism or Realism("ideal", self.name, 0, self.spec.camera.T_tcp_cam, self.camera.K)
        # The camera as it truly is (mount and intrinsics off the calibration); observations carry the nominal ones.
        self._true_projection = None if self.realism.camera_exact else \
            projection_from_intrinsics(self.realism.K, self.camera.width, self.camera.height, self.spec.camera.near,
                                       self.spec.camera.far)
        g = self.spec.gripper
        for link in self.finger_links:
            p.changeDynamics(self.body, link, lateralFriction=g.finger_friction, spinningFriction=0.003,
                             frictionAnchor=1, physicsClientId=self.client)
        # One motor drives both fingers of a real parallel gripper: couple them so a held object stays centred.
        gear = p.createConstraint(self.body, self.finger_links[0], self.body, self.finger_links[1], p.JOINT_GEAR,
                                  [1, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        p.changeConstraint(gear, gearRatio=-1, erp=0.2, maxForce=4 * g.finger_force, physicsClientId=self.client)
        self._gripper_target = g.max_opening / 2
        # What the camera would have seen a while ago: the world's state after every physics tick, however stepped.
        self._history = StateHistory(self.client, self.body, self.arm_joints + self.finger_joints,
                                     self.realism.image_latency + HISTORY_MARGIN_S, world.dt)
        world.add_tick_listener(self._history.record)
        self.reset(self.spec.home)

    # --- state ----------------------------------------------------------------------------------------------
    def reset(self, q: np.ndarray, opening: float | None = None) -> None:
        """Teleport to a configuration at rest (scene resets only, never during a task)."""
        q = np.asarray(q, dtype=float)
        for j, qi in zip(self.arm_joints, q):
            p.resetJointState(self.body, j, qi, 0.0, physicsClientId=self.client)
        half = (self.spec.gripper.max_opening if opening is None else opening) / 2
        for j in self.finger_joints:
            p.resetJointState(self.body, j, half, 0.0, physicsClientId=self.client)
        self._gripper_target = half
        self.command = JointState.at_rest(q)
        self._arm: _ArmMotion | None = None
        self._gripper: _GripperMotion | None = None
        self._hold()
        self._history.clear()       # a teleport: the camera never saw the arm on its way here

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        states = p.getJointStates(self.body, self.arm_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def tcp_pose(self) -> np.ndarray:
        return self.kin.fk(self.joint_state()[0])

    def joint_positions(self) -> np.ndarray:
        return self.joint_state()[0]

    def link_pose(self, link: int) -> np.ndarray:
        s = p.getLinkState(self.body, link, computeForwardKinematics=True, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        T[:3, 3] = s[4]
        return T

    def now(self) -> float:
        return self.world.time

    def gripper_opening(self) -> float:
        # Fingers closed on nothing press into each other by a few microns in the solver; a gripper reads 0 there.
        return max(0.0, float(sum(p.getJointState(self.body, j, physicsClientId=self.client)[0]
                                  for j in self.finger_joints)))

    # --- camera ---------------------------------------------------------------------------------------------
    def render(self, age_s: float | None = None) -> SimRender:
        """What the camera measures from where it truly is (the realism profile's mount, light and sensor), of the
        world as it was when the frame was captured: `age_s` ago, by default the profile's colour latency. Colour and
        depth alike: librealsense pairs the depth frame captured with the colour one."""
        r = self.realism
        f, seg = self._history.rendered(r.image_latency if age_s is None else age_s, lambda: self.camera.render(
            self.tcp_pose() @ r.T_tcp_cam, r.light, self._true_projection))
        rgb, depth = r.measure(f.rgb, f.depth)
        self._last_rgb = rgb
        return SimRender(CameraFrame(rgb, depth, f.K), seg)

    def last_measured_rgb(self) -> np.ndarray | None:
        """The colour image of the last render (for episode videos: no new measurement, so no new noise draw)."""
        return self._last_rgb

    def remount_camera(self, T_offset: np.ndarray) -> None:
        """Take the camera off and put it back `T_offset` away (evaluation: the calibration is not told)."""
        self.realism.T_tcp_cam = self.realism.T_tcp_cam @ T_offset

    def use_camera_calibration(self, T_tcp_cam: np.ndarray) -> None:
        """Report the camera mount a hand-eye calibration found (`robots/calibration.py`) in every observation from
        now on, as the real cell reports the one `compservo calibrate --write` saved. The camera stays where it is."""
        self.camera_mount = np.asarray(T_tcp_cam, dtype=np.float64).copy()

    def await_current_frame(self) -> None:
        """Let the colour latency pass with the arm at rest, so that the next frame shows the world as it is now: a
        demonstrator holding still at a keyframe until the camera has seen it (scripts only; a node never waits)."""
        if self.realism.image_latency > 0:
            self.advance(self.realism.image_latency)

    def observe(self) -> Observation:
        # The frame that has just arrived was captured `image_latency` ago; it is paired with the joints of its
        # capture time, as the real cell's driver pairs a frame with the joints of its timestamp (robots/real/arm.py).
        q, dq = self.joint_state()
        opening = self.gripper_opening()
        then = self._history.ago(self.realism.image_latency) if self.realism.image_latency > 0 else None
        if then is not None and not then.same_as(self._history.now()):
            n = len(self.arm_joints)
            q, dq = np.asarray(then.q[:n]), self._history.velocity(self.realism.image_latency)[:n]
            opening = max(0.0, float(sum(then.q[n:])))
        frame = self.render().frame
        return Observation(rgb=frame.rgb, depth=frame.depth, T_world_tcp=self.kin.fk(q), gripper_opening=opening,
                           joint_positions=q, joint_velocities=dq, intrinsics=self.camera.K.copy(),
                           T_tcp_cam=self.camera_mount.copy(),
                           captured_at=self.now() - self.realism.image_latency)

    # --- motion ---------------------------------------------------------------------------------------------
    def _hold(self) -> None:
        self._set_motors(self.command.q, np.zeros(self.spec.dof))

    def _set_motors(self, q: np.ndarray, dq: np.ndarray) -> None:
        p.setJointMotorControlArray(self.body, self.arm_joints, p.POSITION_CONTROL, targetPositions=q.tolist(),
                                    targetVelocities=dq.tolist(), forces=self.spec.max_effort.tolist(),
                                    positionGains=[0.6] * self.spec.dof, velocityGains=[1.0] * self.spec.dof,
                                    physicsClientId=self.client)
        self._set_fingers()

    def _set_fingers(self) -> None:
        g = self.spec.gripper
        p.setJointMotorControlArray(self.body, self.finger_joints, p.POSITION_CONTROL,
                                    targetPositions=[self._gripper_target] * 2, forces=[g.finger_force] * 2,
                                    positionGains=[0.3] * 2, velocityGains=[1.0] * 2, physicsClientId=self.client)
        for j in self.finger_joints:
            p.setJointMotorControl2(self.body, j, p.POSITION_CONTROL, targetPosition=self._gripper_target,
                                    force=g.finger_force, maxVelocity=g.finger_speed, physicsClientId=self.client)

    def solve_ik(self, T_world_tcp: np.ndarray, q_start: np.ndarray | None = None):
        q0 = self.command.q if q_start is None else q_start
        posture = dict(q_posture=self.spec.home, posture_gain=0.05) if self.spec.dof > 6 else {}
        return self.kin.ik_here_or_from_home(T_world_tcp, q0, self.spec.home, **posture)

    def start_move(self, T_world_tcp: np.ndarray, linear: bool = False) -> bool:
        # The arm lands within its repeatability of the goal; the pose the method reads back is the measured one.
        T_world_tcp = T_world_tcp @ self.realism.landing_error()
        if linear:
            if self._arm_moving():
                log.info("move_linear: a straight line must start at rest")
                return False
            try:
                samples = plan_cartesian_line(JointState.at_rest(self.command.q), self.kin.fk(self.command.q),
                                              T_world_tcp, lambda T, q: self.kin.ik(T, q, max_iterations=50,
                                                                                    tol_pos=1e-9, tol_rot=1e-8),
                                              self.limits, self.world.dt)
            except CompservoError as e:
                log.info("move_linear: %s", e)
                return False
        else:
            res = self.solve_ik(T_world_tcp)
            if not res.success:
                log.info("move_to: unreachable goal %s (IK error %.2e m)", np.round(T_world_tcp[:3, 3], 3),
                         res.position_error)
                return False
            samples = plan_joint_move(self._commanded(), res.q, self.limits, self.world.dt)
        self._start_arm(samples, self.realism.latency_ticks(self.world.dt))
        return True

    def start_joints(self, q: np.ndarray, limits: Limits | None = None) -> None:
        """A joint move to `q` within `limits` (default: the arm's), as a controller's moveJ does."""
        self._start_arm(plan_joint_move(self._commanded(), np.asarray(q, dtype=float), limits or self.limits,
                                        self.world.dt), self.realism.latency_ticks(self.world.dt))

    @property
    def arm_moving(self) -> bool:
        return self._arm_moving()

    @property
    def gripper_moving(self) -> bool:
        return self._gripper is not None and not self._gripper.finished

    def start_home(self) -> None:
        self._start_arm(plan_joint_move(self._commanded(), self.spec.home, self.limits, self.world.dt),
                        self.realism.latency_ticks(self.world.dt))

    def start_gripper(self, close: bool) -> None:
        self._gripper_target = 0.0 if close else self.spec.gripper.max_opening / 2
        if self._arm_moving():
            self._set_fingers()
        else:
            self._hold()
        self._gripper = _GripperMotion(last_opening=self.gripper_opening())

    def motion_state(self) -> MotionState:
        return MotionState(moving=self._arm_moving() or (self._gripper is not None and not self._gripper.finished))

    def stop(self) -> None:
        if self._gripper is not None and not self._gripper.finished:
            self._gripper_target = self.gripper_opening() / 2     # hold the fingers where they are
            self._set_fingers()
            self._gripper.finished = True
        if self._arm_moving():
            # Brake from the set point being commanded now, at the acceleration limit at once (a controller's stop,
            # like UR's stopj(a), limits the deceleration, not the jerk); the controller brakes itself: no latency.
            brake = Limits(self.limits.velocity, self.limits.acceleration, 100 * self.limits.jerk)
            self._start_arm(plan_stop(self._commanded(), brake, self.world.dt), latency=0)

    def advance(self, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds / self.world.dt)))):
            self._control_step()
            self.world.step()
            g = self._gripper
            if g is not None and not g.finished:
                g.steps += 1
                if g.steps % 12 == 0 or g.steps >= int(GRIPPER_TIMEOUT_S / self.world.dt):
                    now = self.gripper_opening()
                    # Fingers stopped: reached the target or closed on an object.
                    g.finished = abs(now - g.last_opening) < 2e-4 or g.steps >= int(GRIPPER_TIMEOUT_S / self.world.dt)
                    g.last_opening = now

    # --- the arm's controller, once per physics step ------------------------------------------------------------
    def _arm_moving(self) -> bool:
        return self._arm is not None and not self._arm.finished

    def _commanded(self) -> JointState:
        """The set point being commanded (mid-motion: the current sample), from which a new motion continues."""
        m = self._arm
        if self._arm_moving() and 0 < m.sent <= len(m.samples.q):
            i = m.sent - 1
            return JointState(m.samples.q[i].copy(), m.samples.dq[i].copy(), m.samples.ddq[i].copy())
        return self.command

    def _start_arm(self, samples: Samples, latency: int) -> None:
        if self._arm_moving():
            self.command = self._commanded()
        # Command latency: the controller keeps the previous set point until the new trajectory arrives.
        self._arm = _ArmMotion(samples, latency)

    def _control_step(self) -> None:
        m = self._arm
        if m is None or m.finished:
            return
        if m.latency > 0:
            m.latency -= 1
            return
        if m.sent < len(m.samples.q):
            self._set_motors(m.samples.q[m.sent], m.samples.dq[m.sent])
            m.sent += 1
            return
        if m.settled == 0:
            s = m.samples
            self.command = JointState(s.q[-1].copy(), s.dq[-1].copy(), s.ddq[-1].copy())
            self._hold()
        m.settled += 1
        m.finished = m.settled >= SETTLE_TICKS   # the motors caught up with the final set point


@dataclass
class _ArmMotion:
    """A sampled trajectory sent one sample per physics step after `latency` steps, then settling."""
    samples: Samples
    latency: int
    sent: int = 0
    settled: int = 0
    finished: bool = False


@dataclass
class _GripperMotion:
    last_opening: float
    steps: int = 0
    finished: bool = False
