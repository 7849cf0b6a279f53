"""A task scene as a gymnasium environment (`TaskEnv`); each task adds its success check in a file of its own
(robots/sim/tasks.py is the registry).

An action is a TCP goal pose plus a gripper command; observations carry no masks and no object poses.
Ground truth (object poses, segmentation, success stages) is in `info` and in `GroundTruth`, for scripted
experts, success checks and metrics only.
"""
from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pybullet as p

from robots.config import load_robot_spec
from robots.errors import CompservoError
from robots.paths import cache_dir
from robots.sim.arm import SimRobot
from robots.sim.assets import ensure_lid_obj, ensure_shape_obj
from robots.sim.camera import nominal_intrinsics
from robots.sim.profiles import load_profile
from robots.sim.realism import Realism
from robots.sim.scene_config import (DISTRACTOR_AREA, DISTRACTOR_CLEARANCE, HOLE_X, LID_FRICTION, LID_THICKNESS,
                                     SHAPE_COLOURS, SORTER_SIZE, SORTER_WALL, SURFACE_SIZE, TEXTURE_SEEDS, GroundTruth,
                                     SceneConfig, yaw_of, yaw_pose)
from robots.sim.shapes import SHAPES, get_shape
from robots.sim.textures import ensure_texture_png
from robots.sim.world import SimWorld


RESET_OPTIONS = ("target_pose", "distractors", "demonstration")
# How a demonstration's scene is reset: a cleared table, the camera on the session's mount.
DEMONSTRATION_RESET = {"distractors": False, "demonstration": True}


