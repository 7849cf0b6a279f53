"""The evaluation verbs: `eval` (sweeps and the paper's presets), `expert` (the scripted expert's success rate)
and `servo-check`."""
from __future__ import annotations

import time

from executive.cli.common import (add_robot, add_scene, add_search, add_world, check_task, checked_realism, csv_list,
                                  emit, objects_scene, progress, scene_kwargs, verb, write_rows)
from executive.evaluation.banks import eval_bank, multi_object_eval_bank
from executive.evaluation.faults import FAULT_HELP, parse_fault
from executive.evaluation.presets import EPISODES, grid, result_path, run_preset
from executive.evaluation.seeds import EVAL_BANK_SEED, EVAL_EPISODE_SEED
from executive.evaluation.servo_check import ServoCheckConfig, servo_check
from executive.evaluation.stats import summarise, write_outputs
from executive.evaluation.sweep import run_sweep
from robots.config import load_robot_spec
from robots.errors import CompservoError
from robots.sim.experts import run_expert
from robots.sim.scene_config import TASKS
from robots.sim.shapes import SHAPES
from robots.sim.tasks import make_env


def register(sub) -> None:
    """Add this module's verbs to the `compservo` parser."""
    p = verb(sub, "eval", cmd_eval,
             help="evaluation sweeps and the paper's experiments (presets)",
             description="Run episodes over trees x partitions x demos x similarities, appending each result to "
                         "OUT/results.jsonl (a rerun resumes), then write summary.json, summary.csv and success.png. "
                         "--preset runs one of the paper's experiments.")
    p.add_argument("--preset", default=None, choices=("e1", "e2", "e3", "e4", "faults"),
                   help="a paper experiment: writes docs/results/NAME.json and NAME.png")
    p.add_argument("--task", default=None, help=f"task: {' or '.join(TASKS)}")
    add_robot(p)
    p.add_argument("--tree", action="append", default=None,
                   help="tree file or shipped name (repeatable; default: the task's tree)")
    p.add_argument("--bank", default=None, help="bank folder (default: an evaluation bank recorded from seeds 20000+)")
    p.add_argument("--partitions", default="3", help="comma list, e.g. 1,2,3 (default: 3)")
    p.add_argument("--demos", default="10", help="comma list of bank sizes (the bank's first N demos; default: 10)")
    p.add_argument("--similarity", default="fs", help="comma list of fs, keypoints, vinn (default: fs)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per point (default: 10; presets: 20)")
    p.add_argument("--seed", type=int, default=EVAL_EPISODE_SEED,
                   help=f"first episode seed (default: {EVAL_EPISODE_SEED}, the evaluation seeds)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help=f"inject a fault in every episode (repeatable): {FAULT_HELP}")
    p.add_argument("--objects", default=None, metavar="A,B[,C]",
                   help="put these shapes on the table, every one a target; the evaluation bank holds --demos "
                        "demos of each")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default: 2)")
    p.add_argument("--videos", type=int, default=0, metavar="K",
                   help="film the episodes and keep OUT/videos/POINT/seed_S.mp4 for the first K failures per point")
    p.add_argument("--btlogs", type=int, default=0, metavar="K",
                   help="keep OUT/btlogs/POINT/seed_S.btlog (BT.CPP's FileLogger2 log: Groot2's log replay, "
                        "compservo view) and the episode's .json beside it, for the first K failures per point")
    p.add_argument("--executor", default="local", choices=("local", "ray"), help="local process pool or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray instance)")
    p.add_argument("--out", default=None, help="output folder (results.jsonl, summary.json/.csv, success.png)")
    add_world(p)

    p = verb(sub, "expert", cmd_expert,
             help="evaluate the scripted expert's success rate",
             description="Run the scripted expert on EPISODES seeds and report its success rate.")
    add_scene(p)
    p.add_argument("--episodes", type=int, default=50, help="number of seeds (default: 50)")

    p = verb(sub, "servo-check", cmd_servo_check,
             help="FlowControl-style test: servo back to a keyframe from random offsets",
             description="Record one keyframe above the target shape, start the TCP from random offsets (up to +-4 "
                         "cm per axis and +-15 deg yaw) and servo back to it from the wrist camera alone. Errors are "
                         "against the keyframe's recorded TCP pose.")
    add_robot(p)
    p.add_argument("--trials", type=int, default=20, help="random starts (default: 20)")
    p.add_argument("--seed", type=int, default=0, help="scene and offset seed (default: 0)")
    p.add_argument("--flow", default="dis", help="flow backend: dis (default), raft (needs --raft-weights) or "
                                                 "oracle (exact flow from sim ground truth, an ablation)")
    p.add_argument("--raft-weights", default=None, help="local torchvision RAFT state_dict for --flow raft")
    p.add_argument("--mode", default="yaw", help="action mode: yaw (tool down, default) or 6dof")
    p.add_argument("--iterations", type=int, default=30, help="servo iterations per trial (default: 30)")
    p.add_argument("--trials-out", default=None, help="also write every trial's figures to this JSON file")
    p.add_argument("--calibrate", action="store_true",
                   help="hand-eye calibrate the camera (as `compservo calibrate`) on the keyframe's mount and again "
                        "after the profile's re-mount, so that the servo returns the tool rather than the camera")
    add_search(p)
    add_world(p)


