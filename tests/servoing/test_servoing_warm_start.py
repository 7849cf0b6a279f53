"""Search "tracking": a servo's frame starts from the last fit carried along by the arm's motion."""
import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robots.camera import backproject, project
from executive.evaluation.recording import record_demo
from robots.errors import CompservoError
from robots.sim.scene_config import yaw_of
from robots.sim.tasks import make_env
from skills.memory import Part
from skills.servoing.alignment import AlignmentConfig, align
from skills.servoing.tracking import PartServo, Status, clip_motion
from skills.servoing.warm_start import follows, predicted_transform, turn_beyond_deg
from skills.vision.flow import make_flow
from skills.vision.global_motion import fit_similarity, object_similarity, predicted_similarity

K = np.array([[220.0, 0.0, 128.0], [0.0, 220.0, 128.0], [0.0, 0.0, 1.0]])


def _camera_move(dx, dy, dz, yaw_deg):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = [dx, dy, dz]
    return T


def test_the_predicted_similarity_is_where_the_camera_motion_projects_the_surface():
    # A plane facing the camera, moved by a turn about the optical axis and a shift: its image moves by a similarity.
    depth = np.full((256, 256), 0.3)
    mask = np.zeros((256, 256), bool)
    mask[90:160, 80:170] = True
    T = _camera_move(0.012, -0.006, 0.0, 9.0)
    S = predicted_similarity(depth, mask, K, K, T)
    us, vs = np.array([85.0, 160.0, 120.0]), np.array([95.0, 150.0, 130.0])
    truth = project(backproject(us, vs, np.full(3, 0.3), K) @ T[:3, :3].T + T[:3, 3], K)
    np.testing.assert_allclose(np.c_[us, vs, np.ones(3)] @ S.T, truth, atol=1e-6)
    # Without depth at the mask the surface is lifted at the depth prior; without either there is no prediction.
    empty = np.zeros_like(depth)
    np.testing.assert_allclose(predicted_similarity(empty, mask, K, K, T, depth_prior=0.3), S, atol=1e-9)
    assert predicted_similarity(empty, mask, K, K, T) is None


def test_the_least_squares_similarity_recovers_an_exact_one():
    rng = np.random.default_rng(3)
    demo = rng.uniform(0, 256, (50, 2))
    S = cv2.getRotationMatrix2D((100.0, 120.0), 23.0, 1.07)
    np.testing.assert_allclose(fit_similarity(demo, demo @ S[:, :2].T + S[:, 2]), S, atol=1e-9)


def test_a_fit_follows_the_prediction_only_within_a_few_mm_and_degrees():
    T_fit = _camera_move(0.01, 0.002, -0.003, 4.0)
    cam_then, cam_now = np.eye(4), _camera_move(0.005, 0.0, 0.0, 2.0)
    T_pred = predicted_transform(cam_now, cam_then, T_fit)
    # The prediction is the camera motion undone: the same scene point seen from the new camera.
    np.testing.assert_allclose(cam_now @ T_pred, cam_then @ T_fit)
    assert follows(T_pred, T_pred)
    assert follows(T_pred @ _camera_move(0.004, 0.0, 0.0, 0.0), T_pred)
    assert not follows(T_pred @ _camera_move(0.006, 0.0, 0.0, 0.0), T_pred)
    assert not follows(T_pred @ _camera_move(0.0, 0.0, 0.0, 3.5), T_pred)


def test_the_turn_beyond_a_prior_is_wrapped_and_relative():
    S = cv2.getRotationMatrix2D((0.0, 0.0), -30.0, 1.0)      # +30 deg in y-down pixel coordinates
    prior = cv2.getRotationMatrix2D((0.0, 0.0), -28.0, 1.0)
    assert turn_beyond_deg(S, None) == pytest.approx(30.0)
    assert turn_beyond_deg(S, prior) == pytest.approx(2.0)
    assert turn_beyond_deg(cv2.getRotationMatrix2D((0, 0), 179.0, 1.0),
                           cv2.getRotationMatrix2D((0, 0), -179.0, 1.0)) == pytest.approx(2.0)


