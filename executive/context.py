"""What a tree's nodes act with: the `SkillContext` (robot, demos, flow, graphs, goal, the run's event log), the
one function that builds it from a robot and a bank, the run's graph cache, and opening a bank for a run.

Nothing here knows the simulator: the real cell's runner builds its context the same way an episode does.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robots.camera import CameraFrame
from robots.config import load_robot_spec
from robots.errors import CompservoError
from robots.protocol import Robot
from skills.goals import Goal, load_goal, resolve_goal
from skills.memory import Bank, Demonstration
from skills.memory.bank import CACHE_FILE, ENCODER_FILE, FEATURE_CACHE_FILE
from skills.memory.parts import skill_sequence
from skills.planning import DemoGraph
from skills.servoing.alignment import AlignmentConfig
from skills.servoing.tracking import TrackingConfig
from skills.vision.flow import FlowBackend, make_flow
from skills.vision.similarity import make_similarity
from skills.vision.similarity.base import Similarity


log = logging.getLogger(__name__)


@dataclass
class SkillContext:
    """What the behaviours act with: one per run, made by `build_context` (or a test)."""
    robot: Robot
    demos: Mapping[str, Demonstration]
    flow: FlowBackend
    make_graph: Callable[[int, str], DemoGraph]     # (partition, similarity) -> graph; the runner caches them
    goal: CameraFrame | None = None
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    events: list[dict] = field(default_factory=list)    # plans, part outcomes, replans: the run's log
    tick: int = 0                                       # set by the runner before each tick
    goals: dict = field(default_factory=dict)           # goals loaded for the nodes' goal ports, by name
    similarity: Callable[..., Similarity] = make_similarity   # (name, **params), for conditions; shares the graphs'

    def live_frame(self) -> CameraFrame:
        o = self.robot.observe()
        return CameraFrame(o.rgb, o.depth, o.intrinsics)

    def goal_named(self, value) -> Goal | None:
        """The goal a `goal` port value names (skills/goals.py); None when it is empty and the run has none."""
        size = next(iter(self.demos.values())).keyframes[0].image_size
        return resolve_goal(value, self.demos, self.goal, size, self.goals)

    def record(self, kind: str, **fields) -> dict:
        event = {"tick": self.tick, "event": kind, **fields}
        self.events.append(event)
        log.info("%s", event)
        return event


def build_context(robot: Robot, demos: Mapping[str, Demonstration], bank_dir: str | Path, task: str,
                  goal: CameraFrame | None = None, seed: int = 0, alignment: AlignmentConfig | None = None,
                  **fields) -> SkillContext:
    """The context of one run: the bank's graphs cached in its folder, DIS flow, the run's seed for random
    choices; `fields` set the rest (tracking, goals, ...)."""
    graphs = GraphCache(demos, Path(bank_dir), task)
    return SkillContext(robot=robot, demos=demos, flow=make_flow("dis"), make_graph=graphs, goal=goal,
                        rng=np.random.default_rng(seed), alignment=alignment or AlignmentConfig(),
                        similarity=graphs.similarity, **fields)


def open_bank(folder: str | Path, task: str, robot: str, limit: int | None = None) -> dict[str, Demonstration]:
    """The bank's demos (its first `limit` by id), checked to be of this robot, to include this task's demos and
    to have been recorded with this robot's setup (its view fingerprint)."""
    folder = Path(folder)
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
    return demos


def load_goal_for_robot(path: str | Path, robot: str) -> CameraFrame:
    """A goal frame checked against the robot's camera size (the size the bank was recorded at)."""
    cam = load_robot_spec(robot).camera
    return load_goal(path, (cam.height, cam.width))


class GraphCache:
    """A run's demonstration graphs by (partition, similarity); edges cached in the bank folder."""

    def __init__(self, demos: Mapping[str, Demonstration], bank_dir: Path, skills_task: str):
        self.demos, self.bank_dir, self.task = demos, bank_dir, skills_task
        self.graphs: dict[tuple[int, str], DemoGraph] = {}
        self.similarities: dict[tuple, Similarity] = {}

    def similarity(self, name: str, **kwargs) -> Similarity:
        """One similarity object per name and parameters for the run (VINN's encoder is the bank's)."""
        key = (name, *sorted(kwargs.items()))
        if key not in self.similarities:
            if name == "vinn":
                kwargs = {"encoder": str(self.bank_dir / ENCODER_FILE), **kwargs}
            if name == "fs":
                kwargs = {"features": str(self.bank_dir / FEATURE_CACHE_FILE), **kwargs}
            self.similarities[key] = make_similarity(name, **kwargs)
        return self.similarities[key]

    def __call__(self, parts: int, similarity: str) -> DemoGraph:
        key = (int(parts), similarity)
        if key not in self.graphs:
            self.graphs[key] = DemoGraph(self.demos, int(parts), self.similarity(similarity),
                                         skills=skill_sequence(self.task, int(parts)),
                                         cache_path=self.bank_dir / CACHE_FILE)
        return self.graphs[key]
