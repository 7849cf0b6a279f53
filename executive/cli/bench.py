"""`compservo bench`: speed and selection figures (selection, plan, episode, realism, servo)."""
from __future__ import annotations

import json
from pathlib import Path

from executive.cli.common import add_robot, add_search, add_world, checked_realism, emit, progress, verb, write_rows
from executive.evaluation.benchmarks import (DIS_PRESETS, REALISM_FACTORS, bench_episode, bench_realism, bench_servo,
                                             bench_watch, plot_realism)
from executive.evaluation.provenance import RESULTS_DIR
from executive.evaluation.seeds import SELECTION_BENCH_QUERY_SEED
from executive.evaluation.selection import bench_plan, bench_selection
from robots.atomic import write_text_atomic
from robots.errors import CompservoError


def register(sub) -> None:
    """Add this module's verbs to the `compservo` parser."""
    p = sub.add_parser("bench", help="speed and selection figures")
    bsub = p.add_subparsers(dest="bench_verb", required=True, metavar="WHAT")
    q = verb(bsub, "selection", cmd_bench_selection,
             help="demo chosen for the first part vs the live scene, against random")
    q.add_argument("--task", default="shape_sort")
    add_robot(q)
    q.add_argument("--similarity", default="fs", help="fs, keypoints or vinn")
    q.add_argument("--encoder", default=None, help="vinn encoder file")
    q.add_argument("--queries", type=int, default=40)
    q.add_argument("--seed", type=int, default=SELECTION_BENCH_QUERY_SEED,
                   help=f"first query scene seed (default: {SELECTION_BENCH_QUERY_SEED})")
    q.add_argument("--bank", default=None, help="bank folder (default: 20 demos recorded on first use)")
    q.add_argument("--rows-out", default=None, help="write every query's figures to this JSON file")
    add_world(q)
    q = verb(bsub, "plan", cmd_bench_plan,
             help="replan latency (20 demos x 3 parts; 1000 synthetic demos) and edge build time")
    q.add_argument("--task", default="shape_sort")
    add_robot(q)
    q.add_argument("--queries", type=int, default=20)
    q.add_argument("--synthetic", type=int, default=1000)
    q = verb(bsub, "episode", cmd_bench_episode,
             help="median shape-sort episode wall time on one core, and where it goes")
    q.add_argument("--episodes", type=int, default=5)
    q.add_argument("--seed", type=int, default=1000)
    q.add_argument("--view", action="store_true",
                   help="instead: what watching costs a tick (Groot2 monitor, .btlog and the page, one client): "
                        "writes docs/results/bench_watch.json (or --out)")
    q.add_argument("--out", default=None, help="with --view: the result file (default docs/results/bench_watch.json)")
    add_robot(q)
    add_world(q)
    q = verb(bsub, "realism", cmd_bench_realism,
             help="servo check with one realism factor scaled at a time (depth noise, lighting, camera re-mount, "
                  "distractors)")
    add_robot(q)
    q.add_argument("--trials", type=int, default=10, help="servo-check trials per level (default: 10)")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--out", default=None, help="result file (default: docs/results/realism.json, and .png beside)")
    add_world(q)
    q = verb(bsub, "servo", cmd_bench_servo,
             help="time per servo step: flow, fit, IK + smoothing, render, physics")
    add_robot(q)
    q.add_argument("--trials", type=int, default=10, help="servo runs per preset (default: 10)")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--preset", default="all", help="DIS preset: ultrafast, fast, medium or all (default)")
    q.add_argument("--episodes", type=int, default=5,
                   help="also time every servo step of this many shape-sort episodes (default: 5; 0: none)")
    q.add_argument("--episode-seed", type=int, default=1000, help="their first scene seed (default: 1000)")
    add_search(q)


def cmd_bench_selection(args) -> int:
    kwargs = {"encoder": args.encoder} if args.similarity == "vinn" and args.encoder else {}
    with progress(args.queries, f"selection {args.similarity}") as bar:
        bar.unit = "query"
        res = bench_selection(args.task, args.robot, args.similarity, args.queries, seed=args.seed,
                              bank_dir=args.bank, similarity_kwargs=kwargs, progress=bar, realism=checked_realism(args))
    write_rows(args.rows_out, res, res.pop("rows"), "rows")
    lines = [f"selection {args.task}/{args.robot} ({args.realism} world) with {res['similarity']} over "
             f"{args.queries} scenes "
             f"({res['demos']} demos):",
             f"  chosen: median {res['median_position_error_mm']:.1f} mm / {res['median_yaw_error_deg']:.1f} deg; "
             f"random: {res['random_median_position_error_mm']:.1f} mm / {res['random_median_yaw_error_deg']:.1f} deg "
             f"(ratios {res['position_ratio_to_random']:.2f} / {res['yaw_ratio_to_random']:.2f})"]
    emit(args, res, lines)
    return 0


def cmd_bench_plan(args) -> int:
    with progress(args.queries, "bench plan") as bar:
        bar.unit = "query"
        res = bench_plan(args.task, args.robot, queries=args.queries, synthetic=args.synthetic, progress=bar)
    big = next(k for k in res if k.startswith("replan_ms_") and not k.endswith("20x3"))
    lines = [f"edge build 20 demos x 3 parts: {res['edge_build_seconds_20x3']:.2f} s",
             f"replan 20 x 3: median {res['replan_ms_20x3']['median']:.1f} ms (95th {res['replan_ms_20x3']['p95']:.1f})",
             f"replan {big[len('replan_ms_'):]}: median {res[big]['median']:.1f} ms (95th {res[big]['p95']:.1f})"]
    emit(args, res, lines)
    return 0


