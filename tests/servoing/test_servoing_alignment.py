"""Frame alignment on rendered sim pairs: accuracy, modes, and bad input that must never move the arm."""
import numpy as np
import pytest
from rgbd_scene import SIZE, K, level_table, render
from scipy.spatial.transform import Rotation

from executive.evaluation.servo_check import keyframe_above_target
from robots.errors import CompservoError
from robots.protocol import Observation
from robots.sim.scene_config import yaw_of
from robots.sim.shapes import trapeze_outline
from robots.sim.tasks import make_env
from skills.servoing.alignment import AlignmentConfig, align, tcp_motion_loss
from skills.servoing.tracking import clip_motion
from skills.servoing.demo_view import DemoView, servo_mask
from skills.vision.flow import make_flow


def offset_pose(T: np.ndarray, dxyz, dyaw_deg: float) -> np.ndarray:
    """T moved by dxyz (world metres) and turned by dyaw_deg about the world's z."""
    out = T.copy()
    out[:3, 3] += dxyz
    out[:3, :3] = Rotation.from_euler("z", np.deg2rad(dyaw_deg)).as_matrix() @ T[:3, :3]
    return out


def _errors(T, T_ref):
    dp = np.linalg.norm(T[:3, 3] - T_ref[:3, 3]) * 1e3
    dyaw = abs(np.rad2deg(yaw_of(np.linalg.inv(T_ref) @ T)))
    return dp, dyaw


@pytest.mark.parametrize("mode", ["yaw", "6dof"])
@pytest.mark.parametrize("dxyz, dyaw", [((0.01, -0.008, 0.005), 4.0), ((-0.03, 0.02, -0.02), -12.0)])
def test_one_shot_estimate_is_accurate(keyframe_scene, mode, dxyz, dyaw):
    env, view, T_kf = keyframe_scene
    env.robot.move_to(offset_pose(T_kf, dxyz, dyaw))
    a = align(view, env.robot.observe(), make_flow("dis"), AlignmentConfig(mode=mode))
    assert a.success, a.reason
    dp, dy = _errors(a.T_world_tcp_goal, T_kf)
    # One pair, so a looser bound than the median over trials (<= 3 mm / 0.5 deg, see servo-check).
    assert dp < 3.0 and dy < 1.0, (dp, dy)
    # The loss reflects the motion asked for (metres + 5 cm per radian).
    assert a.loss == pytest.approx(a.translation + 0.05 * a.rotation)
    assert a.translation > 0.005


def test_each_side_is_aligned_with_its_own_camera_mount():
    # The keyframe recorded with one mount, the camera then re-mounted 5 mm / 2 deg off and both mounts known (a
    # calibration after each): the goal is the keyframe's TCP pose, not the pose that returns the camera.
    env = make_env("shape_sort", "iiwa", realism="ideal")
    try:
        env.reset(seed=0)
        view, T_kf = keyframe_above_target(env)
        remount = np.eye(4)
        remount[:3, :3] = Rotation.from_euler("xz", [1.0, 1.7], degrees=True).as_matrix()
        remount[:3, 3] = [0.004, -0.003, 0.0]
        env.robot.remount_camera(remount)
        env.robot.move_to(offset_pose(T_kf, (0.004, -0.003, 0.002), 1.5))
        told = align(view, env.robot.observe(), make_flow("dis"))
        env.robot.use_camera_calibration(env.robot.realism.T_tcp_cam)
        calibrated = align(view, env.robot.observe(), make_flow("dis"))
        assert told.success and calibrated.success
        assert _errors(told.T_world_tcp_goal, T_kf)[0] > 4.0          # the camera's goal: the tool off by the re-mount
        dp, dyaw = _errors(calibrated.T_world_tcp_goal, T_kf)
        assert dp < 1.0 and dyaw < 0.3, (dp, dyaw)
    finally:
        env.close()


def test_yaw_mode_keeps_the_tool_pointing_down(keyframe_scene):
    env, view, T_kf = keyframe_scene
    env.robot.move_to(offset_pose(T_kf, (0.02, 0.01, 0.0), 8.0))
    a = align(view, env.robot.observe(), make_flow("dis"))
    assert a.success
    # Only turned about the vertical: the keyframe's tool tilt (a few microradians) is kept exactly.
    assert a.T_world_tcp_goal[2, 2] == pytest.approx(T_kf[2, 2], abs=1e-12)
    np.testing.assert_allclose(a.T_world_tcp_goal[:3, 2], [0, 0, -1], atol=1e-5)


