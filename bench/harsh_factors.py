"""What each factor of the harsh world costs: episodes under `harsh` and under `harsh` with one factor put back to its
`realistic` value, before and after a change of the skills.

    python bench/harsh_factors.py run --label before|after [--seeds 10] [--first-seed 8800] [--robots iiwa,ur3]
                                      [--trees shape_sort,flowcontrol] [--factors all] [--out FILE] [--resume]
    python bench/harsh_factors.py report [--out FILE]      # the plot beside FILE and a Markdown table on stdout

Every world runs the same development seeds on both robots; each world records its own default banks on first use
(10 demos, expert seeds 0-9, under $COMPSERVO_HOME), so the demos see the world the episodes see. `run` adds its
label's result (with the commit that produced it) to --out (default docs/results/harsh_factors.json) after every
point, keeping the other labels; --resume goes on with a run that stopped. Run it from another checkout (the script
copied there) to measure that checkout's skills.
"""
import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from executive.evaluation.benchmarks import single_thread  # noqa: E402
from executive.evaluation.episode import EpisodeConfig, run_episode  # noqa: E402
from executive.evaluation.provenance import RESULTS_DIR, machine, provenance  # noqa: E402
from executive.evaluation.stats import wilson_ci  # noqa: E402
from robots.atomic import write_atomic, write_text_atomic  # noqa: E402
from robots.sim.profiles import load_profile  # noqa: E402

# factor: the (section, key) pairs that take realistic's value in that world.
FACTORS = {
    "plain objects": [("scene", "objects")],
    "plain table": [("scene", "table"), ("scene", "table_colour_jitter")],
    "distractors": [("scene", "distractors")],
    "light and gain": [("lighting", None), ("colour", "gain"), ("colour", "exposure"), ("colour", "white_balance")],
    "re-mount": [("calibration", "remount_translation_mm"), ("calibration", "remount_rotation_deg")],
    "fixture jitter": [("scene", "fixture_position_jitter_m"), ("scene", "fixture_yaw_jitter_deg")],
}
TREES = ("shape_sort", "flowcontrol")


def world(factor: str | None):
    """`harsh`, or `harsh` with `factor` at realistic's value (named harsh-<factor>: its banks get their own folder)."""
    harsh = load_profile("harsh")
    if factor is None:
        return harsh
    real = load_profile("realistic")
    p = harsh
    for section, key in FACTORS[factor]:
        if key is None:
            p = dataclasses.replace(p, **{section: getattr(real, section)})
        else:
            body = dataclasses.replace(getattr(p, section), **{key: getattr(getattr(real, section), key)})
            p = dataclasses.replace(p, **{section: body})
    return dataclasses.replace(p, name="harsh-" + factor.replace(" ", "-"), source="")


def run(args) -> None:
    factors = list(FACTORS) if args.factors == "all" else args.factors.split(",")
    worlds = [("none", world(None))] + [(f, world(f)) for f in factors]
    out = Path(args.out)
    data = json.loads(out.read_text()) if out.exists() else {}
    data["factors"] = {f: [f"{s}.{k}" if k else s for s, k in keys] for f, keys in FACTORS.items()}
    entry = {**provenance(), "machine": machine(), "first_seed": args.first_seed, "seeds": args.seeds, "points": []}
    old = data.setdefault("runs", {}).get(args.label)
    if args.resume and old is not None:
        if (old["commit"], old["first_seed"], old["seeds"]) != (entry["commit"], args.first_seed, args.seeds):
            sys.exit(f"--resume: {args.label} in {out} was run at {old['commit'][:7]} on seeds "
                     f"{old['first_seed']}+{old['seeds']}, not at this commit and seeds")
        entry = old
    data["runs"][args.label] = entry
    done = {(p["robot"], p["restored"], p["tree"]) for p in entry["points"]}
    with single_thread():
        for robot in args.robots.split(","):
            for label, profile in worlds:
                for tree in args.trees.split(","):
                    if (robot, label, tree) in done:
                        continue
                    rows = []
                    for s in range(args.first_seed, args.first_seed + args.seeds):
                        r = run_episode(EpisodeConfig(tree, robot=robot, seed=s, realism=profile))
                        rows.append({"seed": s, "success": r["success"], "ticks": r["ticks"],
                                     "wall_seconds": r["wall_seconds"], "failure_reason": r["failure_reason"]})
                        print(args.label, robot, label, tree, s, r["success"], r["wall_seconds"],
                              r["failure_reason"][:100], flush=True)
                    wins = sum(x["success"] for x in rows)
                    entry["points"].append({"robot": robot, "restored": label, "world": profile.name,
                                            "key": profile.key(), "tree": tree, "episodes": len(rows),
                                            "successes": wins, "success_rate": wins / len(rows),
                                            "success_ci95": wilson_ci(wins, len(rows)), "rows": rows})
                    print(f"== {args.label} {robot} {label} {tree}: {wins}/{len(rows)}", flush=True)
                    out.parent.mkdir(parents=True, exist_ok=True)     # after every point: a long run can stop
                    write_text_atomic(out, json.dumps(data, indent=1))


