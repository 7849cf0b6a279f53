"""The `compservo` command line. Each verb has --help; --json prints one JSON object as the last stdout line.

Exit status: 0 when the command did its job, 2 for a user error (one line on stderr), 1 for an internal error.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from robots.errors import CompservoError
from executive.seeds import EVAL_EPISODE_SEED
from robots.calibration import DEFAULT_POSES
from robots.protocol import CONTROL_PERIOD_S, DEFAULT_MAX_TICKS
from robots.sim.realism import DEFAULT_PROFILE, PROFILES

TASKS = ("shape_sort", "pick_and_place")
ROBOTS = ("iiwa", "ur3")
REAL_ROBOTS = ("ur3-real",)


def _emit(args, payload: dict, lines: list[str]) -> None:
    if args.json:
        print(json.dumps(payload, default=_jsonable))
    else:
        print("\n".join(lines))


def _jsonable(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _with_origin(summary: dict, rows: list, name: str) -> dict:
    """A per-trial / per-query file: the rows with the commit and world of the run that produced them."""
    keys = ("commit", "dirty", "robot", "realism", "seed", "similarity")
    return {**{k: summary[k] for k in keys if k in summary}, name: rows}


def _progress(total: int, desc: str):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="demo", file=sys.stderr, disable=None)


def _realism(args) -> str:
    """The --realism value, checked (a bad name, file, key or value is one line and exit 2); a profile file as an
    absolute path, so that sweep workers started elsewhere find it."""
    from robots.sim.realism import load_profile
    load_profile(args.realism)
    return args.realism if args.realism in PROFILES else str(Path(args.realism).expanduser().resolve())


def _scene_kwargs(args) -> dict:
    from robots.sim.scenes import SceneConfig
    kw = {"yaw_range": SceneConfig.named_yaw_range(args.yaw_range), "realism": _realism(args)}
    if args.target:
        kw["target_object"] = args.target
    return kw


# --- verbs ----------------------------------------------------------------------------------------------------
def cmd_record(args) -> int:
    from executive.recording import default_bank_dir, record_bank
    from robots.sim.scenes import make_env
    from skills.memory import Bank

    out = Path(args.out) if args.out else default_bank_dir(args.task, args.robot, _realism(args))
    bank = Bank(out)
    if not args.out and not args.append and len(bank) >= args.demos:
        # The default bank is recorded on first use only; later runs just report it.
        summary = bank.summary()
        _emit(args, {"bank": str(out), "recorded": 0, "attempted": 0, "summary": summary},
              [f"default bank {out} already holds {len(bank)} demos (pass --append to add more)"]
              + _summary_lines(summary))
        return 0
    if len(bank) and not args.append:
        raise CompservoError(f"bank {out} already holds {len(bank)} demos; pass --append to add more "
                             f"or choose another --out")
    env = make_env(args.task, args.robot, **_scene_kwargs(args))
    try:
        with _progress(args.demos, f"record {args.task}/{args.robot}") as bar:
            res = record_bank(env, bank, args.demos, args.seed, frame_images=args.frame_images, progress=bar)
    finally:
        env.close()
    summary = bank.summary()
    payload = {"bank": str(out), "recorded": res.recorded, "attempted": res.attempted,
               "bytes_per_demo": res.bytes_per_demo, "seconds_per_demo": round(res.seconds_per_demo, 3),
               "summary": summary}
    lines = [f"recorded {res.recorded} of {res.attempted} expert runs into {out} "
             f"({res.bytes_per_demo / 1e6:.2f} MB and {res.seconds_per_demo:.2f} s per demo)"]
    lines += _summary_lines(summary)
    _emit(args, payload, lines)
    if res.recorded < args.demos:
        print(f"warning: only {res.recorded} of {args.demos} demos recorded (the expert failed too often)",
              file=sys.stderr)
    return 0


def _summary_lines(s: dict) -> list[str]:
    kf = s["keyframes_per_demo"]
    parts = s["parts_per_partition"]
    lines = [f"bank {s['folder']}: {s['demos']} demos, robot {', '.join(s['robots'])}, task {', '.join(s['tasks'])}, "
             f"target {', '.join(s['target_objects'])}",
             f"  keyframes per demo: min {kf['min']}, median {kf['median']}, max {kf['max']}",
             f"  parts: 1-P {parts[1]}, 2-P {parts[2]}, 3-P {parts[3]}",
             f"  size: {s['bytes_total'] / 1e6:.2f} MB in all, median {s['bytes_per_demo_median'] / 1e6:.2f} MB per demo"]
    if "attempted" in s:
        lines.append(f"  expert runs: {s.get('recorded', s['demos'])} recorded of {s['attempted']} attempted")
    realism = s.get("realism", {"name": "ideal (recorded before the realism profiles)"})
    lines.append(f"  world: realism profile {realism['name']}")
    for demo_id, msg in s.get("unreadable", {}).items():
        lines.append(f"  unreadable {demo_id}: {msg}")
    return lines


def cmd_bank_info(args) -> int:
    from skills.memory import Bank
    summary = Bank.open(args.dir).summary()
    _emit(args, summary, _summary_lines(summary))
    return 0


def cmd_bank_validate(args) -> int:
    from skills.memory import Bank
    results = Bank.open(args.dir).validate()
    bad = [(i, m) for i, ok, m in results if not ok]
    payload = {"bank": args.dir, "demos": len(results), "valid": len(results) - len(bad),
               "errors": {i: m for i, m in bad}}
    lines = [f"{args.dir}: {len(results) - len(bad)} of {len(results)} demos valid"] + [f"  {m}" for _, m in bad]
    _emit(args, payload, lines)
    if bad:
        raise CompservoError(f"bank {args.dir} has {len(bad)} invalid demo file(s); first: {bad[0][1]}")
    return 0


def cmd_bank_import(args) -> int:
    from executive.recording import software_version
    from skills.memory.flowcontrol_import import import_flowcontrol_recording

    if args.task not in TASKS:
        raise CompservoError(f"unknown task '{args.task}'; choose one of: {', '.join(TASKS)}")
    names = [n.strip() for n in args.names.split(",")] if args.names is not None else None
    demo_id, imported = import_flowcontrol_recording(
        args.dir, args.out, robot=args.robot, task=args.task, target_object=args.target_object, names=names,
        open_width_m=args.open_width, control_rate_hz=args.control_rate_hz, software_version=software_version())
    demo = imported.demo
    payload = {"bank": args.out, "demo_id": demo_id, "source": args.dir, "frames": demo.num_frames,
               "keyframes": demo.keyframe_names, "naming": imported.naming, "naming_reason": imported.naming_reason,
               "usable_partitions": imported.usable_partitions, "provenance": imported.provenance}
    usable = ", ".join(f"{p}-P" for p in imported.usable_partitions) or "none"
    lines = [f"imported {args.dir} into {args.out} as {demo_id}: {demo.num_frames} frames, "
             f"{len(demo.keyframes)} keyframes ({', '.join(demo.keyframe_names)})",
             f"  names: {imported.naming} ({imported.naming_reason}); partitions that can cut it: {usable}"]
    if imported.provenance["gripper_widths_from_command"]:
        lines.append(f"  gripper width not recorded on {imported.provenance['gripper_widths_from_command']} frames: "
                     f"stored from the command (open = {args.open_width} m)")
    _emit(args, payload, lines)
    return 0


def cmd_bank_mask(args) -> int:
    from executive.mask_review import contact_sheet, masks_from_depth, set_mask
    from skills.memory import Bank
    bank = Bank.open(args.dir)
    if args.demo not in bank:
        raise CompservoError(f"bank {args.dir} has no demo {args.demo} (it has {', '.join(bank.ids)})")
    if not (args.sheet or args.set or args.from_depth):
        raise CompservoError("bank mask needs --sheet, --set or --from-depth")
    payload, lines = {"bank": args.dir, "demo": args.demo}, []
    if args.from_depth:
        payload["from_depth"] = masks_from_depth(bank, args.demo, args.min_range)
        lines += [f"  {name}: {what}" for name, what in payload["from_depth"].items()]
    if args.set:
        keyframe, sep, png = args.set.partition("=")
        if not sep or not keyframe or not png:
            raise CompservoError(f"--set takes KEYFRAME=MASK.png, got '{args.set}'")
        payload["set"] = {"keyframe": keyframe, "pixels": set_mask(bank, args.demo, keyframe, png)}
        lines.append(f"{args.demo}/{keyframe}: mask replaced from {png} ({payload['set']['pixels']} px)")
    if args.sheet:
        payload["sheet"] = str(contact_sheet(bank.load(args.demo), args.sheet))
        lines.append(f"wrote {payload['sheet']}")
    _emit(args, payload, lines)
    return 0


def cmd_expert(args) -> int:
    import numpy as np

    from robots.sim.experts import run_expert
    from robots.sim.scenes import make_env

    env = make_env(args.task, args.robot, **_scene_kwargs(args))
    failures, t0 = [], time.perf_counter()
    try:
        with _progress(args.episodes, f"expert {args.task}/{args.robot}") as bar:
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
    _emit(args, payload, lines)
    del np
    return 0


def cmd_servo_check(args) -> int:
    from executive.servo_check import ServoCheckConfig, servo_check

    from robots.config import load_robot_spec
    load_robot_spec(args.robot)   # an unknown robot is a user error before any work
    if args.flow not in ("dis", "raft", "oracle"):
        raise CompservoError(f"unknown flow backend '{args.flow}'; choose one of: dis, raft, oracle")
    if args.flow == "raft" and not args.raft_weights:
        raise CompservoError("--flow raft needs --raft-weights PATH (a local torchvision RAFT state_dict; "
                             "nothing is downloaded)")
    if args.mode not in ("yaw", "6dof"):
        raise CompservoError(f"unknown mode '{args.mode}'; choose one of: yaw, 6dof")
    cfg = ServoCheckConfig(trials=args.trials, seed=args.seed, flow=args.flow, mode=args.mode,
                           iterations=args.iterations, raft_weights=args.raft_weights, realism=_realism(args))
    with _progress(args.trials, f"servo-check {args.robot}") as bar:
        bar.unit = "trial"
        res = servo_check(args.robot, cfg, progress=bar)
    trials = res.pop("trial_results")
    if args.trials_out:
        Path(args.trials_out).write_text(json.dumps(_with_origin(res, trials, "trials"), indent=1))
    lines = [f"servo-check {args.robot} ({args.flow}, {args.mode}, {args.realism} world): converged "
             f"{res['converged_rate']:.0%} of "
             f"{args.trials} trials within {args.iterations} iterations (median {res['median_iterations']})",
             f"  final error: median {res['median_position_error_mm']:.3f} mm / {res['median_yaw_error_deg']:.3f} deg, "
             f"95th {res['p95_position_error_mm']:.3f} mm / {res['p95_yaw_error_deg']:.3f} deg",
             f"  first estimate: median {res['first_estimate_median_position_error_mm']:.3f} mm / "
             f"{res['first_estimate_median_yaw_error_deg']:.3f} deg"]
    _emit(args, res, lines)
    return 0


def cmd_bench_realism(args) -> int:
    from executive.benchmarks import REALISM_FACTORS, bench_realism, plot_realism
    from executive.experiments import RESULTS_DIR
    levels = sum(len(v[0]) for v in REALISM_FACTORS.values())
    with _progress(levels, f"bench realism {args.robot}") as bar:
        bar.unit = "level"
        res = bench_realism(args.robot, args.trials, args.seed, _realism(args), progress=bar)
    out = Path(args.out) if args.out else RESULTS_DIR / "realism.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    plot_realism(res, out.with_suffix(".png"))
    lines = [f"servo check around the {res['base_profile']} profile ({args.robot}, {args.trials} trials per level); "
             f"wrote {out} and {out.with_suffix('.png')}"]
    lines += [f"  {r['factor']} {r['level']}: converged {r['converged_rate']:.0%}, median "
              f"{r['median_position_error_mm']:.2f} mm / {r['median_yaw_error_deg']:.2f} deg" for r in res["rows"]]
    _emit(args, res, lines)
    return 0


def cmd_bench_servo(args) -> int:
    from executive.benchmarks import PRESETS, bench_servo

    presets = PRESETS if args.preset == "all" else (args.preset,)
    with _progress(args.trials * len(presets), f"bench servo {args.robot}") as bar:
        bar.unit = "trial"
        res = bench_servo(args.robot, trials=args.trials, seed=args.seed, presets=presets, progress=bar)
    lines = [f"servo step at {res['image']} on one thread, {res['machine']['cpu']} ({res['robot']}):"]
    for name, r in res["presets"].items():
        parts = ", ".join(f"{k} {r[k]['median_ms']:.1f}" for k in ("flow", "fit", "prior", "ik", "smoothing")
                          if k in r)
        near = r.get("compute_near", {}).get("median_ms", float("nan"))
        far = r.get("compute_far", {}).get("median_ms", float("nan"))
        lines.append(f"  {name}: compute median {r['compute']['median_ms']:.1f} ms (95th {r['compute']['p95_ms']:.1f}; "
                     f"near steps {near:.1f}, far steps {far:.1f}) "
                     f"= {parts}; render {r['render']['median_ms']:.1f}, physics {r['physics']['median_ms']:.1f} ms; "
                     f"{r['steps']} steps, {r['steps_with_prior']} needed a prior")
    _emit(args, res, lines)
    return 0


def _similarity(args):
    from skills.vision.similarity import make_similarity
    if args.similarity == "vinn":
        encoder = args.encoder or str(Path(args.bank) / "encoder.pt")
        return make_similarity("vinn", encoder=encoder)
    return make_similarity(args.similarity)


def cmd_graph(args) -> int:
    import numpy as np

    from skills.goals import load_goal
    from robots.camera import CameraFrame
    from skills.memory import Bank
    from skills.planning import DemoGraph

    bank = Bank.open(args.bank)
    demos = {i: d for i, d in bank}
    sim = _similarity(args)
    first = next(iter(demos.values()))
    with _progress(len(demos) * 2, "graph edges") as bar:
        bar.unit = "row"
        graph = DemoGraph(demos, args.partition, sim, cache_path=Path(args.bank) / "graph_cache.h5", progress=bar)
    goal = load_goal(args.goal, first.image_size) if args.goal else None
    from robots.sim.scenes import make_env
    env = make_env(first.task, first.robot)
    try:
        obs, _ = env.reset(seed=args.live_seed)
        live = CameraFrame(obs["rgb"], obs["depth"], env.robot.camera.K.copy())
    finally:
        env.close()
    plan = graph.plan(live, goal=goal, combiner=args.combiner)
    payload = {"bank": args.bank, "similarity": sim.key(), "partition": args.partition,
               "layers": [{"skills": list(s), "nodes": [n.key for n in layer]}
                          for s, layer in zip(graph.skills, graph.layers)],
               "edges": [e.tolist() for e in graph.edges], "build_seconds": round(graph.build_seconds, 3),
               "cache": {"file": str(graph.cache.path), "hits": graph.cache.hits, "misses": graph.cache.misses},
               "live_seed": args.live_seed, "plan": plan.to_json()}
    lines = [f"graph of {len(demos)} demos, {args.partition}-P, similarity {sim.key()} "
             f"(built in {graph.build_seconds:.2f} s; cache {graph.cache.hits} hits, {graph.cache.misses} misses)"]
    for l, (s, layer) in enumerate(zip(graph.skills, graph.layers)):
        lines.append(f"  layer {l} [{'+'.join(s)}]: {len(layer)} parts")
        if l < len(graph.edges):
            # Edges between parts of different demos (a demo's own next part shares its boundary frame: 1.0).
            e = graph.edges[l]
            cross = [e[i, j] for i, a in enumerate(graph.layers[l]) for j, b in enumerate(graph.layers[l + 1])
                     if a.demo_id != b.demo_id]
            if cross:
                lines.append(f"    edges to layer {l + 1} across demos: median {float(np.median(cross)):.3f}, "
                             f"max {float(np.max(cross)):.3f}")
    lines.append(f"plan from a live scene (seed {args.live_seed}){' to the goal' if goal else ''}: cost {plan.cost:.3f}")
    for n, s in zip(plan.nodes, plan.scores):
        lines.append(f"  {n.key} [{'+'.join(n.part.skills)}] keyframes {n.part.start}-{n.part.end}, score in {s:.3f}")
    if plan.goal_score is not None:
        lines.append(f"  goal score {plan.goal_score:.3f}")
    if args.render:
        from executive.graph_render import render_graph
        render_graph(graph, plan, args.render)
        lines.append(f"rendered {args.render}")
    if args.plan_out:
        Path(args.plan_out).write_text(json.dumps(plan.to_json(), indent=1))
    _emit(args, payload, lines)
    return 0


def _episode_lines(r: dict) -> list[str]:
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


def _tree_printer():
    """A tick callback printing the tree with statuses to stderr whenever the display changes."""
    import py_trees
    last = [""]

    def show(root, tick):
        text = py_trees.display.unicode_tree(root, show_status=True)
        if text != last[0]:
            print(f"--- tick {tick}\n{text}", file=sys.stderr)
            last[0] = text
    return show


def _objects_scene(objects: str | None) -> dict:
    """--objects A,B[,C]: those shapes on the table, every one of them a target (the task is done when all are)."""
    if not objects:
        return {}
    from robots.sim.scenes import SceneConfig
    names = tuple(o.strip() for o in objects.split(",") if o.strip())
    scene = {"objects": names, "target_object": "all"}
    SceneConfig(**scene)          # unknown or repeated shapes: a user error before anything is built
    return scene


def _run_on_cell(args) -> int:
    """`run --robot ur3-real`: the tree on the real cell (no scene to reset, no ground truth)."""
    from executive.episode import run_on_robot
    from robots.real.cell import load_cell
    from robots.real.drivers import connect_cell
    from skills.goals import load_goal

    if args.bank is None:
        raise CompservoError(f"on the real cell give the demonstrations with --bank DIR (record them with "
                             f"compservo teleop record TASK --robot {args.robot}, or import them: compservo bank import)")
    for flag, given in (("--objects", args.objects), ("--fault", args.fault), ("--video", args.video),
                        ("--gui", args.gui)):
        if given:
            raise CompservoError(f"{flag} is for the simulator; the real cell runs without it")
    cell = load_cell(args.robot).with_host(args.host)
    goal = load_goal(args.goal, (cell.arm.camera.height, cell.arm.camera.width)) if args.goal else None
    inputs = {k: str(v) for k, v in (("partition", args.partition), ("similarity", args.similarity),
                                     ("combiner", args.combiner)) if v is not None}
    robot = connect_cell(cell)
    try:
        r = run_on_robot(args.tree, robot, args.bank, goal, inputs, args.max_ticks,
                         on_tick=_tree_printer() if args.show_tree else None)
    finally:
        robot.close()
    lines = [f"{r['tree_status']}: {r['task']} on the {r['robot']} at {cell.host}, {r['ticks']} ticks, "
             f"{r['robot_seconds']:.1f} s"] + ([f"reason: {r['failure_reason']}"] if r["failure_reason"] else [])
    _emit(args, r, lines)
    return 0


def cmd_teleop(args) -> int:
    """Record demonstrations by hand with a 3D mouse (or, in the simulator, --scripted: the expert's hand)."""
    from executive.recording import default_bank_dir, note_recording, software_version
    from executive.teleop import PySpaceMouse, ScriptedSpaceMouse, TeleopRecorder, depth_masker, sim_masker
    from skills.memory import Bank
    from skills.memory.demo_file import validate_demo_file

    if args.task not in TASKS:
        raise CompservoError(f"unknown task '{args.task}'; choose one of: {', '.join(TASKS)}")
    out = Path(args.out) if args.out else default_bank_dir(args.task, args.robot, _realism(args))
    bank = Bank(out)
    if args.robot in REAL_ROBOTS:
        if args.scripted:
            raise CompservoError("--scripted drives a simulated scene; on the real cell the SpaceMouse does")
        from robots.real.cell import load_cell
        from robots.real.drivers import connect_cell
        cell = load_cell(args.robot).with_host(args.host)
        robot, env = connect_cell(cell), None
        mouse, masker, name = PySpaceMouse(), depth_masker(min_range=0.195), cell.arm.name
    elif args.robot in ROBOTS:
        from robots.sim.scenes import make_env
        env = make_env(args.task, args.robot, realism=_realism(args), target_object=args.target or "trapeze")
        env.reset(seed=args.seed, options={"distractors": False})
        robot, name = env.robot, args.robot
        mouse = ScriptedSpaceMouse(env) if args.scripted else PySpaceMouse()
        masker = sim_masker(env)
    else:
        raise CompservoError(f"unknown robot '{args.robot}'; choose one of: {', '.join(ROBOTS + REAL_ROBOTS)}")
    try:
        rec = TeleopRecorder(robot, args.task, mouse, masker, name, env.truth.target if env else args.target or "",
                             args.seed, software_version=software_version())
        if not rec.target:
            raise CompservoError("on the real cell say which shape the demonstration moves: --target SHAPE")
        print(f"teleop: jog with the mouse, press button 0 at each keyframe: "
              f"{', '.join(k[0] for k in rec.sequence)}", file=sys.stderr)
        demo = rec.record(on_keyframe=lambda n: print(f"  keyframe {n}", file=sys.stderr))
        demo_id = bank.add(demo)
        note_recording(bank, robot.spec, env.profile if env is not None else None, 1, 1)
    finally:
        if env is not None:
            env.close()
        else:
            robot.close()
    try:
        validate_demo_file(bank.path(demo_id))
    except CompservoError as e:
        raise CompservoError(f"the recorded demo does not validate: {e}") from None
    payload = {"bank": str(out), "demo": demo_id, "frames": len(demo.tcp_poses), "keyframes": len(demo.keyframes)}
    _emit(args, payload, [f"recorded {demo_id} ({len(demo.tcp_poses)} frames, {len(demo.keyframes)} keyframes) "
                          f"into {out}"])
    return 0


def cmd_doctor(args) -> int:
    """Check a robot part by part and say what is wrong."""
    if args.robot in REAL_ROBOTS:
        from robots.real.cell import load_cell
        from robots.real.drivers import doctor
        lines = doctor(load_cell(args.robot).with_host(args.host))
    elif args.robot in ROBOTS:
        from robots.calibration import calibration_file
        from robots.sim.scenes import make_env
        env = make_env("shape_sort", args.robot)
        try:
            env.reset(seed=0)
            frame = env.robot.observe()
            lines = [f"sim: the {args.robot} in the {env.profile.name} world, camera "
                     f"{frame.rgb.shape[1]}x{frame.rgb.shape[0]}, gripper opening {frame.gripper_opening * 1e3:.1f} mm"]
        finally:
            env.close()
        mount = calibration_file(args.robot)
        lines.append(f"calibration: {mount}" if mount.exists() else "calibration: none written (the nominal mount)")
    else:
        raise CompservoError(f"unknown robot '{args.robot}'; choose one of: {', '.join(ROBOTS + REAL_ROBOTS)}")
    _emit(args, {"robot": args.robot, "checks": lines}, lines)
    return 0


def cmd_run(args) -> int:
    from executive.episode import EpisodeConfig, load_goal_for_robot, run_episode
    from executive.faults import parse_fault
    from executive.trees import resolve_tree_path

    if args.robot in REAL_ROBOTS:
        return _run_on_cell(args)
    if args.host:
        raise CompservoError(f"--host is for the real cell (--robot {REAL_ROBOTS[0]}); the {args.robot} is simulated")
    if args.robot not in ROBOTS:
        raise CompservoError(f"unknown robot '{args.robot}'; choose one of: {', '.join(ROBOTS)}")
    if args.task is not None and args.task not in TASKS:
        raise CompservoError(f"unknown task '{args.task}'; choose one of: {', '.join(TASKS)}")
    path = resolve_tree_path(args.tree)
    goal = load_goal_for_robot(args.goal, args.robot) if args.goal else None
    inputs = {k: str(v) for k, v in (("partition", args.partition), ("similarity", args.similarity),
                                     ("combiner", args.combiner)) if v is not None}
    cfg = EpisodeConfig(path, robot=args.robot, task=args.task, bank=args.bank, goal=goal, seed=args.seed,
                        inputs=inputs, faults=[parse_fault(f) for f in args.fault], max_ticks=args.max_ticks,
                        realism=_realism(args), video=args.video, scene=_objects_scene(args.objects))
    show = _tree_printer() if args.show_tree else None
    result = run_episode(cfg, on_tick=show, progress_factory=lambda n, d: _progress(n, d), gui=args.gui)
    _emit(args, result, _episode_lines(result))
    return 0


def cmd_tree(args) -> int:
    import py_trees

    from executive.trees import load_tree, resolve_tree_path, tree_inputs
    if args.models is not None:
        from executive.tree_models import MODELS_FILE, write_models
        out = write_models(args.models or MODELS_FILE)
        _emit(args, {"models": str(out)}, [f"wrote {out}"])
        if args.tree is None:
            return 0
    if args.tree is None:
        raise CompservoError("tree needs a tree file (or --models)")
    path = resolve_tree_path(args.tree)
    root = load_tree(path)
    inputs = tree_inputs(path)
    text = py_trees.display.ascii_tree(root) if args.ascii else py_trees.display.unicode_tree(root)
    lines = [f"{path} (inputs: {', '.join(f'{k}={v}' for k, v in inputs.items()) or 'none'})", text.rstrip()]
    payload = {"tree": str(path), "inputs": inputs,
               "nodes": [{"name": n.name, "type": type(n).__name__, "children": [c.name for c in n.children]}
                         for n in root.iterate()]}
    if args.render:
        from executive.tree_render import render_tree
        payload["rendered"] = str(render_tree(root, args.render))
        lines.append(f"rendered {args.render}")
    _emit(args, payload, lines)
    return 0


def _csv(text: str, cast=str) -> list:
    try:
        return [cast(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CompservoError(f"cannot read the list '{text}'") from None


def cmd_eval(args) -> int:
    from executive.evaluation import run_sweep, summarise, write_outputs
    from executive.experiments import EPISODES, eval_bank, grid, multi_object_eval_bank, result_path, run_preset
    from executive.seeds import EVAL_BANK_SEED

    if args.preset:
        result = run_preset(args.preset, out=args.out, episodes=args.episodes or EPISODES, executor=args.executor,
                            workers=args.workers, address=args.address, realism=_realism(args),
                            videos=args.videos)
        points = result["points"]
        lines = [f"preset {args.preset} ({args.realism}): wrote {result_path(args.preset, _realism(args))}; "
                 f"`python bench/paper.py --tables` rebuilds docs/RESULTS.md and its figures"]
    else:
        if not (args.task and args.out):
            raise CompservoError("eval needs --task and --out (or --preset NAME)")
        if args.task not in TASKS:
            raise CompservoError(f"unknown task '{args.task}'; choose one of: {', '.join(TASKS)}")
        demos = _csv(args.demos, int)
        scene = _objects_scene(args.objects)
        if scene:
            from robots.sim.assets import SHAPES
            if len(demos) != 1:
                raise CompservoError("with --objects, --demos is one number: the demos of each shape")
            bank = args.bank or multi_object_eval_bank(args.task, args.robot, demos[0], _realism(args))
            demos = [demos[0] * len(SHAPES)]             # every shape's
        else:
            bank = args.bank or eval_bank(f"{args.task}_{args.robot}", args.task, args.robot, max(demos),
                                          EVAL_BANK_SEED, _realism(args))
        from executive.faults import parse_fault
        faults = tuple(parse_fault(f).spec() for f in args.fault)
        specs = grid(args.tree or [args.task], args.task, args.robot, bank, _csv(args.partitions, int), demos,
                     _csv(args.similarity), args.episodes or 10, args.seed, faults, realism=_realism(args),
                     scene=tuple(scene.items()))
        rows = run_sweep(specs, args.out, executor=args.executor, workers=args.workers, address=args.address,
                         videos=args.videos)
        points = summarise(rows)
        files = write_outputs(points, args.out, title=f"{args.task} on the {args.robot}")
        lines = [f"wrote {files['json']}, {files['csv']}, {files['png']}"]
    if args.preset == "e4":      # selection errors, not episodes
        for p in points:
            lines.append(f"  {p['name']}: position {p['position_ratio_to_random']:.2f}, yaw "
                         f"{p['yaw_ratio_to_random']:.2f} of random's median error")
        _emit(args, {"points": points}, lines)
        return 0
    for p in points:
        lines.append(f"  {p['label']}: {p['success_rate']:.0%} of {p['episodes']} {p['ci95']}")
    _emit(args, {"points": [{"label": p["label"], "success_rate": p["success_rate"], "episodes": p["episodes"]}
                            for p in points]}, lines)
    return 0


def cmd_bench_episode(args) -> int:
    from executive.benchmarks import bench_episode
    with _progress(args.episodes, "episodes") as bar:
        r = bench_episode(args.episodes, args.seed, args.robot, progress=bar, realism=_realism(args))
    lines = [f"shape-sort episode ({args.realism} world) on one core: median "
             f"{r['median_episode_wall_seconds_one_core']:.2f} s wall over "
             f"{r['episodes']} episodes ({r['success_rate']:.0%} succeeded)",
             "  share: " + ", ".join(f"{k} {v:.0%}" for k, v in r["shares"].items())]
    _emit(args, r, lines)
    return 0


def cmd_bench_selection(args) -> int:
    from executive.selection import bench_selection
    kwargs = {"encoder": args.encoder} if args.similarity == "vinn" and args.encoder else {}
    with _progress(args.queries, f"selection {args.similarity}") as bar:
        bar.unit = "query"
        res = bench_selection(args.task, args.robot, args.similarity, args.queries, seed=args.seed,
                              bank_dir=args.bank, similarity_kwargs=kwargs, progress=bar, realism=_realism(args))
    rows = res.pop("rows")
    if args.rows_out:
        Path(args.rows_out).write_text(json.dumps(_with_origin(res, rows, "rows"), indent=1))
    lines = [f"selection {args.task}/{args.robot} ({args.realism} world) with {res['similarity']} over "
             f"{args.queries} scenes "
             f"({res['demos']} demos):",
             f"  chosen: median {res['median_position_error_mm']:.1f} mm / {res['median_yaw_error_deg']:.1f} deg; "
             f"random: {res['random_median_position_error_mm']:.1f} mm / {res['random_median_yaw_error_deg']:.1f} deg "
             f"(ratios {res['position_ratio_to_random']:.2f} / {res['yaw_ratio_to_random']:.2f})"]
    _emit(args, res, lines)
    return 0


def cmd_bench_plan(args) -> int:
    from executive.selection import bench_plan
    with _progress(args.queries, "bench plan") as bar:
        bar.unit = "query"
        res = bench_plan(args.task, args.robot, queries=args.queries, synthetic=args.synthetic, progress=bar)
    big = next(k for k in res if k.startswith("replan_ms_") and not k.endswith("20x3"))
    lines = [f"edge build 20 demos x 3 parts: {res['edge_build_seconds_20x3']:.2f} s",
             f"replan 20 x 3: median {res['replan_ms_20x3']['median']:.1f} ms (95th {res['replan_ms_20x3']['p95']:.1f})",
             f"replan {big[len('replan_ms_'):]}: median {res[big]['median']:.1f} ms (95th {res[big]['p95']:.1f})"]
    _emit(args, res, lines)
    return 0


def cmd_train_encoder(args) -> int:
    from skills.vision.encoder_training import train_encoder
    path = train_encoder(args.bank, seed=args.seed, progress=True)
    _emit(args, {"bank": args.bank, "encoder": str(path)}, [f"trained encoder saved to {path}"])
    return 0


def _calibrate_cell(args) -> int:
    """calibrate --robot ur3-real: the board lies where --board-at says (to a few cm); the fit is written with --write."""
    import numpy as np

    from robots.calibration import CharucoBoard, calibrate_hand_eye, check_pose_count, write_calibration
    from robots.real.cell import load_cell
    from robots.real.drivers import connect_cell
    from robots.sim.calibration_board import board_on_table

    check_pose_count(args.poses)
    cell = load_cell(args.robot).with_host(args.host)
    board = CharucoBoard()
    x, y, *yaw = (float(v) for v in (args.board_at or ",".join(map(str, cell.arm.object_center))).split(","))
    robot = connect_cell(cell)
    try:
        robot.go_home()
        result = calibrate_hand_eye(robot, board, board_on_table(board, (x, y), np.deg2rad(yaw[0]) if yaw else 0.0),
                                    args.poses, args.seed)
        robot.go_home()
    finally:
        robot.close()
    found = result.to_json()
    lines = [f"hand-eye calibration of the {args.robot} at {cell.host}: {result.views_usable} of "
             f"{result.views_planned} views usable, reprojection rms {result.reprojection_rms_px:.3f} px",
             f"  T_tcp_cam: xyz {np.round(np.asarray(found['xyz']) * 1e3, 3).tolist()} mm, rpy "
             f"{np.round(np.rad2deg(found['rpy']), 4).tolist()} deg"]
    payload = {"robot": args.robot, "host": cell.host, "calibration": found}
    if args.write:
        payload["written"] = str(write_calibration(result, args.robot, about={"world": f"real cell {cell.host}"}))
        lines.append(f"wrote {payload['written']} (the cell reads it from now on)")
    _emit(args, payload, lines)
    return 0


def cmd_calibrate(args) -> int:
    import numpy as np
    from scipy.spatial.transform import Rotation

    from executive.provenance import provenance
    from robots.calibration import check_pose_count, write_calibration
    from robots.sim.calibration_board import calibrate_in_sim

    if args.robot in REAL_ROBOTS:
        return _calibrate_cell(args)
    if args.robot not in ROBOTS:
        raise CompservoError(f"unknown robot '{args.robot}'; choose one of: {', '.join(ROBOTS + REAL_ROBOTS)}")
    check_pose_count(args.poses)
    result, scores = calibrate_in_sim(args.robot, _realism(args), args.seed, args.poses)
    found = result.to_json()
    payload = {"robot": args.robot, "realism": args.realism, "seed": args.seed, **provenance(), "calibration": found,
               **scores}
    xyz_mm = np.asarray(found["xyz"]) * 1e3
    rpy_deg = np.rad2deg(Rotation.from_matrix(result.T_tcp_cam[:3, :3]).as_euler("xyz"))
    k = found["intrinsics"]
    lines = [f"hand-eye calibration of the {args.robot} ({args.realism} world, seed {args.seed}): "
             f"{result.views_usable} of {result.views_planned} views usable ({result.views_reached} reachable), "
             f"reprojection rms {result.reprojection_rms_px:.3f} px",
             f"  T_tcp_cam: xyz {np.round(xyz_mm, 3).tolist()} mm, rpy {np.round(rpy_deg, 4).tolist()} deg; "
             f"K fx {k['fx']:.2f} fy {k['fy']:.2f} cx {k['cx']:.2f} cy {k['cy']:.2f}",
             f"  against the simulator's true mount: {scores['position_error_mm']:.3f} mm, "
             f"{scores['rotation_error_deg']:.3f} deg (the nominal mount: "
             f"{scores['nominal_position_error_mm']:.3f} mm, {scores['nominal_rotation_error_deg']:.3f} deg)"]
    if args.write:
        path = write_calibration(result, args.robot, about={"world": f"simulator, realism {args.realism}",
                                                            "seed": args.seed, "commit": payload["commit"]})
        payload["written"] = str(path)
        lines.append(f"wrote {path}")
    _emit(args, payload, lines)
    return 0


def cmd_realism_show(args) -> int:
    from robots.sim.realism import load_profile
    prof = load_profile(args.profile)
    values = prof.values()
    lines = [f"realism profile {prof.name} ({prof.source}, key {prof.key()})", f"  {prof.description}"]
    payload = {"name": prof.name, "file": prof.source, "key": prof.key(), "description": prof.description,
               "sections": {}}
    for section, body in values.items():
        if body is None:
            lines.append(f"{section}: off (exact)")
            payload["sections"][section] = None
            continue
        lines.append(f"{section}:" + (f"    # {prof.sources[section]}" if section in prof.sources else ""))
        payload["sections"][section] = {}
        for key, value in body.items():
            src = prof.sources.get(f"{section}.{key}", "")
            payload["sections"][section][key] = {"value": value, "source": src}
            shown = list(value) if isinstance(value, tuple) else value
            lines.append(f"  {key} = {shown}" + (f"    # {src}" if src else ""))
    _emit(args, payload, lines)
    return 0


# --- parser -----------------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="compservo", description=__doc__.splitlines()[0])
    ap.add_argument("-v", "--verbose", action="store_true", help="log progress details to stderr")
    sub = ap.add_subparsers(dest="verb", required=True, metavar="VERB")

    def common(p, json_help="print one JSON object as the last line of stdout"):
        p.add_argument("--json", action="store_true", help=json_help)

    def world(p):
        p.add_argument("--realism", default=DEFAULT_PROFILE, metavar="PROFILE",
                       help=f"how imperfect the simulated cell is: {', '.join(PROFILES)} or a profile .yaml file "
                            f"(default: {DEFAULT_PROFILE}; see `compservo realism show NAME`)")

    def scene(p):
        p.add_argument("task", help=f"task scene: {' or '.join(TASKS)}")
        p.add_argument("--robot", default="iiwa", help=f"robot: {' or '.join(ROBOTS)} (default: iiwa)")
        p.add_argument("--seed", type=int, default=0, help="first scene seed (default: 0)")
        p.add_argument("--yaw-range", default="hard", choices=("easy", "hard"),
                       help="object yaw range: easy = +-pi/6, hard = +-pi/2 (default: hard)")
        p.add_argument("--target", default=None, help="target shape: trapeze, oval, semicircle or random "
                                                      "(default: trapeze)")
        world(p)

    p = sub.add_parser("record", help="record scripted-expert demonstrations into a bank",
                       description="Run the scripted expert on seeds SEED, SEED+1, ... and store every successful "
                                   "run as one HDF5 demo file; failed runs are counted, not stored.")
    scene(p)
    p.add_argument("--demos", type=int, default=10, help="successful demos to record (default: 10)")
    p.add_argument("--out", default=None, help="bank folder (default: $COMPSERVO_HOME/banks/PROFILE/TASK_ROBOT)")
    p.add_argument("--append", action="store_true", help="add to an existing bank")
    p.add_argument("--frame-images", action="store_true", help="store RGB-D + mask at every frame, not only at "
                                                                "keyframes (about 7 MB per demo)")
    common(p)
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("bank", help="inspect, validate or import into a demonstration bank")
    bsub = p.add_subparsers(dest="bank_verb", required=True, metavar="ACTION")
    q = bsub.add_parser("info", help="demos, robot, task, parts per partition, keyframes, size")
    q.add_argument("dir", help="bank folder")
    common(q)
    q.set_defaults(func=cmd_bank_info)
    q = bsub.add_parser("validate", help="check every demo file (schema, shapes, dtypes, finite values, masks)")
    q.add_argument("dir", help="bank folder")
    common(q)
    q.set_defaults(func=cmd_bank_validate)
    q = bsub.add_parser("import", help="add a recording made with the FlowControl tools to a bank",
                        description="Read a FlowControl / robot_io recording (frame_NNNNNN.npz, camera_info.npz, "
                                    "servo_keep.json, servo_mask.npz) as one demonstration and add it to BANK; "
                                    "bank.json records where it came from.")
    q.add_argument("dir", help="recording folder")
    q.add_argument("--out", required=True, metavar="BANK", help="bank folder (created if missing)")
    q.add_argument("--robot", default="ur3", help=f"robot: {' or '.join(ROBOTS)} (default: ur3)")
    q.add_argument("--task", default="shape_sort", help=f"task: {' or '.join(TASKS)} (default: shape_sort)")
    q.add_argument("--target-object", required=True, metavar="NAME",
                   help="the object the demonstration moves (the recording does not name it)")
    q.add_argument("--names", default=None, metavar="A,B,...",
                   help="keyframe names in frame order (default: the expert's when the count matches, "
                        "else keyframe_00, ...)")
    q.add_argument("--open-width", type=float, default=None, metavar="METRES",
                   help="fully open gripper width, for recordings without gripper widths (robot_io's UR3): "
                        "the commanded gripper is stored instead")
    q.add_argument("--control-rate-hz", type=float, default=30.0,
                   help="frames per second of the recording, which it does not store (default: 30, robot_io's rate)")
    common(q)
    q.set_defaults(func=cmd_bank_import)
    q = bsub.add_parser("mask", help="review a demo's keyframe masks, or fix one by hand or from depth",
                        description="Write a contact sheet of DEMO's keyframes with their masks (--sheet); replace "
                                    "one keyframe's mask by a PNG (--set KEYFRAME=MASK.png, non-zero = foreground); "
                                    "or take every mask again from depth (--from-depth).")
    q.add_argument("dir", help="bank folder")
    q.add_argument("--demo", required=True, metavar="ID", help="demo id, e.g. demo_0000")
    q.add_argument("--sheet", default=None, metavar="OUT.png", help="write the contact sheet here")
    q.add_argument("--set", default=None, metavar="KEYFRAME=MASK.png", help="replace that keyframe's mask")
    q.add_argument("--from-depth", action="store_true", help="take every keyframe's mask again from its depth")
    q.add_argument("--min-range", type=float, default=None, metavar="METRES",
                   help="with --from-depth: the camera's minimum depth range (a D435: 0.195)")
    common(q)
    q.set_defaults(func=cmd_bank_mask)

    p = sub.add_parser("expert", help="evaluate the scripted expert's success rate",
                       description="Run the scripted expert on EPISODES seeds and report its success rate.")
    scene(p)
    p.add_argument("--episodes", type=int, default=50, help="number of seeds (default: 50)")
    common(p)
    p.set_defaults(func=cmd_expert)

    p = sub.add_parser("servo-check", help="FlowControl-style test: servo back to a keyframe from random offsets",
                       description="Record one keyframe above the target shape, start the TCP from random offsets "
                                   "(up to +-4 cm per axis and +-15 deg yaw) and servo back to it from the wrist "
                                   "camera alone. Errors are against the keyframe's recorded TCP pose.")
    p.add_argument("--robot", default="iiwa", help=f"robot: {' or '.join(ROBOTS)} (default: iiwa)")
    p.add_argument("--trials", type=int, default=20, help="random starts (default: 20)")
    p.add_argument("--seed", type=int, default=0, help="scene and offset seed (default: 0)")
    p.add_argument("--flow", default="dis", help="flow backend: dis (default), raft (needs --raft-weights) or "
                                                 "oracle (exact flow from sim ground truth, an ablation)")
    p.add_argument("--raft-weights", default=None, help="local torchvision RAFT state_dict for --flow raft")
    p.add_argument("--mode", default="yaw", help="action mode: yaw (tool down, default) or 6dof")
    p.add_argument("--iterations", type=int, default=30, help="servo iterations per trial (default: 30)")
    p.add_argument("--trials-out", default=None, help="also write every trial's figures to this JSON file")
    world(p)
    common(p)
    p.set_defaults(func=cmd_servo_check)

    p = sub.add_parser("graph", help="build or load the demonstration graph, print it, plan a path",
                       description="Build (or load from the bank's edge cache) the demonstration graph of a bank, "
                                   "print it in skill layers with edge weights, and plan a path from a fresh live "
                                   "scene (optionally to a goal image).")
    p.add_argument("bank", help="bank folder")
    p.add_argument("--partition", type=int, default=3, help="parts per demo: 1, 2 or 3 (default: 3)")
    p.add_argument("--similarity", default="fs", help="fs (default), keypoints or vinn")
    p.add_argument("--encoder", default=None, help="vinn encoder file (default: BANK/encoder.pt)")
    p.add_argument("--goal", default=None, help="goal image: PNG (RGB) or .npz with rgb[, depth, K]")
    p.add_argument("--live-seed", type=int, default=0, help="scene seed of the live frame (default: 0)")
    p.add_argument("--combiner", default="product", help="path cost: product (default) or inverted_sum")
    p.add_argument("--render", default=None, help="write a picture of the graph and the path to this PNG")
    p.add_argument("--plan-out", default=None, help="write the plan as JSON to this file")
    common(p)
    p.set_defaults(func=cmd_graph)

    p = sub.add_parser("run", help="run one episode of a task tree",
                       description="Reset the task scene by seed and tick the tree until it succeeds, fails or "
                                   "runs out of ticks. Without --bank the default bank for the task and robot "
                                   "under $COMPSERVO_HOME is used (recorded first when missing).")
    p.add_argument("tree", help="tree file (trees/*.xml) or a shipped tree's name: shape_sort, pick_and_place, "
                                "flowcontrol, selection_1p")
    p.add_argument("--robot", default="iiwa", help=f"robot: {', '.join(ROBOTS + REAL_ROBOTS)} (default: iiwa; "
                                                   f"ur3-real: the real cell, with --host and --bank)")
    p.add_argument("--host", default=None, help="the real cell's UR controller (default: robots/data/ur3_real.yaml)")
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
                   help="inject a fault (repeatable): push@SECONDS:DX,DY[,DYAW_DEG] | push@partN:... | drop:P | holes:P[,RADIUS_PX]")
    p.add_argument("--max-ticks", type=int, default=DEFAULT_MAX_TICKS,
                   help=f"episode tick budget at the {1 / CONTROL_PERIOD_S:g} Hz control rate (default: {DEFAULT_MAX_TICKS})")
    p.add_argument("--objects", default=None, metavar="A,B[,C]",
                   help="put these shapes on the table, every one a target (trees such as sort_all); the default "
                        "bank then holds demos of each")
    p.add_argument("--video", default=None, metavar="OUT.mp4",
                   help="write the episode as a video: wrist view beside a third-person view, one frame per tick")
    p.add_argument("--gui", action="store_true", help="open the PyBullet GUI (needs a display)")
    p.add_argument("--show-tree", action="store_true", help="print the tree with statuses to stderr when it changes")
    world(p)
    common(p, "print the episode result as one JSON object on the last line")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("tree", help="show or render a tree file; write the node models file (Groot2, BT.CPP)")
    p.add_argument("tree", nargs="?", default=None, help="tree file (trees/*.xml) or a shipped tree's name")
    p.add_argument("--models", nargs="?", const="", default=None, metavar="OUT",
                   help="write the <TreeNodesModel> of every compservo node (default: trees/models/compservo_nodes.xml)")
    p.add_argument("--ascii", action="store_true", help="plain ASCII instead of unicode")
    p.add_argument("--render", default=None, metavar="OUT", help="write a drawing: out.png, out.svg or out.dot")
    common(p)
    p.set_defaults(func=cmd_tree)

    p = sub.add_parser("eval", help="evaluation sweeps and the paper's experiments (presets)",
                       description="Run episodes over trees x partitions x demos x similarities, appending each "
                                   "result to OUT/results.jsonl (a rerun resumes), then write summary.json, "
                                   "summary.csv and success.png. --preset runs one of the paper's experiments.")
    p.add_argument("--preset", default=None, choices=("e1", "e2", "e3", "e4", "faults"),
                   help="a paper experiment: writes docs/results/NAME.json and NAME.png")
    p.add_argument("--task", default=None, help=f"task: {' or '.join(TASKS)}")
    p.add_argument("--robot", default="iiwa", help=f"robot: {' or '.join(ROBOTS)} (default: iiwa)")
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
                   help="inject a fault in every episode (repeatable): push@SECONDS:DX,DY[,DYAW_DEG] | push@partN:... | drop:P | holes:P[,R]")
    p.add_argument("--objects", default=None, metavar="A,B[,C]",
                   help="put these shapes on the table, every one a target; the evaluation bank holds --demos "
                        "demos of each")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default: 2)")
    p.add_argument("--videos", type=int, default=0, metavar="K",
                   help="film the episodes and keep OUT/videos/POINT/seed_S.mp4 for the first K failures per point")
    p.add_argument("--executor", default="local", choices=("local", "ray"), help="local process pool or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray instance)")
    p.add_argument("--out", default=None, help="output folder (results.jsonl, summary.json/.csv, success.png)")
    world(p)
    common(p, "print success rate and count per point as one JSON object on the last line")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("teleop", help="record demonstrations by hand with a 3D mouse (SpaceMouse)")
    tsub = p.add_subparsers(dest="teleop_verb", required=True)
    q = tsub.add_parser("record", help="jog the TCP with the mouse, button 0 takes each keyframe; one demo per run",
                        description="Drive the TCP with a SpaceMouse (pyspacemouse) and press button 0 at each "
                                    "keyframe, in the order the scripted expert records them; the demo goes into "
                                    "the bank (default: the task's default bank). In the simulator --scripted "
                                    "moves the mouse for you (the expert's waypoints).")
    q.add_argument("task", help=f"task: {' or '.join(TASKS)}")
    q.add_argument("--robot", default="ur3-real", help=f"robot: {', '.join(ROBOTS + REAL_ROBOTS)} (default: ur3-real)")
    q.add_argument("--host", default=None, help="the real cell's UR controller (default: robots/data/ur3_real.yaml)")
    q.add_argument("--out", default=None, help="bank folder (default: the task's default bank)")
    q.add_argument("--target", default=None, help="the shape the demonstration moves (default in the simulator: trapeze)")
    q.add_argument("--seed", type=int, default=0, help="simulated scene seed (default: 0)")
    q.add_argument("--scripted", action="store_true", help="simulator only: a scripted hand moves the mouse")
    world(q)
    common(q)
    q.set_defaults(func=cmd_teleop)

    p = sub.add_parser("doctor", help="check a robot part by part (real cell: arm, gripper, camera, calibration)",
                       description="Connect to the robot's parts one by one and say what works; the first that "
                                   "does not is one line naming it, exit status 2.")
    p.add_argument("--robot", default="ur3-real", help=f"robot: {', '.join(ROBOTS + REAL_ROBOTS)} (default: ur3-real)")
    p.add_argument("--host", default=None, help="the real cell's UR controller (default: robots/data/ur3_real.yaml)")
    common(p)
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("calibrate", help="hand-eye calibration of the wrist camera from a ChArUco board (simulator "
                                         "or the real cell)",
                       description="Clear the robot's simulated cell, put a ChArUco board on the table, move through "
                                   "POSES views of it and fit the camera mount T_tcp_cam (and the intrinsics); "
                                   "print it with its error against the simulator's true mount, and the nominal "
                                   "mount's error beside it.")
    p.add_argument("--robot", default="ur3", help=f"robot: {', '.join(ROBOTS + REAL_ROBOTS)} (default: ur3; "
                                                  f"ur3-real: the real cell, with --host and --board-at)")
    p.add_argument("--poses", type=int, default=DEFAULT_POSES, help=f"viewpoints (default: {DEFAULT_POSES})")
    p.add_argument("--host", default=None, help="ur3-real: the UR controller (default: robots/data/ur3_real.yaml)")
    p.add_argument("--board-at", default=None, metavar="X,Y[,YAW_DEG]",
                   help="ur3-real: where the ChArUco board lies in the base frame, to a few cm (default: the "
                        "workspace's object centre)")
    p.add_argument("--seed", type=int, default=0, help="scene and viewpoint seed (default: 0)")
    p.add_argument("--write", action="store_true",
                   help="write the result to $COMPSERVO_HOME/calibration/ROBOT.yaml (not the shipped robot data)")
    world(p)
    common(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("realism", help="show a realism profile (the simulated cell's imperfections) with its sources")
    rsub = p.add_subparsers(dest="realism_verb", required=True, metavar="WHAT")
    q = rsub.add_parser("show", help="print a profile's values, each with the source its file names")
    q.add_argument("profile", help=f"{', '.join(PROFILES)} or a profile .yaml file")
    common(q)
    q.set_defaults(func=cmd_realism_show)

    p = sub.add_parser("train-encoder", help="train the VINN-style encoder on a bank's own frames (CPU)")
    p.add_argument("bank", help="bank folder; the encoder is saved beside its demos")
    p.add_argument("--seed", type=int, default=0)
    common(p)
    p.set_defaults(func=cmd_train_encoder)

    p = sub.add_parser("bench", help="speed and selection figures")
    bsub = p.add_subparsers(dest="bench_verb", required=True, metavar="WHAT")
    q = bsub.add_parser("selection", help="demo chosen for the first part vs the live scene, against random")
    q.add_argument("--task", default="shape_sort")
    q.add_argument("--robot", default="iiwa")
    q.add_argument("--similarity", default="fs", help="fs, keypoints or vinn")
    q.add_argument("--encoder", default=None, help="vinn encoder file")
    q.add_argument("--queries", type=int, default=40)
    q.add_argument("--seed", type=int, default=5000, help="first query scene seed (default: 5000)")
    q.add_argument("--bank", default=None, help="bank folder (default: 20 demos recorded on first use)")
    q.add_argument("--rows-out", default=None, help="write every query's figures to this JSON file")
    world(q)
    common(q)
    q.set_defaults(func=cmd_bench_selection)
    q = bsub.add_parser("plan", help="replan latency (20 demos x 3 parts; 1000 synthetic demos) and edge build time")
    q.add_argument("--task", default="shape_sort")
    q.add_argument("--robot", default="iiwa")
    q.add_argument("--queries", type=int, default=20)
    q.add_argument("--synthetic", type=int, default=1000)
    common(q)
    q.set_defaults(func=cmd_bench_plan)
    q = bsub.add_parser("episode", help="median shape-sort episode wall time on one core, and where it goes")
    q.add_argument("--episodes", type=int, default=5)
    q.add_argument("--seed", type=int, default=1000)
    q.add_argument("--robot", default="iiwa")
    world(q)
    common(q)
    q.set_defaults(func=cmd_bench_episode)
    q = bsub.add_parser("realism", help="servo check with one realism factor scaled at a time (depth noise, "
                                        "lighting, camera re-mount, distractors)")
    q.add_argument("--robot", default="iiwa", help="robot (default: iiwa)")
    q.add_argument("--trials", type=int, default=10, help="servo-check trials per level (default: 10)")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--out", default=None, help="result file (default: docs/results/realism.json, and .png beside)")
    world(q)
    common(q)
    q.set_defaults(func=cmd_bench_realism)
    q = bsub.add_parser("servo", help="time per servo step: flow, fit, IK + smoothing, render, physics")
    q.add_argument("--robot", default="iiwa", help="robot (default: iiwa)")
    q.add_argument("--trials", type=int, default=10, help="servo runs per preset (default: 10)")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--preset", default="all", help="DIS preset: ultrafast, fast, medium or all (default)")
    common(q)
    q.set_defaults(func=cmd_bench_servo)
    return ap


def _check_counts(args) -> None:
    for name in ("demos", "episodes", "trials", "iterations", "queries", "synthetic", "max_ticks", "workers", "poses"):
        v = getattr(args, name, None)
        if isinstance(v, int) and v < 1:
            raise CompservoError(f"--{name} must be at least 1, got {v}")


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        _check_counts(args)
        return args.func(args)
    except CompservoError as e:
        print(f"compservo: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("compservo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
