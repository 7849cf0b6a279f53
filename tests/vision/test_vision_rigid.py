"""Kabsch and seeded RANSAC: recovery under noise and outliers, determinism, the failure gates, speed sanity."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robots.errors import CompservoError
from skills.vision.rigid import kabsch, ransac_iterations, ransac_rigid


def _random_T(rng: np.random.Generator, max_angle_deg: float = 20.0, max_shift: float = 0.03) -> np.ndarray:
    T = np.eye(4)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    T[:3, :3] = Rotation.from_rotvec(axis * np.radians(rng.uniform(2.0, max_angle_deg))).as_matrix()
    T[:3, 3] = rng.uniform(-max_shift, max_shift, 3)
    return T


def _apply(T: np.ndarray, X: np.ndarray) -> np.ndarray:
    return X @ T[:3, :3].T + T[:3, 3]


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error in metres, rotation error in degrees)."""
    d = np.linalg.inv(T_true) @ T_est
    return float(np.linalg.norm(d[:3, 3])), float(np.degrees(Rotation.from_matrix(d[:3, :3]).magnitude()))


def _scene(seed: int, n: int = 4000, outliers: float = 0.4, sigma: float = 5e-4):
    """Points on an object 0.25-0.32 m in front of a camera, a known motion, Gaussian noise and gross outliers."""
    rng = np.random.default_rng(seed)
    A = rng.uniform([-0.05, -0.05, 0.25], [0.05, 0.05, 0.32], (n, 3))
    T = _random_T(rng)
    B = _apply(T, A) + rng.normal(0.0, sigma, (n, 3))
    bad = rng.random(n) < outliers
    B[bad] = rng.uniform(B.min(axis=0), B.max(axis=0), (int(bad.sum()), 3))
    return A, B, T, bad


# ------------------------------------------------------------------------------------------------ Kabsch


def test_kabsch_recovers_an_exact_transform():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(50, 3)) * 0.05
    T = _random_T(rng, 90.0)
    est = kabsch(A, _apply(T, A))
    np.testing.assert_allclose(est, T, atol=1e-12)


def test_kabsch_returns_a_proper_rotation_for_mirrored_data():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(40, 3))
    B = A * np.array([1.0, 1.0, -1.0])  # a reflection: the unconstrained optimum has det -1
    R = kabsch(A, B)[:3, :3]
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    # Planar data with noise is the practical case where a reflection can win without the fix.
    P = np.column_stack([rng.normal(size=(40, 2)), np.zeros(40)])
    Rp = kabsch(P, P * np.array([1.0, -1.0, 1.0]) + rng.normal(0, 1e-3, (40, 3)))[:3, :3]
    assert np.linalg.det(Rp) == pytest.approx(1.0, abs=1e-12)


def test_kabsch_weights_ignore_zero_weight_points():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(30, 3))
    T = _random_T(rng)
    B = _apply(T, A)
    B[:5] += 10.0
    w = np.ones(30)
    w[:5] = 0.0
    np.testing.assert_allclose(kabsch(A, B, w), T, atol=1e-10)
    assert np.abs(kabsch(A, B) - T).max() > 0.01
    with pytest.raises(CompservoError, match="weights"):
        kabsch(A, B, -w)


