"""GoalReached on development scenes: does "the shape lies on the table as the demos start" separate a shape
still on the table from one that is done (sorted, or placed on the surface), from the home view?

    python bench/goal_reached.py [--task shape_sort|pick_and_place] [--scenes 40] [--first-seed 7200]
                                 [--robot iiwa] [--threshold T] [--similarity keypoints|objects|fs|vinn]
                                 [--realism realistic|plain|harsh]

Each scene is a scene of the task in the world of --realism (default realistic), with the trapeze and the oval on
the table and the robot at home. In every scene one of the two (alternating) is made done, as a done shape ends:
put into its hole in the sorter, or on its spot of the surface (simulator truth sets up the scene; the condition never reads it). GoalReached(goal=
bank:SHAPE:start) is asked for both shapes: it should fail for the done one and succeed for the one still on the
table. The goals are the task's default multi-object bank's demos ($COMPSERVO_HOME, recorded on first use under the
profile). Writes docs/results/goal_reached.json (shape sort, realistic, keypoints), with _pick_and_place, _PROFILE
and _SIMILARITY added for another task, world or measure: every score, the accuracy at the
threshold (default: GoalReached's), the score ranges of both classes, the commit.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
from py_trees.common import Status

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from executive.context import build_context, open_bank  # noqa: E402
from executive.evaluation.banks import default_bank  # noqa: E402
from executive.evaluation.benchmarks import single_thread  # noqa: E402
from executive.evaluation.provenance import machine, provenance  # noqa: E402
from robots.atomic import write_text_atomic  # noqa: E402
from executive.evaluation.seeds import check  # noqa: E402
from executive.nodes.conditions import GOAL_REACHED_THRESHOLD, GoalReached  # noqa: E402
from executive.testing import prepare_node  # noqa: E402
from robots.sim.tasks import make_env  # noqa: E402

OBJECTS = ("trapeze", "oval")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="shape_sort", choices=("shape_sort", "pick_and_place"))
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--first-seed", type=int, default=7200)
    ap.add_argument("--robot", default="iiwa")
    ap.add_argument("--threshold", type=float, default=GOAL_REACHED_THRESHOLD)
    ap.add_argument("--similarity", default="keypoints",
                    help="GoalReached's measure: keypoints (default), objects, fs, vinn")
    ap.add_argument("--realism", default="realistic", help="the world's profile (default realistic)")
    ap.add_argument("--out", default=None,
                    help="default: docs/results/goal_reached[_pick_and_place][_PROFILE][_SIMILARITY].json")
    args = ap.parse_args()
    suffix = "".join(f"_{v}" for v, default in ((args.task, "shape_sort"), (args.realism, "realistic"),
                                                  (args.similarity, "keypoints")) if v != default)
    out_path = args.out or f"docs/results/goal_reached{suffix}.json"
    check(args.first_seed, "development")
    check(args.first_seed + args.scenes - 1, "development")
    bank_dir = default_bank(args.task, args.robot, every_shape=True, realism=args.realism)
    demos = open_bank(bank_dir, args.task, args.robot)
    spots = {"place_spots": True} if args.task == "pick_and_place" else {}
    rows = []
    with single_thread():
        for i in range(args.scenes):
            seed = args.first_seed + i
            env = make_env(args.task, args.robot, objects=OBJECTS, target_object="all", realism=args.realism,
                           **spots)
            try:
                env.reset(seed=seed)
                done_shape = OBJECTS[i % 2]
                (env.drop_into_hole if args.task == "shape_sort" else env.put_on_spot)(done_shape)
                ctx = build_context(env.robot, demos, bank_dir, args.task)
                for shape in OBJECTS:
                    node = prepare_node(GoalReached, ctx, goal=f"bank:{shape}:start", similarity=args.similarity,
                                        threshold=args.threshold)
                    node.tick_once()
                    score = node.get_last_output("score")
                    rows.append({"seed": seed, "shape": shape, "on_table": shape != done_shape,
                                 "score": round(score, 4), "reached": node.status is Status.SUCCESS})
                    print(seed, shape, "on table" if shape != done_shape else "done", round(score, 3), flush=True)
            finally:
                env.close()
    on = [r["score"] for r in rows if r["on_table"]]
    off = [r["score"] for r in rows if not r["on_table"]]
    correct = sum(r["reached"] == r["on_table"] for r in rows)
    out = {"machine": machine(), **provenance(), "task": args.task, "robot": args.robot, "realism": args.realism,
           "similarity": args.similarity,
           "first_seed": args.first_seed, "scenes": args.scenes, "threshold": args.threshold,
           "accuracy": round(correct / len(rows), 4), "checks": len(rows), "correct": correct,
           "on_table_scores": {"min": min(on), "median": float(np.median(on)), "max": max(on)},
           "sorted_scores": {"min": min(off), "median": float(np.median(off)), "max": max(off)},
           "rows": rows}
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(Path(out_path), json.dumps(out, indent=1))
    print(f"accuracy {correct}/{len(rows)} at threshold {args.threshold}; on the table {out['on_table_scores']}, "
          f"done {out['sorted_scores']}; wrote {out_path}")


if __name__ == "__main__":
    main()
