"""The bench verbs' measurements: `bench servo`, `bench episode` (and what watching costs: --view) and `bench realism`.

`bench servo`: where the time of one servo step goes, at 256×256 on one thread, in two populations of steps.

* Far starts, per DIS preset ("presets"): the servo-check scene, a keyframe above the target shape and starts at
  random offsets (±4 cm, ±15°) that the servo works back from. A step is: render the wrist camera, compute flow
  from the demo keyframe, correspondences + rigid fit, IK and Ruckig smoothing of the goal, then the physics ticks
  that execute it; "compute" is flow + fit (+ prior) + IK + smoothing, each part timed. "compute_near" and
  "compute_far" split the steps by whether the plain (or warm-started) flow sufficed or a coarse prior ran.
* Task steps ("episodes"): every servo iteration of shape-sort episodes (the shipped tree, the default DIS preset),
  as `PartServo` times it: from the frame to the motion started (alignment, clip, IK, smoothing). The steps a task
  takes: a servo keyframe is reached by feed-forward first, so a part's first alignment starts far and the next
  ones near.
"""
from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from executive.evaluation.provenance import machine, provenance
from executive.evaluation.servo_check import keyframe_above_target
from robots.atomic import write_atomic
from robots.sim.profiles import DEFAULT_PROFILE
from robots.sim.tasks import make_env
from robots.smoothing import plan_joint_move
from skills.servoing.alignment import AlignmentConfig, align
from skills.servoing.tracking import TrackingConfig, clip_motion
from skills.vision.flow import DEFAULT_DIS_PRESET, DISFlow

DIS_PRESETS = ("ultrafast", "fast", "medium")


@contextmanager
def single_thread():
    """One thread for OpenCV, torch and BLAS, as the issue's figures ask."""
    import cv2
    import torch
    from threadpoolctl import threadpool_limits
    cv_threads, torch_threads = cv2.getNumThreads(), torch.get_num_threads()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        cv2.setNumThreads(cv_threads)
        torch.set_num_threads(torch_threads)


def _stats(xs: list[float]) -> dict:
    a = np.asarray(xs) * 1e3
    return {"median_ms": round(float(np.median(a)), 3), "p95_ms": round(float(np.percentile(a, 95)), 3), "n": a.size}


def bench_servo(robot: str = "iiwa", trials: int = 10, seed: int = 0, presets=DIS_PRESETS, iterations: int = 12,
                progress=None, episodes: int = 0, episode_seed: int = 1000,
                search: str = AlignmentConfig.search) -> dict:
    """Per-step timings per DIS preset from far starts, and over the servo steps of `episodes` shape-sort episodes
    (seeds from `episode_seed`), with the alignment's prior `search`; medians and 95th percentiles in ms."""
    results = {"machine": machine(), **provenance(), "robot": robot, "image": "256x256", "threads": 1,
               "search": search, "presets": {}}
    with single_thread():
        for preset in presets:
            env = make_env("shape_sort", robot)
            try:
                results["presets"][preset] = _bench_preset(env, DISFlow(preset), trials, seed, iterations, progress,
                                                              AlignmentConfig(search=search))
            finally:
                env.close()
        if episodes:
            results["episodes"] = _bench_task_steps(robot, episodes, episode_seed, progress, search)
    return results


def _bench_task_steps(robot: str, episodes: int, seed: int, progress, search: str) -> dict:
    from executive.evaluation.episode import EpisodeConfig, run_episode

    steps, successes, kinds = [], [], {}
    for e in range(episodes):
        r = run_episode(EpisodeConfig("shape_sort", robot=robot, seed=seed + e, alignment={"search": search}))
        steps += [step for part in r["parts"] for step in part["servo_steps"]]
        successes.append(bool(r["success"]))
        if progress is not None:
            progress.update(1)
    for step in steps:    # by the motion prior the alignment took ("+planar", "+refine" set aside)
        kinds.setdefault(step["prior"].split("+")[0], []).append(step["wall_ms"] / 1e3)
    return {"tree": "shape_sort", "realism": DEFAULT_PROFILE, "flow": "dis " + DEFAULT_DIS_PRESET, "episodes": episodes,
            "first_seed": seed, "successes": int(sum(successes)),
            "compute": _stats([step["wall_ms"] / 1e3 for step in steps]) if steps else None,
            "by_prior": {k: _stats(v) for k, v in sorted(kinds.items(), key=lambda kv: -len(kv[1]))}}