def cmd_eval(args) -> int:
    if args.preset:
        result = run_preset(args.preset, out=args.out, episodes=args.episodes or EPISODES, executor=args.executor,
                            workers=args.workers, address=args.address, realism=checked_realism(args),
                            videos=args.videos, btlogs=args.btlogs)
        points = result["points"]
        lines = [f"preset {args.preset} ({args.realism}): wrote {result_path(args.preset, checked_realism(args))}; "
                 f"`python bench/paper.py --tables` rebuilds docs/RESULTS.md and its figures"]
    else:
        if not (args.task and args.out):
            raise CompservoError("eval needs --task and --out (or --preset NAME)")
        check_task(args.task)
        demos = csv_list(args.demos, int)
        scene = objects_scene(args.objects)
        if scene:
            if len(demos) != 1:
                raise CompservoError("with --objects, --demos is one number: the demos of each shape")
            bank = args.bank or multi_object_eval_bank(args.task, args.robot, demos[0], checked_realism(args))
            demos = [demos[0] * len(SHAPES)]             # every shape's
        else:
            bank = args.bank or eval_bank(f"{args.task}_{args.robot}", args.task, args.robot, max(demos),
                                          EVAL_BANK_SEED, checked_realism(args))
        faults = tuple(parse_fault(f).spec() for f in args.fault)
        specs = grid(args.tree or [args.task], args.task, args.robot, bank, csv_list(args.partitions, int), demos,
                     csv_list(args.similarity), args.episodes or 10, args.seed, faults, realism=checked_realism(args),
                     scene=tuple(scene.items()))
        rows = run_sweep(specs, args.out, executor=args.executor, workers=args.workers, address=args.address,
                         videos=args.videos, btlogs=args.btlogs)
        points = summarise(rows)
        files = write_outputs(points, args.out, title=f"{args.task} on the {args.robot}")
        lines = [f"wrote {files['json']}, {files['csv']}, {files['png']}"]
    if args.preset == "e4":      # selection errors, not episodes
        for p in points:
            lines.append(f"  {p['name']}: position {p['position_ratio_to_random']:.2f}, yaw "
                         f"{p['yaw_ratio_to_random']:.2f} of random's median error")
        emit(args, {"points": points}, lines)
        return 0
    for p in points:
        lines.append(f"  {p['label']}: {p['success_rate']:.0%} of {p['episodes']} {p['ci95']}")
    emit(args, {"points": [{"label": p["label"], "success_rate": p["success_rate"], "episodes": p["episodes"]}
                            for p in points]}, lines)
    return 0


