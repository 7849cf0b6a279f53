"""Sequence tracking: imitate one demonstration part, keyframe by keyframe, from the wrist camera.

Servo keyframes are reached by feed-forward and then frame alignment repeated until the loss is under the keyframe's
threshold; skip keyframes are reached by the recorded relative motion alone. The feed-forward is the recorded
relative TCP motion from the previous keyframe while the reference object stays the same; at the first servo
keyframe on a new reference (the sorter after the shape was grasped) it is the demo's absolute TCP pose: the fixture
stands where it stood in the demo, give or take its jitter, whereas a relative transport motion from a grasp that
was turned by 15° would land 6 cm off over a 25 cm lever. A servo keyframe whose feed-forward goal is not reachable
(an IK failure) is aligned to from where the arm is; a skip keyframe's is the only way there, so the part fails.
Each keyframe's recorded gripper action runs when it is reached; a recorded close that ends with the fingers shut on
nothing (a missed grasp) fails the part, so that a replanning parent retries it. The threshold grows while a
keyframe takes long (×`growth` per iteration after `grow_after`, like the paper-era code), and a keyframe that
exhausts its iteration budget fails the part with a reason. A frame the servo has used already (a driver that handed
the last one out again: same capture time) is no new evidence: the step ends and the next tick looks again,
instead of aligning it twice, which would count one bad frame's failure again and take a view from before the last
motion for the present one. Every step is bounded and never waits:
`PartServo.step()` polls the running motion or does one alignment and starts at most one motion, so a behaviour tree
ticks it at its control rate and can halt it (`stop()`) mid-motion.
"""
from __future__ import annotations

import enum
import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from robots.errors import CompservoError
from robots.protocol import CONTROL_PERIOD_S, Observation, Robot, gripper_holding
from skills.memory import Demonstration, Part
from skills.servoing.alignment import Alignment, AlignmentConfig, align, prepare
from skills.servoing.demo_view import DemoView
from skills.vision.flow import FlowBackend

log = logging.getLogger(__name__)


class Status(enum.Enum):
    RUNNING = "running"
    SUCCESS = "success"
    FAILURE = "failure"


@dataclass(frozen=True)
class TrackingConfig:
    threshold: float = 0.001          # loss (metres) under which a servo keyframe counts as reached
    grow_after: int = 10              # iterations on one keyframe before the threshold starts to grow
    growth: float = 1.05              # threshold factor per iteration after that
    budget: int = 30                  # alignment iterations per servo keyframe
    max_fit_failures: int = 3         # consecutive failed alignments before the part fails
    max_stale_frames: int = 20        # ticks in a row without a new camera frame (1 s at 20 Hz) before it fails
    max_step_translation: float = 0.03   # per-step motion clip, metres
    max_step_rotation: float = np.deg2rad(15.0)
    final_correction: bool = True     # apply the converged estimate's last small correction
    feed_forward: bool = True         # dead-reckon to a servo keyframe before aligning to it

    def __post_init__(self):
        if (self.threshold <= 0 or self.budget < 1 or self.growth < 1.0 or self.max_fit_failures < 1
                or self.max_stale_frames < 1):
            raise CompservoError("tracking needs threshold > 0, budget >= 1, growth >= 1, max_fit_failures >= 1, "
                                 "max_stale_frames >= 1")

    def threshold_at(self, iteration: int) -> float:
        return self.threshold * self.growth ** max(0, iteration - self.grow_after)


@dataclass
class StepReport:
    status: Status
    keyframe: int                 # index into the demo's keyframes
    keyframe_name: str
    iteration: int
    loss: float = float("nan")
    reason: str = ""


@dataclass
class PartResult:
    status: Status
    reason: str
    steps: int
    alignments: list[Alignment] = field(default_factory=list)
    keyframe: str = ""            # where the part ended (the failing keyframe on FAILURE)
    unreachable_feed_forward: list[str] = field(default_factory=list)   # servo keyframes aligned to without it
    servo_wall_seconds: list[float] = field(default_factory=list)       # each servo iteration's compute


