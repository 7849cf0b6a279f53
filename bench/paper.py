"""The paper's experiments: run the presets in their worlds, then rebuild docs/RESULTS.md and its figures.

    python bench/paper.py [--presets e1,e2,e3,e4,faults] [--worlds ideal,realistic] [--episodes 20] [--workers 2]
                          [--search exhaustive|tracking]
    python bench/paper.py --tables [--allow-mixed-commits]

Each preset runs under each of its worlds (e1 and e4: ideal, realistic, plain, harsh; the others: ideal,
realistic; --worlds restricts them), resumes from $COMPSERVO_HOME/eval/NAME_WORLD/results.jsonl and writes
docs/results/NAME_WORLD.json (see executive/evaluation/presets.py for what each one runs). --tables only rebuilds
docs/RESULTS.md and docs/results/*.png from those files (executive/evaluation/report.py), refusing files from different
commits unless --allow-mixed-commits. --search sets every arm's alignment search (AlignmentConfig.search) and writes
docs/results/search_SEARCH/NAME_WORLD.json instead, beside the default's (the tables read the default's and are
not rebuilt then).
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from executive.evaluation.presets import EPISODES, WORLDS, result_path, run_preset  # noqa: E402
from executive.evaluation.report import write_results_md  # noqa: E402
from robots.errors import CompservoError  # noqa: E402
from skills.servoing.alignment import SEARCH_MODES  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="e1,e2,e3,e4,faults")
    ap.add_argument("--worlds", default=None, help="comma list of realism profiles (default: each preset's worlds)")
    ap.add_argument("--episodes", type=int, default=EPISODES)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--search", default=None, choices=SEARCH_MODES, help="every arm's alignment search")
    ap.add_argument("--tables", action="store_true", help="only rebuild docs/RESULTS.md and the figures")
    ap.add_argument("--allow-mixed-commits", action="store_true",
                    help="build the tables from result files of different commits")
    args = ap.parse_args()
    try:
        if not args.tables:
            for name in args.presets.split(","):
                for world in (args.worlds.split(",") if args.worlds else WORLDS[name]):
                    run_preset(name, episodes=args.episodes, workers=args.workers, realism=world, search=args.search)
                    print(f"{name} ({world}): wrote {result_path(name, world, args.search)}", flush=True)
        if not args.search:
            print(f"wrote {write_results_md(allow_mixed=args.allow_mixed_commits)}")
    except CompservoError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
