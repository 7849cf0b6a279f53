"""Scripted-expert runs recorded as demonstrations, into a bank.

The expert is privileged (it reads the simulator's object poses), so this is evaluation machinery: it joins the
simulator (robots/sim) with the bank (skills/memory) through the one recorder, `skills.memory.recorder`.
"""
from __future__ import annotations

import hashlib
import inspect
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import robots
from robots.errors import CompservoError
from robots.sim import experts
from robots.sim.experts import Waypoint, run_expert
from robots.sim.profiles import bank_realism
from robots.sim.scenes import DEMONSTRATION_RESET, TaskEnv
from robots.sim.world import PHYSICS_HZ
from skills.memory import Bank, Demonstration, recorder as demo_recorder
from skills.memory.bank import note_recording
from skills.memory.recorder import DemoRecorder


log = logging.getLogger(__name__)
CONTROL_RATE_HZ = 10.0


# The simulated world a demo is recorded in, besides the expert: scenes, camera, arm, physics, and the robots' own
# files (their kinematics, camera mounts and specs). Realism profiles are keyed on their own (banks.py).
ROBOTS = Path(robots.__file__).parent
SIMULATOR_FILES = ("sim/*.py", "*.py", "data/*.yaml")


def recording_digest() -> str:
    """A hash of the code a demo is recorded by: the scripted expert's, the recorder's and the simulator's. A bank
    recorded on first use by other code is recorded again (executive/evaluation/banks.py), so that a cached bank is
    never older than the world it stands for."""
    h = hashlib.sha1()
    for module in (experts, demo_recorder):
        h.update(inspect.getsource(module).encode())
    h.update(inspect.getsource(_ExpertRecorder).encode() + inspect.getsource(record_demo).encode())
    for path in sorted({f for pattern in SIMULATOR_FILES for f in ROBOTS.glob(pattern)}):
        h.update(path.relative_to(ROBOTS).as_posix().encode() + path.read_bytes())
    return h.hexdigest()[:12]


class _ExpertRecorder:
    """Feeds the recorder from the simulated arm: a row at the control rate (a physics-tick listener) and a
    keyframe at the end of each expert waypoint, its mask from the scene's segmentation."""

    def __init__(self, env: TaskEnv, control_rate_hz: float, frame_images: bool):
        self.env, self.robot = env, env.robot
        self.every = max(1, int(round(PHYSICS_HZ / control_rate_hz)))
        self.demo = DemoRecorder(self.robot.tcp_pose(), frame_images)
        self.mask_label = "target_shape"
        self.last_tick = -1

    def _frame(self) -> None:
        q, _ = self.robot.joint_state()
        tcp, opening, images = self.robot.kin.fk(q), self.robot.gripper_opening(), {}
        if self.demo.frame_images:
            f, seg = self.robot.render()
            images = {"rgb": f.rgb, "depth": f.depth, "mask": self.env.foreground_mask(seg, self.mask_label)}
        self.demo.row(tcp, opening, q, **images)
        self.last_tick = self.env.world.ticks

    def on_tick(self, tick: int) -> None:
        if tick % self.every == 0:
            self._frame()

    def before(self, wp: Waypoint) -> None:
        if wp.tcp_pose is not None:
            self.demo.goal = np.asarray(wp.tcp_pose, dtype=float)
        if wp.gripper_action != "none":
            self.demo.gripper_cmd = 1.0 if wp.gripper_action == "open" else 0.0

    def after(self, wp: Waypoint, info: dict) -> None:
        """A keyframe at the end of each waypoint: the state the method must reproduce there."""
        self.mask_label = wp.mask_label
        self.robot.await_current_frame()      # the keyframe's image shows the pose it is recorded with
        if self.last_tick != self.env.world.ticks:
            self._frame()
        f, seg = self.robot.render()
        self.demo.keyframe(wp.name, wp.kind, wp.gripper_action, f.rgb, f.depth,
                           self.env.foreground_mask(seg, wp.mask_label), wp.mask_label)


def record_demo(env: TaskEnv, seed: int, control_rate_hz: float = CONTROL_RATE_HZ,
                frame_images: bool = False) -> tuple[Demonstration | None, dict]:
    """One expert run on the scene of `seed`; the demonstration if it succeeded, else None. Also the final info.

    Demos are taken under the scene's realism profile (its camera, light and arm), on a table without distractors,
    with the camera on the session's mount (an episode's may have been re-mounted since).
    """
    env.reset(seed=seed, options=dict(DEMONSTRATION_RESET))
    rec = _ExpertRecorder(env, control_rate_hz, frame_images)
    rec._frame()
    env.world.add_tick_listener(rec.on_tick)
    try:
        info = run_expert(env, on_waypoint=rec.after, before_waypoint=rec.before)
    finally:
        env.world.remove_tick_listener(rec.on_tick)
    if not info["success"]:
        return None, info
    demo = rec.demo.demonstration(env.config.robot, env.config.task, env.truth.target, seed, PHYSICS_HZ / rec.every,
                                  env.robot.camera.K.copy(), env.spec_robot.camera.T_tcp_cam.copy())
    return demo, info


@dataclass
class RecordResult:
    recorded: int
    attempted: int
    seconds_per_demo: float
    bytes_per_demo: float
    ids: list[str]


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
    note_recording(bank, env.robot.spec, bank_realism(env.profile), len(ids), attempted, expert=recording_digest())
    return RecordResult(len(ids), attempted, elapsed / max(1, len(ids)), float(np.median(sizes)) if sizes else 0.0, ids)
