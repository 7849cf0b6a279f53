"""The tick loop: a tree ticked at the control rate on any robot, and one run of a task tree on a robot outside
the simulator (the real cell). Ticks are time: after each tick the robot's clock runs one control period.

Nothing here knows the simulator or its truth; an episode in the simulator (executive/evaluation/episode.py) ticks
through the same `tick_tree`.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import py_trees
from py_trees.common import Status

from executive.context import SkillContext, build_context, open_bank
from executive.trees import load_tree, resolve_tree_path, tree_inputs
from executive.watch import Watch
from robots.camera import CameraFrame
from robots.protocol import CONTROL_PERIOD_S, DEFAULT_MAX_TICKS


TickCallback = Callable[[py_trees.behaviour.Behaviour, int], None]


def tick_tree(tree: py_trees.trees.BehaviourTree, ctx: SkillContext, robot, max_ticks: int,
              before: Callable[[int], None] | None = None, after: Callable[[int], None] | None = None,
              watch: Watch | None = None) -> tuple[int, Status]:
    """Tick until the root succeeds or fails or `max_ticks` pass; (ticks, root status).

    Ticks are time: after each tick the robot's clock runs one control period (the simulator steps its physics,
    a real arm's driver sleeps until then). `watch` (Groot2, .btlog, the browser page) sees the statuses after
    each tick, stamped with the robot's time of that tick; it only reads.
    """
    ticks, status = 0, Status.RUNNING
    if watch is not None:
        watch.start(robot.now())
    while ticks < max_ticks:
        ctx.tick = ticks
        if before is not None:
            before(ticks)
        t_tick = robot.now() if watch is not None else 0.0
        tree.tick()
        robot.advance(CONTROL_PERIOD_S)
        ticks += 1
        if watch is not None:
            watch.after_tick(ticks, t_tick)
        if after is not None:
            after(ticks)
        status = tree.root.status
        if status in (Status.SUCCESS, Status.FAILURE):
            break
    return ticks, status


def failure_reason(root: py_trees.behaviour.Behaviour) -> str:
    """The top-most failed node's message: decorators summarise what their children reported."""
    failed = [n for n in _preorder(root) if n.status is Status.FAILURE and n.feedback_message]
    return f"{failed[0].name}: {failed[0].feedback_message}" if failed else "the tree failed"


def _preorder(node):
    # py_trees' iterate() yields children before their parent; the top-most failure comes first here.
    yield node
    for c in node.children:
        yield from _preorder(c)


def _wall_free(plan_event: dict) -> dict:
    e = dict(plan_event)
    e["wall_ms"] = e.pop("ms", None)
    e["wall_timings_ms"] = e.pop("timings_ms", None)
    return e


def split_events(events: list[dict]) -> dict:
    """A run's events as a result has them: plans (without wall times), parts, and the rest."""
    return {"plans": [_wall_free(e) for e in events if e["event"] in ("plan", "replan")],
            "parts": [e for e in events if e["event"] in ("part_done", "part_failed")],
            "events": [e for e in events if e["event"] not in ("plan", "replan", "part_done", "part_failed")]}


def run_on_robot(tree: str | Path, robot, bank: str | Path, goal: CameraFrame | None = None,
                 inputs: dict[str, str] | None = None, max_ticks: int = DEFAULT_MAX_TICKS,
                 on_tick: TickCallback | None = None, watchers: list | None = None) -> dict:
    """One run of a task tree on a robot outside the simulator (the real cell): no scene, no ground truth.

    The result says what the tree did (status, failure reason, ticks, seconds on the robot's clock, plans, parts,
    events); whether the task is done is for the person watching the cell to say.
    """
    path = resolve_tree_path(tree)
    declared = tree_inputs(path)
    task = declared.get("task")
    demos = open_bank(Path(bank), task, robot.spec.name)
    ctx = build_context(robot, demos, bank, task, goal)
    root = load_tree(path, ctx, inputs)
    bt = py_trees.trees.BehaviourTree(root)
    bt.setup()
    watch = Watch(path, root, watchers, inputs, ctx, robot) if watchers else None
    t0, wall = robot.now(), time.perf_counter()
    try:
        ticks, status = tick_tree(bt, ctx, robot, max_ticks,
                                  after=None if on_tick is None else (lambda t: on_tick(root, t)), watch=watch)
    finally:
        if root.status is Status.RUNNING:
            bt.interrupt()                      # halts the running node: the arm stops
        if watch is not None:
            watch.close(robot.now())
    reason = failure_reason(root) if status is Status.FAILURE else \
        "" if status is Status.SUCCESS else f"tick budget of {max_ticks} spent"
    return {"tree": str(path), "task": task, "robot": robot.name, "bank": str(bank), "demos": len(demos),
            "inputs": {**{k: v for k, v in declared.items() if k != "task"}, **(inputs or {})},
            "goal": goal is not None, "tree_status": status.value, "failure_reason": reason, "ticks": ticks,
            "robot_seconds": round(robot.now() - t0, 3),
            **split_events(ctx.events),
            "wall_seconds": round(time.perf_counter() - wall, 3)}