def clip_motion(T_world_tcp: np.ndarray, T_world_goal: np.ndarray, max_translation: float,
                max_rotation: float) -> np.ndarray:
    """Shorten a TCP motion so that no single step exceeds the limits (a bad fit cannot throw the arm)."""
    T_delta = np.linalg.inv(T_world_tcp) @ T_world_goal
    dp = T_delta[:3, 3]
    rv = Rotation.from_matrix(T_delta[:3, :3]).as_rotvec()
    s = min(1.0, max_translation / max(np.linalg.norm(dp), 1e-12), max_rotation / max(np.linalg.norm(rv), 1e-12))
    if s >= 1.0:
        return T_world_goal.copy()
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rv * s).as_matrix()
    T[:3, 3] = dp * s
    return T_world_tcp @ T


def demo_view(demo: Demonstration, k: int) -> DemoView:
    kf = demo.keyframes[k]
    return DemoView(kf.rgb, kf.depth, kf.mask, demo.intrinsics, demo.tcp_poses[kf.frame], demo.T_tcp_cam,
                    depth_prior=mask_depth_prior(demo, k))


def mask_depth_prior(demo: Demonstration, k: int, min_valid: float = 0.5) -> float | None:
    """Median depth of keyframe k's masked surface, taken from the nearest keyframe whose mask has depth.

    Close-up keyframes (before a grasp, at an insertion) lie below an active-stereo camera's minimum range, so their
    own depth is empty. The same surface was seen with depth from farther away a keyframe or two earlier (or later);
    moving that median along the camera's own axis by the recorded TCP motion gives its depth here. None when no
    keyframe of the demo saw the surface with depth.
    """
    def valid_median(j: int) -> float | None:
        kf = demo.keyframes[j]
        z = kf.depth[kf.mask]
        z = z[np.isfinite(z) & (z > 0)]
        return float(np.median(z)) if z.size and z.size >= min_valid * np.count_nonzero(kf.mask) else None

    own = valid_median(k)
    if own is not None:
        return own
    label = demo.keyframes[k].mask_label
    order = sorted((j for j in range(len(demo.keyframes)) if j != k and demo.keyframes[j].mask_label == label),
                   key=lambda j: abs(j - k))
    T_k = demo.tcp_poses[demo.keyframes[k].frame] @ demo.T_tcp_cam
    for j in order:
        z = valid_median(j)
        if z is None:
            continue
        T_j = demo.tcp_poses[demo.keyframes[j].frame] @ demo.T_tcp_cam
        # The surface point on camera j's axis at depth z, seen from camera k: its depth along k's axis.
        point = T_j @ np.array([0.0, 0.0, z, 1.0])
        return float((np.linalg.inv(T_k) @ point)[2])
    return None


