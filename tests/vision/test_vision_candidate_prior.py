"""The candidate prior: the demo's plain object found by depth among plain distractors, laid onto it by a 2-D
similarity close enough for the flow to start from."""

from __future__ import annotations

import numpy as np
import pytest

from rgbd_scene import level_table, render

from robots.camera import project
from skills.vision.candidate_prior import candidate_prior, outline_similarity, refine_outline
from skills.vision.candidates import objects_in_view
from test_vision_candidates import DISTRACTORS, TRAPEZE


def _centre_px(xy, T_cam_table, K):
    p = T_cam_table @ np.array([xy[0], xy[1], TRAPEZE["height"], 1.0])        # the top face: most of the outline
    return project(p[None, :3], K)[0]


@pytest.mark.parametrize("yaw_turn", [-1.2, 0.4, 2.5])
def test_the_prior_lays_the_demo_object_onto_its_live_candidate(yaw_turn):
    """Turned and moved among distractors alike in some features: S moves the demo object's centre onto the live
    one's within 2 px and turns it by the object's turn within 2 degrees."""
    T = level_table()
    demo, (demo_mask,) = render([TRAPEZE], T_cam_table=T, seed=1)
    moved = {**TRAPEZE, "xy": (0.03, -0.025), "yaw": TRAPEZE["yaw"] + yaw_turn}
    live, (truth, *_) = render([moved] + DISTRACTORS, T_cam_table=T, seed=2, exposure=0.8)
    found = candidate_prior(demo, demo_mask, objects_in_view(demo), live, objects_in_view(live))
    assert found is not None and truth[found.candidate.candidate.mask].mean() > 0.9
    S = found.S
    c_demo, c_live = _centre_px(TRAPEZE["xy"], T, demo.K), _centre_px(moved["xy"], T, live.K)
    # (A 2-D similarity is not exact in perspective: the side faces seen off-axis move the outline a pixel or so.)
    assert np.linalg.norm(S[:, :2] @ c_demo + S[:, 2] - c_live) < 2.0
    # The camera looks down with the image's v axis along the table's -y: a turn of the object by +a on the table
    # is a turn by -a in the image.
    turn = np.arctan2(S[1, 0], S[0, 0])
    assert abs(np.rad2deg(np.angle(np.exp(1j * (turn + yaw_turn))))) < 2.0
    assert abs(np.hypot(S[0, 0], S[1, 0]) - 1.0) < 0.05 and found.overlap > 0.85


def test_an_unrefined_prior_is_the_overlap_search_and_refines_to_the_refined_one():
    T = level_table()
    demo, (demo_mask,) = render([TRAPEZE], T_cam_table=T, seed=1)
    moved = {**TRAPEZE, "xy": (0.03, -0.025), "yaw": TRAPEZE["yaw"] + 0.4}
    live, _ = render([moved] + DISTRACTORS, T_cam_table=T, seed=2, exposure=0.8)
    args = (demo, demo_mask, objects_in_view(demo), live, objects_in_view(live))
    refined, coarse = candidate_prior(*args), candidate_prior(*args, refine=False)
    np.testing.assert_array_equal(coarse.refined(), refined.S)
    assert not np.array_equal(coarse.S, refined.S)
    # The overlap search alone is within a degree and a couple of pixels of the chamfer fit: within DIS's reach.
    c = _centre_px(TRAPEZE["xy"], T, demo.K)
    assert np.linalg.norm((coarse.S - refined.S) @ np.r_[c, 1.0]) < 3.0
    turn = np.arctan2(coarse.S[1, 0], coarse.S[0, 0]) - np.arctan2(refined.S[1, 0], refined.S[0, 0])
    assert abs(np.rad2deg(turn)) < 1.5


def test_no_prior_without_the_object_or_without_depth():
    T = level_table()
    demo, (demo_mask,) = render([TRAPEZE], T_cam_table=T, seed=1)
    only_distractors, _ = render(DISTRACTORS, T_cam_table=T, seed=3)
    assert candidate_prior(demo, demo_mask, objects_in_view(demo), only_distractors,
                           objects_in_view(only_distractors)) is None
    assert candidate_prior(demo, demo_mask, objects_in_view(demo), demo, None) is None


def test_outline_similarity_recovers_a_known_similarity():
    """A silhouette moved, turned and scaled by a known S: the same S back, to a pixel and a degree."""
    h = w = 200
    v, u = np.mgrid[:h, :w]
    demo = ((u - 70) / 30.0) ** 2 + ((v - 80) / 15.0) ** 2 < 1            # an ellipse, 30 x 15 px
    demo |= (abs(u - 95) < 6) & (abs(v - 80) < 4)                          # a nub: no symmetry left
    a, s, t = np.deg2rad(35.0), 1.1, np.array([30.0, 25.0])
    R = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    src = np.linalg.solve(R, np.stack([u.ravel(), v.ravel()]) - t[:, None])   # live pixel -> demo pixel
    su, sv = np.rint(src).astype(int)
    ok = (su >= 0) & (su < w) & (sv >= 0) & (sv < h)
    live = np.zeros(h * w, bool)
    live[ok] = demo[sv[ok], su[ok]]
    S, overlap = outline_similarity(demo, live.reshape(h, w))
    assert abs(np.rad2deg(np.arctan2(S[1, 0], S[0, 0])) - 35.0) < 1.5
    assert abs(np.hypot(S[0, 0], S[1, 0]) - s) < 0.02
    probe = np.array([70.0, 80.0])
    assert np.linalg.norm(S[:, :2] @ probe + S[:, 2] - (R @ probe + t)) < 1.0
    assert overlap > 0.95
    # The chamfer fit of the outlines: a fraction of a pixel and of a degree.
    F = refine_outline(S, demo, live.reshape(h, w))
    assert abs(np.rad2deg(np.arctan2(F[1, 0], F[0, 0])) - 35.0) < 0.5
    for probe in ([70.0, 80.0], [45.0, 70.0], [95.0, 84.0]):
        probe = np.array(probe)
        assert np.linalg.norm(F[:, :2] @ probe + F[:, 2] - (R @ probe + t)) < 0.5