def _bench_preset(env, flow, trials: int, seed: int, iterations: int, progress, acfg: AlignmentConfig) -> dict:
    tcfg = TrackingConfig()
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    robot = env.robot
    view, T_kf = keyframe_above_target(env)
    t = {k: [] for k in ("render", "flow", "fit", "prior", "ik", "smoothing", "physics", "compute",
                         "compute_near", "compute_far")}
    priors = 0
    for _ in range(trials):
        start = T_kf.copy()
        start[:3, 3] += rng.uniform(-1, 1, 3) * 0.04
        start[:3, :3] = Rotation.from_euler("z", rng.uniform(-1, 1) * np.deg2rad(15)).as_matrix() @ T_kf[:3, :3]
        robot.move_to(start)
        previous = None
        for _ in range(iterations):
            t0 = time.perf_counter()
            obs = robot.observe()
            t1 = time.perf_counter()
            a = previous = align(view, obs, flow, acfg, previous=previous)
            if not a.success:
                break
            goal = clip_motion(obs.T_world_tcp, a.T_world_tcp_goal, tcfg.max_step_translation,
                               tcfg.max_step_rotation)
            t2 = time.perf_counter()
            # What start_move computes, timed on its own: the IK solve, then the jerk-limited move from rest.
            ik = robot.solve_ik(goal)
            t3 = time.perf_counter()
            plan_joint_move(robot.command, ik.q, robot.limits, robot.world.dt)
            t4 = time.perf_counter()
            if not robot.start_move(goal):
                break
            t_moving = time.perf_counter()          # start_move's own IK and planning are not counted again
            robot.wait_motion()
            t5 = time.perf_counter()
            t["render"].append(t1 - t0)
            t["flow"].append(a.timings.get("flow", 0.0))
            t["fit"].append(a.timings.get("fit", 0.0))
            t["prior"].append(a.timings.get("prior", 0.0))
            # Near: the plain or warm-started flow sufficed. Far: it needed a coarse prior (first steps from far).
            far = a.prior.split("+")[0] not in ("none", "warm")
            priors += far
            t["ik"].append(t3 - t2)
            t["smoothing"].append(t4 - t3)
            t["physics"].append(t5 - t_moving)
            t["compute"].append((t2 - t1) + (t4 - t2))
            t["compute_far" if far else "compute_near"].append((t2 - t1) + (t4 - t2))
            if a.loss < tcfg.threshold:
                break
        if progress is not None:
            progress.update(1)
    out = {k: _stats(v) for k, v in t.items() if v}
    out["steps"] = len(t["compute"])
    out["steps_with_prior"] = priors
    return out


def bench_episode(episodes: int = 5, seed: int = 1000, robot: str = "iiwa", progress=None,
                  realism: str = DEFAULT_PROFILE) -> dict:
    """Median shape-sort episode wall time on one core (default bank, tree shape_sort) and where it goes.

    Wall times come from plain runs; the shares from the same episodes run again under cProfile (which slows
    Python code a little more than the C++ renderer and physics, so the shares lean slightly towards Python).
    Render = TinyRenderer calls, physics = stepSimulation, flow = DIS (or RAFT) inside frame alignment, prior = the
    coarse motion priors (depth candidates, the object's template match, the scene's ORB match), fit = RANSAC,
    planning = graph queries (their FS flow included), setup = opening the bank and building the simulator and
    the tree. Shares are of the whole episode (setup and reset included); the wall time is the ticking alone.
    """
    import cProfile
    import pstats

    from executive.evaluation.episode import EpisodeConfig, run_episode

    walls, successes, totals = [], [], {}
    with single_thread():
        for e in range(episodes):
            cfg = EpisodeConfig("shape_sort", robot=robot, seed=seed + e, realism=realism)
            r = run_episode(cfg)
            walls.append(r["wall_seconds_ticking"])
            successes.append(r["success"])
            prof = cProfile.Profile()
            prof.enable()
            run_episode(cfg)
            prof.disable()
            for name, secs in _episode_buckets(pstats.Stats(prof)).items():
                totals[name] = totals.get(name, 0.0) + secs
            if progress is not None:
                progress.update(1)
    whole = totals.pop("_total")
    shares = {k: v / whole for k, v in totals.items()}
    shares["other"] = max(0.0, 1.0 - sum(shares.values()))
    return {"episodes": episodes, "first_seed": seed, "robot": robot, "realism": str(realism),
            "success_rate": float(np.mean(successes)),
            "median_episode_wall_seconds_one_core": float(np.median(walls)),
            "wall_seconds": [round(w, 3) for w in walls], "shares": shares, "machine": machine(), **provenance()}


class _Recorder:
    """A watcher that keeps the run's Watch, to read its per-tick cost afterwards."""

    def open(self, watch) -> None:
        self.watch = watch

    def tick(self, snapshot) -> None:
        pass

    def close(self) -> None:
        pass


