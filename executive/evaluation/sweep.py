"""Evaluation sweeps: many episodes over a grid of configurations, resumable, on a local pool or on Ray.

A sweep is a list of `EpisodeSpec`s (one episode each: tree, bank, demos, partition, similarity, faults, goal,
seed), grouped into points by `label`. Every finished episode is appended as one JSON line to OUT/results.jsonl;
a sweep started again with the same OUT skips the episodes already there, so an interrupted sweep resumes without
redoing or losing any. Episodes are deterministic given their spec, and the graph edges are built once in the
driver before any worker starts, so results are the same whichever executor ran them and in whatever order.
Outputs (executive/evaluation/stats.py): OUT/summary.json, OUT/summary.csv (one row per point) and OUT/success.png.
"""
from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
import os
import re
import sys
import traceback
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from executive.context import GraphCache, load_goal_for_robot
from executive.evaluation.banks import open_bank_in_world
from executive.evaluation.episode import EpisodeConfig, run_episode
from executive.evaluation.faults import parse_fault
from executive.trees import input_overrides, resolve_tree_path, tree_inputs
from robots.atomic import write_text_atomic
from robots.errors import CompservoError
from robots.native import native_output_silenced
from robots.protocol import DEFAULT_MAX_TICKS
from robots.sim.profiles import DEFAULT_PROFILE


log = logging.getLogger(__name__)

EXECUTORS = ("local", "ray")
RESULTS_FILE = "results.jsonl"


@dataclass(frozen=True)
class EpisodeSpec:
    label: str                        # the point (configuration) this episode belongs to
    tree: str
    task: str
    robot: str
    bank: str
    seed: int
    demos: int | None = None          # the bank's first N demos
    partition: int | None = None      # None: the tree's own input
    similarity: str | None = None
    combiner: str | None = None       # None: the tree's own input
    faults: tuple[str, ...] = ()
    goal: str | None = None           # .npz goal frame
    scene: tuple[tuple[str, object], ...] = ()   # extra scene fields, e.g. (("objects", (...)),)
    max_ticks: int = DEFAULT_MAX_TICKS
    alignment: tuple[tuple[str, object], ...] = ()   # AlignmentConfig overrides (ablations)
    params: tuple[tuple[str, object], ...] = field(default=())   # what the point varies, for tables and plots
    realism: str = DEFAULT_PROFILE    # the world: a profile name or file (robots/data/realism/)
    video: str | None = None          # write the episode as an .mp4 here (kept only for failures: run_sweep)
    btlog: str | None = None          # write the episode's .btlog here, its result .json beside (failures only)

    @property
    def key(self) -> str:
        return f"{self.label}|realism={self.realism}|seed={self.seed}"


def located(spec: EpisodeSpec) -> EpisodeSpec:
    """The spec with absolute tree, bank, goal and profile-file paths: a worker on a cluster node starts in another
    directory (a shipped profile stays a name)."""
    realism = Path(spec.realism).expanduser()
    return replace(spec, tree=str(resolve_tree_path(spec.tree).resolve()),
                   bank=str(Path(spec.bank).expanduser().resolve()),
                   goal=str(Path(spec.goal).expanduser().resolve()) if spec.goal else None,
                   realism=str(realism.resolve()) if realism.suffix in (".yaml", ".yml") else spec.realism)


def tree_digest(tree: str | Path) -> str:
    """A short hash of a tree file's content: a resumed sweep reruns episodes whose tree has changed since."""
    return hashlib.sha1(resolve_tree_path(tree).read_bytes()).hexdigest()[:12]


