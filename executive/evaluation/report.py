"""docs/RESULTS.md and its figures, rebuilt from the presets' result files (docs/results/PRESET_WORLD.json).

Every rate is shown with its Wilson 95 % interval. A comparison "A > B" is *held* where A's interval lies wholly
above B's, *not held* where it lies wholly below, and a *tie* where they overlap; a claim made of several such
comparisons is held only when each one is, and not held when any one is reversed. The paper's claims and our goals
get one row per world. The report refuses result files from a dirty tree, or from commits whose code differs (not
only their docs and tests), unless told to mix them: a table must describe one version of the code.
"""
from __future__ import annotations

from pathlib import Path

from executive.evaluation.figures import write_figures
from executive.evaluation.provenance import RESULTS_DIR
from executive.evaluation.results import (E1_ARM_ORDER, PAPER, PRESET_ORDER, WORLD_ORDER, check_provenance, find_points,
                                          load_results, one_point, sorted_worlds)
from executive.evaluation.stages import STAGES
from executive.evaluation.stats import wilson_ci
from robots.atomic import write_text_atomic
from robots.errors import CompservoError


NOTES_MARKER = "<!-- notes: everything below this line is written by hand and kept when the tables are rebuilt -->"


# --- rates, intervals, verdicts ------------------------------------------------------------------------------------
def pooled(points: list[dict]) -> dict:
    """Successes, episodes, rate and Wilson interval of several points taken together (same seeds per arm)."""
    k = sum(p["successes"] for p in points)
    n = sum(p["episodes"] for p in points)
    return {"successes": int(k), "episodes": int(n), "success_rate": k / n if n else 0.0,
            "ci95": wilson_ci(k, n) if n else [0.0, 1.0]}


def cell(p: dict | None, stage: str = "success") -> str:
    """'85 [64–95]': a rate and its interval, in percent."""
    if p is None:
        return "–"
    rate = p["success_rate"] if stage == "success" else p[f"{stage}_rate"]
    lo, hi = p["ci95"] if stage == "success" else p[f"{stage}_ci95"]
    return f"{100 * rate:.0f} [{100 * lo:.0f}–{100 * hi:.0f}]"


def compare(a: dict, b: dict) -> str:
    """held (a above b), not held (a below b) or tie, from the two intervals."""
    if a["ci95"][0] > b["ci95"][1]:
        return "held"
    if a["ci95"][1] < b["ci95"][0]:
        return "not held"
    return "tie"


def combine(verdicts: list[str]) -> str:
    if verdicts and all(v == "held" for v in verdicts):
        return "held"
    return "not held" if "not held" in verdicts else "tie"


def _count(p: dict) -> str:
    return f"{p['successes']}/{p['episodes']} {cell(p)}"


