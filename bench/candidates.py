"""Object candidates from depth (skills/vision/candidates.py): time per view, and how often the best candidate is
the demo's object, in the plain and harsh worlds.

    python bench/candidates.py [--robot iiwa] [--profiles harsh,plain] [--first-seed 7400] [--seeds 20]
                               [--out docs/results/candidates.json]

For each live scene seed S (development seeds FIRST..FIRST+SEEDS-1; shape_sort, target shape drawn by the seed,
the profile's distractors), the demo is the scripted expert's run on scene S + SEEDS with the same target shape
on a cleared table (another scene, another light: another day). Both runs are captured at the two keyframes with
depth, `locate_high` (demo mask: the target shape) and `over_target` (the sorter, the shape in the hand). The live
capture is taken from the keyframe's pose moved by up to ±4 cm per axis and ±15° of yaw (the servo check's start
offsets, executive/evaluation/servo_check.py), as a feed-forward lands, then the expert goes on from the keyframe.

Ground truth is read here only: a candidate is the target when at least half its pixels are the target's in the
simulator's segmentation. The servo's object gate is measured on the same views: the coverage it computes for a
perfect fit (the live target's own mask) and for one that settled on a patch of table (that mask moved by 8 px
steps to the nearest place wholly on bare table).

Times are of candidates with their features and the ranking against the demo's object, on one thread (OpenCV and
BLAS limited to one); per live view the best of three runs, as other jobs share the machine's cores (see
`load_average`; the first run's times are reported too). The demo object's features are computed once per
keyframe, and timed apart.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from executive.evaluation.provenance import machine, provenance
from executive.evaluation.seeds import check as check_seed
from robots.atomic import write_text_atomic
from robots.sim.experts import run_expert
from robots.sim.scenes import DEMONSTRATION_RESET
from robots.sim.tasks import make_env
from skills.servoing.alignment import AlignmentConfig
from skills.vision.candidates import (FEATURES, CandidateConfig, demo_object, object_candidates, object_coverage,
                                      objects_in_view, rank_candidates)

KEYFRAMES = {"locate_high": "target_shape", "over_target": "sorter"}
MAX_OFFSET_M, MAX_YAW_DEG = 0.04, 15.0     # the servo check's start offsets
REPEATS = 3


def capture(env, rng: np.random.Generator | None) -> dict:
    """{keyframe: (CameraFrame, target mask, bare table)} from one expert run, moved off the keyframe by rng's
    offset if given."""
    out = {}

    def on_waypoint(wp, info):
        if wp.name not in KEYFRAMES:
            return
        if rng is not None:
            T = wp.tcp_pose.copy()
            T[:3, 3] += rng.uniform(-1, 1, 3) * MAX_OFFSET_M
            T[:3, :3] = Rotation.from_euler("z", rng.uniform(-1, 1) * MAX_YAW_DEG, degrees=True).as_matrix() @ T[:3, :3]
            env.robot.move_to(T)
        env.robot.await_current_frame()
        frame, seg = env.robot.render()
        out[wp.name] = (frame, env.foreground_mask(seg, KEYFRAMES[wp.name]), seg == env.world.table_id)
        if rng is not None:
            env.robot.move_to(wp.tcp_pose)
    run_expert(env, on_waypoint)
    return out


def distances(parts: dict[str, float], config: CandidateConfig) -> dict[str, float]:
    scales = dict(zip(FEATURES, (config.silhouette_scale, config.area_scale, config.height_scale,
                                 config.colour_scale)))
    return {f: float(-np.log(max(p, 1e-300)) * scales[f]) for f, p in parts.items()}


def table_patch(mask: np.ndarray, bare: np.ndarray) -> np.ndarray | None:
    """`mask` moved to the nearest place where all of it lies on bare table (shifts of 8 px steps), or None."""
    h, w = mask.shape
    for r in range(8, max(h, w), 8):
        for dx, dy in ((r, 0), (-r, 0), (0, r), (0, -r), (r, r), (-r, -r), (r, -r), (-r, r)):
            moved = cv2.warpAffine(mask.astype(np.uint8), np.float32([[1, 0, dx], [0, 1, dy]]), (w, h)).astype(bool)
            if moved.sum() == mask.sum() and not (moved & ~bare).any():
                return moved
    return None


def gate(lframe, truth: np.ndarray, bare: np.ndarray, min_depth: float) -> dict:
    """The object gate's coverage (skills/servoing/alignment.py) of a perfect fit (the live target's own mask) and
    of a fit that settled on a patch of table (that mask moved onto bare table)."""
    objects = objects_in_view(lframe)
    patch = table_patch(truth, bare)
    cover = (lambda m: None if objects is None or m is None else object_coverage(m, objects, lframe.depth, min_depth))
    return {"on_object": cover(truth), "on_table_patch": cover(patch)}


def evaluate(demo: tuple, live: tuple, config: CandidateConfig, seed: int) -> dict:
    (dframe, dmask, _), (lframe, truth, bare) = demo, live
    t0 = time.perf_counter()
    demo_features = demo_object(dframe, dmask, seed, config)
    demo_seconds = time.perf_counter() - t0
    if demo_features is None:
        return {"demo_without_depth": True}
    seconds = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        candidates = object_candidates(lframe, seed, config)
        ranked = rank_candidates(demo_features, candidates or [], config)
        seconds.append(time.perf_counter() - t0)
    if candidates is None:
        return {"live_without_depth": True}
    rows = []
    for s in ranked:
        c = s.candidate
        rows.append({"is_target": bool((c.mask & truth).sum() >= 0.5 * c.mask.sum()), "score": s.score,
                     "parts": s.parts, "distances": distances(s.parts, config), "at_border": c.features.at_border,
                     "pixels": int(c.mask.sum()), "area_mm2": c.features.area_m2 * 1e6,
                     "height_mm": c.features.height_m * 1e3})
    target = [r for r in rows if r["is_target"]]
    others = [r for r in rows if not r["is_target"]]
    best = rows[0] if rows else None
    return {"seconds": min(seconds), "seconds_first": seconds[0], "demo_seconds": demo_seconds,
            "gate": gate(lframe, truth, bare, AlignmentConfig().object_gate_min_depth),
            "candidates": len(rows), "others": len(others), "target_found": bool(target),
            "best_is_target": bool(best and best["is_target"]),
            "accepted_is_target": bool(best and best["is_target"] and best["score"] >= config.min_score),
            "wrong_accepted": bool(best and not best["is_target"] and best["score"] >= config.min_score),
            "target_score": target[0]["score"] if target else None,
            "best_other_score": others[0]["score"] if others else None,
            "demo": {"area_mm2": demo_features.area_m2 * 1e6, "height_mm": demo_features.height_m * 1e3},
            "ranked": rows}


def run_profile(profile: str, robot: str, first: int, count: int, config: CandidateConfig) -> list[dict]:
    rows = []
    for seed in range(first, first + count):
        live_env = make_env("shape_sort", robot, realism=profile, target_object="random")
        try:
            live_env.reset(seed=seed)
            shape = live_env.truth.target
            live = capture(live_env, np.random.default_rng(seed))
        finally:
            live_env.close()
        demo_env = make_env("shape_sort", robot, realism=profile, target_object=shape)
        try:
            demo_env.reset(seed=seed + count, options=DEMONSTRATION_RESET)
            demo = capture(demo_env, None)
        finally:
            demo_env.close()
        for name in KEYFRAMES:
            base = {"profile": profile, "seed": seed, "demo_seed": seed + count, "shape": shape, "keyframe": name}
            if name not in live or name not in demo:
                rows.append({**base, "expert_failed_before": True})
                continue
            rows.append({**base, **evaluate(demo[name], live[name], config, seed)})
        r = rows[-2:]
        print(f"{profile} {seed} {shape}: " + ", ".join(
            f"{x['keyframe']} {x.get('candidates', '-')} cand, best target {x.get('best_is_target')}" for x in r),
            file=sys.stderr)
    return rows


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if "seconds" in r]
    if not ok:
        return {"views": 0}
    ms = np.array([r["seconds"] for r in ok]) * 1e3
    with_others = [r for r in ok if r["others"] > 0 and r["target_found"]]
    return {"views": len(ok), "skipped": len(rows) - len(ok),
            "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
            "median_ms_first_run": float(np.median([r["seconds_first"] for r in ok]) * 1e3),
            "p95_ms_first_run": float(np.percentile([r["seconds_first"] for r in ok], 95) * 1e3),
            "median_demo_ms": float(np.median([r["demo_seconds"] for r in ok]) * 1e3),
            "target_found": sum(r["target_found"] for r in ok),
            "best_is_target": sum(r["best_is_target"] for r in ok),
            "accepted_is_target": sum(r["accepted_is_target"] for r in ok),
            "wrong_accepted": sum(r["wrong_accepted"] for r in ok),
            "views_with_target_and_others": len(with_others),
            "best_is_target_among_others": sum(r["best_is_target"] for r in with_others),
            "median_candidates": float(np.median([r["candidates"] for r in ok])),
            "gate_coverage": {k: _range([r["gate"][k] for r in ok]) for k in ("on_object", "on_table_patch")}}


def _range(values: list) -> dict:
    v = np.array([x for x in values if x is not None], dtype=float)
    return {"n": int(v.size), "judged_none": len(values) - int(v.size),
            **({"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())} if v.size else {})}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="iiwa")
    ap.add_argument("--profiles", default="harsh,plain")
    ap.add_argument("--first-seed", type=int, default=7400, help="first live scene (a development seed)")
    ap.add_argument("--seeds", type=int, default=20, help="live scenes; demos from the next as many seeds")
    ap.add_argument("--out", default="docs/results/candidates.json")
    args = ap.parse_args()
    check_seed(args.first_seed, "development")
    check_seed(args.first_seed + 2 * args.seeds - 1, "development")
    cv2.setNumThreads(1)                 # one core: OpenCV's threads, and BLAS's below
    threadpool_limits(1)
    config = CandidateConfig()
    t_start = time.perf_counter()
    rows = []
    for profile in args.profiles.split(","):
        rows += run_profile(profile, args.robot, args.first_seed, args.seeds, config)
    groups = {f"{p}/{k}": summary([r for r in rows if r["profile"] == p and r["keyframe"] == k])
              for p in args.profiles.split(",") for k in KEYFRAMES}
    results = {"machine": machine(), **provenance(), "load_average": list(os.getloadavg()), "robot": args.robot,
               "live_seeds": [args.first_seed, args.first_seed + args.seeds - 1],
               "demo_seeds": [args.first_seed + args.seeds, args.first_seed + 2 * args.seeds - 1],
               "config": {k: getattr(config, k) for k in config.__dataclass_fields__},
               "threads": 1, "repeats_per_view": REPEATS,
               "all": summary(rows), "per_profile_keyframe": groups,
               "total_seconds": time.perf_counter() - t_start, "views": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(results, indent=2))
    for name, g in {"all": results["all"], **groups}.items():
        if g.get("views"):
            print(f"{name:24s} {g['views']:3d} views: {g['median_ms']:.1f} ms median, {g['p95_ms']:.1f} p95 "
                  f"(first run {g['median_ms_first_run']:.1f}); best is the target {g['best_is_target']}/"
                  f"{g['target_found']} (target found), accepted {g['accepted_is_target']}, wrong accepted "
                  f"{g['wrong_accepted']}; among distractors {g['best_is_target_among_others']}/"
                  f"{g['views_with_target_and_others']}")
            c = g["gate_coverage"]
            on, patch = ({k: c[side].get(k, float("nan")) for k in ("min", "max")}
                         for side in ("on_object", "on_table_patch"))
            print(f"{'':24s} gate coverage on the object {on['min']:.2f}-{on['max']:.2f}, on a table patch "
                  f"{patch['min']:.2f}-{patch['max']:.2f}")
    print(f"wrote {out} in {results['total_seconds']:.0f} s")


if __name__ == "__main__":
    main()
