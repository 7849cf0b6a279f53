"""The 4-DoF yaw fit and the coarse motion priors (object template, scene ORB, warp-then-flow composition)."""
import cv2
import numpy as np
import pytest

from skills.vision.global_motion import SceneMotion, compose_flow, object_similarity, warp_back
from skills.vision.rigid import _rz, ransac_yaw


def _yaw_data(seed, n=3000, outliers=0.4, noise=0.0005):
    rng = np.random.default_rng(seed)
    A = rng.uniform(-0.05, 0.05, (n, 3)) + [0, 0, 0.3]
    th, t = 0.35, np.array([0.012, -0.02, 0.006])
    B = A @ _rz(th).T + t + rng.normal(0, noise, A.shape)
    bad = rng.random(n) < outliers
    B[bad] = rng.uniform(-0.05, 0.05, (int(bad.sum()), 3)) + [0, 0, 0.3]
    return A, B, th, t


def test_yaw_fit_recovers_the_transform_with_outliers():
    A, B, th, t = _yaw_data(0)
    fit = ransac_yaw(A, B)
    assert fit.success and 0.55 < fit.inlier_ratio < 0.65
    assert abs(np.arctan2(fit.T[1, 0], fit.T[0, 0]) - th) < np.deg2rad(0.05)
    assert np.linalg.norm(fit.T[:3, 3] - t) < 1e-4
    np.testing.assert_allclose(fit.T[:3, 2], [0, 0, 1])          # a pure turn about z


def test_a_given_yaw_is_kept_and_only_the_translation_fitted():
    A, B, th, t = _yaw_data(0)
    fit = ransac_yaw(A, B, fixed_yaw=th)
    assert fit.success and 0.55 < fit.inlier_ratio < 0.65
    np.testing.assert_allclose(fit.T[:3, :3], _rz(th), atol=1e-12)
    assert np.linalg.norm(fit.T[:3, 3] - t) < 1e-4
    # Another yaw than the data's: kept all the same; the translation is the inliers' best under it.
    held = ransac_yaw(A, B, fixed_yaw=0.0, min_inlier_ratio=0.0)
    np.testing.assert_allclose(held.T[:3, :3], np.eye(3), atol=1e-12)


def test_yaw_fit_is_seeded_and_gated():
    A, B, *_ = _yaw_data(1)
    np.testing.assert_array_equal(ransac_yaw(A, B, seed=3).T, ransac_yaw(A, B, seed=3).T)
    few = ransac_yaw(A[:10], B[:10])
    assert not few.success and "only 10" in few.reason
    np.testing.assert_array_equal(few.T, np.eye(4))
    rng = np.random.default_rng(2)
    junk = ransac_yaw(A, rng.permutation(B))
    assert not junk.success and "inlier ratio" in junk.reason


def _textured(seed, size=256):
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.integers(0, 255, (32, 32), dtype=np.uint8), (size, size), interpolation=cv2.INTER_CUBIC)
    return cv2.add(img, rng.integers(0, 40, (size, size), dtype=np.uint8))


def test_object_similarity_finds_a_moved_and_turned_object():
    background, obj = _textured(0), _textured(1)
    demo = background.copy()
    mask = np.zeros_like(demo, bool)
    mask[100:150, 90:160] = True
    demo[mask] = obj[mask]
    S_true = cv2.getRotationMatrix2D((125, 125), 12.0, 1.0)
    S_true[:, 2] += (18, -11)
    live = _textured(5)                                   # a different background: the object moved against it
    moved = cv2.warpAffine(demo, S_true, (256, 256))
    moved_mask = cv2.warpAffine(mask.astype(np.uint8), S_true, (256, 256), flags=cv2.INTER_NEAREST) > 0
    live[moved_mask] = moved[moved_mask]
    S = object_similarity(demo, mask, live)
    assert S is not None
    ys, xs = np.nonzero(mask)
    pts = np.stack([xs, ys, np.ones_like(xs)], 1).astype(float)
    err = np.linalg.norm(pts @ S.T - pts @ S_true.T, axis=1)
    assert np.median(err) < 1.5


def test_scene_similarity_and_flow_composition():
    demo = _textured(3)
    S_true = cv2.getRotationMatrix2D((128, 128), -9.0, 1.05)
    S_true[:, 2] += (6, 9)
    live = cv2.warpAffine(demo, S_true, (256, 256), borderMode=cv2.BORDER_REFLECT)
    S = SceneMotion().estimate(demo, live)
    assert S is not None and np.abs(S - S_true).max() < 0.5 * np.abs(S_true).max()
    # Warping the live image back by the true S leaves zero residual flow; composing gives S(x) - x.
    def diff(img):
        return np.abs(img[40:-40, 40:-40].astype(int) - demo[40:-40, 40:-40]).mean()
    # Two resamplings of pixel noise leave ~6 grey levels; an unaligned image differs by ~40.
    assert diff(warp_back(live, S_true)) < 8 < 4 * 8 < diff(live)
    flow = compose_flow(S_true, np.zeros((256, 256, 2), np.float32))
    assert flow[10, 20] == pytest.approx(S_true @ [20, 10, 1] - [20, 10], abs=1e-4)
