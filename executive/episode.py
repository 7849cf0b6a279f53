"""One episode of a task tree: reset the scene by seed, load the bank, tick the tree until it ends.

The result is a JSON-ready dict: success, failure reason, ticks, sim and wall seconds, every plan and replan, each
part's outcome, and success per stage (position / grasp / orientation / success, the paper's Table II), measured
from simulator truth by `StageTracker` (evaluation only: the tree never sees it). Wall-clock figures are the only
fields whose names contain "wall"; everything else is the same for the same seed.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import py_trees
from py_trees.common import Status

from executive.faults import Fault, FaultyCamera
from executive.recording import bank_realism
from executive.trees import load_tree, resolve_tree_path, tree_inputs
from robots.camera import CameraFrame
from robots.config import load_robot_spec
from robots.errors import CompservoError
from robots.protocol import CONTROL_PERIOD_S, DEFAULT_MAX_TICKS
from robots.sim.assets import SHAPES, get_shape
from robots.sim.realism import DEFAULT_PROFILE, RealismProfile, load_profile
from robots.sim.scenes import SURFACE_SIZE, SceneConfig, TaskEnv, demo_scene, make_env, yaw_of
from skills.behaviours import SkillContext
from skills.goals import load_goal
from skills.memory import Bank, Demonstration
from skills.memory.parts import skill_sequence
from skills.planning import DemoGraph
from skills.servoing.alignment import AlignmentConfig
from skills.vision.flow import make_flow
from skills.vision.similarity import Similarity, make_similarity

log = logging.getLogger(__name__)

DEFAULT_BANK_DEMOS = 10
MULTI_OBJECT_BANK_SEEDS = {"trapeze": 100, "oval": 200, "semicircle": 300}


@dataclass
class EpisodeConfig:
    tree: str | Path
    robot: str = "iiwa"
    task: str | None = None              # default: the tree's task attribute
    bank: str | Path | None = None       # default: $COMPSERVO_HOME/banks/PROFILE/TASK_ROBOT (recorded when missing)
    demo_limit: int | None = None        # use only the bank's first N demos (by id)
    goal: CameraFrame | None = None
    seed: int = 0
    inputs: dict[str, str] = field(default_factory=dict)    # tree inputs, e.g. {"partition": "2"}
    faults: list[Fault] = field(default_factory=list)
    max_ticks: int = DEFAULT_MAX_TICKS
    yaw_range: str = "hard"
    scene: dict = field(default_factory=dict)              # extra SceneConfig fields (e.g. objects)
    realism: str | RealismProfile = DEFAULT_PROFILE        # the world: a profile name or file
    alignment: dict = field(default_factory=dict)          # AlignmentConfig overrides (ablations)
    video: str | Path | None = None                         # write the episode as an .mp4 (executive/video.py)
    # How the method reaches the simulated arm: "sim" (SimRobot itself) or "ur-rtde-standin" (the real cell's
    # URRobot over stand-ins of ur-rtde, the gripper and the camera: the real-robot code path, UR3 only).
    driver: str = "sim"


def open_bank(folder: Path, task: str, robot: str, limit: int | None = None,
              realism: str | RealismProfile | None = None) -> dict[str, Demonstration]:
    """The bank's demos (its first `limit` by id), checked to be of this robot, to include this task's demos and,
    given a realism profile, to have been recorded under it (a bank without a record predates the profiles: ideal)."""
    bank = Bank.open(folder)
    ids = bank.ids[:limit] if limit is not None else bank.ids
    if limit is not None and len(ids) < limit:
        raise CompservoError(f"bank {folder} has {len(ids)} demos, fewer than the {limit} asked for")
    demos = {i: bank.load(i) for i in ids}
    if not demos:
        raise CompservoError(f"bank {folder} has no demonstrations")
    robots = sorted({d.robot for d in demos.values()})
    if robots != [robot]:
        raise CompservoError(f"bank {folder} holds {'/'.join(robots)} demos but the episode runs the {robot}")
    tasks = sorted({d.task for d in demos.values()})
    if task not in tasks:
        raise CompservoError(f"bank {folder} is a {'/'.join(tasks)} bank but the tree's task is {task}")
    recorded = (bank.info() or {}).get("robot_setup", {}).get(robot)
    if recorded is not None and recorded != load_robot_spec(robot).view_fingerprint():
        raise CompservoError(f"bank {folder} was recorded with another {robot} setup (home pose, camera, TCP or "
                             f"workspace in robots/data/{robot}.yaml changed since); its views no longer match the "
                             f"robot's: record it again (a default bank: delete the folder, the next run records it)")
    if realism is not None:
        profile = load_profile(realism)
        recorded_in = (bank.info() or {}).get("realism", {"name": "ideal", "key": load_profile("ideal").key()})
        if recorded_in != bank_realism(profile):
            raise CompservoError(f"bank {folder} was recorded under realism profile '{recorded_in['name']}' but the "
                                 f"episode runs under '{profile.name}'; pass --realism {recorded_in['name']}, or "
                                 f"record a bank under '{profile.name}' (compservo record {task} --robot {robot} "
                                 f"--realism {profile.name} --out DIR)")
    return demos


def ensure_default_bank(task: str, robot: str, progress_factory=None,
                        realism: str | RealismProfile = DEFAULT_PROFILE, every_shape: bool = False) -> Path:
    """$COMPSERVO_HOME/banks/PROFILE/TASK_ROBOT, recording DEFAULT_BANK_DEMOS expert demos first when it is missing.

    `every_shape` (scenes of several objects): TASK_ROBOT_shapes, DEFAULT_BANK_DEMOS demos of each shape (one shape
    on the table, as a demonstration is taken; pick and place puts each on its own spot of the surface:
    robots.sim.scenes.demo_scene), so a tree can plan for, and look for, any shape.
    """
    from executive.recording import default_bank_dir, record_bank
    folder = default_bank_dir(task, robot, realism, every_shape)
    bank = Bank(folder)
    if len(bank) == 0:
        shapes = sorted(SHAPES) if every_shape else [None]
        bar = progress_factory(DEFAULT_BANK_DEMOS * len(shapes), f"recording the default {task} bank "
                                                                 f"({load_profile(realism).name})") \
            if progress_factory else None
        try:
            for shape in shapes:
                scene = {} if shape is None else demo_scene(task, shape)
                env = make_env(task, robot, realism=realism, **scene)
                try:
                    # Each shape's demos start at their own development seeds (the single-shape bank: 0-9).
                    first = 0 if shape is None else MULTI_OBJECT_BANK_SEEDS[shape]
                    record_bank(env, bank, DEFAULT_BANK_DEMOS, first, progress=bar)
                finally:
                    env.close()
        finally:
            if bar is not None:
                bar.close()
    return folder


def load_goal_for_robot(path: str | Path, robot: str) -> CameraFrame:
    """A goal frame checked against the robot's camera size (the size the bank was recorded at)."""
    cam = load_robot_spec(robot).camera
    return load_goal(path, (cam.height, cam.width))


