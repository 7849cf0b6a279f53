"""The colour stream's latency in the simulator: a frame shows the world as it was when it was captured.

A D435's colour frame reaches the host 60-140 ms after it was exposed (robots/data/realism/realistic.yaml,
`colour.latency_s`). Rendering at the camera's frame rate so as to hand out late frames would cost a render per
frame; instead `StateHistory` keeps, after every physics tick, all that a render depends on and that moves: the
robot's joints (arm and fingers) and the pose of every free body (a held shape moves with the camera and must stay
where the fingers are). A render `age` seconds old puts that state back, renders once and restores the world with
PyBullet's saveState/restoreState, which keep contacts and the solver's warm start, so the physics goes on bit for
bit as if nothing had been rendered (resetting the bodies back by hand does not: a held shape then drifts).
When nothing moved since then, the render is the present one, bit for bit.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import pybullet as p

# A change below this (rad, m, quaternion component) moves no pixel: 1 um at 0.1 m is 0.003 px at f = 327 px.
STILL = 1e-6

T = TypeVar("T")


@dataclass(frozen=True)
class WorldState:
    """What moves in a render: the robot's joint positions and each free body's (position, orientation)."""
    q: tuple[float, ...]
    bodies: dict[int, tuple[tuple[float, ...], tuple[float, ...]]]

    def same_as(self, other: WorldState) -> bool:
        if len(self.q) != len(other.q) or np.max(np.abs(np.subtract(self.q, other.q)), initial=0.0) > STILL:
            return False
        for body, (pos, orn) in self.bodies.items():
            if body in other.bodies:
                pos2, orn2 = other.bodies[body]
                if max(np.max(np.abs(np.subtract(pos, pos2))), np.max(np.abs(np.subtract(orn, orn2)))) > STILL:
                    return False
        return True


class StateHistory:
    """The world's state after each of the last physics ticks (`seconds` of them), and renders of a past one.

    `record` is a tick listener (robots/sim/world.py); `clear` forgets the past (a teleport is no motion).
    """

    def __init__(self, client: int, robot_body: int, joints: list[int], seconds: float, dt: float):
        self.client, self.robot_body, self.joints, self.dt = client, robot_body, list(joints), dt
        self._states: deque[WorldState] = deque(maxlen=math.ceil(seconds / dt) + 1)
        self._free: dict[int, bool] = {}      # body -> has mass (a fixed body never moves); reset when bodies change
        self._body_count = -1

    def record(self, tick: int | None = None) -> None:
        self._states.append(self.now())

    def clear(self) -> None:
        self._states.clear()
        self.record()

    def now(self) -> WorldState:
        c = self.client
        q = tuple(s[0] for s in p.getJointStates(self.robot_body, self.joints, physicsClientId=c))
        n = p.getNumBodies(physicsClientId=c)
        if n != self._body_count:
            self._free, self._body_count = {}, n
        bodies = {}
        for i in range(n):
            b = p.getBodyUniqueId(i, physicsClientId=c)
            if b == self.robot_body:
                continue
            if b not in self._free:
                self._free[b] = p.getDynamicsInfo(b, -1, physicsClientId=c)[0] > 0
            if self._free[b]:
                bodies[b] = p.getBasePositionAndOrientation(b, physicsClientId=c)
        return WorldState(q, bodies)

    def ago(self, age_s: float) -> WorldState | None:
        """The state `age_s` ago at the nearest tick (the oldest kept, when older); None with nothing kept."""
        if not self._states:
            return None
        ticks = max(0, int(round(age_s / self.dt)))
        return self._states[max(0, len(self._states) - 1 - ticks)]

    def velocity(self, age_s: float) -> np.ndarray:
        """The joints' velocities `age_s` ago, from the ticks either side (zeros with fewer than two kept)."""
        if len(self._states) < 2:
            return np.zeros(len(self.joints))
        i = max(1, len(self._states) - 1 - max(0, int(round(age_s / self.dt))))
        return (np.asarray(self._states[i].q) - np.asarray(self._states[i - 1].q)) / self.dt

    def rendered(self, age_s: float, render: Callable[[], T]) -> T:
        """`render()` of the world as it was `age_s` ago: the present's when nothing has moved since."""
        past = self.ago(age_s) if age_s > 0 else None
        if past is None:
            return render()
        now = self.now()
        if past.same_as(now):
            return render()
        c = self.client
        saved = p.saveState(physicsClientId=c)
        try:
            for joint, q in zip(self.joints, past.q):
                p.resetJointState(self.robot_body, joint, q, 0.0, physicsClientId=c)
            for body, (pos, orn) in past.bodies.items():
                if body in now.bodies:            # a body removed since stays removed
                    p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=c)
            return render()
        finally:
            p.restoreState(saved, physicsClientId=c)
            p.removeState(saved, physicsClientId=c)
