"""Record scripted-expert runs as demonstrations, and evaluate the expert.

This sits in executive/ because it joins the simulator (robots/sim) with the bank schema (skills/memory).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from robots.errors import CompservoError
from robots.paths import home_dir
from robots.sim.experts import Waypoint, run_expert
from robots.sim.realism import DEFAULT_PROFILE, PROFILE_DIR, PROFILES, RealismProfile, load_profile
from robots.sim.scenes import TaskEnv
from robots.sim.world import PHYSICS_HZ
from skills.memory import Bank, Demonstration, Keyframe

log = logging.getLogger(__name__)
CONTROL_RATE_HZ = 10.0


def default_bank_dir(task: str, robot: str, realism: str | RealismProfile = DEFAULT_PROFILE,
                     every_shape: bool = False) -> Path:
    """Where `record` writes and `run` looks when no bank is given: $COMPSERVO_HOME/banks/PROFILE/TASK_ROBOT, and
    TASK_ROBOT_shapes (demos of every shape) for scenes of several objects.

    One folder per realism profile, so switching profiles never finds a bank recorded in another world. A user's
    profile file gets its name and the hash of its numbers.
    """
    return home_dir() / "banks" / profile_tag(realism) / f"{task}_{robot}{'_shapes' if every_shape else ''}"


def profile_tag(realism: str | RealismProfile) -> str:
    """A shipped profile's name; for a user's profile file, its name and the hash of its numbers."""
    p = load_profile(realism)
    shipped = p.name in PROFILES and Path(p.source) == PROFILE_DIR / f"{p.name}.yaml"
    return p.name if shipped else f"{p.name}-{p.key()}"


def bank_realism(profile: RealismProfile) -> dict:
    """What a bank records of the world its demos were taken in (bank.json "realism")."""
    return {"name": profile.name, "key": profile.key()}


def software_version() -> str:
    try:
        return metadata.version("compservo")
    except metadata.PackageNotFoundError:
        return "0+unknown"


class _Recorder:
    """Samples proprioception at the control rate and a full RGB-D + mask snapshot at every keyframe."""

    def __init__(self, env: TaskEnv, control_rate_hz: float, frame_images: bool):
        self.env, self.robot = env, env.robot
        self.every = max(1, int(round(PHYSICS_HZ / control_rate_hz)))
        self.frame_images = frame_images
        self.rows: dict[str, list] = {k: [] for k in ("tcp", "grip", "q", "goal", "cmd", "rgb", "depth", "mask")}
        self.keyframes: list[Keyframe] = []
        self.goal = self.robot.tcp_pose()
        self.gripper_cmd = 1.0
        self.mask_label = "target_shape"
        self.last_tick = -1
        self.last_kf_pose = None

    def _frame(self) -> None:
        r = self.rows
        q, _ = self.robot.joint_state()
        r["tcp"].append(self.robot.kin.fk(q))
        r["grip"].append(self.robot.gripper_opening())
        r["q"].append(q)
        r["goal"].append(self.goal.copy())
        r["cmd"].append(self.gripper_cmd)
        if self.frame_images:
            f, seg = self.robot.render()
            r["rgb"].append(f.rgb)
            r["depth"].append(f.depth)
            r["mask"].append(self.env.foreground_mask(seg, self.mask_label))
        self.last_tick = self.env.world.ticks

    def on_tick(self, tick: int) -> None:
        if tick % self.every == 0:
            self._frame()

    def before(self, wp: Waypoint) -> None:
        if wp.tcp_pose is not None:
            self.goal = np.asarray(wp.tcp_pose, dtype=float)
        if wp.gripper_action != "none":
            self.gripper_cmd = 1.0 if wp.gripper_action == "open" else 0.0

    def after(self, wp: Waypoint, info: dict) -> None:
        """A keyframe at the end of each waypoint: the state the method must reproduce there."""
        self.mask_label = wp.mask_label
        if self.last_tick != self.env.world.ticks:
            self._frame()
        f, seg = self.robot.render()
        T = self.rows["tcp"][-1]
        rel = np.eye(4) if self.last_kf_pose is None else np.linalg.inv(self.last_kf_pose) @ T
        self.last_kf_pose = T
        self.keyframes.append(Keyframe(
            frame=len(self.rows["tcp"]) - 1, name=wp.name, kind=wp.kind, gripper_action=wp.gripper_action,
            rel_motion=rel, rgb=f.rgb, depth=f.depth, mask=self.env.foreground_mask(seg, wp.mask_label),
            mask_label=wp.mask_label))


def record_demo(env: TaskEnv, seed: int, control_rate_hz: float = CONTROL_RATE_HZ,
                frame_images: bool = False) -> tuple[Demonstration | None, dict]:
    """One expert run on the scene of `seed`; the demonstration if it succeeded, else None. Also the final info.

    Demos are taken under the scene's realism profile (its camera, light and arm), on a table without distractors.
    """
    env.reset(seed=seed, options={"distractors": False})
    rec = _Recorder(env, control_rate_hz, frame_images)
    rec._frame()
    env.world.add_tick_listener(rec.on_tick)
    try:
        info = run_expert(env, on_waypoint=rec.after, before_waypoint=rec.before)
    finally:
        env.world.remove_tick_listener(rec.on_tick)
    if not info["success"]:
        return None, info
    r = rec.rows
    # The first keyframe has no predecessor; rows were appended in time order.
    rec.keyframes[0].rel_motion = np.eye(4)
    demo = Demonstration(
        robot=env.config.robot, task=env.config.task, target_object=env.truth.target, seed=int(seed),
        control_rate_hz=float(PHYSICS_HZ / rec.every), intrinsics=env.robot.camera.K.copy(),
        T_tcp_cam=env.spec_robot.camera.T_tcp_cam.copy(), tcp_poses=np.array(r["tcp"]),
        gripper_opening=np.array(r["grip"], dtype=float), joint_positions=np.array(r["q"]),
        action_tcp_goal=np.array(r["goal"]), action_gripper=np.array(r["cmd"], dtype=float),
        keyframes=rec.keyframes,
        frame_rgb=np.array(r["rgb"]) if frame_images else None,
        frame_depth=np.array(r["depth"]) if frame_images else None,
        frame_mask=np.array(r["mask"]) if frame_images else None,
        software_version=software_version())
    return demo, info


@dataclass
class RecordResult:
    recorded: int
    attempted: int
    seconds_per_demo: float
    bytes_per_demo: float
    ids: list[str]


def note_recording(bank: Bank, spec, profile: RealismProfile | None, recorded: int, attempted: int) -> None:
    """Add to bank.json what the new demos were recorded with: the robot's setup (its view fingerprint) and the
    world (the realism profile; None on the real cell), and how many runs it took."""
    prev = bank.info() or {}
    setups = dict(prev.get("robot_setup", {}))
    setups[spec.name] = spec.view_fingerprint()
    info = dict(recorded=prev.get("recorded", 0) + recorded, attempted=prev.get("attempted", 0) + attempted,
                robot_setup=setups)
    if profile is not None:
        info["realism"] = bank_realism(profile)
    bank.write_info(**info)


def record_bank(env: TaskEnv, bank: Bank, demos: int, seed: int, frame_images: bool = False,
                max_attempts_factor: int = 3, progress=None) -> RecordResult:
    """Record `demos` successful expert runs on seeds seed, seed+1, ...; failed runs are counted, not stored."""
    if env.config.target_object == "all":
        raise CompservoError("a demonstration shows one target shape: record with --target SHAPE or random")
    recorded_in = (bank.info() or {}).get("realism")
    if len(bank) and recorded_in != bank_realism(env.profile):
        raise CompservoError(f"bank {bank.folder} holds demos recorded under realism profile "
                             f"'{(recorded_in or {'name': 'ideal'})['name']}'; these would be recorded under "
                             f"'{env.profile.name}': record into another folder")
    attempted, ids, t0 = 0, [], time.perf_counter()
    s, since_last = seed, 0
    while len(ids) < demos and attempted < demos * max_attempts_factor:
        demo, info = record_demo(env, s, frame_images=frame_images)
        attempted += 1
        since_last += 1
        s += 1
        if demo is None:
            log.info("seed %d: expert failed at %s", s - 1, info.get("failed_at"))
        else:
            demo.attempts, since_last = since_last, 0   # runs it took, this success included
            ids.append(bank.add(demo))
        if progress is not None:
            progress.update(1 if demo is not None else 0)
            progress.set_postfix(attempted=attempted)
    elapsed = time.perf_counter() - t0
    sizes = [bank.path(i).stat().st_size for i in ids]
    note_recording(bank, env.robot.spec, env.profile, len(ids), attempted)
    return RecordResult(len(ids), attempted, elapsed / max(1, len(ids)), float(np.median(sizes)) if sizes else 0.0, ids)