# --- claims and goals -------------------------------------------------------------------------------------------------
def claims(results: dict) -> list[dict]:
    """One row per claim of the paper and world: the comparisons behind it and the verdict."""
    rows = []
    worlds = sorted({w for _, w in results}, key=lambda w: WORLD_ORDER.index(w) if w in WORLD_ORDER else 9)
    for world in worlds:
        e1 = results.get(("e1", world), {}).get("points", [])
        iiwa = find_points(e1, robot="iiwa")
        if iiwa:
            arm = {a: pooled(find_points(iiwa, arm=a)) for a in E1_ARM_ORDER if find_points(iiwa, arm=a)}
            few, many = one_point(iiwa, arm="3-P", demos=1), one_point(iiwa, arm="3-P", demos=20)
            if few and many:
                rows.append(_claim("more demos help (e1, iiwa, 3-P: 20 demos vs 1)", world,
                                   [("20 demos", many, "1 demo", few)]))
            if all(a in arm for a in ("1-P", "2-P", "3-P")):
                rows.append(_claim("3-P > 2-P > 1-P (e1, iiwa, pooled over 1–20 demos)", world,
                                   [("3-P", arm["3-P"], "2-P", arm["2-P"]), ("2-P", arm["2-P"], "1-P", arm["1-P"])]))
            if "FlowControl" in arm:
                rows.append(_claim("every arm > FlowControl (e1, iiwa, pooled over 1–20 demos)", world,
                                   [(a, arm[a], "FlowControl", arm["FlowControl"])
                                    for a in E1_ARM_ORDER[1:] if a in arm]))
        e2 = results.get(("e2", world), {}).get("points", [])
        if find_points(e2, condition="both_goal") and find_points(e2, condition="both_no_goal"):
            rows.append(_claim("goal conditioning helps (e2, both shapes' demos, goal vs no goal)", world,
                               [("goal", pooled(find_points(e2, condition="both_goal")),
                                 "no goal", pooled(find_points(e2, condition="both_no_goal")))]))
        e3 = results.get(("e3", world), {}).get("points", [])
        cross, base = one_point(e3, combiner="inverted_sum", shape_sort_demos=10), one_point(e3, arm="FlowControl")
        if cross and base:
            rows.append(_claim("cross-task beats the single-demo baseline (e3, 10 shape-sort demos + 1, inverted "
                               "sum, vs one random pick-and-place demo)", world,
                               [("cross-task", cross, "baseline", base)]))
        fa = results.get(("faults", world), {}).get("points", [])
        pushes = [p for p in fa if p.get("faults", "").startswith("push")]
        if find_points(pushes, arm="replan") and find_points(pushes, arm="plan once"):
            rows.append(_claim("replanning recovers pushes (faults, both pushes pooled: replan vs plan once)", world,
                               [("replan", pooled(find_points(pushes, arm="replan")),
                                 "plan once", pooled(find_points(pushes, arm="plan once")))]))
    return rows


def _claim(claim: str, world: str, comparisons: list[tuple[str, dict, str, dict]]) -> dict:
    verdicts = [compare(a, b) for _, a, _, b in comparisons]
    evidence = "; ".join(f"{na} {_count(a)} vs {nb} {_count(b)}: {v}"
                         for (na, a, nb, b), v in zip(comparisons, verdicts))
    return {"claim": claim, "world": world, "evidence": evidence, "verdict": combine(verdicts)}


# A goal per world where the worlds ask for different ones (issue 22: the paper's method at 10 demos ≥ 70 % under
# harsh), else one for every world.
GOALS = (("e1", "the paper's method, 3-P, 10 demos, iiwa", {"robot": "iiwa", "arm": "3-P", "demos": 10},
          {"harsh": 0.70, "*": 0.90}),
         ("e1", "the paper's method, 3-P fs, 10 demos, UR3", {"robot": "ur3", "arm": "3-P", "demos": 10,
                                                            "similarity": "fs"}, 0.85),
         ("e3", "cross-task, 10 shape-sort demos + 1, inverted sum", {"combiner": "inverted_sum",
                                                                     "shape_sort_demos": 10}, 0.80))


def goals(results: dict) -> list[dict]:
    """Our acceptance goals per world: measured value, goal, met (the point estimate) and whether its interval
    clears the goal."""
    rows = []
    for (preset, world), data in sorted(results.items(), key=lambda kv: (WORLD_ORDER.index(kv[0][1])
                                                                         if kv[0][1] in WORLD_ORDER else 9)):
        pts = data["points"]
        for g_preset, what, want, goal in GOALS:
            p = one_point(pts, **want) if preset == g_preset else None
            if isinstance(goal, dict):
                goal = goal.get(world, goal["*"])
            if p:
                rows.append({"goal": f"{what} ≥ {100 * goal:.0f} %", "world": world, "measured": _count(p),
                             "met": p["success_rate"] >= goal, "interval_clears": p["ci95"][0] >= goal})
        if preset == "e2" and find_points(pts, condition="both_goal"):
            p = pooled(find_points(pts, condition="both_goal"))
            rows.append({"goal": "goal-conditioned e2 ≥ 90 %", "world": world, "measured": _count(p),
                         "met": p["success_rate"] >= 0.9, "interval_clears": p["ci95"][0] >= 0.9})
        if preset == "e4":
            for p in pts:
                if p["name"] in ("fs", "keypoints"):
                    pos, yaw = p["position_ratio_to_random"], p["yaw_ratio_to_random"]
                    rows.append({"goal": f"e4 {p['name']}: error ≤ 0.5 of random's (position and yaw)",
                                 "world": world,
                                 "measured": f"position {pos:.2f} {_ratio(p['position_ratio_ci95'])}, "
                                             f"yaw {yaw:.2f} {_ratio(p['yaw_ratio_ci95'])}",
                                 "met": pos <= 0.5 and yaw <= 0.5,
                                 "interval_clears": p["position_ratio_ci95"][1] <= 0.5
                                 and p["yaw_ratio_ci95"][1] <= 0.5})
    return rows