def report(args) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    data = json.loads(Path(args.out).read_text())
    runs = data["runs"]
    order = ("before", "partway", "after")               # the file's runs in the order the work went
    labels = [k for k in order if k in runs] + [k for k in runs if k not in order]
    restored = ["none"] + list(data["factors"])
    pts = {(lab, p["robot"], p["tree"], p["restored"]): p for lab in labels for p in runs[lab]["points"]}
    trees = list(TREES) + sorted({p["tree"] for lab in labels for p in runs[lab]["points"]} - set(TREES))
    panels = sorted({(p["robot"], p["tree"]) for lab in labels for p in runs[lab]["points"]},
                    key=lambda rt: (rt[0], trees.index(rt[1])))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), sharey=True, squeeze=False)
    width = 0.8 / len(labels)
    for ax, (robot, tree) in zip(axes[0], panels):
        x = np.arange(len(restored))
        for i, lab in enumerate(labels):
            got = [pts.get((lab, robot, tree, f)) for f in restored]
            rate = [p["success_rate"] if p else np.nan for p in got]
            lo = [p["success_rate"] - p["success_ci95"][0] if p else 0 for p in got]
            hi = [p["success_ci95"][1] - p["success_rate"] if p else 0 for p in got]
            ax.bar(x + (i - (len(labels) - 1) / 2) * width, rate, width, yerr=[lo, hi], capsize=2,
                   label=f"{lab} ({runs[lab]['commit'][:7]})")
        ax.set_xticks(x, ["harsh"] + [f"+ realistic\n{f}" for f in restored[1:]], fontsize=6.5, rotation=45,
                      ha="right")
        ax.set_title(f"{tree}, {robot}", fontsize=10)
        ax.set_ylim(0, 1.05)
    axes[0][0].set_ylabel("success rate (95 % interval)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("harsh, and harsh with one factor put back to realistic", fontsize=10)
    fig.tight_layout()
    png = Path(args.out).with_suffix(".png")
    write_atomic(png, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    head = "| world | " + " | ".join(f"{t} {r} {lab}" for r, t in panels for lab in labels) + " |"
    print(head)
    print("|" + "---|" * (1 + len(panels) * len(labels)))
    for f in restored:
        cells = []
        for robot, tree in panels:
            for lab in labels:
                p = pts.get((lab, robot, tree, f))
                cells.append(f"{p['successes']}/{p['episodes']}" if p else "–")
        print(f"| {'harsh' if f == 'none' else 'harsh, realistic ' + f} | " + " | ".join(cells) + " |")
    print(f"\nwrote {png}", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    r = sub.add_parser("run")
    r.add_argument("--label", required=True, help="the name of this run in the file, e.g. before or after")
    r.add_argument("--seeds", type=int, default=10)
    r.add_argument("--first-seed", type=int, default=8800)
    r.add_argument("--robots", default="iiwa,ur3")
    r.add_argument("--trees", default=",".join(TREES))
    r.add_argument("--factors", default="all", help=f"comma list of: {', '.join(FACTORS)} (default: all)")
    r.add_argument("--out", default=str(RESULTS_DIR / "harsh_factors.json"))
    r.add_argument("--resume", action="store_true", help="keep the label's points already in --out (same commit "
                                                          "and seeds) and run the rest")
    q = sub.add_parser("report")
    q.add_argument("--out", default=str(RESULTS_DIR / "harsh_factors.json"))
    args = ap.parse_args()
    run(args) if args.verb == "run" else report(args)


if __name__ == "__main__":
    main()