def cmd_expert(args) -> int:
    env = make_env(args.task, args.robot, **scene_kwargs(args))
    failures, t0 = [], time.perf_counter()
    try:
        with progress(args.episodes, f"expert {args.task}/{args.robot}") as bar:
            for seed in range(args.seed, args.seed + args.episodes):
                env.reset(seed=seed)
                info = run_expert(env)
                if not info["success"]:
                    failures.append({"seed": seed, "failed_at": info["failed_at"], "stages": info["stages"]})
                bar.update(1)
    finally:
        env.close()
    rate = 1.0 - len(failures) / args.episodes
    sec = (time.perf_counter() - t0) / args.episodes
    payload = {"task": args.task, "robot": args.robot, "episodes": args.episodes, "seed": args.seed,
               "yaw_range": args.yaw_range, "success_rate": rate, "seconds_per_episode": round(sec, 3),
               "failures": failures}
    lines = [f"expert {args.task}/{args.robot}: success {rate:.0%} over {args.episodes} seeds from {args.seed} "
             f"({args.yaw_range} yaw range), {sec:.2f} s per episode"]
    lines += [f"  seed {f['seed']}: failed at {f['failed_at']}" for f in failures]
    emit(args, payload, lines)
    return 0


def cmd_servo_check(args) -> int:
    load_robot_spec(args.robot)   # an unknown robot is a user error before any work
    if args.flow not in ("dis", "raft", "oracle"):
        raise CompservoError(f"unknown flow backend '{args.flow}'; choose one of: dis, raft, oracle")
    if args.flow == "raft" and not args.raft_weights:
        raise CompservoError("--flow raft needs --raft-weights PATH (a local torchvision RAFT state_dict; "
                             "nothing is downloaded)")
    if args.mode not in ("yaw", "6dof"):
        raise CompservoError(f"unknown mode '{args.mode}'; choose one of: yaw, 6dof")
    cfg = ServoCheckConfig(trials=args.trials, seed=args.seed, flow=args.flow, mode=args.mode,
                           iterations=args.iterations, raft_weights=args.raft_weights, realism=checked_realism(args),
                           calibrate=args.calibrate, search=args.search)
    with progress(args.trials, f"servo-check {args.robot}") as bar:
        bar.unit = "trial"
        res = servo_check(args.robot, cfg, progress=bar)
    write_rows(args.trials_out, res, res.pop("trial_results"), "trials")
    lines = [f"servo-check {args.robot} ({args.flow}, {args.mode}, {args.realism} world): converged "
             f"{res['converged_rate']:.0%} of "
             f"{args.trials} trials within {args.iterations} iterations (median {res['median_iterations']})",
             f"  final error: median {res['median_position_error_mm']:.3f} mm / {res['median_yaw_error_deg']:.3f} deg, "
             f"95th {res['p95_position_error_mm']:.3f} mm / {res['p95_yaw_error_deg']:.3f} deg",
             f"  against the keyframe's view (where a camera servo stops; the re-mount moves the tool "
             f"{res['remount_tcp_offset_mm']:.2f} mm / {res['remount_tcp_offset_deg']:.2f} deg): median "
             f"{res['median_view_position_error_mm']:.3f} mm / {res['median_view_yaw_error_deg']:.3f} deg",
             f"  first estimate: median {res['first_estimate_median_position_error_mm']:.3f} mm / "
             f"{res['first_estimate_median_yaw_error_deg']:.3f} deg"]
    if res["calibration_error"]:
        lines.append("  calibrated mounts, error against the true ones: " + "; ".join(
            f"{side} {e['position_error_mm']:.2f} mm / {e['rotation_error_deg']:.3f} deg"
            for side, e in res["calibration_error"].items()))
    emit(args, res, lines)
    return 0