def cmd_bench_episode(args) -> int:
    if args.view:
        return _bench_watch(args)
    with progress(args.episodes, "episodes") as bar:
        r = bench_episode(args.episodes, args.seed, args.robot, progress=bar, realism=checked_realism(args))
    lines = [f"shape-sort episode ({args.realism} world) on one core: median "
             f"{r['median_episode_wall_seconds_one_core']:.2f} s wall over "
             f"{r['episodes']} episodes ({r['success_rate']:.0%} succeeded)",
             "  share of the whole episode (setup and reset included): "
             + ", ".join(f"{k} {v:.0%}" for k, v in r["shares"].items())]
    emit(args, r, lines)
    return 0


def _bench_watch(args) -> int:
    with progress(args.episodes, "episodes (plain and watched)") as bar:
        r = bench_watch(args.episodes, args.seed, args.robot, progress=bar, realism=checked_realism(args))
    out = Path(args.out) if args.out else RESULTS_DIR / "bench_watch.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(r, indent=1))
    w = r["watch_ms_per_tick"]
    lines = [f"watching a shape-sort episode ({args.realism} world, {r['ticks']} ticks of {r['episodes']} episodes): "
             f"median {w['median']:.3f} ms per tick (95th {w['p95']:.3f}, max {w['max']:.2f}); a tick takes "
             f"{r['tick_wall_ms_median_plain']:.1f} ms plain, {r['tick_wall_ms_median_watched']:.1f} ms watched; "
             f"same episodes: {'yes' if r['same_episodes'] else 'NO'}; wrote {out}"]
    emit(args, r, lines)
    return 0


def cmd_bench_realism(args) -> int:
    levels = sum(len(v[0]) for v in REALISM_FACTORS.values())
    with progress(levels, f"bench realism {args.robot}") as bar:
        bar.unit = "level"
        res = bench_realism(args.robot, args.trials, args.seed, checked_realism(args), progress=bar)
    out = Path(args.out) if args.out else RESULTS_DIR / "realism.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(res, indent=1))
    plot_realism(res, out.with_suffix(".png"))
    lines = [f"servo check around the {res['base_profile']} profile ({args.robot}, {args.trials} trials per level); "
             f"wrote {out} and {out.with_suffix('.png')}"]
    lines += [f"  {r['factor']} {r['level']}: converged {r['converged_rate']:.0%}, median "
              f"{r['median_position_error_mm']:.2f} mm / {r['median_yaw_error_deg']:.2f} deg" for r in res["rows"]]
    emit(args, res, lines)
    return 0


def cmd_bench_servo(args) -> int:
    presets = DIS_PRESETS if args.preset == "all" else (args.preset,)
    if args.episodes < 0:
        raise CompservoError(f"--episodes must be >= 0, got {args.episodes}")
    with progress(args.trials * len(presets) + args.episodes, f"bench servo {args.robot}") as bar:
        bar.unit = "run"
        res = bench_servo(args.robot, trials=args.trials, seed=args.seed, presets=presets, progress=bar,
                          episodes=args.episodes, episode_seed=args.episode_seed, search=args.search)
    lines = [f"servo step at {res['image']} on one thread, {res['machine']['cpu']} ({res['robot']}, {res['search']} "
             f"search), from far starts (±4 cm, ±15°):"]
    for name, r in res["presets"].items():
        if "compute" not in r:          # no trial's first alignment succeeded: nothing was timed
            lines.append(f"  {name}: no servo step aligned in {args.trials} trial(s)")
            continue
        parts = ", ".join(f"{k} {r[k]['median_ms']:.1f}" for k in ("flow", "fit", "prior", "ik", "smoothing")
                          if k in r)
        near = r.get("compute_near", {}).get("median_ms", float("nan"))
        far = r.get("compute_far", {}).get("median_ms", float("nan"))
        lines.append(f"  {name}: compute median {r['compute']['median_ms']:.1f} ms (95th {r['compute']['p95_ms']:.1f}; "
                     f"near steps {near:.1f}, far steps {far:.1f}) "
                     f"= {parts}; render {r['render']['median_ms']:.1f}, physics {r['physics']['median_ms']:.1f} ms; "
                     f"{r['steps']} steps, {r['steps_with_prior']} needed a prior")
    if "episodes" in res:
        e = res["episodes"]
        c = e["compute"]
        lines.append(f"the servo steps of {e['episodes']} {e['tree']} episode(s) ({e['realism']}, {e['flow']}, "
                     f"{e['successes']} succeeded): "
                     + (f"compute median {c['median_ms']:.1f} ms (95th {c['p95_ms']:.1f}) over {c['n']} steps" if c
                        else "no servo step"))
        for kind, k in e["by_prior"].items():
            lines.append(f"  prior {kind}: {k['n']} steps, median {k['median_ms']:.1f} ms (95th {k['p95_ms']:.1f})")
    emit(args, res, lines)
    return 0
