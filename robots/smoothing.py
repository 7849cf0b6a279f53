"""Jerk-limited motion with Ruckig: joint moves from the current state, and straight Cartesian lines.

Ruckig's state-to-state mode only (its waypoint mode needs a cloud service). A joint move starts from the
commanded position, velocity and acceleration, so a new target mid-motion continues smoothly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ruckig
from scipy.spatial.transform import Rotation, Slerp

from robots.errors import CompservoError


@dataclass
class JointState:
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    @classmethod
    def at_rest(cls, q) -> "JointState":
        q = np.asarray(q, dtype=float)
        return cls(q.copy(), np.zeros_like(q), np.zeros_like(q))


@dataclass(frozen=True)
class Limits:
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def scaled(self, s: float) -> "Limits":
        return Limits(self.velocity * s, self.acceleration * s, self.jerk * s)


@dataclass
class Samples:
    """A trajectory sampled at the physics rate: rows are ticks."""
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0


def _ruckig_samples(start: JointState, target: np.ndarray, limits: Limits, dt: float, brake: bool = False) -> Samples:
    """Ruckig from `start` to rest at `target`, or (`brake`) to rest wherever the limits let it stop."""
    n = len(target)
    # Round-off velocities (1e-16) on a start at the target make Ruckig throw instead of planning nothing.
    dq0 = np.where(np.abs(start.dq) < 1e-9, 0.0, start.dq)
    ddq0 = np.where(np.abs(start.ddq) < 1e-9, 0.0, start.ddq)
    if not dq0.any() and not ddq0.any() and (brake or np.allclose(start.q, target, rtol=0.0, atol=1e-12)):
        z = np.zeros((1, n))
        return Samples(np.array([dt]), np.asarray(target, dtype=float)[None].copy(), z, z.copy())
    otg, inp, traj = ruckig.Ruckig(n, dt), ruckig.InputParameter(n), ruckig.Trajectory(n)
    inp.current_position, inp.current_velocity = start.q.tolist(), dq0.tolist()
    # Ruckig rejects a start acceleration beyond the limit; the commanded state is always within it.
    inp.current_acceleration = np.clip(ddq0, -limits.acceleration, limits.acceleration).tolist()
    if brake:
        inp.control_interface = ruckig.ControlInterface.Velocity
    inp.target_position = np.asarray(target, dtype=float).tolist()
    inp.target_velocity, inp.target_acceleration = [0.0] * n, [0.0] * n
    inp.max_velocity, inp.max_acceleration = limits.velocity.tolist(), limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    try:
        result = otg.calculate(inp, traj)
    except ruckig.RuckigError as e:
        raise CompservoError(f"Ruckig could not plan a motion to {np.round(target, 4).tolist()}: {e}") from None
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise CompservoError(f"Ruckig could not plan a motion to {np.round(target, 4).tolist()}: {result}")
    steps = max(1, int(np.ceil(traj.duration / dt)))
    t = np.minimum(np.arange(1, steps + 1) * dt, traj.duration)
    rows = [traj.at_time(float(ti)) for ti in t]
    return Samples(t, np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))


def plan_joint_move(start: JointState, target_q: np.ndarray, limits: Limits, dt: float) -> Samples:
    """Time-optimal jerk-limited joint trajectory from `start` to rest at `target_q`, sampled every dt."""
    return _ruckig_samples(start, np.asarray(target_q, dtype=float), limits, dt)


def plan_stop(start: JointState, limits: Limits, dt: float) -> Samples:
    """The quickest jerk-limited braking from `start` (mid-motion) to rest, sampled every dt."""
    return _ruckig_samples(start, start.q, limits, dt, brake=True)


def plan_cartesian_line(start: JointState, T_start: np.ndarray, T_goal: np.ndarray, ik, limits: Limits, dt: float,
                        linear_speed: float = 0.12, angular_speed: float = 0.8) -> Samples:
    """Straight TCP line (position lerp, orientation slerp) with a jerk-limited path parameter.

    The path parameter u in [0, 1] is smoothed by a 1-DoF Ruckig profile; each tick's pose is solved by IK
    warm-started from the previous tick. If the joint velocities or accelerations this implies exceed the
    limits, the profile is slowed down and planned again.
    """
    if np.linalg.norm(start.dq) > 1e-6:
        raise CompservoError("a straight-line move must start at rest")
    dist = float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
    angle = float(Rotation.from_matrix(T_start[:3, :3].T @ T_goal[:3, :3]).magnitude())
    if dist < 1e-6 and angle < 1e-6:
        return Samples(np.array([dt]), start.q[None].copy(), np.zeros((1, len(start.q))), np.zeros((1, len(start.q))))
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T_start[:3, :3], T_goal[:3, :3]])))
    # Path-parameter limits such that neither the linear nor the angular speed limit is exceeded.
    u_vel = min(linear_speed / max(dist, 1e-9), angular_speed / max(angle, 1e-9))
    for scale in (1.0, 0.6, 0.35, 0.2, 0.1, 0.05):
        v = u_vel * scale
        u_lim = Limits(np.array([v]), np.array([4.0 * v]), np.array([40.0 * v]))
        u = np.clip(_ruckig_samples(JointState.at_rest([0.0]), np.array([1.0]), u_lim, dt).q[:, 0], 0.0, 1.0)
        qs, q = [], start.q
        # One slerp call for every tick: the same rotations as one call per tick, at a fraction of the cost.
        rotations = slerp(u).as_matrix()
        for ui, R in zip(u, rotations):
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = (1 - ui) * T_start[:3, 3] + ui * T_goal[:3, 3]
            res = ik(T, q)
            if not res.success:
                raise CompservoError(f"straight-line move leaves the reachable workspace at "
                                     f"{np.round(T[:3, 3], 3).tolist()} (IK error {res.position_error:.2e} m)")
            q = res.q
            qs.append(q)
        qs = np.array(qs)
        dq = np.diff(np.vstack([start.q, qs]), axis=0) / dt
        ddq = np.diff(np.vstack([np.zeros_like(start.q), dq]), axis=0) / dt
        if np.all(np.abs(dq) <= limits.velocity) and np.all(np.abs(ddq) <= limits.acceleration):
            dq[-1] = 0.0
            return Samples(np.arange(1, len(u) + 1) * dt, qs, dq, ddq)
    raise CompservoError("straight-line move cannot be made within the joint limits (near a singularity?)")