def _ratio(ci: list[float]) -> str:
    return f"[{ci[0]:.2f}–{ci[1]:.2f}]"


# --- tables -----------------------------------------------------------------------------------------------------------
def results_tables(results: dict, source: str) -> str:
    out = ["# Results: our numbers beside the paper's", "",
           f"Simulation. Every file under docs/results/ this page reads comes from {source}. Every arm of "
           "a preset ran on the same banks (expert seeds 20000+), the same episode seeds (31000+) and in the same "
           "world; both seed ranges are disjoint from every seed used while developing (0–9999). A rate is "
           "`% [95 % Wilson interval]`; \"A > B\" is *held* only where the intervals do not overlap, a *tie* where "
           "they do. Rebuilt by `python bench/paper.py --tables`; figures in docs/results/*.png.", ""]
    out += _claims_table(results) + _goals_table(results)
    out += _e1_tables(results) + _e2_table(results) + _e3_table(results) + _e4_table(results)
    out += _faults_table(results) + _breakdown(results)
    return "\n".join(out)


def _claims_table(results: dict) -> list[str]:
    rows = claims(results)
    if not rows:
        return []
    out = ["## The paper's claims, per world", "", "| claim | world | evidence (successes/episodes, % [95 % CI]) | "
           "verdict |", "|---|---|---|---|"]
    out += [f"| {r['claim']} | {r['world']} | {r['evidence']} | **{r['verdict']}** |" for r in rows]
    return out + [""]


def _goals_table(results: dict) -> list[str]:
    rows = goals(results)
    if not rows:
        return []
    out = ["## Our goals, per world", "", "| goal | world | measured | met | interval clears the goal |",
           "|---|---|---|---|---|"]
    out += [f"| {r['goal']} | {r['world']} | {r['measured']} | {'yes' if r['met'] else 'no'} | "
            f"{'yes' if r['interval_clears'] else 'no'} |" for r in rows]
    return out + [""]


def _e1_tables(results: dict) -> list[str]:
    out = []
    worlds = sorted_worlds(results, "e1")
    if not worlds:
        return out
    out += ["## e1 — shape sort vs number of demos (paper Fig. 4), iiwa", "",
            "Arms: *FlowControl* one random whole demo, no replanning; *1-P* the whole demo whose start looks most "
            "like the live view (Izquierdo et al.; the paper's method at 1-P has nothing to replan and is the same "
            "tree); *2-P*, *3-P* the paper's method (replan after every part, no retries, "
            "`trees/shape_sort_no_retry.xml`); *3-P + recovery* ours (`trees/shape_sort.xml`: 2 retries, then once "
            "a restart from home). The paper's Fig. 4 gives its numbers only as a figure: success grows with demos, "
            "3-P above 2-P above 1-P, FlowControl lowest.", ""]
    for world in worlds:
        pts = find_points(results[("e1", world)]["points"], robot="iiwa")
        n_eps = results[("e1", world)]["episodes_per_point"]
        out += [f"**{world}** ({n_eps} episodes per point)", "",
                "| demos | " + " | ".join(E1_ARM_ORDER) + " |", "|---" * (len(E1_ARM_ORDER) + 1) + "|"]
        for n in sorted({p["demos"] for p in pts}):
            out.append(f"| {n} | " + " | ".join(cell(one_point(pts, arm=a, demos=n)) for a in E1_ARM_ORDER) + " |")
        out.append("")
    out += ["### UR3, per stage (paper Table II: real UR3, 20 trials, 20 demos)", "",
            "| world | arm | similarity | demos | position | grasp | orientation | success | paper (of 20) |",
            "|---|---|---|---|---|---|---|---|---|"]
    for world in worlds:
        for p in find_points(results[("e1", world)]["points"], robot="ur3"):
            paper = PAPER["table2"].get((p["arm"], p["similarity"])) if p["demos"] == 20 else None
            out.append(f"| {world} | {p['arm']} | {p['similarity']} | {p['demos']} | "
                       + " | ".join(cell(p, s) for s in STAGES)
                       + " | " + ("/".join(map(str, paper)) if paper else "–") + " |")
    return out + [""]


