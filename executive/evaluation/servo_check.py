"""`compservo servo-check`: the FlowControl alignment test, made stricter.

Record one keyframe looking down at the target shape, start the TCP from random offsets (up to ±4 cm per axis and
±15° yaw) and servo back to it from the wrist camera alone. The keyframe's recorded TCP pose is the ground truth
(the scene is static), so errors are exact. The scene's segmentation is read once, for the demo-side mask.

The keyframe is a demonstration and the servo an episode: the keyframe is recorded with the camera on the session's
mount, and the camera is then re-mounted as the profile re-mounts it between demos and episodes (harsh; none in
realistic), before any re-mount of the check's own. A re-mount moves the tool against the camera, so a servo that
returns the camera to the keyframe's view leaves the tool off by it: the errors are given against the keyframe's TCP
pose (what the tool does) and against the TCP pose at which the re-mounted camera sees the keyframe's view (what a
camera servo can reach, "view_*"), with the re-mount's own offset between the two.

With `calibrate` the camera's mount is calibrated as a lab calibrates it after putting a camera back
(`robots/calibration.py`, a ChArUco board in the cleared cell): once on the keyframe's mount, which the keyframe then
records, and once on the re-mounted camera, which the observations then report. Alignment takes each side's mount
(`skills/servoing/alignment.py`), so the servo returns the tool, not the camera, to the keyframe.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from executive.evaluation.provenance import provenance
from robots.angles import wrap_angle
from robots.sim.calibration_board import calibrate_in_sim
from robots.sim.experts import ScriptedExpert, tcp_yaw
from robots.sim.profiles import DEFAULT_PROFILE, RealismProfile
from robots.sim.shapes import get_shape
from robots.sim.tasks import make_env
from skills.servoing.alignment import AlignmentConfig, align
from skills.servoing.demo_view import DemoView
from skills.servoing.tracking import TrackingConfig, clip_motion
from skills.vision.flow import make_flow


KEYFRAME_CAMERA_HEIGHT = 0.22     # camera above the object's top face, metres


@dataclass(frozen=True)
class ServoCheckConfig:
    trials: int = 20
    seed: int = 0
    flow: str = "dis"                 # "dis", "raft" (needs raft_weights) or "oracle" (sim ground truth, ablation)
    raft_weights: str | None = None
    mode: str = "yaw"
    max_offset: float = 0.04
    max_yaw: float = np.deg2rad(15.0)
    iterations: int = 30
    threshold: float = 0.0005         # loss (m) at which a trial counts as converged
    realism: str | RealismProfile = DEFAULT_PROFILE   # the world (robots/data/realism/)
    # The camera taken off and put back between recording the keyframe and servoing (mm, deg; a fixed direction), on
    # top of the profile's own re-mount: the servo returns the camera, not the TCP, to the keyframe, so the TCP error
    # is about this offset.
    remount_mm: float = 0.0
    remount_deg: float = 0.0
    # The light drawn again from the profile between keyframe and servo, as a demo and a live view are lit on two
    # days (the lighting within one episode is otherwise fixed).
    relight: bool = False
    # Hand-eye calibrate the keyframe's camera mount and the re-mounted one (see the module docstring).
    calibrate: bool = False
    search: str = AlignmentConfig.search   # the alignment's prior search (AlignmentConfig.search)


def _errors(T: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """Position error (mm) and yaw error (deg) of a TCP pose against the reference."""
    return (float(np.linalg.norm(T[:3, 3] - T_ref[:3, 3]) * 1e3),
            float(abs(np.rad2deg(wrap_angle(tcp_yaw(T) - tcp_yaw(T_ref))))))


def remount_offset(mm: float, deg: float) -> np.ndarray:
    """A camera re-mount of `mm` along a fixed oblique direction and `deg` about a fixed oblique axis."""
    axis = np.array([1.0, -1.0, 0.5]) / 1.5
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(axis * np.deg2rad(deg)).as_matrix()
    T[:3, 3] = axis * mm * 1e-3
    return T


def keyframe_above_target(env) -> tuple[DemoView, np.ndarray]:
    """Record a keyframe with the camera KEYFRAME_CAMERA_HEIGHT above the target shape: (view, T_world_tcp).

    The mask comes from the scene's segmentation, as a demo's would; the live side never gets one.
    """
    T_obj = env.object_pose()
    # The camera sits -T_tcp_cam[2, 3] behind the TCP along the (downward) tool axis.
    camera_z = get_shape(env.truth.target).height + KEYFRAME_CAMERA_HEIGHT
    T_kf = ScriptedExpert(env).camera_over(T_obj[:2, 3], camera_z + env.spec_robot.camera.T_tcp_cam[2, 3],
                                           tcp_yaw(env.robot.tcp_pose()))
    env.robot.move_to(T_kf)
    env.robot.await_current_frame()           # the keyframe's image shows the pose it is recorded with
    T_kf = env.robot.tcp_pose()
    frame, seg = env.robot.render()
    view = DemoView(frame.rgb, frame.depth, env.foreground_mask(seg, "target_shape"), frame.K, T_kf,
                    env.robot.camera_mount.copy())
    return view, T_kf


def _calibrations(robot: str, cfg: ServoCheckConfig, extra: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray, dict]:
    """The keyframe's and the re-mounted camera's mounts (`extra`: the check's own re-mount) as a hand-eye
    calibration finds them in the check's world, and their errors against the true mounts (evaluation only)."""
    demo, demo_scores = calibrate_in_sim(robot, cfg.realism, cfg.seed, demonstration=True)
    live, live_scores = calibrate_in_sim(robot, cfg.realism, cfg.seed, remount=extra)
    errors = {side: {k: round(scores[k], 4) for k in ("position_error_mm", "rotation_error_deg")}
              for side, scores in (("keyframe", demo_scores), ("episode", live_scores))}
    return demo.T_tcp_cam, live.T_tcp_cam, errors


def servo_check(robot: str, cfg: ServoCheckConfig, progress=None) -> dict:
    t_start = time.perf_counter()
    extra = remount_offset(cfg.remount_mm, cfg.remount_deg) if cfg.remount_mm or cfg.remount_deg else None
    mount_demo, mount_live, calibration = _calibrations(robot, cfg, extra) if cfg.calibrate else (None, None, None)
    env = make_env("shape_sort", robot, realism=cfg.realism)
    # The oracle reads both camera poses from the simulator, so it is built per step below.
    flow = None if cfg.flow == "oracle" else make_flow(cfg.flow, **({"weights": cfg.raft_weights}
                                                                    if cfg.flow == "raft" else {}))
    acfg = AlignmentConfig(mode=cfg.mode, seed=cfg.seed, search=cfg.search)
    tcfg = TrackingConfig()
    rng = np.random.default_rng(cfg.seed)
    trials = []
    try:
        env.reset(seed=cfg.seed, options={"demonstration": True})
        if mount_demo is not None:
            env.robot.use_camera_calibration(mount_demo)
        view, T_kf = keyframe_above_target(env)
        T_world_cam_kf = T_kf @ env.robot.realism.T_tcp_cam          # the keyframe's true camera pose
        # From here an episode: the profile's re-mount since the demo, then the check's own.
        env.realism.end_demonstration()
        if extra is not None:
            env.robot.remount_camera(extra)
        if cfg.relight:
            env.robot.realism.redraw_light(cfg.seed + 1)
        if mount_live is not None:
            env.robot.use_camera_calibration(mount_live)
        # Where the TCP is when the re-mounted camera sees the keyframe's view: the best a camera servo can do. The
        # tool's error against the keyframe's TCP pose is that error plus the re-mount's (see the module docstring).
        T_view = T_world_cam_kf @ np.linalg.inv(env.robot.realism.T_tcp_cam)
        remount = _errors(T_view, T_kf)
        for _ in range(cfg.trials):
            offset = np.eye(4)
            offset[:3, :3] = Rotation.from_euler("z", rng.uniform(-1, 1) * cfg.max_yaw).as_matrix()
            offset[:3, 3] = rng.uniform(-1, 1, 3) * cfg.max_offset
            start = T_kf.copy()
            start[:3, 3] += offset[:3, 3]
            start[:3, :3] = offset[:3, :3] @ T_kf[:3, :3]
            env.robot.move_to(start)
            first, converged, it, previous = None, False, 0, None
            for it in range(1, cfg.iterations + 1):
                obs = env.robot.observe()
                step_flow = flow or make_flow("oracle", demo_depth=view.depth, K_demo=view.K,
                                              T_world_cam_demo=T_kf @ view.T_tcp_cam, K_live=obs.intrinsics,
                                              T_world_cam_live=obs.T_world_cam)
                a = align(view, obs, step_flow, acfg, previous=previous)
                if first is None:
                    first = _errors(a.T_world_tcp_goal, T_kf) if a.success else (float("inf"), float("inf"))
                if not a.success:
                    continue
                previous = a
                if a.loss < cfg.threshold:
                    env.robot.move_to(a.T_world_tcp_goal)
                    converged = True
                    break
                env.robot.move_to(clip_motion(obs.T_world_tcp, a.T_world_tcp_goal, tcfg.max_step_translation,
                                              tcfg.max_step_rotation))
            pos, yaw = _errors(env.robot.tcp_pose(), T_kf)
            view_pos, view_yaw = _errors(env.robot.tcp_pose(), T_view)
            trials.append({"converged": converged, "iterations": it, "position_error_mm": pos, "yaw_error_deg": yaw,
                           "view_position_error_mm": view_pos, "view_yaw_error_deg": view_yaw,
                           "first_position_error_mm": first[0], "first_yaw_error_deg": first[1]})
            if progress is not None:
                progress.update(1)
    finally:
        env.close()
    conv = [t for t in trials if t["converged"]]

    def med(key, rows):
        return float(np.median([t[key] for t in rows])) if rows else float("nan")

    def p95(key, rows):
        return float(np.percentile([t[key] for t in rows], 95)) if rows else float("nan")
    return {
        "robot": robot, "realism": str(cfg.realism), "flow": cfg.flow, "mode": cfg.mode, "search": cfg.search,
        "trials": cfg.trials, "seed": cfg.seed, "world": env.realism.truth(),
        "converged_rate": len(conv) / len(trials),
        "median_position_error_mm": med("position_error_mm", conv), "p95_position_error_mm": p95("position_error_mm", conv),
        "median_yaw_error_deg": med("yaw_error_deg", conv), "p95_yaw_error_deg": p95("yaw_error_deg", conv),
        "median_view_position_error_mm": med("view_position_error_mm", conv),
        "median_view_yaw_error_deg": med("view_yaw_error_deg", conv),
        "remount_tcp_offset_mm": remount[0], "remount_tcp_offset_deg": remount[1],
        "calibrated": cfg.calibrate, "calibration_error": calibration,
        "median_iterations": med("iterations", conv),
        "first_estimate_median_position_error_mm": med("first_position_error_mm", trials),
        "first_estimate_median_yaw_error_deg": med("first_yaw_error_deg", trials),
        "seconds": round(time.perf_counter() - t_start, 2), **provenance(),
        "trial_results": trials,
    }