def test_the_object_search_centred_on_a_prediction_finds_an_object_turned_beyond_its_range():
    rng = np.random.default_rng(0)
    grey = cv2.normalize(cv2.GaussianBlur((rng.random((256, 256)) * 255).astype(np.uint8), (0, 0), 2), None, 0, 255,
                         cv2.NORM_MINMAX)
    mask = np.zeros((256, 256), bool)
    mask[100:150, 100:160] = True
    R = cv2.getRotationMatrix2D((130.0, 125.0), 50.0, 1.0)
    live = cv2.warpAffine(grey, R, (256, 256))
    assert object_similarity(grey, mask, live) is None                     # ±30° about the demo's own yaw
    S = object_similarity(grey, mask, live, around=R)
    assert S is not None
    np.testing.assert_allclose(S[:, :2], R[:, :2], atol=0.02)
    np.testing.assert_allclose(S @ [130.0, 125.0, 1.0], R @ [130.0, 125.0, 1.0], atol=1.0)


def test_an_unknown_search_is_a_clear_error():
    with pytest.raises(CompservoError, match="unknown search mode"):
        AlignmentConfig(search="greedy")


def _offset(T, dxyz, dyaw_deg):
    out = T.copy()
    out[:3, 3] += dxyz
    out[:3, :3] = Rotation.from_euler("z", dyaw_deg, degrees=True).as_matrix() @ T[:3, :3]
    return out


def test_a_tracking_frame_starts_from_the_last_fit_and_lands_as_an_exhaustive_one(keyframe_scene):
    env, view, T_kf = keyframe_scene
    cfg = AlignmentConfig(search="tracking")
    env.robot.move_to(_offset(T_kf, (0.02, -0.015, 0.01), 8.0))
    first = align(view, env.robot.observe(), make_flow("dis"), cfg)
    assert first.success and first.prior.split("+")[0] != "warm", first.reason      # nothing to start from yet
    env.robot.move_to(clip_motion(env.robot.tcp_pose(), first.T_world_tcp_goal, 0.03, np.deg2rad(15)))
    obs = env.robot.observe()
    warm = align(view, obs, make_flow("dis"), cfg, previous=first)
    plain = align(view, obs, make_flow("dis"), AlignmentConfig())
    assert warm.success and warm.prior.split("+")[0] == "warm", warm.reason
    assert warm.object_coverage is not None and warm.object_coverage >= cfg.min_object_coverage
    assert np.linalg.norm(warm.T_world_tcp_goal[:3, 3] - T_kf[:3, 3]) < 0.002
    assert np.linalg.norm(warm.T_world_tcp_goal[:3, 3] - plain.T_world_tcp_goal[:3, 3]) < 0.001
    # A failed fit is nothing to start from.
    assert align(view, obs, make_flow("dis"), cfg, previous=type(first)(**{**first.__dict__, "success": False})
                 ).prior.split("+")[0] != "warm"


def test_a_tracking_servo_reaches_the_keyframe_from_its_later_frames():
    env = make_env("shape_sort", "iiwa")
    try:
        demo, info = record_demo(env, seed=0)
        assert demo is not None, info
        env.reset(seed=0)
        T = env.object_pose()
        env.reset(seed=7, options={"target_pose": (T[0, 3] + 0.02, T[1, 3] - 0.01, yaw_of(T) + 0.2)})
        k = next(i for i, kf in enumerate(demo.keyframes) if kf.name == "locate_high")
        result = PartServo(env.robot, demo, Part("d", 0, ("locate",), k, k), make_flow("dis"),
                           AlignmentConfig(search="tracking")).run()
        assert result.status is Status.SUCCESS, result.reason
        priors = [a.prior.split("+")[0] for a in result.alignments]
        assert priors[0] != "warm" and "warm" in priors[1:], priors
    finally:
        env.close()