def run_spec(spec: EpisodeSpec) -> dict:
    """One episode of a sweep; a compact row (the full episode result minus plans and events)."""
    inputs = input_overrides(spec.partition, spec.similarity, spec.combiner)
    goal = load_goal_for_robot(spec.goal, spec.robot) if spec.goal else None
    scene = {k: tuple(v) if isinstance(v, list) else v for k, v in spec.scene}
    r = run_episode(EpisodeConfig(spec.tree, robot=spec.robot, task=spec.task, bank=spec.bank,
                                  demo_limit=spec.demos, goal=goal, seed=spec.seed, inputs=inputs,
                                  faults=[parse_fault(f) for f in spec.faults], max_ticks=spec.max_ticks,
                                  scene=scene, alignment=dict(spec.alignment), realism=spec.realism,
                                  video=spec.video, btlog=spec.btlog))
    if spec.btlog:
        # The whole result beside the log: `compservo view` replays the statuses with the plans and parts.
        write_text_atomic(Path(spec.btlog).with_suffix(".json"), json.dumps(r, default=str))
    return {"key": spec.key, "label": spec.label, "seed": spec.seed, "tree_sha": tree_digest(spec.tree),
            "realism": spec.realism,
            **dict(spec.params),
            "success": r["success"], "stages": r["stages"], "ticks": r["ticks"], "sim_seconds": r["sim_seconds"],
            "wall_seconds": r["wall_seconds"], "failure_reason": r["failure_reason"],
            "replans": sum(p["why"] != "initial" for p in r["plans"]),
            "failed_parts": sum(e["event"] == "part_failed" for e in r["parts"]),
            "chosen": [[f"{p['demo_id']}/{p['part']}" for p in e["parts"]] for e in r["plans"]][:1],
            **({"video": r["video"]} if "video" in r else {}),
            **({"btlog": spec.btlog} if spec.btlog else {})}


def attempt_spec(spec: EpisodeSpec) -> dict:
    """run_spec, with an exception turned into an error row (not recorded: a rerun tries the episode again).

    One episode that raises must not cost a sweep its other results: the executors would otherwise stop at the
    first exception, and a process pool would still wait for every queued episode before giving up.
    """
    try:
        return run_spec(spec)
    except Exception as e:          # noqa: BLE001 - reported with its traceback at the end of the sweep
        return {"key": spec.key, "label": spec.label, "error": f"{type(e).__name__}: {e}",
                "traceback": traceback.format_exc()}


# --- executors ------------------------------------------------------------------------------------------------------
def _worker_init() -> None:
    # One thread per worker: the workers are the parallelism.
    import cv2
    import torch
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    os.environ["OMP_NUM_THREADS"] = "1"


def local_results(specs: list[EpisodeSpec], workers: int) -> Iterator[dict]:
    if workers <= 1:
        _worker_init()
        for s in specs:
            yield attempt_spec(s)
        return
    ctx = multiprocessing.get_context("spawn")     # fresh interpreters: no inherited PyBullet or thread state
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init) as pool:
        futures = [pool.submit(attempt_spec, s) for s in specs]
        for f in as_completed(futures):
            yield f.result()


