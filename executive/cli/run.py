"""`compservo run`: one episode of a task tree in the simulator, or a run on the real cell."""
from __future__ import annotations

import sys

from executive.cli.common import (REAL_ROBOTS, add_robot, add_world, check_robot, check_task, checked_realism, emit,
                                  objects_scene, progress, tree_printer, verb)
from executive.cli.watch import add_watch_flags, linger, shutdown, watchers_for
from executive.context import load_goal_for_robot
from executive.evaluation.episode import EpisodeConfig, run_episode
from executive.evaluation.faults import FAULT_HELP, parse_fault
from executive.runner import run_on_robot
from executive.trees import input_overrides, resolve_tree_path
from robots.errors import CompservoError
from robots.protocol import CONTROL_PERIOD_S, DEFAULT_MAX_TICKS
from robots.real.cell import load_cell
from robots.real.drivers import connect_cell
from skills.goals import load_goal


def register(sub) -> None:
    """Add this module's verbs to the `compservo` parser."""
    p = verb(sub, "run", cmd_run,
             help="run one episode of a task tree",
             description="Reset the task scene by seed and tick the tree until it succeeds, fails or runs out of "
                         "ticks. Without --bank the default bank for the task and robot under $COMPSERVO_HOME is "
                         "used (recorded first when missing).")
    p.add_argument("tree", help="tree file (trees/*.xml) or a shipped tree's name: shape_sort, pick_and_place, "
                                "flowcontrol, selection_1p")
    add_robot(p, real=True, note="; ur3-real: the real cell, with --host and --bank")
    p.add_argument("--task", default=None, help="task scene (default: the tree's task attribute)")
    p.add_argument("--bank", default=None, help="bank folder (default: $COMPSERVO_HOME/banks/PROFILE/TASK_ROBOT)")
    p.add_argument("--goal", default=None, help="goal image: PNG (RGB) or .npz with rgb[, depth, K]")
    p.add_argument("--seed", type=int, default=1000,
                   help="scene seed (default: 1000, a scene unlike any demo of the default bank, seeds 0-9)")
    p.add_argument("--partition", type=int, default=None, choices=(1, 2, 3),
                   help="parts per demo (default: the tree's partition input)")
    p.add_argument("--similarity", default=None, choices=("fs", "keypoints", "vinn"),
                   help="similarity for the graph (default: the tree's similarity input)")
    p.add_argument("--combiner", default=None, choices=("product", "inverted_sum"),
                   help="path cost (default: the tree's combiner input)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help=f"inject a fault (repeatable): {FAULT_HELP}")
    p.add_argument("--max-ticks", type=int, default=DEFAULT_MAX_TICKS,
                   help=f"episode tick budget at the {1 / CONTROL_PERIOD_S:g} Hz control rate "
                        f"(default: {DEFAULT_MAX_TICKS})")
    p.add_argument("--objects", default=None, metavar="A,B[,C]",
                   help="put these shapes on the table, every one a target (trees such as sort_all); the default "
                        "bank then holds demos of each")
    p.add_argument("--video", default=None, metavar="OUT.mp4",
                   help="write the episode as a video: wrist view beside a third-person view, one frame per tick")
    p.add_argument("--gui", action="store_true", help="open the PyBullet GUI (needs a display)")
    p.add_argument("--show-tree", action="store_true", help="print the tree with statuses to stderr when it changes")
    add_watch_flags(p)
    add_world(p)


def _episode_lines(r: dict) -> list[str]:
    """An episode's result for a person: outcome, stages, and the timeline of plans and parts."""
    st = r["stages"]
    lines = [f"{'SUCCESS' if r['success'] else 'FAILURE'}: {r['task']} on the {r['robot']} in the "
             f"{r['realism']['profile']} world, seed {r['seed']}, {r['ticks']} ticks, {r['sim_seconds']:.1f} s "
             f"simulated, {r['wall_seconds']:.1f} s wall",
             "stages: " + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in st.items())]
    timeline = sorted([(e["tick"], 1, e) for e in r["plans"]] + [(e["tick"], 0, e) for e in r["parts"]],
                      key=lambda t: (t[0], t[1]))
    for tick, is_plan, e in timeline:
        if is_plan:
            parts = " -> ".join(f"{p['demo_id']}/{p['part']}" for p in e["parts"])
            cost = "random choice" if e["cost"] is None else f"cost {e['cost']:.3f}"
            lines.append(f"  tick {tick:3d} plan ({e['why']}): {parts}  {cost}")
        else:
            what = "done" if e["event"] == "part_done" else f"FAILED: {e['reason']}"
            lines.append(f"  tick {tick:3d} part {e['part']} [{'+'.join(e['skills'])}] {what} "
                         f"({e['steps']} servo steps)")
    if not r["success"]:
        lines.append(f"reason: {r['failure_reason']}")
    return lines


def _run_on_cell(args) -> int:
    """`run --robot ur3-real`: the tree on the real cell (no scene to reset, no ground truth)."""
    if args.bank is None:
        raise CompservoError(f"on the real cell give the demonstrations with --bank DIR (record them with "
                             f"compservo teleop record TASK --robot {args.robot}, or import them: compservo bank import)")
    for flag, given in (("--objects", args.objects), ("--fault", args.fault), ("--video", args.video),
                        ("--gui", args.gui)):
        if given:
            raise CompservoError(f"{flag} is for the simulator; the real cell runs without it")
    cell = load_cell(args.robot).with_host(args.host)
    goal = load_goal(args.goal, (cell.arm.camera.height, cell.arm.camera.width)) if args.goal else None
    inputs = input_overrides(args.partition, args.similarity, args.combiner)
    watchers, servers = watchers_for(args)
    try:
        robot = connect_cell(cell)
        try:
            r = run_on_robot(args.tree, robot, args.bank, goal, inputs, args.max_ticks,
                             on_tick=tree_printer() if args.show_tree else None, watchers=watchers)
        finally:
            robot.close()
    except BaseException:
        shutdown(servers)
        raise
    lines = [f"{r['tree_status']}: {r['task']} on the {r['robot']} at {cell.host}, {r['ticks']} ticks, "
             f"{r['robot_seconds']:.1f} s"] + ([f"reason: {r['failure_reason']}"] if r["failure_reason"] else [])
    emit(args, r, lines)
    linger(args, servers)
    return 0


def cmd_run(args) -> int:
    if args.robot in REAL_ROBOTS:
        return _run_on_cell(args)
    if args.host:
        raise CompservoError(f"--host is for the real cell (--robot {REAL_ROBOTS[0]}); the {args.robot} is simulated")
    check_robot(args.robot)
    check_task(args.task)
    path = resolve_tree_path(args.tree)
    goal = load_goal_for_robot(args.goal, args.robot) if args.goal else None
    inputs = input_overrides(args.partition, args.similarity, args.combiner)
    cfg = EpisodeConfig(path, robot=args.robot, task=args.task, bank=args.bank, goal=goal, seed=args.seed,
                        inputs=inputs, faults=[parse_fault(f) for f in args.fault], max_ticks=args.max_ticks,
                        realism=checked_realism(args), video=args.video, scene=objects_scene(args.objects))
    show = tree_printer() if args.show_tree else None
    watchers, servers = watchers_for(args)
    try:
        result = run_episode(cfg, on_tick=show, progress_factory=lambda n, d: progress(n, d), gui=args.gui,
                             watchers=watchers)
    except BaseException:
        shutdown(servers)
        raise
    emit(args, result, _episode_lines(result))
    sys.stdout.flush()
    linger(args, servers)
    return 0
