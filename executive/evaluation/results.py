"""The presets' result files (docs/results/PRESET_WORLD.json) as the report and its figures read them: loading,
the one-commit check, selecting points, and the paper's own numbers to set beside ours."""
from __future__ import annotations

import json
import re
from pathlib import Path

from executive.evaluation.provenance import REPO, RESULTS_DIR, code_changes
from robots.errors import CompservoError


PRESET_ORDER = ("e1", "e2", "e3", "e4", "faults")
WORLD_ORDER = ("ideal", "realistic", "plain", "harsh")
# The paper's numbers: Table I (% success, trapeze / oval / mean), Table II (of 20 trials on the real UR3:
# position / grasp / orientation / success), Fig. 5's baseline (mean reward).
PAPER = {
    "table1": {"one_shape": (60, 80, 70), "both_no_goal": (45, 35, 40), "both_goal": (70, 85, 78)},
    "table2": {("1-P", "fs"): (17, 7, 5, 2), ("3-P", "fs"): (18, 16, 13, 10), ("1-P", "keypoints"): (20, 13, 13, 11),
               ("3-P", "keypoints"): (20, 18, 18, 17)},
    "fig5_baseline": 0.37,
}
E1_ARM_ORDER = ("FlowControl", "1-P", "2-P", "3-P", "3-P + recovery")


def load_results(results_dir: Path = RESULTS_DIR) -> dict[tuple[str, str], dict]:
    """{(preset, world): result} for every docs/results/PRESET_WORLD.json."""
    out = {}
    for path in sorted(results_dir.glob("*.json")):
        m = re.fullmatch(rf"({'|'.join(PRESET_ORDER)})_(.+)\.json", path.name)
        if m:
            data = json.loads(path.read_text())
            out[(m.group(1), m.group(2))] = data | {"file": path.name}
    return out


def check_provenance(results: dict[tuple[str, str], dict], allow_mixed: bool = False,
                     repo: Path = REPO) -> str:
    """Where the result files come from, as the phrase RESULTS.md prints ("commit X", or commits whose code is the
    same). CompservoError naming the files when they come from a dirty tree, or from commits whose code differs
    (anything but docs, tests and the report itself: executive/evaluation/provenance.py, NOT_RESULT_CODE)."""
    commits: dict[str, list[str]] = {}
    for r in results.values():
        commits.setdefault(r.get("commit", "unknown"), []).append(r["file"])
    dirty = [r["file"] for r in results.values() if r.get("dirty", True)]
    if dirty and not allow_mixed:
        raise CompservoError(f"{', '.join(dirty)} came from a tree with uncommitted changes; rerun from a "
                             f"clean checkout, or pass --allow-mixed-commits")
    names = list(commits)
    if len(names) == 1:
        return f"commit {names[0][:10]}"
    diffs = [code_changes(names[0], c, repo) for c in names[1:]]
    which = "; ".join(f"{c[:10]}: {', '.join(files)}" for c, files in commits.items())
    if all(d == [] for d in diffs):
        return (f"commits {', '.join(c[:10] for c in names)}, whose code is the same (they differ only in docs, "
                f"tests and this report)")
    changed = sorted({f for d in diffs if d for f in d})
    what = (f"their code differs in {', '.join(changed[:8])}{' and more' if len(changed) > 8 else ''}" if changed
            and all(d is not None for d in diffs) else "git cannot compare their code")
    if not allow_mixed:
        raise CompservoError(f"the result files come from {len(commits)} commits ({which}) and {what}; rerun the "
                             f"older presets, or pass --allow-mixed-commits to build the tables anyway")
    per_commit = ", ".join(f"{c[:10]} ({' '.join(files)})" for c, files in commits.items())
    return f"commits {per_commit}; {what}"


def sorted_worlds(results: dict, preset: str) -> list[str]:
    worlds = [w for p, w in results if p == preset]
    return sorted(worlds, key=lambda w: (WORLD_ORDER.index(w) if w in WORLD_ORDER else len(WORLD_ORDER), w))


def find_points(points: list[dict], **want) -> list[dict]:
    return [p for p in points if all(p.get(k) == v for k, v in want.items())]


def one_point(points: list[dict], **want) -> dict | None:
    found = find_points(points, **want)
    return found[0] if found else None