def ray_results(specs: list[EpisodeSpec], address: str | None) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise CompservoError("the Ray executor needs Ray: pip install 'compservo[ray]'") from None
    started = not ray.is_initialized()
    if started:
        # A cluster's nodes need compservo installed and the banks on a path they all see.
        try:
            with native_output_silenced():
                ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
        except Exception as e:      # noqa: BLE001 - Ray raises several types for a refused or unauthorised client
            first = (str(e).strip().splitlines() or [type(e).__name__])[0]
            raise CompservoError(f"could not connect to the Ray cluster at {address or 'a new local instance'}: "
                                 f"{first} (check the address, and that this client has the cluster's "
                                 f"authentication token)") from None
    try:
        task = ray.remote(num_cpus=1)(_ray_run)
        pending = [task.remote(s) for s in specs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def _ray_run(spec: EpisodeSpec) -> dict:
    _worker_init()
    return attempt_spec(spec)


# --- the sweep --------------------------------------------------------------------------------------------------------
def read_results(out: Path) -> list[dict]:
    path = out / RESULTS_FILE
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            pass        # a line cut short by an interruption: that episode runs again
    return rows


def run_sweep(specs: list[EpisodeSpec], out: str | Path, executor: str = "local", workers: int = 2,
              address: str | None = None, progress: bool = True, videos: int = 0, btlogs: int = 0) -> list[dict]:
    """Run every spec not yet in OUT/results.jsonl; returns all rows of these specs (old and new).

    With `videos` K > 0, the episodes run now are filmed and OUT/videos/POINT/seed_S.mp4 is kept for the first K
    failures (by seed) of each point; `btlogs` K the same for OUT/btlogs/POINT/seed_S.btlog (and its .json)."""
    if executor not in EXECUTORS:
        raise CompservoError(f"unknown executor '{executor}'; choose one of: {', '.join(EXECUTORS)}")
    specs = [located(s) for s in specs]
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise CompservoError("the sweep has two episodes with the same label and seed")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # A row counts as done when its tree file is unchanged (rows from before trees were hashed are trusted).
    digests = {t: tree_digest(t) for t in {s.tree for s in specs}}
    wanted = {s.key: digests[s.tree] for s in specs}
    done = {r["key"]: r for r in read_results(out)
            if r.get("key") in wanted and r.get("tree_sha", wanted[r["key"]]) == wanted[r["key"]]}
    todo = [s for s in specs if s.key not in done]
    if videos > 0:
        todo = [replace(s, video=str(_video_path(out, s))) for s in todo]
    if btlogs > 0:
        todo = [replace(s, btlog=str(_video_path(out, s, "btlogs", ".btlog"))) for s in todo]
    prebuild_graphs(todo)
    bar = tqdm(total=len(specs), initial=len(done), desc="episodes", unit="ep", file=sys.stderr,
               disable=not progress or None)
    results = local_results(todo, workers) if executor == "local" else ray_results(todo, address)
    path = out / RESULTS_FILE
    if path.exists() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
        with open(path, "a") as f:
            f.write("\n")        # close a line an interruption cut short, so the next row starts clean
    errors = []
    with open(path, "a") as f:
        for row in results:
            bar.update(1)
            if "error" in row:
                errors.append(row)
                log.error("episode %s raised %s", row["key"], row["traceback"])
                continue
            if row["success"] and videos > 0:
                Path(row.pop("video")).unlink(missing_ok=True)     # only failures are worth watching
            if row["success"] and btlogs > 0:
                _unlink_btlog(row.pop("btlog"))
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
            done[row["key"]] = row
            bar.set_postfix_str(_running_rates(done.values()), refresh=False)
    bar.close()
    if videos > 0:
        _keep_first_failure_videos(done.values(), videos)
    if btlogs > 0:
        _keep_first_failure_videos(done.values(), btlogs, "btlog")
    if errors:
        raise CompservoError(f"{len(errors)} of {len(todo)} episodes raised an error and were not recorded (the "
                             f"others were; a rerun retries these); the first, {errors[0]['key']}: "
                             f"{errors[0]['error']}")
    return [done[k] for k in keys]


def _video_path(out: Path, spec: EpisodeSpec, folder: str = "videos", suffix: str = ".mp4") -> Path:
    return out / folder / re.sub(r"[^A-Za-z0-9_.=+-]+", "_", spec.label) / f"seed_{spec.seed}{suffix}"


def _unlink_btlog(path: str) -> None:
    Path(path).unlink(missing_ok=True)
    Path(path).with_suffix(".json").unlink(missing_ok=True)


def _keep_first_failure_videos(rows: Iterable[dict], keep: int, kind: str = "video") -> None:
    """Of each point's filmed (kind "video") or logged ("btlog") failures, keep the `keep` with the lowest seeds."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        if r.get(kind):
            by.setdefault(r["label"], []).append(r)
    for rs in by.values():
        for r in sorted(rs, key=lambda r: r["seed"])[keep:]:
            if kind == "btlog":
                _unlink_btlog(r[kind])
            else:
                Path(r[kind]).unlink(missing_ok=True)


def _running_rates(rows: Iterable[dict], limit: int = 4) -> str:
    by: dict[str, list[bool]] = {}
    for r in rows:
        by.setdefault(r["label"], []).append(r["success"])
    items = list(by.items())[-limit:]
    return " ".join(f"{k}: {np.mean(v):.0%}/{len(v)}" for k, v in items)


def prebuild_graphs(specs: list[EpisodeSpec]) -> None:
    """Build (and cache in each bank) every graph the specs will use, so workers only read the edge caches."""
    seen = set()
    for s in specs:
        inputs = tree_inputs(resolve_tree_path(s.tree))
        parts = int(s.partition or inputs.get("partition", 3))
        sim = s.similarity or inputs.get("similarity", "fs")
        key = (s.bank, s.demos, s.task, s.robot, parts, sim)
        if key in seen:
            continue
        seen.add(key)
        demos = open_bank_in_world(s.bank, s.task, s.robot, s.realism, s.demos)
        GraphCache(demos, Path(s.bank), s.task)(parts, sim)
