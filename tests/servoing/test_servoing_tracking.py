"""Sequence tracking: threshold growth, budgets, and short end-to-end servos in sim."""
import contextlib

import numpy as np
import pytest

from executive.evaluation.recording import record_demo
from executive.evaluation.servo_check import ServoCheckConfig, servo_check
from robots.errors import CompservoError
from robots.protocol import MIN_HOLD_OPENING, gripper_holding
from robots.sim.tasks import make_env
from robots.sim.scene_config import yaw_of
from skills.memory import Part, partition
from skills.servoing.tracking import PartServo, Status, TrackingConfig
from skills.vision.flow import make_flow


def test_threshold_grows_after_a_while():
    cfg = TrackingConfig(threshold=0.001, grow_after=10, growth=1.05)
    assert cfg.threshold_at(1) == cfg.threshold_at(10) == 0.001
    assert cfg.threshold_at(11) == pytest.approx(0.00105)
    assert cfg.threshold_at(20) == pytest.approx(0.001 * 1.05 ** 10)
    with pytest.raises(CompservoError):
        TrackingConfig(budget=0)


@pytest.fixture(scope="module")
def demo_and_scene():
    env = make_env("shape_sort", "iiwa")
    demo, info = record_demo(env, seed=0)
    assert demo is not None, info
    env.reset(seed=0)
    T = env.object_pose()
    yield env, demo, (T[0, 3], T[1, 3], yaw_of(T))
    env.close()


def test_budget_ends_a_stuck_keyframe_with_a_reason(demo_and_scene):
    env, demo, (x, y, yaw) = demo_and_scene
    env.reset(seed=7, options={"target_pose": (x + 0.02, y - 0.01, yaw + 0.2)})
    k = [kf.name for kf in demo.keyframes].index("locate_high")
    env.robot.move_to(demo.tcp_poses[demo.keyframes[k].frame])   # where a previous part would have ended
    part = Part("d", 0, ("locate",), k, k)
    servo = PartServo(env.robot, demo, part, make_flow("dis"), tracking=TrackingConfig(threshold=1e-7, budget=3))
    result = servo.run()
    assert result.status is Status.FAILURE
    assert "not converged in 3 iterations" in result.reason and "locate_high" in result.reason
    assert len(result.alignments) == 3
    assert len(result.servo_wall_seconds) == 3 and all(t > 0 for t in result.servo_wall_seconds)   # one per iteration


@contextlib.contextmanager
def no_demo_depth(demo):
    """No demo depth anywhere (no depth prior either): every fit fails."""
    saved = [kf.depth for kf in demo.keyframes]
    for kf in demo.keyframes:
        kf.depth = np.zeros_like(kf.depth)
    try:
        yield
    finally:
        for kf, d in zip(demo.keyframes, saved):
            kf.depth = d


def test_failed_fits_end_the_part_without_moving(demo_and_scene):
    env, demo, _ = demo_and_scene
    env.reset(seed=0)
    k = [kf.name for kf in demo.keyframes].index("locate_high")
    before = env.robot.tcp_pose()
    with no_demo_depth(demo):
        result = PartServo(env.robot, demo, Part("d", 0, ("locate",), k, k), make_flow("dis"),
                           tracking=TrackingConfig(max_fit_failures=2)).run()
    assert result.status is Status.FAILURE and "alignment failed 2 times" in result.reason
    np.testing.assert_allclose(env.robot.tcp_pose(), before, atol=1e-9)


class RepeatingCamera:
    """The scene's robot, but its camera hands every new frame out `times` times (None: the first one for ever), as
    a driver that gives the last frame again when none came (evaluation/faults.py's drop)."""

    def __init__(self, robot, times: int | None):
        self._robot, self.times, self.observed = robot, times, 0
        self._last, self._handed = None, 0

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def observe(self):
        self.observed += 1
        if self._last is None or (self.times is not None and self._handed >= self.times):
            self._last, self._handed = self._robot.observe(), 0
        self._handed += 1
        return self._last


def test_a_frame_handed_out_twice_is_aligned_once_and_its_failure_counted_once(demo_and_scene):
    env, demo, _ = demo_and_scene
    env.reset(seed=0)
    k = keyframe(demo, "locate_high")
    robot = RepeatingCamera(env.robot, times=2)
    with no_demo_depth(demo):
        result = PartServo(robot, demo, Part("d", 0, ("locate",), k, k), make_flow("dis"),
                           tracking=TrackingConfig(max_fit_failures=2)).run()
    assert result.status is Status.FAILURE and "alignment failed 2 times" in result.reason
    # Frame 1 failed, its second showing was skipped, frame 2 failed: two frames, two alignments, three observes.
    assert len(result.alignments) == 2 and robot.observed == 3
    assert len(result.servo_wall_seconds) == 2        # a frame seen before is no servo iteration: not timed


