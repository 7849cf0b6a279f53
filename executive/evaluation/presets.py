"""The paper's experiments as sweep presets, and the grid behind `compservo eval`.

Seeds come from the registry (executive/evaluation/seeds.py): banks for evaluation are recorded from bank seeds (20000+;
e4's from 26000+) and episodes and queries run on evaluation seeds (31000+; e4's queries 35000+), both disjoint
from every seed used while developing (0-9999). Every arm of a preset runs on the same banks and seeds in the same
world. A preset under one world writes docs/results/NAME_WORLD.json (its commit, world and configuration; per point
success and stage rates with Wilson 95 % intervals, failure reasons); executive/evaluation/report.py builds
docs/RESULTS.md and the figures from those files.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from executive.evaluation.banks import combined_bank, eval_bank, selection_bank
from executive.evaluation.provenance import RESULTS_DIR, machine, provenance
from executive.evaluation.recording import record_demo
from executive.evaluation.seeds import (EVAL_BANK_SEED, EVAL_EPISODE_SEED, SELECTION_BANK_SEED, SELECTION_QUERY_SEED,
                                        check)
from executive.evaluation.selection import bench_selection
from executive.evaluation.stats import ratio_ci, summarise, write_outputs
from executive.evaluation.sweep import EpisodeSpec, run_sweep
from robots.atomic import write_atomic, write_text_atomic
from robots.errors import CompservoError
from robots.paths import home_dir
from robots.sim.profiles import DEFAULT_PROFILE, profile_tag
from robots.sim.tasks import make_env
from skills.memory.bank import ENCODER_FILE
from skills.servoing.alignment import AlignmentConfig


BASELINE_TREES = {"flowcontrol": "random", "selection_1p": None}   # tree -> the similarity it ignores, if any
THREE_OBJECTS = ("trapeze", "oval", "semicircle")


# --- banks and goals ------------------------------------------------------------------------------------------------
def goal_file(name: str, task: str, robot: str, seed: int, realism: str = DEFAULT_PROFILE, **scene) -> Path:
    """The last keyframe (the placed shape seen from the retreat pose) of a held-out expert run, as an .npz."""
    path = home_dir() / "goals" / profile_tag(realism) / f"{name}.npz"
    if not path.exists():
        env = make_env(task, robot, realism=realism, **scene)
        try:
            demo, _ = record_demo(env, seed=seed)
        finally:
            env.close()
        kf = demo.keyframes[-1]
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, lambda tmp: np.savez_compressed(tmp, rgb=kf.rgb, depth=kf.depth, K=demo.intrinsics))
    return path


# --- the generic grid -------------------------------------------------------------------------------------------------
def grid(trees: list[str], task: str, robot: str, bank: str | Path, partitions: list[int], demos: list[int],
         similarities: list[str], episodes: int, seed: int = EVAL_EPISODE_SEED, faults: tuple[str, ...] = (),
         goal: str | None = None, scene: tuple = (), prefix: str = "", alignment: tuple = (),
         realism: str = DEFAULT_PROFILE) -> list[EpisodeSpec]:
    """Every tree × partition × demos × similarity, `episodes` seeds each (the same seeds for every point).

    Baseline trees keep their own partition (1), and FlowControl's random choice ignores the similarity.
    """
    specs = []
    for tree in trees:
        stem = Path(tree).stem
        for n in demos:
            parts = [None] if stem in BASELINE_TREES else partitions
            sims = [None] if BASELINE_TREES.get(stem) == "random" else similarities
            for p in parts:
                for sim in sims:
                    params = {"tree": stem, "robot": robot, "task": task, "demos": n,
                              "partition": p if p is not None else 1,
                              "similarity": sim if sim is not None else "random", "faults": " ".join(faults),
                              "goal": goal is not None}
                    label = prefix + "|".join(f"{k}={params[k]}" for k in ("tree", "robot", "partition",
                                                                           "similarity", "demos"))
                    if faults:
                        label += f"|faults={' '.join(faults)}"
                    if alignment:
                        params["servo"] = ",".join(f"{k}={v}" for k, v in alignment)
                        label += f"|servo={params['servo']}"
                    specs += [EpisodeSpec(label, tree, task, robot, str(bank), seed + e, demos=n, partition=p,
                                          similarity=sim, faults=tuple(faults), goal=goal, scene=scene,
                                          alignment=tuple(alignment), params=tuple(params.items()),
                                          realism=str(realism))
                              for e in range(episodes)]
    return specs


# --- presets ------------------------------------------------------------------------------------------------------------
# Episodes per point: 20 keeps every preset under an hour on 2 workers (a Wilson interval of about ±20 points
# at 50 %, ±10 at 95 %); --episodes asks for more.
EPISODES = 20
WORLDS = {"e1": ("ideal", "realistic", "plain", "harsh"), "e2": ("ideal", "realistic"), "e3": ("ideal", "realistic"),
          "e4": ("ideal", "realistic", "plain", "harsh"), "faults": ("ideal", "realistic")}


def _point(label: str, params: dict, tree: str, task: str, robot: str, bank: Path, episodes: int, realism: str,
           **fields) -> list[EpisodeSpec]:
    """`episodes` episodes of one configuration, on the evaluation seeds every other point of the preset uses."""
    return [EpisodeSpec(label, tree, task, robot, str(bank), EVAL_EPISODE_SEED + e, params=tuple(params.items()),
                        realism=str(realism), **fields) for e in range(episodes)]


# The arms of e1, each its own tree. The paper's method at 1-P has one part per demo and so nothing to replan:
# it is the 1-P selection tree (Izquierdo et al.), run once for both.
E1_ARMS = (("FlowControl", "flowcontrol", 1), ("1-P", "selection_1p", 1), ("2-P", "shape_sort_no_retry", 2),
           ("3-P", "shape_sort_no_retry", 3), ("3-P + recovery", "shape_sort", 3))
E1_DEMOS = (1, 5, 10, 15, 20)


def _e1_point(arm: str, tree: str, parts: int, robot: str, sim: str, n: int, bank: Path, episodes: int,
              realism: str) -> list[EpisodeSpec]:
    sim = "random" if tree == "flowcontrol" else sim
    params = {"arm": arm, "robot": robot, "tree": tree, "partition": parts, "similarity": sim, "demos": n}
    return _point(f"e1|{robot}|{arm}|{sim}|demos={n}", params, tree, "shape_sort", robot, bank, episodes, realism,
                  demos=n, partition=parts, similarity=None if sim == "random" else sim)


def preset_e1(episodes: int = EPISODES, realism: str = DEFAULT_PROFILE) -> list[EpisodeSpec]:
    """Fig. 4 (iiwa: success vs demos for FlowControl, 1-P, 2-P, 3-P and 3-P with our recovery) and Table II (UR3,
    20 demos, 1-P and 3-P with fs and keypoints, per stage; 3-P fs also at 10 demos). One bank of 20 demos per
    robot; a point with N demos uses its first N."""
    bank = eval_bank("shape_sort_iiwa", "shape_sort", "iiwa", 20, EVAL_BANK_SEED, realism)
    specs = [s for arm, tree, parts in E1_ARMS for n in E1_DEMOS
             for s in _e1_point(arm, tree, parts, "iiwa", "fs", n, bank, episodes, realism)]
    ur3 = eval_bank("shape_sort_ur3", "shape_sort", "ur3", 20, EVAL_BANK_SEED, realism)
    for sim in ("fs", "keypoints"):
        for arm, tree, parts in (E1_ARMS[1], E1_ARMS[3]):
            specs += _e1_point(arm, tree, parts, "ur3", sim, 20, ur3, episodes, realism)
    return specs + _e1_point(*E1_ARMS[3], "ur3", "fs", 10, ur3, episodes, realism)


def preset_e2(episodes: int = EPISODES, realism: str = DEFAULT_PROFILE) -> list[EpisodeSpec]:
    """Table I: pick and place with three shapes on the table, 20 demos for the trapeze and 20 for the oval.

    Per target shape: "one_shape" plans over the target's 20 demos; "both_no_goal" over all 40 with no goal
    image; "both_goal" over all 40 towards an image of the target placed (the paper's method, no retries).
    """
    banks, goals = {}, {}
    for i, shape in enumerate(("trapeze", "oval")):
        scene = {"objects": THREE_OBJECTS, "target_object": shape}
        banks[shape] = eval_bank(f"pick_and_place_iiwa_3obj_{shape}", "pick_and_place", "iiwa", 20,
                                 EVAL_BANK_SEED + 1000 * (i + 1), realism, **scene)
        goals[shape] = goal_file(f"e2_{shape}_placed", "pick_and_place", "iiwa", EVAL_BANK_SEED + 1000 * (i + 1) + 999,
                                 realism, **scene)
    both = combined_bank("pick_and_place_iiwa_3obj_both", [(banks["trapeze"], 20), (banks["oval"], 20)])
    specs = []
    for cond, goal in (("one_shape", False), ("both_no_goal", False), ("both_goal", True)):
        for shape in ("trapeze", "oval"):
            bank = banks[shape] if cond == "one_shape" else both
            params = {"condition": cond, "target": shape, "demos": 20 if cond == "one_shape" else 40}
            specs += _point(f"e2|{cond}|{shape}", params, "pick_and_place_no_retry", "pick_and_place", "iiwa", bank,
                            episodes, realism, goal=str(goals[shape]) if goal else None,
                            scene=(("objects", THREE_OBJECTS), ("target_object", shape)))
    return specs


E3_COMBINERS = ("inverted_sum", "product")     # the paper's e3 used the inverted sum


def preset_e3(episodes: int = EPISODES, realism: str = DEFAULT_PROFILE) -> list[EpisodeSpec]:
    """Fig. 5: pick and place from N shape-sort 3-P demos + 1 pick-and-place demo, with a goal image, under both
    path combiners; the baseline servos one random whole pick-and-place demo of 20 (FlowControl)."""
    ss = eval_bank("shape_sort_iiwa", "shape_sort", "iiwa", 20, EVAL_BANK_SEED, realism)
    pp = eval_bank("pick_and_place_iiwa", "pick_and_place", "iiwa", 20, EVAL_BANK_SEED + 4000, realism)
    goal = str(goal_file("e3_trapeze_placed", "pick_and_place", "iiwa", EVAL_BANK_SEED + 4999, realism))
    specs = []
    for combiner in E3_COMBINERS:
        for n in E1_DEMOS:
            bank = combined_bank(f"e3_{n}ss_1pp", [(ss, n), (pp, 1)])
            params = {"arm": "graph", "combiner": combiner, "shape_sort_demos": n, "pick_and_place_demos": 1}
            specs += _point(f"e3|{combiner}|ss={n}+pp=1", params, "pick_and_place_no_retry", "pick_and_place", "iiwa",
                            bank, episodes, realism, goal=goal, combiner=combiner)
    params = {"arm": "FlowControl", "combiner": "", "shape_sort_demos": 0, "pick_and_place_demos": 20}
    return specs + _point("e3|FlowControl|pp=20", params, "flowcontrol", "pick_and_place", "iiwa", pp, episodes,
                          realism)


# 3 cm + 3 cm and 20° right after the locate part, before the grasp part's first motion (the arm above the shape).
# A push at a fixed time (4 s, tried first) found the open gripper already around the shape on most scenes (locate
# ends 1.7-3.9 s in on development seeds 9000-9004) and knocked the shape out of it: a different fault.
PUSH = "push@part1:0.03,-0.03,20"
# 6 cm + 6 cm and 30°: the shape leaves the close-up view, so the servo cannot absorb the push within the part.
# Chosen on development seeds (9000+, 12 episodes) after the small push gave 100 % with and without replanning:
# 92 % with ReplanAfterPart (restart from home) against 75 % planning once.
PUSH_FAR = "push@part1:0.06,-0.06,30"
DROP = "drop:0.3"
FAULT_ARMS = (("plan once", "shape_sort_no_replan"), ("replan", "shape_sort_no_retry"),
              ("replan + recovery", "shape_sort"))


def preset_faults(episodes: int = EPISODES, realism: str = DEFAULT_PROFILE) -> list[EpisodeSpec]:
    """Shape sort (iiwa, 10 demos, 3-P) with the shape pushed mid-episode (near and far) and with 30 % dropped
    frames: planning once, replanning after every part (the paper), and replanning with our retries and restart."""
    bank = eval_bank("shape_sort_iiwa", "shape_sort", "iiwa", 20, EVAL_BANK_SEED, realism)
    specs = []
    for fault in (PUSH, PUSH_FAR, DROP):
        for arm, tree in FAULT_ARMS:
            params = {"arm": arm, "tree": tree, "faults": fault, "demos": 10}
            specs += _point(f"faults|{fault}|{arm}", params, tree, "shape_sort", "iiwa", bank, episodes, realism,
                            demos=10, partition=3, similarity="fs", faults=(fault,))
    return specs


PRESETS = {"e1": preset_e1, "e2": preset_e2, "e3": preset_e3, "faults": preset_faults}


def result_path(name: str, realism: str, search: str | None = None) -> Path:
    """docs/results/NAME_WORLD.json: one file per preset and world; with every arm's alignment `search` set
    (AlignmentConfig.search), docs/results/search_SEARCH/NAME_WORLD.json."""
    folder = RESULTS_DIR / f"search_{search}" if search else RESULTS_DIR
    return folder / f"{name}_{profile_tag(realism)}.json"


def run_preset(name: str, out: str | Path | None = None, episodes: int = EPISODES, executor: str = "local",
               workers: int = 2, address: str | None = None, realism: str = DEFAULT_PROFILE, videos: int = 0,
               btlogs: int = 0, search: str | None = None) -> dict:
    """Run a preset under one world (resuming from OUT), write docs/results/NAME_WORLD.json; returns the JSON.
    `search`: every arm's alignment search (on top of the arm's own servo settings), written beside the others
    (`result_path`). e4 selects demos and servos nothing: it takes none."""
    if name == "e4":
        if search:
            raise CompservoError("e4 measures demo selection and runs no servo: it takes no alignment search")
        return run_e4(realism=realism)
    if name not in PRESETS:
        raise CompservoError(f"unknown preset '{name}'; choose one of: {', '.join([*PRESETS, 'e4'])}")
    t0 = time.perf_counter()
    specs = PRESETS[name](episodes, realism)
    if search:
        specs = [replace(s, alignment=s.alignment + (("search", search),)) for s in specs]
    for spec in specs:
        check(spec.seed, "evaluation")
    tag = profile_tag(realism) + (f"_{search}" if search else "")       # a search's episodes resume apart
    out = Path(out) if out else home_dir() / "eval" / f"{name}_{tag}"
    rows = run_sweep(specs, out, executor=executor, workers=workers, address=address, videos=videos,
                     btlogs=btlogs)
    points = summarise(rows)
    write_outputs(points, out, title=f"{name} ({realism})")
    result = {"preset": name, **provenance(), "realism": str(realism), "episodes_per_point": episodes,
              "episode_seeds": [EVAL_EPISODE_SEED, EVAL_EPISODE_SEED + episodes - 1], "machine": machine(),
              "workers": workers, "wall_seconds": round(time.perf_counter() - t0, 1),     # this run (resumed: less)
              "search": search or AlignmentConfig.search, "configuration": _configuration(specs), "points": points}
    path = result_path(name, realism, search)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(result, indent=1))
    return result


def _configuration(specs: list[EpisodeSpec]) -> dict:
    """Everything a point's episodes ran with, per point (the bank as a path under $COMPSERVO_HOME)."""
    home = str(home_dir())
    config = {}
    for s in specs:
        if s.label not in config:
            d = {k: v for k, v in asdict(s).items() if k not in ("label", "seed", "params")}
            for k in ("bank", "goal"):
                if d[k]:
                    d[k] = d[k].replace(home, "$COMPSERVO_HOME")
            config[s.label] = d
    return config


