"""One episode of a task tree: reset the scene by seed, load the bank, tick the tree until it ends.

The result is a JSON-ready dict: success, failure reason, ticks, sim and wall seconds, every plan and replan, each
part's outcome (with each servo iteration's motion prior and compute, `servo_steps`), and success per stage
(position / grasp / orientation / success, the paper's Table II), measured from simulator truth by `StageTracker`
(evaluation only: the tree never sees it). Wall-clock figures are the only fields whose names contain "wall";
everything else is the same for the same seed.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import py_trees
from py_trees.common import Status

from executive.context import build_context
from executive.evaluation.banks import default_bank, open_bank_in_world
from executive.evaluation.faults import Fault, FaultyCamera
from executive.evaluation.stages import StageTracker
from executive.runner import TickCallback, failure_reason, split_events, tick_tree
from executive.trees import load_tree, resolve_tree_path, tree_inputs
from executive.watch import Watch
from robots.camera import CameraFrame
from robots.config import load_robot_spec
from robots.errors import CompservoError
from robots.protocol import DEFAULT_MAX_TICKS
from robots.sim.profiles import DEFAULT_PROFILE, RealismProfile, load_profile
from robots.sim.scene_config import TASKS, SceneConfig
from robots.sim.scenes import TaskEnv
from robots.sim.tasks import make_env
from skills.servoing.alignment import AlignmentConfig


log = logging.getLogger(__name__)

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
    video: str | Path | None = None                         # write the episode as an .mp4 (evaluation/video.py)
    btlog: str | Path | None = None                         # write BT.CPP's FileLogger2 log (executive/watch/btlog.py)
    # How the method reaches the simulated arm: "sim" (SimRobot itself) or "ur-rtde-standin" (the real cell's
    # URRobot over stand-ins of ur-rtde, the gripper and the camera: the real-robot code path, UR3 only).
    driver: str = "sim"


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


def without_wall_times(result: dict) -> str:
    """An episode's result as canonical JSON without its wall-clock keys: what must be the same when only the
    machine's speed differs (a video, the watchers, a rerun of the same seed)."""
    def strip(o):
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if "wall" not in k}
        return [strip(v) for v in o] if isinstance(o, list) else o
    return json.dumps(strip(result), sort_keys=True)


def run_episode(cfg: EpisodeConfig, on_tick: TickCallback | None = None, progress_factory=None,
                gui: bool = False, watchers: list | None = None) -> dict:
    """Run one episode; see the module docstring for the result's fields. `watchers` (executive/watch: Groot2,
    .btlog, the browser page) see the tree after each tick and change nothing."""
    t_wall = time.perf_counter()
    path = resolve_tree_path(cfg.tree)
    declared = tree_inputs(path)
    task = cfg.task or declared.get("task")
    if task not in TASKS:
        raise CompservoError(f"{path}: the tree names no task (task=\"shape_sort\" or \"pick_and_place\" on the "
                             f"main tree's <SubTree> call) and none was given")
    load_robot_spec(cfg.robot)            # unknown robot -> a clear error before anything is built
    profile = load_profile(cfg.realism)
    bank_dir = Path(cfg.bank) if cfg.bank else default_bank(task, cfg.robot, progress_factory, profile,
                                                             every_shape=bool(cfg.scene.get("objects")))
    demos = open_bank_in_world(bank_dir, task, cfg.robot, profile, cfg.demo_limit)
    first = next(iter(demos.values())).keyframes[0]
    if cfg.goal is not None and cfg.goal.size != first.image_size:
        raise CompservoError(f"goal image is {cfg.goal.size[1]}x{cfg.goal.size[0]} but the bank's frames are "
                             f"{first.image_size[1]}x{first.image_size[0]}")
    env = make_env(task, cfg.robot, gui=gui, yaw_range=SceneConfig.named_yaw_range(cfg.yaw_range), realism=profile,
                   **cfg.scene)
    video = watch = None
    try:
        env.reset(seed=cfg.seed)
        pushes = [f for f in cfg.faults if f.kind == "push"]
        robot = _driver(env, cfg)
        if any(f.kind != "push" for f in cfg.faults):
            robot = FaultyCamera(robot, cfg.faults, cfg.seed)
        ctx = build_context(robot, demos, bank_dir, task, cfg.goal, cfg.seed, AlignmentConfig(**cfg.alignment))
        root = load_tree(path, ctx, cfg.inputs)
        tree = py_trees.trees.BehaviourTree(root)
        tree.setup()
        if cfg.btlog is not None:
            from executive.watch.btlog import BtlogWriter
            watchers = [*(watchers or []), BtlogWriter(cfg.btlog)]
        if watchers:
            watch = Watch(path, root, watchers, cfg.inputs, ctx, env.robot)   # env.robot: its last image
        tracker = StageTracker(env)
        if cfg.video is not None:
            from executive.evaluation.video import EpisodeVideo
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

        ticks, status = tick_tree(tree, ctx, robot, cfg.max_ticks, before, after, watch)
        reason = ""
        if status is Status.FAILURE:
            reason = failure_reason(root)
        elif status is not Status.SUCCESS:
            reason = f"episode tick budget of {cfg.max_ticks} spent"
            tree.interrupt()
        if watch is not None:
            watch.close(env.robot.now())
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
            **split_events(ctx.events),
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
        if watch is not None and not watch.finished:
            watch.close()
        env.close()