def test_a_camera_that_delivers_no_new_frame_fails_the_part_with_the_reason(demo_and_scene):
    env, demo, _ = demo_and_scene
    env.reset(seed=0)
    k = keyframe(demo, "locate_high")
    env.robot.move_to(demo.tcp_poses[demo.keyframes[k].frame])
    robot = RepeatingCamera(env.robot, times=None)
    result = PartServo(robot, demo, Part("d", 0, ("locate",), k, k), make_flow("dis"),
                       tracking=TrackingConfig(threshold=1e-7, max_stale_frames=3)).run()
    assert result.status is Status.FAILURE
    assert result.reason == "keyframe locate_high: no new camera frame in 3 ticks"
    assert len(result.alignments) == 1 and robot.observed == 4
    with pytest.raises(CompservoError):
        TrackingConfig(max_stale_frames=0)


def keyframe(demo, name: str) -> int:
    return [kf.name for kf in demo.keyframes].index(name)


def test_a_recorded_close_on_nothing_fails_the_part_and_an_open_does_not(demo_and_scene):
    env, demo, _ = demo_and_scene
    env.reset(seed=0)                                   # at home: nothing between the open fingers
    k = keyframe(demo, "gripper_close")
    result = PartServo(env.robot, demo, Part("d", 1, ("grasp",), k, k), make_flow("dis")).run()
    assert result.status is Status.FAILURE
    assert result.reason == "keyframe gripper_close: the fingers closed on nothing"
    assert env.robot.gripper_opening() < MIN_HOLD_OPENING
    k = keyframe(demo, "gripper_open")                  # opens an empty hand: nothing to miss
    result = PartServo(env.robot, demo, Part("d", 2, ("insert",), k, k), make_flow("dis")).run()
    assert result.status is Status.SUCCESS, result.reason


def test_a_recorded_close_on_the_shape_goes_on(demo_and_scene):
    env, demo, _ = demo_and_scene
    env.reset(seed=0)                                   # the demo's own scene: its grasp pose holds the shape
    assert env.robot.move_to(demo.tcp_poses[demo.keyframes[keyframe(demo, "pre_grasp")].frame])
    assert env.robot.move_linear(demo.tcp_poses[demo.keyframes[keyframe(demo, "grasp")].frame])
    k = keyframe(demo, "gripper_close")
    result = PartServo(env.robot, demo, Part("d", 1, ("grasp",), k, k + 1), make_flow("dis")).run()
    assert result.status is Status.SUCCESS, result.reason
    assert gripper_holding(env.robot.gripper_opening(), env.robot.max_gripper_opening)


class RefusingRobot:
    """The scene's robot, but its first `refusals` arm goals are not reachable (all of them with None)."""

    def __init__(self, robot, refusals: int | None = None):
        self._robot, self.refusals, self.refused = robot, refusals, 0

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def start_move(self, T_world_tcp, linear=False):
        if self.refusals is None or self.refused < self.refusals:
            self.refused += 1
            return False
        return self._robot.start_move(T_world_tcp, linear=linear)


def test_an_unreachable_feed_forward_aligns_from_where_the_arm_is(demo_and_scene):
    env, demo, _ = demo_and_scene
    env.reset(seed=0)                                   # at home, where the demo started
    robot = RefusingRobot(env.robot, refusals=1)        # the dead-reckoned move to locate_high
    servo = PartServo(robot, demo, Part("d", 0, ("locate",), 0, keyframe(demo, "locate_high")), make_flow("dis"))
    result = servo.run()
    assert robot.refused == 1
    assert result.status is Status.SUCCESS, result.reason
    assert result.unreachable_feed_forward == ["locate_high"] and result.alignments