def test_far_start_uses_a_prior_and_stays_accurate(keyframe_scene):
    env, view, T_kf = keyframe_scene
    env.robot.move_to(offset_pose(T_kf, (0.04, -0.04, 0.03), 14.0))
    cfg = AlignmentConfig()
    plain = align(view, env.robot.observe(), make_flow("dis"), AlignmentConfig(prealign="never"))
    a = align(view, env.robot.observe(), make_flow("dis"), cfg)
    assert a.success and a.prior != "none"
    assert a.fit.inlier_ratio >= cfg.trusted_inlier_ratio
    assert _errors(a.T_world_tcp_goal, T_kf)[0] < 3.0
    # Without the prior DIS loses track here: failed or clearly less consistent.
    assert (not plain.success) or plain.fit.inlier_ratio < a.fit.inlier_ratio


def test_same_input_same_result(keyframe_scene):
    env, view, T_kf = keyframe_scene
    env.robot.move_to(offset_pose(T_kf, (0.01, 0.01, 0.0), 3.0))
    obs = env.robot.observe()
    a, b = align(view, obs, make_flow("dis")), align(view, obs, make_flow("dis"))
    np.testing.assert_array_equal(a.T_world_tcp_goal, b.T_world_tcp_goal)


def _pose_unchanged(env, before):
    np.testing.assert_allclose(env.robot.tcp_pose(), before, atol=1e-9)


def test_empty_mask_fails_with_reason(keyframe_scene):
    env, view, _ = keyframe_scene
    bad = DemoView(view.rgb, view.depth, np.zeros_like(view.mask), view.K, view.T_world_tcp, view.T_tcp_cam)
    before = env.robot.tcp_pose()
    a = align(bad, env.robot.observe(), make_flow("dis"))
    assert not a.success and "mask is empty" in a.reason
    np.testing.assert_array_equal(a.T_world_tcp_goal, env.robot.observe().T_world_tcp)
    _pose_unchanged(env, before)


def test_all_nan_depth_fails_with_reason(keyframe_scene):
    env, view, _ = keyframe_scene
    bad = DemoView(view.rgb, np.full_like(view.depth, np.nan), view.mask, view.K, view.T_world_tcp, view.T_tcp_cam)
    before = env.robot.tcp_pose()
    a = align(bad, env.robot.observe(), make_flow("dis"))
    assert not a.success and a.reason
    assert not np.isfinite(a.loss)
    _pose_unchanged(env, before)
    # No live depth (the live camera too close for its depth range): the planar fit takes over from the demo's
    # masked depth, and asks for the motion the depth-based fit asks for.
    exact = align(view, env.robot.observe(), make_flow("dis"))
    obs = env.robot.observe()
    obs.depth[:] = np.nan
    a = align(view, obs, make_flow("dis"))
    assert a.success and a.prior.endswith("+planar"), a.reason
    assert np.linalg.norm(a.T_world_tcp_goal[:3, 3] - exact.T_world_tcp_goal[:3, 3]) < 2e-3


def test_mismatched_sizes_are_a_clear_error(keyframe_scene):
    env, view, _ = keyframe_scene
    small = DemoView(view.rgb[:128], view.depth[:128], view.mask[:128], view.K, view.T_world_tcp, view.T_tcp_cam)
    with pytest.raises(CompservoError, match="differ in size"):
        align(small, env.robot.observe(), make_flow("dis"))


def test_servo_mask_erodes_but_keeps_enough_pixels():
    m = np.zeros((100, 100), bool)
    m[20:80, 20:80] = True
    e = servo_mask(m, 5, 300)
    assert e.sum() == pytest.approx(50 * 50, rel=0.05) and not (e & ~m).any()
    tiny = np.zeros((100, 100), bool)
    tiny[40:55, 40:55] = True          # 225 px: erosion would leave too few
    assert servo_mask(tiny, 5, 300).sum() == 225


def test_clip_motion_bounds_a_step():
    T = np.eye(4)
    G = offset_pose(T, (0.1, 0.0, 0.0), 40.0)
    C = clip_motion(T, G, 0.03, np.deg2rad(15))
    d = np.linalg.inv(T) @ C
    loss, dp, dr = tcp_motion_loss(d, 0.0)
    assert dp <= 0.03 + 1e-12 and dr <= np.deg2rad(15) + 1e-12
    # One scale for both: the translation limit binds (0.3 of the step), the rotation shrinks with it.
    assert dp == pytest.approx(0.03) and dr == pytest.approx(np.deg2rad(40) * 0.3)
    np.testing.assert_allclose(clip_motion(T, offset_pose(T, (0.01, 0, 0), 2.0), 0.03, 0.3),
                               offset_pose(T, (0.01, 0, 0), 2.0))


# The object gate, on synthetic views (tests/rgbd_scene.py) from a camera 0.3 m straight above a plain table.
PLAIN_TRAPEZE = {"outline": trapeze_outline(), "height": 0.03, "xy": (0.0, 0.0), "yaw": 0.4, "rgb": (60, 110, 200)}
SHIFT_PX = 0.02 * K[0, 0] / 0.27         # the trapeze's top (0.27 m from the camera) moved 2 cm along the image's x