def _read_events(url: str, stop) -> None:
    """A page's event stream, read and dropped: the page server then copies images and blackboards too."""
    import urllib.request
    try:
        with urllib.request.urlopen(url + "events", timeout=5) as r:
            while not stop.is_set() and r.readline():
                pass
    except OSError:
        pass


def bench_watch(episodes: int = 5, seed: int = 1000, robot: str = "iiwa", progress=None,
                realism: str = DEFAULT_PROFILE) -> dict:
    """What watching costs a tick (`bench episode --view`): the same episodes run plain and with Groot2's monitor,
    a .btlog and the page (one event-stream client connected). Per tick: the wall time of Watch.after_tick (the
    status snapshot and every watcher); per episode: the ticking wall time with and without. The results also
    say whether the watched episodes were the same (apart from wall times)."""
    import socket
    import tempfile
    import threading

    from executive.evaluation.episode import EpisodeConfig, run_episode, without_wall_times
    from executive.watch.groot import GrootServer
    from executive.watch.view_server import ViewServer

    def port_pair() -> int:
        while True:
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", 0))
                try:
                    b.bind(("127.0.0.1", a.getsockname()[1] + 1))
                except OSError:
                    continue
                return a.getsockname()[1]

    per_tick, plain_walls, watched_walls, same = [], [], [], []
    with single_thread(), tempfile.TemporaryDirectory(prefix="compservo-bench-watch-") as tmp:
        for e in range(episodes):
            cfg = EpisodeConfig("shape_sort", robot=robot, seed=seed + e, realism=realism)
            plain = run_episode(cfg)
            groot, view, rec = GrootServer(port_pair()), ViewServer(0), _Recorder()
            stop = threading.Event()
            reader = threading.Thread(target=_read_events, args=(view.url, stop), daemon=True)
            reader.start()
            try:
                cfg.btlog = Path(tmp) / f"seed_{seed + e}.btlog"
                watched = run_episode(cfg, watchers=[groot, view, rec])
            finally:
                stop.set()
                groot.shutdown()
                view.shutdown()
            per_tick += rec.watch.seconds
            plain_walls.append(plain["wall_seconds_ticking"] / plain["ticks"])
            watched_walls.append(watched["wall_seconds_ticking"] / watched["ticks"])
            same.append(without_wall_times(plain) == without_wall_times(watched))
            if progress is not None:
                progress.update(1)
    ms = np.asarray(per_tick) * 1e3
    return {"episodes": episodes, "first_seed": seed, "robot": robot, "realism": str(realism), "ticks": len(ms),
            "watchers": ["groot", "btlog", "view (one event-stream client)"],
            "watch_ms_per_tick": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                                  "max": float(ms.max()), "mean": float(ms.mean())},
            "tick_wall_ms_median_plain": float(np.median(plain_walls) * 1e3),
            "tick_wall_ms_median_watched": float(np.median(watched_walls) * 1e3),
            "same_episodes": all(same), "machine": machine(), **provenance()}


def _code(fn) -> tuple[str, str]:
    """cProfile's (file, name) of a Python function. Buckets name the functions themselves, not their files' names,
    so that a moved or renamed function fails here at import instead of leaving its bucket silently at 0 %."""
    code = fn.__code__
    return code.co_filename, code.co_name


def _episode_buckets(stats) -> dict[str, float]:
    """Seconds per bucket from a profile of one episode (see bench_episode)."""
    from executive.context import build_context
    from executive.evaluation.banks import open_bank_in_world
    from executive.evaluation.episode import run_episode
    from executive.nodes.actions import make_plan
    from executive.trees import load_tree
    from robots.sim.realism import Realism
    from robots.sim.scenes import TaskEnv
    from robots.sim.tasks import make_env
    from skills.servoing.alignment import align
    from skills.vision.candidate_prior import candidate_prior
    from skills.vision.flow import DISFlow, RAFTFlow
    from skills.vision.global_motion import SceneMotion, object_similarity
    from skills.vision.rigid import ransac_rigid, ransac_yaw

    def cum(fns=(), builtin: str | None = None, called_from=None) -> float:
        want = {_code(f) for f in fns}
        total = 0.0
        for (file, _, func), (_, _, _, ct, callers) in stats.stats.items():
            if not ((file, func) in want or (builtin is not None and builtin in func)):
                continue
            if called_from is None:
                total += ct
            else:
                total += sum(c[3] for (cf, _, _), c in callers.items() if cf == called_from)
        return total
    in_alignment = _code(align)[0]
    out = {
        "render": cum(builtin="getCameraImage"),
        "physics": cum(builtin="stepSimulation"),
        "flow": cum([DISFlow.flow, RAFTFlow.flow], called_from=in_alignment),
        "prior": cum([candidate_prior, object_similarity, SceneMotion.estimate], called_from=in_alignment),
        "fit": cum([ransac_rigid, ransac_yaw], called_from=in_alignment),
        "planning": cum([make_plan]),
        # The realism layer: sensor models on every frame, and the scene's draws and distractors at reset.
        "realism": cum([Realism.measure, Realism.__init__, TaskEnv._place_distractors]),
        # Before the first tick: open the bank, build the simulator and the tree.
        "setup": cum([open_bank_in_world, make_env, build_context, load_tree]),
    }
    # The whole episode, reset included: the realism bucket's draws, and some render and physics, happen there.
    out["_total"] = cum([run_episode])
    return out


