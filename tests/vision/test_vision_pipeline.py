"""Flow → correspondences → RANSAC on the rendered pair recovers the camera motion (what the servo will do)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from skills.vision import DISFlow, correspondences, ransac_rigid


def test_dis_correspondences_and_fit_recover_the_camera_motion(rendered_pair):
    pr = rendered_pair
    flow = DISFlow().flow(pr.demo_rgb, pr.live_rgb)
    c = correspondences(pr.demo_depth, pr.box_mask, pr.K, flow, pr.live_depth, pr.K, rng=0)
    assert len(c) == 4000 and c.counts["depth_edge"] > 0  # the box outline straddles depth steps
    fit = ransac_rigid(c.demo_points, c.live_points, seed=0)
    assert fit.success and fit.inlier_ratio > 0.9
    # live = T · demo for a static scene means T = T_live_demo = inv(T_world_live) · T_world_demo.
    T_true = np.linalg.solve(pr.T_world_cam_live, pr.T_world_cam_demo)
    d = np.linalg.inv(T_true) @ fit.T
    assert np.linalg.norm(d[:3, 3]) < 1e-3
    assert np.degrees(Rotation.from_matrix(d[:3, :3]).magnitude()) < 0.2
    # The motion itself is several times larger than the tolerated error.
    assert np.linalg.norm(T_true[:3, 3]) > 4e-3