class GraphCache:
    """The episode's demonstration graphs by (partition, similarity); edges cached in the bank folder."""

    def __init__(self, demos: dict[str, Demonstration], bank_dir: Path, skills_task: str):
        self.demos, self.bank_dir, self.task = demos, bank_dir, skills_task
        self.graphs: dict[tuple[int, str], DemoGraph] = {}
        self.similarities: dict[tuple, Similarity] = {}

    def similarity(self, name: str, **kwargs) -> Similarity:
        """One similarity object per name and parameters for the episode (VINN's encoder is the bank's)."""
        key = (name, *sorted(kwargs.items()))
        if key not in self.similarities:
            if name == "vinn":
                kwargs = {"encoder": str(self.bank_dir / "encoder.pt"), **kwargs}
            self.similarities[key] = make_similarity(name, **kwargs)
        return self.similarities[key]

    def __call__(self, parts: int, similarity: str) -> DemoGraph:
        key = (int(parts), similarity)
        if key not in self.graphs:
            self.graphs[key] = DemoGraph(self.demos, int(parts), self.similarity(similarity),
                                         skills=skill_sequence(self.task, int(parts)),
                                         cache_path=self.bank_dir / "graph_cache.h5")
        return self.graphs[key]


class StageTracker:
    """Table II's stages from simulator truth, updated after every tick (evaluation only), for the target (with
    several targets, the first; the episode's `objects` says which of them ended done).

    position: the open gripper reached the shape (TCP within 1 cm in xy, at most 3 cm above its centre);
    grasp: the shape was lifted in the gripper; orientation: while held, the shape was over its hole within 5 mm
    and 5° (shape sort) or over the red surface (pick and place); success: the task's own check at the end.
    """

    def __init__(self, env: TaskEnv):
        self.env = env
        self.reached = {"position": None, "grasp": None, "orientation": None}
        shape = get_shape(env.truth.target)
        self.height, self.symmetric = shape.height, shape.symmetric_yaws
        self.max_opening = env.spec_robot.gripper.max_opening

    def update(self, tick: int) -> None:
        env = self.env
        T_obj, T_tcp = env.object_pose(), env.robot.tcp_pose()
        held = env.object_stages(env.truth.target)["grasped"]
        if self.reached["position"] is None:
            near = np.linalg.norm(T_tcp[:2, 3] - T_obj[:2, 3]) < 0.01 and T_tcp[2, 3] - T_obj[2, 3] < 0.03
            if near and env.robot.gripper_opening() > 0.5 * self.max_opening:
                self.reached["position"] = tick
        if self.reached["grasp"] is None and held:
            self.reached["grasp"] = tick
        if self.reached["orientation"] is None and held and self._over_target(T_obj):
            self.reached["orientation"] = tick

    def _over_target(self, T_obj: np.ndarray) -> bool:
        truth = self.env.truth
        if self.env.config.task == "shape_sort":
            T_hole = truth.holes[truth.target]
            d_xy = np.linalg.norm(T_obj[:2, 3] - T_hole[:2, 3])
            dyaw = min(abs((yaw_of(T_obj) - yaw_of(T_hole) - s + np.pi) % (2 * np.pi) - np.pi) for s in self.symmetric)
            return d_xy < 0.005 and dyaw < np.deg2rad(5.0)
        local = np.linalg.inv(truth.T_world_fixture) @ T_obj
        return abs(local[0, 3]) < SURFACE_SIZE[0] / 2 and abs(local[1, 3]) < SURFACE_SIZE[1] / 2

    def result(self, success: bool) -> dict:
        stages = {k: v is not None for k, v in self.reached.items()}
        stages["success"] = bool(success)
        return {"stages": stages, "stage_ticks": dict(self.reached)}