def test_kabsch_input_errors():
    with pytest.raises(CompservoError, match="3 point pairs"):
        kabsch(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(CompservoError, match=r"\(N, 3\)"):
        kabsch(np.zeros((5, 2)), np.zeros((5, 2)))


# ------------------------------------------------------------------------------------------------ RANSAC


def test_iteration_count_follows_the_formula():
    assert ransac_iterations(0.99, 0.5, 3) == 35  # log(0.01) / log(1 - 0.125) = 34.5
    assert ransac_iterations(0.99, 0.5, 5) == 146
    A, B, _, _ = _scene(0, n=200)
    assert ransac_rigid(A, B).iterations == 35
    assert ransac_rigid(A, B, sample_size=5, max_iterations=100).iterations == 100


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_transform_from_noisy_points_with_40_percent_outliers(seed):
    A, B, T, bad = _scene(seed)
    fit = ransac_rigid(A, B, seed=seed)
    assert fit.success and fit.reason == ""
    dt, dr = _errors(fit.T, T)
    assert dt < 1e-3 and dr < 0.1
    assert fit.n_points == 4000
    assert fit.inlier_ratio == pytest.approx(0.6, abs=0.03)
    # Inliers are (almost only) the clean points, and the rmse matches 0.5 mm noise per axis (~0.83 mm).
    assert np.mean(bad[fit.inliers]) < 0.02 and np.mean(fit.inliers[~bad]) > 0.97
    assert 0.6e-3 < fit.rmse < 1.0e-3


def test_same_seed_gives_identical_results_and_other_seeds_agree():
    A, B, T, _ = _scene(5, n=1500, outliers=0.45)
    f1, f2 = ransac_rigid(A, B, seed=11), ransac_rigid(A, B, seed=11)
    assert np.array_equal(f1.T, f2.T) and np.array_equal(f1.inliers, f2.inliers)
    assert (f1.n_inliers, f1.rmse) == (f2.n_inliers, f2.rmse)
    gen = ransac_rigid(A, B, seed=np.random.default_rng(11))
    assert np.array_equal(gen.T, f1.T)
    for s in (12, 13):
        other = ransac_rigid(A, B, seed=s)
        assert other.success
        dt, dr = _errors(other.T, f1.T)
        assert dt < 2e-4 and dr < 0.02


def test_too_few_points_fails_with_identity():
    A, B, _, _ = _scene(3, n=31, outliers=0.0)
    fit = ransac_rigid(A, B)
    assert not fit.success and "31" in fit.reason and "32" in fit.reason
    assert np.array_equal(fit.T, np.eye(4))
    assert ransac_rigid(A, B, min_points=20).success


def test_all_outliers_fail_with_identity():
    rng = np.random.default_rng(4)
    A = rng.uniform(-0.05, 0.05, (2000, 3))
    B = rng.uniform(-0.05, 0.05, (2000, 3))
    fit = ransac_rigid(A, B)
    assert not fit.success and "inlier ratio" in fit.reason
    assert fit.inlier_ratio < 0.3
    assert np.array_equal(fit.T, np.eye(4))


def test_inlier_gate_uses_min_inlier_ratio():
    A, B, T, _ = _scene(6, n=1000, outliers=0.8)
    fit = ransac_rigid(A, B, outlier_ratio=0.85, max_iterations=3000)  # enough draws to find the 20% inliers
    assert not fit.success and "below min_inlier_ratio 0.30" in fit.reason
    lenient = ransac_rigid(A, B, outlier_ratio=0.85, max_iterations=3000, min_inlier_ratio=0.15)
    assert lenient.success
    assert _errors(lenient.T, T)[0] < 1e-3


def test_collinear_points_are_degenerate():
    t = np.linspace(0.0, 0.1, 100)
    A = np.column_stack([t, 2 * t, np.full_like(t, 0.3)])
    fit = ransac_rigid(A, A + 0.01)
    assert not fit.success and "degenerate" in fit.reason
    assert np.array_equal(fit.T, np.eye(4))


def test_non_finite_rows_are_ignored():
    A, B, T, _ = _scene(7, n=600, outliers=0.2)
    A[:50] = np.nan
    B[50:60, 1] = np.inf
    fit = ransac_rigid(A, B)
    assert fit.success and fit.n_points == 540
    assert not fit.inliers[:60].any() and fit.inliers.shape == (600,)
    assert _errors(fit.T, T)[0] < 1e-3


def test_input_errors():
    with pytest.raises(CompservoError, match="100 points but B has 99"):
        ransac_rigid(np.zeros((100, 3)), np.zeros((99, 3)))
    with pytest.raises(CompservoError, match="threshold"):
        ransac_rigid(np.zeros((100, 3)), np.zeros((100, 3)), threshold=0.0)


def test_speed_sanity():
    """Loose guard against a slow path creeping in (the 1.5 ms figure on one thread is measured by the bench)."""
    A, B, _, _ = _scene(8)
    ransac_rigid(A, B)
    times = []
    for s in range(10):
        t0 = time.perf_counter()
        ransac_rigid(A, B, seed=s)
        times.append(time.perf_counter() - t0)
    assert np.median(times) < 0.015