def run_e4(queries: int = 40, realism: str = DEFAULT_PROFILE) -> dict:
    """Figs. 6-7: selection position/yaw error for fs, keypoints, vinn and random (shape sort, iiwa, 20 demos),
    with a bootstrap 95 % interval of each ratio to random (queries resampled, paired)."""
    from skills.vision.similarity.encoder import encoder_is_current      # PyTorch: only e4 needs it
    from skills.vision.similarity.training import train_encoder
    folder = selection_bank("shape_sort", "iiwa", realism, seed=SELECTION_BANK_SEED)
    if not encoder_is_current(folder):
        train_encoder(folder)
    rows = []
    for sim in ("fs", "keypoints", "vinn"):
        kwargs = {"encoder": str(folder / ENCODER_FILE)} if sim == "vinn" else None
        r = bench_selection("shape_sort", "iiwa", sim, queries, seed=check(SELECTION_QUERY_SEED, "evaluation"),
                            bank_dir=folder, similarity_kwargs=kwargs, realism=realism)
        rows.append({k: r[k] for k in ("similarity", "median_position_error_mm", "median_yaw_error_deg",
                                       "random_median_position_error_mm", "random_median_yaw_error_deg",
                                       "position_ratio_to_random", "yaw_ratio_to_random", "median_plan_ms")}
                    | {"name": sim, "queries": queries,
                       "position_ratio_ci95": ratio_ci(r["rows"], "position_error_mm"),
                       "yaw_ratio_ci95": ratio_ci(r["rows"], "yaw_error_deg")})
    result = {"preset": "e4", **provenance(), "realism": str(realism), "queries": queries,
              "query_seeds": [SELECTION_QUERY_SEED, SELECTION_QUERY_SEED + queries - 1], "machine": machine(),
              "configuration": {"task": "shape_sort", "robot": "iiwa", "bank_seed": SELECTION_BANK_SEED,
                                "partition": 3}, "points": rows}
    path = result_path("e4", realism)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(result, indent=1))
    return result