def _failure_reason(root: py_trees.behaviour.Behaviour) -> str:
    """The top-most failed node's message: decorators summarise what their children reported."""
    failed = [n for n in _preorder(root) if n.status is Status.FAILURE and n.feedback_message]
    return f"{failed[0].name}: {failed[0].feedback_message}" if failed else "the tree failed"


def _preorder(node):
    yield node
    for c in node.children:
        yield from _preorder(c)


def _wall_free(plan_event: dict) -> dict:
    e = dict(plan_event)
    e["wall_ms"] = e.pop("ms", None)
    e["wall_timings_ms"] = e.pop("timings_ms", None)
    return e


def _split_events(events: list[dict]) -> dict:
    """The run's events as a result has them: plans (without wall times), parts, and the rest."""
    return {"plans": [_wall_free(e) for e in events if e["event"] in ("plan", "replan")],
            "parts": [e for e in events if e["event"] in ("part_done", "part_failed")],
            "events": [e for e in events if e["event"] not in ("plan", "replan", "part_done", "part_failed")]}


def tick_tree(tree: py_trees.trees.BehaviourTree, ctx: SkillContext, robot, max_ticks: int,
              before: Callable[[int], None] | None = None, after: Callable[[int], None] | None = None
              ) -> tuple[int, Status]:
    """Tick until the root succeeds or fails or `max_ticks` pass; (ticks, root status).

    Ticks are time: after each tick the robot's clock runs one control period (the simulator steps its physics,
    a real arm's driver sleeps until then).
    """
    ticks, status = 0, Status.RUNNING
    while ticks < max_ticks:
        ctx.tick = ticks
        if before is not None:
            before(ticks)
        tree.tick()
        robot.advance(CONTROL_PERIOD_S)
        ticks += 1
        if after is not None:
            after(ticks)
        status = tree.root.status
        if status in (Status.SUCCESS, Status.FAILURE):
            break
    return ticks, status