# --- realism ---------------------------------------------------------------------------------------------------------
REALISM_FACTORS = {
    # factor: (levels, what a level means)
    "depth_noise": ((0.0, 1.0, 2.0, 3.0), "x realistic's disparity RMS"),
    "lighting": ((0, 1), "light redrawn between keyframe and servo: off / on"),
    "camera_offset": (((0.0, 0.0), (1.0, 0.5), (2.5, 1.0), (5.0, 2.0)),
                      "re-mount between keyframe and servo: mm / deg"),
    "distractors": ((0, 1, 2, 3, 4), "distractor objects on the table"),
}


def bench_realism(robot: str = "iiwa", trials: int = 10, seed: int = 0, base: str = DEFAULT_PROFILE,
                  progress=None) -> dict:
    """The servo check under `base` with one factor changed at a time; median final error and converged rate.

    Every level runs the same keyframe scene and the same random starts (same seed), so levels differ only in the
    factor. Lighting and camera offset change between recording the keyframe and servoing, as between a demo and
    an episode: the light drawn again from the profile, the camera re-mounted (on top of the base profile's own
    re-mount between demos and episodes, which `realistic` does not have). (A mount that stays put is invisible to a
    servo that returns the camera to where the demo's was; one fixed light is what every episode has.)
    """
    from executive.evaluation.servo_check import ServoCheckConfig, servo_check
    from robots.sim.profiles import load_profile
    profile = load_profile(base)
    rows = []
    for factor, (levels, meaning) in REALISM_FACTORS.items():
        for level in levels:
            extra = {}
            if factor == "depth_noise":
                prof = profile.scaled(depth_noise=level)
            elif factor == "lighting":
                prof, extra = profile, {"relight": bool(level)}
            elif factor == "distractors":
                prof = profile.scaled(distractors=level)
            else:
                prof, extra = profile, {"remount_mm": level[0], "remount_deg": level[1]}
            r = servo_check(robot, ServoCheckConfig(trials=trials, seed=seed, realism=prof, **extra))
            rows.append({"factor": factor, "level": list(level) if isinstance(level, tuple) else level,
                         "meaning": meaning, "converged_rate": r["converged_rate"],
                         "median_position_error_mm": r["median_position_error_mm"],
                         "median_yaw_error_deg": r["median_yaw_error_deg"],
                         "p95_position_error_mm": r["p95_position_error_mm"], "trials": trials,
                         "distractors_placed": len(r["world"]["distractors"])})
            if progress is not None:
                progress.update(1)
    return {"robot": robot, "base_profile": profile.name, "base_profile_key": profile.key(), "trials": trials,
            "seed": seed, "rows": rows, "machine": machine(), **provenance()}


def plot_realism(result: dict, path) -> None:
    """One panel per factor: median final position error (bars) and converged rate (line) per level."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    factors = list(REALISM_FACTORS)
    fig, axes = plt.subplots(1, len(factors), figsize=(3.6 * len(factors), 3.4))
    for ax, factor in zip(axes, factors):
        rows = [r for r in result["rows"] if r["factor"] == factor]
        labels = ["/".join(f"{v:g}" for v in r["level"]) if isinstance(r["level"], list) else f"{r['level']:g}"
                  for r in rows]
        x = np.arange(len(rows))
        ax.bar(x, [r["median_position_error_mm"] for r in rows], color="tab:blue", alpha=0.7)
        ax.set_xticks(x, labels)
        ax.set_ylabel("median final error (mm)", color="tab:blue")
        ax.set_title(factor.replace("_", " "), fontsize=10)
        ax.set_xlabel(REALISM_FACTORS[factor][1], fontsize=7)
        ax2 = ax.twinx()
        ax2.plot(x, [r["converged_rate"] for r in rows], "o-", color="tab:red")
        ax2.set_ylim(0, 1.05)
        ax2.set_ylabel("converged rate", color="tab:red")
    fig.suptitle(f"servo check ({result['robot']}, {result['trials']} trials per level) around the "
                 f"{result['base_profile']} profile", fontsize=10)
    fig.tight_layout()
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)