def _e2_table(results: dict) -> list[str]:
    worlds = sorted_worlds(results, "e2")
    if not worlds:
        return []
    out = ["## e2 — goal conditioning, pick and place among three shapes (paper Table I)", "",
           "20 demos per shape; the paper's method (no retries). *one shape*: the target's 20 demos; *both*: the 40 "
           "demos of trapeze and oval, without and with an image of the target placed.", "",
           "| world | demos for | goal image | trapeze | oval | both targets | paper trapeze / oval / mean |",
           "|---|---|---|---|---|---|---|"]
    for world in worlds:
        pts = results[("e2", world)]["points"]
        for cond, what, goal in (("one_shape", "the target's shape", "–"), ("both_no_goal", "trapeze & oval", "–"),
                                 ("both_goal", "trapeze & oval", "✓")):
            by = find_points(pts, condition=cond)
            if by:
                cells = [cell(one_point(by, target=t)) for t in ("trapeze", "oval")]
                out.append(f"| {world} | {what} | {goal} | {cells[0]} | {cells[1]} | {cell(pooled(by))} | "
                           + "/".join(map(str, PAPER["table1"][cond])) + " |")
    return out + [""]


def _e3_table(results: dict) -> list[str]:
    worlds = sorted_worlds(results, "e3")
    if not worlds:
        return []
    head = [f"{c} ({w})" for w in worlds for c in ("inverted sum", "product")]
    out = ["## e3 — pick and place from shape-sort demos + 1 pick-and-place demo, goal image (paper Fig. 5)", "",
           "The paper's method (no retries) over N shape-sort demos (3-P) and one pick-and-place demo, towards an "
           "image of the shape placed, with the paper's inverted-sum path cost and with the product.", "",
           "| shape-sort demos | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    ns = sorted({p["shape_sort_demos"] for w in worlds for p in results[("e3", w)]["points"]
                 if p.get("arm") == "graph"})
    for n in ns:
        out.append(f"| {n} | " + " | ".join(cell(one_point(results[("e3", w)]["points"], combiner=c, shape_sort_demos=n))
                                             for w in worlds for c in ("inverted_sum", "product")) + " |")
    for w in worlds:
        base = one_point(results[("e3", w)]["points"], arm="FlowControl")
        if base:
            out.append(f"\nBaseline ({w}), one random whole pick-and-place demo of 20 (FlowControl): {cell(base)} "
                       f"(paper: mean reward {PAPER['fig5_baseline']}).")
    return out + [""]


