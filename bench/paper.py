"""The paper's experiments: run the presets, then rebuild docs/RESULTS.md's tables.

    python bench/paper.py [--presets e1,e2,e3,e4,faults] [--episodes 40] [--workers 2] [--tables]

Each preset resumes from $COMPSERVO_HOME/eval/NAME/results.jsonl and writes docs/results/NAME.json and NAME.png
(see executive/experiments.py for what each one runs). --tables only rebuilds docs/RESULTS.md from the JSONs.
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from executive.experiments import run_preset, write_results_md  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="e1,e2,e3,e4,faults")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tables", action="store_true", help="only rebuild docs/RESULTS.md")
    args = ap.parse_args()
    if not args.tables:
        for name in args.presets.split(","):
            run_preset(name, episodes=args.episodes, workers=args.workers)
            print(f"{name}: wrote docs/results/{name}.json", flush=True)
    print(f"wrote {write_results_md()}")


if __name__ == "__main__":
    main()