class TaskEnv(gym.Env):
    """One task scene with one robot. `reset(seed)` rebuilds the world: same seed, same scene."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, config: SceneConfig | None = None, gui: bool = False, **overrides):
        config = replace(config or SceneConfig(), **overrides)
        self.config, self.gui = config, gui
        self.spec_robot = load_robot_spec(config.robot)
        h, w = self.spec_robot.camera.height, self.spec_robot.camera.width
        self.observation_space = gym.spaces.Dict({
            "rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, np.inf, (h, w), np.float32),
            "tcp_pose": gym.spaces.Box(-np.inf, np.inf, (4, 4), np.float64),
            "gripper_opening": gym.spaces.Box(0.0, 1.0, (), np.float64),
            "joint_positions": gym.spaces.Box(-np.inf, np.inf, (self.spec_robot.dof,), np.float64),
        })
        # gripper: 1 = open, 0 = close, anything else = keep; motion: 0 = joint move, 1 = straight line.
        self.action_space = gym.spaces.Dict({
            "tcp_pose": gym.spaces.Box(-np.inf, np.inf, (4, 4), np.float64),
            "gripper": gym.spaces.Box(-1.0, 1.0, (), np.float64),
            "motion": gym.spaces.Discrete(2),
        })
        self.world: SimWorld | None = None
        self.robot: SimRobot | None = None
        self.truth = GroundTruth()
        self.profile = load_profile(config.realism)
        self.realism: Realism | None = None
        self._assets = cache_dir("assets")

    # --- building ---------------------------------------------------------------------------------------------
    def _build_table(self, rng) -> None:
        r = self.realism
        if r.table_texture == "plain":
            self.world.table_id = self.world.add_box([0.6, 0.6, 0.02], [0.35, 0.0, -0.02],
                                                     rgba=(*(r.table_colour / 255.0), 1.0), friction=0.8)
            return
        # A large texture so the table keeps millimetre-scale detail across its 1.2 m (flow needs texture). A table
        # drawn per episode picks one of a few textures, so the cache of generated PNGs stays small.
        seed = TEXTURE_SEEDS["table"] if r.table_texture == "speckle" and r.profile.scene.table == "speckle" \
            else int(r.scene_rng.integers(100, 108))
        tex = self.world.load_texture(ensure_texture_png(self._assets, seed, tuple(int(c) for c in r.table_colour),
                                                         r.table_texture, size=2048))
        self.world.table_id = self.world.add_box([0.6, 0.6, 0.02], [0.35, 0.0, -0.02], texture=tex, friction=0.8)

    def _add_shape(self, name: str, xy, yaw: float, tex_seed: int, index: int) -> int:
        spec, c = get_shape(name), self.world.client
        path = str(ensure_shape_obj(self._assets, name))
        friction, mass = self.realism.object_dynamics(index)
        col = p.createCollisionShape(p.GEOM_MESH, fileName=path, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_MESH, fileName=path, physicsClientId=c)
        body = p.createMultiBody(mass, col, vis, basePosition=[xy[0], xy[1], spec.height / 2 + 1e-4],
                                 baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=c)
        kind = self.realism.profile.scene.objects
        if kind == "plain":
            p.changeVisualShape(body, -1, rgbaColor=[*(np.asarray(SHAPE_COLOURS[name]) / 255.0), 1.0],
                                physicsClientId=c)
        else:
            tex = self.world.load_texture(ensure_texture_png(self._assets, tex_seed, SHAPE_COLOURS[name], kind))
            p.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=friction, spinningFriction=0.002, rollingFriction=0.0001,
                         physicsClientId=c)
        return body

    def _build_fixture(self, rng) -> None:
        cfg, c = self.config, self.world.client
        jitter = self.realism.profile.scene
        centre = self.spec_robot.target_center + rng.uniform(-1, 1, 2) * jitter.fixture_position_jitter_m
        yaw = float(rng.uniform(-1, 1) * np.deg2rad(jitter.fixture_yaw_jitter_deg))
        if cfg.task == "pick_and_place":
            sx, sy, sz = SURFACE_SIZE
            tex = self.world.load_texture(ensure_texture_png(self._assets, TEXTURE_SEEDS["surface"], (200, 30, 30), "noise"))
            body = self.world.add_box([sx / 2, sy / 2, sz / 2], [centre[0], centre[1], sz / 2], yaw=yaw, texture=tex)
            self.truth.fixture_ids = (body,)
            self.truth.T_world_fixture = yaw_pose([centre[0], centre[1], sz], yaw)
            self.truth.surface_top_z = sz
            return
        sx, sy, sz = SORTER_SIZE
        holes = [(get_shape(n).hole_outline(cfg.hole_clearance), (HOLE_X[n], 0.0), 0.0) for n in SHAPES]
        lid_path = str(ensure_lid_obj(self._assets, sx, sy, LID_THICKNESS, holes))
        lid_z = sz - LID_THICKNESS / 2
        quat = p.getQuaternionFromEuler([0, 0, yaw])
        col = p.createCollisionShape(p.GEOM_MESH, fileName=lid_path, flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                                     physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_MESH, fileName=lid_path, physicsClientId=c)
        lid = p.createMultiBody(0, col, vis, basePosition=[centre[0], centre[1], lid_z], baseOrientation=quat,
                                physicsClientId=c)
        tex = self.world.load_texture(ensure_texture_png(self._assets, TEXTURE_SEEDS["sorter"], (200, 70, 40), "checker_noise"))
        p.changeVisualShape(lid, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        p.changeDynamics(lid, -1, lateralFriction=LID_FRICTION, physicsClientId=c)
        # Walls (four boxes) below the lid, one static compound body.
        wall_h = sz - LID_THICKNESS
        t = SORTER_WALL
        halves = [[sx / 2, t / 2, wall_h / 2], [sx / 2, t / 2, wall_h / 2], [t / 2, sy / 2, wall_h / 2], [t / 2, sy / 2, wall_h / 2]]
        offsets = [[0, sy / 2 - t / 2, 0], [0, -sy / 2 + t / 2, 0], [sx / 2 - t / 2, 0, 0], [-sx / 2 + t / 2, 0, 0]]
        cols = p.createCollisionShapeArray([p.GEOM_BOX] * 4, halfExtents=halves, collisionFramePositions=offsets,
                                           physicsClientId=c)
        viss = p.createVisualShapeArray([p.GEOM_BOX] * 4, halfExtents=halves, visualFramePositions=offsets,
                                        rgbaColors=[[0.75, 0.3, 0.2, 1]] * 4, physicsClientId=c)
        walls = p.createMultiBody(0, cols, viss, basePosition=[centre[0], centre[1], wall_h / 2], baseOrientation=quat,
                                  physicsClientId=c)
        p.changeVisualShape(walls, -1, textureUniqueId=tex, physicsClientId=c)
        self.truth.fixture_ids = (lid, walls)
        T_fix = yaw_pose([centre[0], centre[1], sz], yaw)
        self.truth.T_world_fixture = T_fix
        self.truth.lid_top_z = sz
        self.truth.holes = {n: T_fix @ yaw_pose([HOLE_X[n], 0.0, 0.0], 0.0) for n in SHAPES}

    def _place_objects(self, rng, target_pose=None) -> None:
        cfg = self.config
        target = {"random": lambda: str(rng.choice(sorted(SHAPES))), "all": lambda: cfg.objects[0]}.get(
            cfg.target_object, lambda: cfg.target_object)()
        names = list(cfg.objects) if cfg.objects else [target]
        if target not in names:
            names.append(target)
        fixture_yaw = yaw_of(self.truth.T_world_fixture)
        centre = self.spec_robot.object_center
        spread = cfg.position_range if len(names) == 1 else max(cfg.position_range, 0.08)
        for _ in range(1000):
            xy = centre + rng.uniform(-1, 1, (len(names), 2)) * spread
            d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(names))
            if len(names) == 1 or d.min() >= cfg.min_object_distance:
                break
        else:
            raise CompservoError(f"{len(names)} objects do not fit on the table {cfg.min_object_distance * 100:.1f} cm "
                                 f"apart within +-{spread * 100:.0f} cm; put fewer objects on it")
        yaws = fixture_yaw + rng.uniform(-1, 1, len(names)) * cfg.yaw_range
        if target_pose is not None:
            # An explicit target pose (x, y, yaw): e.g. a scene near a given demo's, for replay tests.
            i = names.index(target)
            xy[i], yaws[i] = np.asarray(target_pose[:2], dtype=float), float(target_pose[2])
        self.truth.target = target
        self.truth.object_ids = {n: self._add_shape(n, xy[i], float(yaws[i]), TEXTURE_SEEDS[n], i)
                                 for i, n in enumerate(names)}

    def _place_distractors(self) -> None:
        """The profile's clutter: small boxes and cylinders that no demo shows, clear of the shapes and the fixture."""
        r, c = self.realism, self.world.client
        rng = r.scene_rng
        objects = [self.world.body_pose(b)[:2, 3] for b in self.truth.object_ids.values()]
        fixture = self.truth.T_world_fixture
        half = np.asarray(SURFACE_SIZE[:2] if self.config.task == "pick_and_place" else SORTER_SIZE[:2]) / 2
        centre = (self.spec_robot.object_center + self.spec_robot.target_center) / 2
        for _ in range(r.distractor_count):
            for _attempt in range(200):
                xy = centre + rng.uniform(-1, 1, 2) * DISTRACTOR_AREA
                local = (np.linalg.inv(fixture) @ [xy[0], xy[1], 0.0, 1.0])[:2]
                clear_fixture = np.any(np.abs(local) > half + DISTRACTOR_CLEARANCE)
                placed = [d["xy"] for d in r.distractors]
                if clear_fixture and all(np.linalg.norm(xy - o) > DISTRACTOR_CLEARANCE + 0.04 for o in objects) \
                        and all(np.linalg.norm(xy - np.asarray(o)) > 0.05 for o in placed):
                    break
            else:
                break
            kind = "box" if rng.uniform() < 0.5 else "cylinder"
            size = rng.uniform(0.012, 0.025, 2)             # half-width (radius), half-height
            rgba = [*rng.uniform(0.05, 0.95, 3), 1.0]
            yaw = float(rng.uniform(-np.pi, np.pi))
            if kind == "box":
                ext = [size[0], size[0] * rng.uniform(0.6, 1.4), size[1]]
                col = p.createCollisionShape(p.GEOM_BOX, halfExtents=ext, physicsClientId=c)
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=ext, rgbaColor=rgba, physicsClientId=c)
            else:
                col = p.createCollisionShape(p.GEOM_CYLINDER, radius=size[0], height=2 * size[1], physicsClientId=c)
                vis = p.createVisualShape(p.GEOM_CYLINDER, radius=size[0], length=2 * size[1], rgbaColor=rgba,
                                          physicsClientId=c)
            body = p.createMultiBody(0.04, col, vis, basePosition=[xy[0], xy[1], size[1] + 1e-4],
                                     baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=c)
            self.truth.distractor_ids += (body,)
            r.distractors.append({"kind": kind, "xy": np.round(xy, 4).tolist(), "yaw_deg": round(np.rad2deg(yaw), 1),
                                  "half_size_m": np.round(size, 4).tolist(),
                                  "rgb": np.round(np.asarray(rgba[:3]) * 255).astype(int).tolist()})

    # --- gym API ----------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Rebuild the scene of `seed`.

        options: {"target_pose": (x, y, yaw)} puts the target shape there; {"distractors": False} leaves the
        profile's distractors out (a demonstration is recorded on a cleared table); {"demonstration": True} keeps the
        camera on the session's mount, where the demos were recorded (an episode's camera was re-mounted since, in
        profiles that say so), every other draw of the seed unchanged.
        """
        if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
            raise CompservoError(f"a scene seed is a non-negative integer, got {seed}")
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise CompservoError(f"unknown reset option(s) {sorted(unknown)}; known: {', '.join(RESET_OPTIONS)}")
        rng = self.np_random
        if self.world is not None:
            self.world.close()
        self.world = SimWorld(gui=self.gui)
        self.truth = GroundTruth()
        cam = self.spec_robot.camera
        self.realism = Realism(self.profile, self.spec_robot.name, seed, cam.T_tcp_cam, nominal_intrinsics(cam),
                               demonstration=bool(options.get("demonstration", False)))
        self._build_table(rng)
        self._build_fixture(rng)
        self._place_objects(rng, options.get("target_pose"))
        if options.get("distractors", self.config.distractors):
            self._place_distractors()
        self.robot = SimRobot(self.world, self.spec_robot, self.realism)
        self.world.step(60)   # let the objects settle on the table
        return self._obs(), self._info()

    def step(self, action: dict):
        pose = action.get("tcp_pose")
        moved = True
        if pose is not None:
            pose = np.asarray(pose, dtype=float)
            moved = self.robot.move_linear(pose) if int(action.get("motion", 0)) == 1 else self.robot.move_to(pose)
        g = action.get("gripper")
        if g is not None and g >= 0.5:
            self.robot.open_gripper()
        elif g is not None and 0.0 <= g < 0.5:
            self.robot.close_gripper()
        info = self._info()
        info["moved"] = moved
        success = info["success"]
        return self._obs(), float(success), success, False, info

    def render(self):
        return self.robot.render().frame.rgb

    def close(self):
        if self.world is not None:
            self.world.close()
            self.world = None

    # --- observation and truth -----------------------------------------------------------------------------------
    def _obs(self) -> dict:
        o = self.robot.observe()
        return {"rgb": o.rgb, "depth": o.depth, "tcp_pose": o.T_world_tcp, "gripper_opening": np.float64(o.gripper_opening),
                "joint_positions": o.joint_positions}

    def push_object(self, dx: float, dy: float, dyaw: float = 0.0, name: str | None = None) -> None:
        """Displace an object on the table (fault injection: a disturbance the method must recover from)."""
        body = self.truth.object_ids[name or self.truth.target]
        T = self.object_pose(name)
        pos = T[:3, 3] + np.array([dx, dy, 0.005])
        quat = p.getQuaternionFromEuler([0.0, 0.0, yaw_of(T) + dyaw])
        p.resetBasePositionAndOrientation(body, pos.tolist(), quat, physicsClientId=self.world.client)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.world.client)
        self.robot.advance(60 * self.world.dt)   # let it settle (the arm's running motion goes on meanwhile)

    def object_pose(self, name: str | None = None) -> np.ndarray:
        return self.world.body_pose(self.truth.object_ids[name or self.truth.target])

    def foreground_mask(self, segmentation: np.ndarray, label: str) -> np.ndarray:
        """Demo-side mask from the sim segmentation. Never robot pixels.

        'target_shape', the fixture ('sorter' / 'surface'), or the fixture with the target on or in it
        ('sorter+target_shape' / 'surface+target_shape': the goal state a goal image is compared with).
        """
        target = (self.truth.object_ids[self.truth.target],)
        if label == "target_shape":
            ids = target
        elif label.endswith("+target_shape"):
            ids = self.truth.fixture_ids + target
        else:
            ids = self.truth.fixture_ids
        return np.isin(segmentation, ids)

    def _info(self) -> dict:
        stages = self.stages()
        return {"success": stages["success"], "stages": stages, "target": self.truth.target,
                "object_poses": {n: self.world.body_pose(b) for n, b in self.truth.object_ids.items()},
                "T_world_fixture": self.truth.T_world_fixture.copy()}

    @property
    def targets(self) -> tuple[str, ...]:
        """The objects the task is about: every one on the table for target "all", else the target alone."""
        return tuple(self.truth.object_ids) if self.config.target_object == "all" else (self.truth.target,)

    def stages(self) -> dict:
        """grasped / success of the target (of every target, for "all"), and success per target object."""
        per = {n: self.object_stages(n) for n in self.targets}
        return {"grasped": any(v["grasped"] for v in per.values()), "success": all(v["success"] for v in per.values()),
                "objects": {n: v["success"] for n, v in per.items()}}

    def object_stages(self, name: str) -> dict:
        raise NotImplementedError

    def _touching_fingers(self, name: str) -> bool:
        body = self.truth.object_ids[name]
        return any(len(p.getContactPoints(self.robot.body, body, linkIndexA=l, physicsClientId=self.world.client)) > 0
                   for l in self.robot.finger_links)


