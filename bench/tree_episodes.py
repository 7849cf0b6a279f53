"""Episodes of the shipped trees on the default banks: success over fresh seeds, per tree and robot.

    python bench/tree_episodes.py [--seeds 10] [--first-seed 8000] [--robots iiwa,ur3] [--realism realistic,...]
                                  [--search exhaustive|tracking]

Runs `compservo run TREE --robot R --seed S --realism P` (in-process) for every shipped task tree, robot, realism
profile and seed, on the default banks under $COMPSERVO_HOME (10 demos, expert seeds 0-9, recorded on first use
under the profile; the seeds here start at 8000, far from anything used during development). The trees for
several objects (`--trees sort_all,pick_and_place_two`) run with the trapeze and the oval on the table, as
`--objects trapeze,oval` does, on the banks of every shape. Writes --out (default docs/results/tree_episodes.json):
success rate with its Wilson 95 % interval, stage rates, median ticks, sim and wall seconds per (tree, robot,
profile), every episode's summary row (with the outcome per object), and the commit that produced it.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from executive.evaluation.benchmarks import single_thread  # noqa: E402
from executive.evaluation.episode import EpisodeConfig, run_episode  # noqa: E402
from executive.evaluation.provenance import machine, provenance  # noqa: E402
from executive.evaluation.stages import STAGES  # noqa: E402
from executive.evaluation.stats import wilson_ci  # noqa: E402
from robots.atomic import write_text_atomic  # noqa: E402
from skills.servoing.alignment import SEARCH_MODES, AlignmentConfig  # noqa: E402

TREES = ("shape_sort", "pick_and_place", "flowcontrol", "selection_1p")
# Trees for several objects, and the shapes put on the table for them (their default banks hold every shape).
OBJECTS = {"sort_all": ("trapeze", "oval"), "pick_and_place_two": ("trapeze", "oval")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=8000)
    ap.add_argument("--robots", default="iiwa,ur3")
    ap.add_argument("--trees", default=",".join(TREES))
    ap.add_argument("--realism", default="realistic", help="comma list of realism profiles (default: realistic)")
    ap.add_argument("--out", default="docs/results/tree_episodes.json")
    ap.add_argument("--search", default=AlignmentConfig.search, choices=SEARCH_MODES,
                    help=f"the alignment's prior search (default: {AlignmentConfig.search})")
    args = ap.parse_args()
    out = {"machine": machine(), **provenance(), "first_seed": args.first_seed, "seeds": args.seeds,
           "search": args.search, "configs": []}
    alignment = {} if args.search == AlignmentConfig.search else {"search": args.search}
    with single_thread():
        for tree, robot, realism in ((t, r, p) for p in args.realism.split(",") for t in args.trees.split(",")
                                     for r in args.robots.split(",")):
            rows = []
            for s in range(args.first_seed, args.first_seed + args.seeds):
                scene = {"objects": OBJECTS[tree], "target_object": "all"} if tree in OBJECTS else {}
                r = run_episode(EpisodeConfig(tree, robot=robot, seed=s, realism=realism, scene=scene,
                                              alignment=alignment))
                rows.append({k: r[k] for k in ("seed", "success", "objects", "stages", "ticks", "sim_seconds",
                                               "wall_seconds", "failure_reason")}
                            | {"replans": len(r["plans"]) - 1,
                               "failed_parts": sum(e["event"] == "part_failed" for e in r["parts"])})
                print(tree, robot, realism, s, r["success"], r["ticks"], r["wall_seconds"],
                      r["failure_reason"][:120], flush=True)
            med = lambda k: float(np.median([x[k] for x in rows]))  # noqa: E731
            wins = sum(x["success"] for x in rows)
            out["configs"].append({
                "tree": tree, "robot": robot, "realism": realism, "objects": list(OBJECTS.get(tree, ())),
                "episodes": len(rows),
                "success_rate": wins / len(rows), "success_ci95": wilson_ci(wins, len(rows)),
                "stage_rates": {k: float(np.mean([x["stages"][k] for x in rows]))
                                for k in STAGES},
                "median_ticks": med("ticks"), "median_sim_seconds": med("sim_seconds"),
                "median_wall_seconds_one_core": med("wall_seconds"), "rows": rows})
            c = out["configs"][-1]
            print(f"== {tree} {robot} {realism}: {c['success_rate']:.0%} success {c['success_ci95']}, median wall "
                  f"{c['median_wall_seconds_one_core']:.1f} s", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(Path(args.out), json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
