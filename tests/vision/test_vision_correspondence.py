"""Flow-based 3D correspondences: exact on a planar scene, the drop rules, seeded subsets, empty results, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robots.camera import backproject
from robots.errors import CompservoError
from skills.vision.correspondence import correspondences, planar_correspondences
from skills.vision.flow import OracleFlow

H, W = 120, 160


def _K(f: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


K_DEMO = _K(150.0, 80.0, 59.0)
K_LIVE = _K(160.0, 79.0, 61.5)  # different on purpose: each side must be lifted with its own intrinsics


def _pose(rotvec_deg, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T[:3, 3] = xyz
    return T


def _plane_depth(K: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    """Depth image of the plane n·X = d (camera frame): Z = d / (n·ray) with ray = K⁻¹[u, v, 1]."""
    v, u = np.mgrid[0:H, 0:W]
    rays = backproject(u, v, np.ones((H, W)), K)
    return (d / (rays @ n)).astype(np.float32)


@pytest.fixture
def planar_scene():
    """A plane tilted 30° at 0.3 m, seen by a demo camera and a live camera moved by ~5 mm and ~3°."""
    n = Rotation.from_rotvec(np.radians([30.0, 0.0, 10.0])).apply([0.0, 0.0, 1.0])
    d = 0.3 * n[2]
    T_world_demo = _pose([180.0, 0.0, 0.0], [0.4, 0.0, 0.3])
    T_demo_live = _pose([1.0, -1.5, 2.5], [0.004, -0.002, 0.003])
    T_world_live = T_world_demo @ T_demo_live
    demo_depth = _plane_depth(K_DEMO, n, d)
    R, t = T_demo_live[:3, :3], T_demo_live[:3, 3]
    live_depth = _plane_depth(K_LIVE, R.T @ n, d - n @ t)
    flow = OracleFlow.from_views(demo_depth, K_DEMO, T_world_demo, K_LIVE, T_world_live).flow(
        np.zeros((H, W, 3), np.uint8), np.zeros((H, W, 3), np.uint8))
    mask = np.zeros((H, W), bool)
    mask[20:100, 30:130] = True
    return dict(demo_depth=demo_depth, mask=mask, flow=flow, live_depth=live_depth,
                T_live_demo=np.linalg.inv(T_demo_live))


def _run(s, **kw):
    return correspondences(s["demo_depth"], s["mask"], K_DEMO, s["flow"], s["live_depth"], K_LIVE, **kw)


def test_lifted_points_satisfy_the_camera_motion(planar_scene):
    c = _run(planar_scene, max_points=None)
    assert c.reason == "" and len(c) == planar_scene["mask"].sum()
    T = planar_scene["T_live_demo"]
    predicted = c.demo_points @ T[:3, :3].T + T[:3, 3]
    assert np.max(np.linalg.norm(predicted - c.live_points, axis=1)) < 1e-4
    # Not vacuous: the motion moves points by millimetres.
    assert np.median(np.linalg.norm(c.demo_points - c.live_points, axis=1)) > 3e-3


def test_pixels_are_demo_pixels_and_sub_pixel_live_positions(planar_scene):
    c = _run(planar_scene, max_points=None)
    u, v = c.demo_pixels[:, 0].astype(int), c.demo_pixels[:, 1].astype(int)
    np.testing.assert_array_equal(c.demo_pixels, np.stack([u, v], 1).astype(float))
    assert np.all(planar_scene["mask"][v, u])
    np.testing.assert_allclose(c.live_pixels, c.demo_pixels + planar_scene["flow"][v, u], atol=1e-5)
    frac = c.live_pixels - np.floor(c.live_pixels)
    assert np.mean(frac > 0.05) > 0.5  # kept sub-pixel, not rounded as in the authors' code
    # Demo points lie on their pixel rays with the demo depth.
    np.testing.assert_allclose(c.demo_points[:, 2], planar_scene["demo_depth"][v, u], rtol=1e-6)


def test_subset_is_seeded(planar_scene):
    a = _run(planar_scene, max_points=500, rng=3)
    b = _run(planar_scene, max_points=500, rng=np.random.default_rng(3))
    other = _run(planar_scene, max_points=500, rng=4)
    assert len(a) == 500 and a.counts["kept"] == 500
    np.testing.assert_array_equal(a.demo_points, b.demo_points)
    np.testing.assert_array_equal(a.live_pixels, b.live_pixels)
    assert not np.array_equal(a.demo_pixels, other.demo_pixels)
    np.testing.assert_array_equal(_run(planar_scene, max_points=500).demo_points,
                                  _run(planar_scene, max_points=500).demo_points)


def test_depth_discontinuity_is_not_interpolated():
    demo_depth = np.full((H, W), 0.30, np.float32)
    live_depth = np.full((H, W), 0.30, np.float32)
    live_depth[:, 80:] = 0.25  # a 5 cm step between columns 79 and 80
    flow = np.zeros((H, W, 2), np.float32)
    flow[..., 0] = 0.5  # every lookup sits halfway between two columns
    mask = np.zeros((H, W), bool)
    mask[10:110, 60:100] = True
    c = correspondences(demo_depth, mask, K_DEMO, flow, live_depth, K_DEMO)
    assert c.counts["depth_edge"] == 100  # the row segment at column 79 (lookup at 79.5)
    assert len(c) == mask.sum() - 100
    z = c.live_points[:, 2]
    assert np.all((np.abs(z - 0.30) < 1e-6) | (np.abs(z - 0.25) < 1e-6))


def test_invalid_live_depth_neighbour_drops_the_point():
    demo_depth = np.full((H, W), 0.3, np.float32)
    live_depth = np.full((H, W), 0.3, np.float32)
    live_depth[50, 50] = 0.0
    flow = np.full((H, W, 2), 0.25, np.float32)
    mask = np.zeros((H, W), bool)
    mask[45:55, 45:55] = True
    c = correspondences(demo_depth, mask, K_DEMO, flow, live_depth, K_DEMO)
    # Pixels (49..50, 49..50) have the hole among their 4 neighbours.
    assert c.counts["no_live_depth"] == 4 and len(c) == 96
    dropped = {(49, 49), (49, 50), (50, 49), (50, 50)}
    assert not dropped & {(int(u), int(v)) for u, v in c.demo_pixels}


def test_border_and_bad_demo_depth_are_dropped():
    demo_depth = np.full((H, W), 0.3, np.float32)
    demo_depth[0, :] = np.nan
    demo_depth[1, :] = -1.0
    live_depth = np.full((H, W), 0.3, np.float32)
    flow = np.zeros((H, W, 2), np.float32)
    mask = np.ones((H, W), bool)
    c = correspondences(demo_depth, mask, K_DEMO, flow, live_depth, K_DEMO, max_points=None)
    assert c.counts["no_demo_depth"] == 2 * W
    # With zero flow the 1 px border drops the last row and the first/last columns of the remaining rows.
    assert c.counts["out_of_view"] == W + 2 * (H - 3)
    assert c.live_pixels[:, 0].min() >= 1 and c.live_pixels[:, 0].max() <= W - 2
    assert c.live_pixels[:, 1].max() <= H - 2


@pytest.mark.parametrize("case, words", [
    ("empty_mask", "mask is empty"),
    ("nan_depth", "demo depth"),
    ("nan_flow", "non-finite"),
    ("out_of_view", "out of the live view"),
    ("no_live_depth", "live depth"),
])
def test_empty_results_carry_a_reason(planar_scene, case, words):
    s = dict(planar_scene)
    if case == "empty_mask":
        s["mask"] = np.zeros_like(s["mask"])
    elif case == "nan_depth":
        s["demo_depth"] = np.full_like(s["demo_depth"], np.nan)
    elif case == "nan_flow":
        s["flow"] = np.full_like(s["flow"], np.nan)
    elif case == "out_of_view":
        s["flow"] = s["flow"] + 1000.0
    else:
        s["live_depth"] = np.zeros_like(s["live_depth"])
    c = _run(s)
    assert len(c) == 0 and words in c.reason
    assert c.demo_points.shape == (0, 3) and c.live_points.shape == (0, 3)
    assert c.demo_pixels.shape == (0, 2) and c.live_pixels.shape == (0, 2)


def test_size_mismatches_raise_with_both_sizes(planar_scene):
    s = planar_scene
    with pytest.raises(CompservoError, match=r"80x60.*160x120"):
        correspondences(s["demo_depth"], s["mask"][::2, ::2], K_DEMO, s["flow"], s["live_depth"], K_LIVE)
    with pytest.raises(CompservoError, match=r"flow is 80x60.*160x120"):
        correspondences(s["demo_depth"], s["mask"], K_DEMO, s["flow"][::2, ::2], s["live_depth"], K_LIVE)
    with pytest.raises(CompservoError, match=r"160x120.*80x60"):
        correspondences(s["demo_depth"], s["mask"], K_DEMO, s["flow"], s["live_depth"][::2, ::2], K_LIVE)


def _looming(scale: float, shift=(3.0, -2.0), size: int = 96):
    """A mask and a flow field that moves every pixel by a similarity about the image centre (scale, a shift)."""
    v, u = np.mgrid[:size, :size].astype(np.float64)
    c = (size - 1) / 2
    mask = (abs(u - c) < 25) & (abs(v - c) < 20)
    uv = np.stack([(u - c) * (scale - 1) + shift[0], (v - c) * (scale - 1) + shift[1]], axis=-1).astype(np.float32)
    K = np.array([[100.0, 0, c], [0, 100.0, c], [0, 0, 1]])
    return mask, uv, K


@pytest.mark.parametrize("keyframe_has_depth", [False, True])
def test_planar_correspondences_hold_the_height_only_where_the_keyframe_has_no_depth(keyframe_has_depth):
    """No live depth: both sides lifted at the keyframe's depth (or the prior without one); the live side at z / scale
    only where the keyframe has depth, i.e. the live camera is the one too close."""
    mask, uv, K = _looming(1.05)
    demo_depth = np.full(mask.shape, 0.2 if keyframe_has_depth else 0.0, np.float32)
    c = planar_correspondences(demo_depth, mask, K, uv, K, 0.15, 32, 4000)
    z = 0.2 if keyframe_has_depth else 0.15
    assert c is not None and len(c) == mask.sum() and c.counts == {"planar": int(mask.sum())}
    np.testing.assert_allclose(c.demo_points[:, 2], z)
    np.testing.assert_allclose(c.live_points[:, 2], z / 1.05 if keyframe_has_depth else z, rtol=1e-3)
    np.testing.assert_allclose(c.live_pixels, c.demo_pixels + uv[c.demo_pixels[:, 1].astype(int),
                                                                 c.demo_pixels[:, 0].astype(int)], atol=1e-4)


def test_planar_correspondences_need_a_depth_or_a_prior():
    mask, uv, K = _looming(1.0)
    assert planar_correspondences(np.zeros(mask.shape, np.float32), mask, K, uv, K, None, 32, 4000) is None