def test_unreachable_alignment_and_skip_goals_still_fail_the_part(demo_and_scene):
    env, demo, _ = demo_and_scene
    env.reset(seed=0)
    robot = RefusingRobot(env.robot)                    # no goal is reachable
    result = PartServo(robot, demo, Part("d", 0, ("locate",), 0, keyframe(demo, "locate_high")),
                       make_flow("dis")).run()
    assert result.status is Status.FAILURE and result.reason == "keyframe locate_high: servo goal is not reachable"
    assert result.unreachable_feed_forward == ["locate_high"] and len(result.alignments) == 1
    # A skip keyframe has no view to align to: its recorded motion is the only way there.
    k = keyframe(demo, "grasp")
    result = PartServo(robot, demo, Part("d", 1, ("grasp",), k, k + 1), make_flow("dis")).run()
    assert result.status is Status.FAILURE
    assert result.reason == "keyframe gripper_close: recorded motion is not reachable"


@pytest.mark.slow
def test_short_servo_check_converges_precisely():
    res = servo_check("iiwa", ServoCheckConfig(trials=3, seed=1))
    assert res["converged_rate"] == 1.0
    assert res["median_position_error_mm"] < 1.0 and res["median_yaw_error_deg"] < 0.3
    assert res["first_estimate_median_position_error_mm"] < 3.0


@pytest.mark.slow
def test_a_calibrated_servo_check_returns_the_tool_after_a_remount():
    # A 4 mm / 1.5 deg re-mount between keyframe and servo: the camera servo returns the camera, so the tool ends
    # about the re-mount's offset away; calibrating both mounts (as a lab does after putting a camera back) and
    # aligning each side with its own mount returns the tool.
    cfg = dict(trials=2, seed=1, remount_mm=4.0, remount_deg=1.5)
    plain = servo_check("iiwa", ServoCheckConfig(**cfg))
    calibrated = servo_check("iiwa", ServoCheckConfig(**cfg, calibrate=True))
    assert plain["converged_rate"] == calibrated["converged_rate"] == 1.0
    assert plain["remount_tcp_offset_mm"] > 4.0
    assert plain["median_position_error_mm"] > 4.0
    assert calibrated["median_position_error_mm"] < 1.0 and calibrated["median_yaw_error_deg"] < 0.3
    assert not plain["calibrated"] and plain["calibration_error"] is None
    for side in ("keyframe", "episode"):
        assert calibrated["calibration_error"][side]["position_error_mm"] < 1.0


@pytest.mark.slow
def test_replaying_a_demo_on_a_nearby_scene_sorts_the_shape():
    env = make_env("shape_sort", "iiwa")
    try:
        demo, _ = record_demo(env, seed=3)
        env.reset(seed=3)
        T = env.object_pose()
        env.reset(seed=40, options={"target_pose": (T[0, 3] + 0.02, T[1, 3] - 0.015, yaw_of(T) + np.deg2rad(10))})
        result = PartServo(env.robot, demo, partition(demo, "d", 1)[0], make_flow("dis")).run()
        env.world.step(120)
        assert result.status is Status.SUCCESS, result.reason
        assert env.stages()["success"]
    finally:
        env.close()


def test_a_close_up_without_depth_keeps_the_live_yaw_and_corrects_the_position(demo_and_scene):
    """At pre_grasp neither view has depth at the mask: the planar fit holds the height and the yaw and only moves
    the camera across (skills/vision/correspondence.py: planar_correspondences)."""
    from scipy.spatial.transform import Rotation
    from skills.servoing.alignment import align
    from skills.servoing.tracking import demo_view
    env, demo, _ = demo_and_scene
    env.reset(seed=0)                                   # the demo's own scene
    k = keyframe(demo, "pre_grasp")
    view = demo_view(demo, k)
    assert not np.any(view.depth[view.mask] > 0)        # a close-up: below the camera's minimum range
    T = demo.tcp_poses[demo.keyframes[k].frame].copy()
    T[:3, 3] += (0.002, 0.0, 0.0)
    T[:3, :3] = Rotation.from_euler("z", np.deg2rad(2.0)).as_matrix() @ T[:3, :3]
    assert env.robot.move_to(T)
    env.robot.await_current_frame()
    obs = env.robot.observe()
    a = align(view, obs, make_flow("dis"))
    assert a.success and "planar" in a.prior
    turn = Rotation.from_matrix(a.T_world_tcp_goal[:3, :3] @ obs.T_world_tcp[:3, :3].T).magnitude()
    assert turn < 1e-4                                  # the yaw is kept (0.006°: the tilts differ by µrad)
    move = a.T_world_tcp_goal[:3, 3] - obs.T_world_tcp[:3, 3]
    assert abs(move[2]) < 1e-6                          # and so is the height
    assert move[0] < -0.001                             # the 2 mm offset is taken back, most of it
