"""A PyBullet world: DIRECT by default (GUI by flag), 240 Hz physics, a textured table top at z = 0."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pybullet as p

from robots.sim.assets import CONTACT_BREAKING_THRESHOLD

PHYSICS_HZ = 240


class SimWorld:
    def __init__(self, gui: bool = False):
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        p.resetSimulation(physicsClientId=self.client)
        p.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=self.client)
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        # A 1 mm contact-breaking threshold (Bullet's default is 2 cm) keeps a shape resting on a narrow lid
        # rim from creeping into its hole; see tests/sim/test_assets.py.
        p.setPhysicsEngineParameter(numSolverIterations=80, contactBreakingThreshold=CONTACT_BREAKING_THRESHOLD,
                                    physicsClientId=self.client)
        self.dt = 1.0 / PHYSICS_HZ
        self.ticks = 0
        self._tick_listeners: list[Callable[[int], None]] = []
        self._before_tick: list[Callable[[], None]] = []
        self.table_id = -1

    # --- stepping -------------------------------------------------------------------------------------------
    def add_tick_listener(self, fn: Callable[[int], None]) -> None:
        """Called after every physics tick with the tick count (the recorder samples frames this way)."""
        self._tick_listeners.append(fn)

    def remove_tick_listener(self, fn: Callable[[int], None]) -> None:
        self._tick_listeners.remove(fn)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)
            self.ticks += 1
            for fn in self._tick_listeners:
                fn(self.ticks)

    @property
    def time(self) -> float:
        return self.ticks * self.dt

    # --- bodies ---------------------------------------------------------------------------------------------
    def add_box(self, half_extents, position, rgba=(0.8, 0.8, 0.8, 1.0), mass: float = 0.0, yaw: float = 0.0,
                texture: int | None = None, friction: float = 0.9) -> int:
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents, physicsClientId=self.client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba, physicsClientId=self.client)
        body = p.createMultiBody(mass, col, vis, basePosition=position,
                                 baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=self.client)
        if texture is not None:
            p.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=self.client)
        p.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=self.client)
        return body

    def load_texture(self, path) -> int:
        return p.loadTexture(str(path), physicsClientId=self.client)

    def body_pose(self, body: int) -> np.ndarray:
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        T[:3, 3] = pos
        return T

    def close(self) -> None:
        if p.isConnected(self.client):
            p.disconnect(self.client)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