class PartServo:
    """Servo one part (keyframes part.start .. part.end of `demo`) on `robot`, one bounded step at a time.

    The part's first keyframe is aligned to directly (the live state is where the previous part ended, not where
    the demo was); later keyframes get the recorded relative motion first.
    """

    def __init__(self, robot: Robot, demo: Demonstration, part: Part, flow: FlowBackend,
                 alignment: AlignmentConfig = AlignmentConfig(), tracking: TrackingConfig = TrackingConfig()):
        if not 0 <= part.start <= part.end < len(demo.keyframes):
            raise CompservoError(f"part {part} does not fit demo with {len(demo.keyframes)} keyframes")
        self.robot, self.demo, self.part, self.flow = robot, demo, part, flow
        self.acfg, self.tcfg = alignment, tracking
        self.k = part.start
        self.entered = False
        self.iteration = 0
        self.fit_failures = 0
        self.stale_frames = 0             # ticks in a row whose frame had been aligned already
        self.last_capture = float("-inf")   # capture time of the last frame aligned
        self.steps = 0
        self.alignments: list[Alignment] = []
        self.previous: Alignment | None = None   # the last successful alignment to this keyframe (search "tracking")
        self.done: StepReport | None = None
        self.reference = demo.keyframes[part.start].mask_label   # what the last servoed keyframe was aligned to
        self._views: dict[int, DemoView] = {}                     # per keyframe: its depth prior is computed once
        self._then = None          # what to do once the running motion has finished (None: no motion running)
        self.unreachable_feed_forward: list[str] = []             # servo keyframes aligned to from where the arm was
        # Per servo iteration, the wall time from the frame to the motion started (alignment, clip, IK, smoothing):
        # what a step costs the controller, on whatever machine runs it.
        self.servo_wall_seconds: list[float] = []
        if demo.keyframes[part.start].kind == "servo":   # its demo-side work before the first frame, not in a step
            self._view(part.start)

    # --- one tick ---------------------------------------------------------------------------------------------
    def step(self) -> StepReport:
        """One tick: while a motion runs, poll it; else do the next bounded piece of work (an alignment, or
        arriving at a keyframe) until a motion has been started or the part has an outcome. Never waits."""
        if self.done is not None:
            return self.done
        if self._then is not None:
            state = self.robot.motion_state()
            if state.moving:
                return self._report(Status.RUNNING)
            then, self._then = self._then, None
            if state.error:
                return self._finish(Status.FAILURE, f"keyframe {self.demo.keyframes[self.k].name}: {state.error}")
            report = then()
            if report is not None:
                return report
        while True:
            report = self._next_piece()
            if report is not None:
                return report

    def stop(self) -> None:
        """Halt the running motion (the node was halted); the part cannot be resumed."""
        if self._then is not None:
            self.robot.stop()
            self._then = None

    def _next_piece(self) -> StepReport | None:
        self.steps += 1
        kf = self.demo.keyframes[self.k]
        if not self.entered:
            self.entered = True
            self.iteration = 0
            self.fit_failures = 0
            self.previous = None
            if self.k != self.part.start and (kf.kind == "skip" or self.tcfg.feed_forward):
                if kf.kind == "servo" and kf.mask_label != self.reference:
                    started = self._move(self.demo.tcp_poses[kf.frame], self._arrived)
                else:
                    started = self._dead_reckon(kf.rel_motion, linear=kf.kind == "skip")
                if started is not None:
                    if kf.kind == "servo":      # its demo-side work while the arm moves there, not in the servo loop
                        self._view(self.k)
                    return started
                if kf.kind == "skip":
                    return self._finish(Status.FAILURE, f"keyframe {kf.name}: recorded motion is not reachable")
                # Alignment needs no feed-forward, only a view of the reference: servo to it from here.
                self.unreachable_feed_forward.append(kf.name)
                log.warning("part %s, keyframe %s: feed-forward goal is not reachable; aligning from the current pose",
                            self.part, kf.name)
            return self._arrived()
        return self._servo_iteration()

    def _arrived(self) -> StepReport | None:
        """At the keyframe's feed-forward pose: a skip keyframe is reached; a servo keyframe is aligned next."""
        kf = self.demo.keyframes[self.k]
        if kf.kind == "servo":
            self.reference = kf.mask_label
            return None
        return self._reached()

    def _servo_iteration(self) -> StepReport | None:
        kf = self.demo.keyframes[self.k]
        obs = self.robot.observe()
        if obs.captured_at <= self.last_capture:          # False for an unknown (NaN) capture time
            self.stale_frames += 1
            if self.stale_frames >= self.tcfg.max_stale_frames:
                return self._finish(Status.FAILURE, f"keyframe {kf.name}: no new camera frame in "
                                                    f"{self.stale_frames} ticks")
            return self._report(Status.RUNNING, reason="waiting for a new camera frame")
        self.stale_frames, self.last_capture = 0, obs.captured_at
        t0 = time.perf_counter()
        try:
            return self._align_and_move(obs)
        finally:
            self.servo_wall_seconds.append(time.perf_counter() - t0)

    def _align_and_move(self, obs: Observation) -> StepReport | None:
        kf = self.demo.keyframes[self.k]
        a = align(self._view(self.k), obs, self.flow, self.acfg, previous=self.previous)
        self.alignments.append(a)
        self.iteration += 1
        if not a.success:
            self.fit_failures += 1
            if self.fit_failures >= self.tcfg.max_fit_failures:
                return self._finish(Status.FAILURE, f"keyframe {kf.name}: alignment failed "
                                                    f"{self.fit_failures} times in a row ({a.reason})")
            return self._report(Status.RUNNING, reason=a.reason)
        self.fit_failures, self.previous = 0, a
        threshold = self.tcfg.threshold_at(self.iteration)
        if a.loss < threshold:
            if self.tcfg.final_correction:
                started = self._move(a.T_world_tcp_goal, lambda: self._reached(loss=a.loss), loss=a.loss)
                if started is not None:
                    return started
            return self._reached(loss=a.loss)
        if self.iteration >= self.tcfg.budget:
            return self._finish(Status.FAILURE, f"keyframe {kf.name}: not converged in {self.iteration} iterations "
                                                f"(loss {a.loss * 1e3:.2f} mm > {threshold * 1e3:.2f} mm)", a.loss)
        goal = clip_motion(obs.T_world_tcp, a.T_world_tcp_goal, self.tcfg.max_step_translation,
                           self.tcfg.max_step_rotation)
        started = self._move(goal, lambda: None, loss=a.loss)
        if started is None:
            return self._finish(Status.FAILURE, f"keyframe {kf.name}: servo goal is not reachable", a.loss)
        return started

    # --- helpers --------------------------------------------------------------------------------------------
    def _view(self, k: int) -> DemoView:
        if k not in self._views:
            self._views[k] = prepare(demo_view(self.demo, k), self.acfg)
        return self._views[k]

    def _move(self, T_world_tcp: np.ndarray, then, linear: bool = False, loss: float = float("nan")
              ) -> StepReport | None:
        """Start a motion and run `then` once it has finished; None (nothing started) when it is not reachable."""
        if not self.robot.start_move(T_world_tcp, linear=linear):
            return None
        self._then = then
        return self._report(Status.RUNNING, loss=loss)

    def _dead_reckon(self, rel_motion: np.ndarray, linear: bool) -> StepReport | None:
        goal = self.robot.tcp_pose() @ rel_motion
        started = self._move(goal, self._arrived, linear=True) if linear else None
        return started if started is not None else self._move(goal, self._arrived)

    def _reached(self, loss: float = float("nan")) -> StepReport | None:
        """At the keyframe: run its recorded gripper action, then finish the part or go on to the next keyframe."""
        kf = self.demo.keyframes[self.k]
        if kf.gripper_action in ("close", "open"):
            close = kf.gripper_action == "close"
            self.robot.start_gripper(close=close)
            self._then = (lambda: self._after_close(loss)) if close else (lambda: self._next_keyframe(loss))
            return self._report(Status.RUNNING, loss=loss)
        return self._next_keyframe(loss)

    def _after_close(self, loss: float) -> StepReport | None:
        """A grasp that missed shuts the fingers; going on would carry an empty hand through the rest of the plan."""
        if not gripper_holding(self.robot.gripper_opening(), self.robot.max_gripper_opening):
            return self._finish(Status.FAILURE, f"keyframe {self.demo.keyframes[self.k].name}: the fingers closed on "
                                                f"nothing", loss)
        return self._next_keyframe(loss)

    def _next_keyframe(self, loss: float) -> StepReport | None:
        if self.k >= self.part.end:
            return self._finish(Status.SUCCESS, "", loss)
        self.k += 1
        self.entered = False
        return None

    def _report(self, status: Status, loss: float = float("nan"), reason: str = "") -> StepReport:
        kf = self.demo.keyframes[self.k]
        return StepReport(status, self.k, kf.name, self.iteration, loss, reason)

    def _finish(self, status: Status, reason: str, loss: float = float("nan")) -> StepReport:
        self.done = self._report(status, loss, reason)
        if status is Status.FAILURE:
            log.info("part %s failed: %s", self.part, reason)
        return self.done

    # --- plain call -----------------------------------------------------------------------------------------
    def run(self, max_steps: int = 10_000, period_s: float = CONTROL_PERIOD_S) -> PartResult:
        """Servo the whole part without a tree: step, let `period_s` pass, step again (as a tree's ticks do)."""
        report = self.step()
        while report.status is Status.RUNNING and self.steps < max_steps:
            self.robot.advance(period_s)
            report = self.step()
        if report.status is Status.RUNNING:
            report = self._finish(Status.FAILURE, f"step limit {max_steps} reached")
        return PartResult(report.status, report.reason, self.steps, self.alignments, report.keyframe_name,
                          list(self.unreachable_feed_forward), list(self.servo_wall_seconds))


def servo_part(robot: Robot, demo: Demonstration, part: Part, flow: FlowBackend,
               alignment: AlignmentConfig = AlignmentConfig(), tracking: TrackingConfig = TrackingConfig()
               ) -> PartResult:
    return PartServo(robot, demo, part, flow, alignment, tracking).run()