def _driver(env: TaskEnv, cfg: EpisodeConfig):
    if cfg.driver == "sim":
        return env.robot
    if cfg.driver == "ur-rtde-standin":
        if cfg.robot != "ur3":
            raise CompservoError(f"the ur-rtde stand-in drives the UR3, not the {cfg.robot}")
        from robots.real.cell import load_cell
        from robots.real.standin import standin_robot
        return standin_robot(env.robot, load_cell("ur3-real"))
    raise CompservoError(f"unknown driver '{cfg.driver}'; choose sim or ur-rtde-standin")


def run_episode(cfg: EpisodeConfig, on_tick: Callable[[py_trees.behaviour.Behaviour, int], None] | None = None,
                progress_factory=None, gui: bool = False) -> dict:
    """Run one episode; see the module docstring for the result's fields."""
    t_wall = time.perf_counter()
    path = resolve_tree_path(cfg.tree)
    declared = tree_inputs(path)
    task = cfg.task or declared.get("task")
    if task not in ("shape_sort", "pick_and_place"):
        raise CompservoError(f"{path}: the tree names no task (task=\"shape_sort\" or \"pick_and_place\" on the "
                             f"main tree's <SubTree> call) and none was given")
    load_robot_spec(cfg.robot)            # unknown robot -> a clear error before anything is built
    profile = load_profile(cfg.realism)
    bank_dir = Path(cfg.bank) if cfg.bank else ensure_default_bank(task, cfg.robot, progress_factory, profile,
                                                                    every_shape=bool(cfg.scene.get("objects")))
    demos = open_bank(bank_dir, task, cfg.robot, cfg.demo_limit, profile)
    first = next(iter(demos.values())).keyframes[0]
    if cfg.goal is not None and cfg.goal.size != first.image_size:
        raise CompservoError(f"goal image is {cfg.goal.size[1]}x{cfg.goal.size[0]} but the bank's frames are "
                             f"{first.image_size[1]}x{first.image_size[0]}")
    env = make_env(task, cfg.robot, gui=gui, yaw_range=SceneConfig.named_yaw_range(cfg.yaw_range), realism=profile,
                   **cfg.scene)
    video = None
    try:
        env.reset(seed=cfg.seed)
        pushes = [f for f in cfg.faults if f.kind == "push"]
        robot = _driver(env, cfg)
        if any(f.kind != "push" for f in cfg.faults):
            robot = FaultyCamera(robot, cfg.faults, cfg.seed)
        graphs = GraphCache(demos, bank_dir, task)
        ctx = SkillContext(robot=robot, demos=demos, flow=make_flow("dis"), make_graph=graphs,
                           goal=cfg.goal, rng=np.random.default_rng(cfg.seed),
                           alignment=AlignmentConfig(**cfg.alignment), similarity=graphs.similarity)
        root = load_tree(path, ctx, cfg.inputs)
        tree = py_trees.trees.BehaviourTree(root)
        tree.setup()
        tracker = StageTracker(env)
        if cfg.video is not None:
            from executive.video import EpisodeVideo
            video = EpisodeVideo(cfg.video, env)
        t_start = time.perf_counter()
        t0 = env.robot.now()

        def before(tick: int) -> None:
            if not pushes:
                return
            done = sum(e["event"] == "part_done" for e in ctx.events)
            for f in [f for f in pushes if f.due(env.robot.now() - t0, done)]:
                pushes.remove(f)
                env.push_object(f.values[0], f.values[1], np.deg2rad(f.values[2]) if len(f.values) > 2 else 0.0)
                ctx.record("fault", fault=f.spec())

        def after(tick: int) -> None:
            tracker.update(tick)
            if video is not None:
                video.add(root, tick, ctx.events)
            if on_tick is not None:
                on_tick(root, tick)

        ticks, status = tick_tree(tree, ctx, robot, cfg.max_ticks, before, after)
        reason = ""
        if status is Status.FAILURE:
            reason = _failure_reason(root)
        elif status is not Status.SUCCESS:
            reason = f"episode tick budget of {cfg.max_ticks} spent"
            tree.interrupt()
        final = env.stages()
        success = bool(final["success"])
        if status is Status.SUCCESS and not success:
            reason = "the tree finished but the task check failed"
        result = {
            "tree": str(path), "task": task, "robot": cfg.robot, "seed": cfg.seed, "bank": str(bank_dir),
            "demos": len(demos), "inputs": {**{k: v for k, v in declared.items() if k != "task"}, **cfg.inputs},
            "goal": cfg.goal is not None, "faults": [f.spec() for f in cfg.faults],
            "realism": env.realism.truth(),
            "success": success, "objects": final["objects"], "tree_status": status.value,
            "failure_reason": "" if success else reason,
            "ticks": ticks, "sim_seconds": round(env.robot.now() - t0, 4),
            **_split_events(ctx.events),
            **tracker.result(success),
            "wall_seconds": round(time.perf_counter() - t_wall, 3),
            "wall_seconds_ticking": round(time.perf_counter() - t_start, 3),
        }
        if isinstance(robot, FaultyCamera):
            result["frames_dropped"], result["frames_holed"] = robot.dropped, robot.holed
        if video is not None:
            result["video"], result["video_frames"] = str(video.close()), video.frames
            video = None
        return result
    finally:
        if video is not None:
            video.close()
        env.close()