def _e4_table(results: dict) -> list[str]:
    worlds = sorted_worlds(results, "e4")
    if not worlds:
        return []
    out = ["## e4 — selection error of the first part's demo (paper Figs. 6–7)", "",
           "Shape sort, iiwa, 20 demos (bank seeds 26000+), 40 fresh scenes (seeds 35000+): median error between the "
           "live shape and the chosen demo's (sim truth, metric only) and its ratio to a random choice in the same "
           "run, with a bootstrap 95 % interval. The paper (real robot) found FS best in position for small "
           "displacements and HLOC best in orientation.", "",
           "| world | similarity | position mm | yaw ° | position / random | yaw / random |", "|---|---|---|---|---|---|"]
    for w in worlds:
        pts = results[("e4", w)]["points"]
        for p in pts:
            out.append(f"| {w} | {p['name']} | {p['median_position_error_mm']:.1f} | {p['median_yaw_error_deg']:.1f} "
                       f"| {p['position_ratio_to_random']:.2f} {_ratio(p['position_ratio_ci95'])} | "
                       f"{p['yaw_ratio_to_random']:.2f} {_ratio(p['yaw_ratio_ci95'])} |")
        r = pts[0]
        out.append(f"| {w} | random | {r['random_median_position_error_mm']:.1f} | "
                   f"{r['random_median_yaw_error_deg']:.1f} | 1 | 1 |")
    return out + [""]


def _faults_table(results: dict) -> list[str]:
    worlds = sorted_worlds(results, "faults")
    if not worlds:
        return []
    arms = ("plan once", "replan", "replan + recovery")
    out = ["## faults — recovery from pushes and dropped frames (shape sort, iiwa, 10 demos, 3-P)", "",
           "*plan once* `trees/shape_sort_no_replan.xml`; *replan* the paper's method "
           "(`trees/shape_sort_no_retry.xml`); *replan + recovery* ours (`trees/shape_sort.xml`).", "",
           "| world | fault | " + " | ".join(arms) + " |", "|---|---" + "|---" * len(arms) + "|"]
    for w in worlds:
        pts = results[("faults", w)]["points"]
        for fault in dict.fromkeys(p["faults"] for p in pts):
            out.append(f"| {w} | `{fault}` | " + " | ".join(cell(one_point(pts, faults=fault, arm=a)) for a in arms)
                       + " |")
    return out + [""]


def _breakdown(results: dict) -> list[str]:
    """Every point of every preset and world: its stage rates and why its episodes failed."""
    out = ["## Every point: stages and failure reasons", "",
           "Stage rates from simulator truth (evaluation only, `executive/evaluation/stages.py: StageTracker`): "
           "*position* "
           "the open gripper reached the target shape (1 cm in xy, ≤ 3 cm above it), *grasp* the shape was lifted, "
           "*orientation* while held it was over its hole within 5 mm / 5° (shape sort) or over the red surface "
           "(pick and place), *success* the task's check at the end. Failure reasons are the top-most failed "
           "node's message, numbers replaced by N.", "",
           "| preset | world | point | episodes | position | grasp | orientation | success | failures |",
           "|---|---|---|---|---|---|---|---|---|"]
    for (preset, world), data in sorted(results.items(), key=lambda kv: (PRESET_ORDER.index(kv[0][0]), kv[0][1])):
        if preset == "e4":
            continue
        for p in data["points"]:
            why = "; ".join(f"{k} ×{v}" for k, v in p.get("failure_reasons", {}).items()) or "–"
            out.append(f"| {preset} | {world} | {p['label'].split('|', 1)[1]} | {p['episodes']} | "
                       + " | ".join(f"{100 * (p['success_rate'] if s == 'success' else p[f'{s}_rate']):.0f}"
                                    for s in STAGES) + f" | {why} |")
    return out + [""]


# --- docs/RESULTS.md --------------------------------------------------------------------------------------------------
def write_results_md(path: Path | None = None, results_dir: Path = RESULTS_DIR, allow_mixed: bool = False) -> Path:
    """Rebuild RESULTS.md's tables and the figures from the result files, keeping the notes below the marker."""
    results = load_results(results_dir)
    if not results:
        raise CompservoError(f"no preset results in {results_dir}; run `python bench/paper.py` first")
    source = check_provenance(results, allow_mixed)
    write_figures(results, results_dir)
    path = path or results_dir.parent / "RESULTS.md"
    notes = ""
    if path.exists() and NOTES_MARKER in path.read_text():
        notes = path.read_text().split(NOTES_MARKER, 1)[1]
    write_text_atomic(path, results_tables(results, source) + "\n" + NOTES_MARKER + notes)
    return path