class ShiftFlow:
    """A flow that moves every demo pixel by the same image shift: what a flow that lost a plain object does."""
    name = "shift"

    def flow(self, demo_rgb, live_rgb, prior=None):
        return np.tile(np.float32([SHIFT_PX, 0.0]), (*demo_rgb.shape[:2], 1))


def _views(live_objects: list[dict], demo_mask=None, live_depth=None, camera_z: float = 0.3, demo_object=None):
    """(DemoView of the trapeze (or `demo_object`) at the table's origin, the live Observation of `live_objects`)."""
    T_world_cam = np.linalg.inv(level_table(0.3))             # the table frame is the world; the TCP is the camera
    demo, (mask,) = render([demo_object or PLAIN_TRAPEZE], level_table(0.3), seed=1, noise=4.0)
    live, _ = render(live_objects, level_table(0.3), seed=2, noise=4.0)
    view = DemoView(demo.rgb, demo.depth, mask if demo_mask is None else demo_mask, K, T_world_cam, np.eye(4))
    T_live = T_world_cam.copy()
    T_live[2, 3] = camera_z                                   # where the arm says the camera is
    obs = Observation(live.rgb, live.depth if live_depth is None else live_depth, T_live, 0.0, np.zeros(7),
                      np.zeros(7), K, np.eye(4))
    return view, obs


GATED = AlignmentConfig(prealign="never")


def test_a_fit_onto_the_object_passes_the_object_gate():
    view, obs = _views([{**PLAIN_TRAPEZE, "xy": (0.02, 0.0)}])
    a = align(view, obs, ShiftFlow(), GATED)
    assert a.success, a.reason
    assert a.object_coverage > 0.9
    assert a.T_world_tcp_goal[:3, 3] == pytest.approx(obs.T_world_tcp[:3, 3] + [0.02, 0, 0], abs=2e-3)


def test_a_fit_onto_a_patch_of_plain_table_fails_the_object_gate():
    """The trapeze lies elsewhere; the shifted mask lands on bare table. The fit is consistent (the trapeze's top
    matched to the table 3 cm lower) and the plain colours pass the photometric gate: only depth tells."""
    view, obs = _views([{**PLAIN_TRAPEZE, "xy": (-0.06, 0.05)}])
    ungated = align(view, obs, ShiftFlow(), AlignmentConfig(prealign="never", object_gate=False))
    assert ungated.success, ungated.reason
    a = align(view, obs, ShiftFlow(), GATED)
    assert not a.success and "no object under the aligned demo mask" in a.reason and "patch of table" in a.reason
    assert a.object_coverage < 0.05
    np.testing.assert_array_equal(a.T_world_tcp_goal, obs.T_world_tcp)      # a failure asks for no motion


@pytest.mark.parametrize("case", ["no live depth", "demo mask not standing", "live plane not the demo's table",
                                  "demo object too thin"])
def test_the_object_gate_says_nothing_where_depth_cannot_tell(case):
    """Without live depth (nearer than the minimum range), on a demo mask depth does not see standing (a flat
    surface that fills the view is taken for the table), where the live view's lowest plane is not where the
    camera's motion puts the demo's table (a lid filling a close view; here the arm's height is off by 3 cm), or on
    a demo object too thin for a plane fitted to its top to be told from the table (pick and place's 4 mm
    surface: here seen standing in the demo, and on bare table after the shift)."""
    live = [{**PLAIN_TRAPEZE, "xy": (-0.06, 0.05)}]
    flat = np.zeros((SIZE, SIZE), bool)
    flat[20:60, 20:70] = True                                 # a patch of the demo's table
    kwargs = {"no live depth": dict(live_depth=np.zeros((SIZE, SIZE), np.float32)),
              "demo mask not standing": dict(demo_mask=flat),
              "live plane not the demo's table": dict(camera_z=0.33),
              "demo object too thin": dict(demo_object={"size": (0.06, 0.06, 0.004), "xy": (0.0, 0.0),
                                                        "yaw": 0.0, "rgb": (200, 40, 40)})}[case]
    view, obs = _views(live, **kwargs)
    a = align(view, obs, ShiftFlow(), GATED)
    assert a.success, a.reason
    assert a.object_coverage is None


def test_a_converged_sim_fit_covers_the_object(keyframe_scene):
    """The realistic D435 in the simulator: a correct fit's aligned mask lies on the shape."""
    env, view, T_kf = keyframe_scene
    env.robot.move_to(offset_pose(T_kf, (0.01, -0.008, 0.005), 4.0))
    env.robot.await_current_frame()
    a = align(view, env.robot.observe(), make_flow("dis"))
    assert a.success, a.reason
    assert a.object_coverage > 0.9