def run_on_robot(tree: str | Path, robot, bank: str | Path, goal: CameraFrame | None = None,
                 inputs: dict[str, str] | None = None, max_ticks: int = DEFAULT_MAX_TICKS,
                 on_tick: Callable[[py_trees.behaviour.Behaviour, int], None] | None = None) -> dict:
    """One run of a task tree on a robot outside the simulator (the real cell): no scene, no ground truth.

    The result says what the tree did (status, failure reason, ticks, seconds on the robot's clock, plans, parts,
    events); whether the task is done is for the person watching the cell to say.
    """
    path = resolve_tree_path(tree)
    declared = tree_inputs(path)
    task = declared.get("task")
    demos = open_bank(Path(bank), task, robot.spec.name)
    graphs = GraphCache(demos, Path(bank), task)
    ctx = SkillContext(robot=robot, demos=demos, flow=make_flow("dis"), make_graph=graphs, goal=goal,
                       similarity=graphs.similarity)
    root = load_tree(path, ctx, inputs)
    bt = py_trees.trees.BehaviourTree(root)
    bt.setup()
    t0, wall = robot.now(), time.perf_counter()
    try:
        ticks, status = tick_tree(bt, ctx, robot, max_ticks,
                                  after=None if on_tick is None else (lambda t: on_tick(root, t)))
    finally:
        if root.status is Status.RUNNING:
            bt.interrupt()                      # halts the running node: the arm stops
    reason = _failure_reason(root) if status is Status.FAILURE else \
        "" if status is Status.SUCCESS else f"tick budget of {max_ticks} spent"
    return {"tree": str(path), "task": task, "robot": robot.name, "bank": str(bank), "demos": len(demos),
            "inputs": {**{k: v for k, v in declared.items() if k != "task"}, **(inputs or {})},
            "goal": goal is not None, "tree_status": status.value, "failure_reason": reason, "ticks": ticks,
            "robot_seconds": round(robot.now() - t0, 3),
            **_split_events(ctx.events),
            "wall_seconds": round(time.perf_counter() - wall, 3)}
