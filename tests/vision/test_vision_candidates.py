"""Object candidates: a plain shape picked among plain distractors, a bare table, no depth, the features themselves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rgbd_scene import K, level_table, render

from robots.camera import CameraFrame
from robots.sim.shapes import ellipse_outline, semicircle_outline, trapeze_outline
from skills.vision.candidates import (CandidateConfig, best_candidate, demo_object, object_candidates,
                                      rank_candidates)

BLUE = (60, 110, 200)
TRAPEZE = {"outline": trapeze_outline(), "height": 0.03, "xy": (0.0, 0.0), "yaw": 0.5, "rgb": BLUE}
# Each distractor is like the trapeze in all but one or two features.
DISTRACTORS = [
    {"size": (0.045, 0.032, 0.03), "xy": (-0.06, 0.03), "yaw": 0.3, "rgb": (200, 80, 60)},     # colour
    {"outline": ellipse_outline(), "height": 0.03, "xy": (0.06, 0.035), "yaw": 0.2, "rgb": BLUE},  # outline, area
    {"size": (0.04, 0.03, 0.045), "xy": (-0.05, -0.06), "yaw": 1.0, "rgb": BLUE},              # outline, height
    {"outline": semicircle_outline(), "height": 0.03, "xy": (0.06, -0.07), "yaw": 0.0, "rgb": (60, 170, 80)},
]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


@pytest.fixture(scope="module")
def demo():
    """The demo keyframe: the trapeze alone on the table, and its true mask."""
    frame, (mask,) = render([TRAPEZE], seed=1)
    return frame, mask


def test_the_demo_object_is_picked_among_plain_distractors(demo):
    """The trapeze turned and moved, under another exposure, among shapes and boxes each alike in some features."""
    live, (truth, *others) = render([{**TRAPEZE, "xy": (0.02, -0.03), "yaw": -1.2}] + DISTRACTORS, seed=2,
                                    exposure=0.8)
    assert len(object_candidates(live)) == 5
    best = best_candidate(*demo, live)
    assert best is not None and _iou(best.candidate.mask, truth) > 0.75
    ranked = rank_candidates(demo_object(*demo), object_candidates(live))
    assert truth[ranked[0].candidate.mask].mean() > 0.9                       # it lies on the trapeze
    assert all(r.score < CandidateConfig().min_score for r in ranked[1:])     # every distractor is rejected
    assert len({int(np.argmax([(r.candidate.mask & o).sum() for o in others])) for r in ranked[1:]}) == 4


def test_only_distractors_give_no_best_candidate(demo):
    live, _ = render(DISTRACTORS, seed=3)
    assert len(object_candidates(live)) == 4
    assert best_candidate(*demo, live) is None


def test_a_bare_table_gives_no_candidate(demo):
    live, _ = render([], seed=4)
    assert object_candidates(live) == []
    assert best_candidate(*demo, live) is None


def test_a_view_without_depth_says_nothing(demo):
    """Nearer than the minimum range there is no table plane: None (depth cannot tell), not an empty table."""
    live, _ = render([TRAPEZE], seed=5)
    blind = CameraFrame(live.rgb, np.zeros_like(live.depth), K)
    assert object_candidates(blind) is None
    assert best_candidate(*demo, blind) is None
    assert best_candidate(CameraFrame(demo[0].rgb, np.zeros_like(demo[0].depth), K), demo[1], live) is None


def test_features_are_metric_and_light_invariant():
    """A 40 x 30 x 25 mm box seen from 0.3 and 0.4 m, under two exposures: one area, height and colour."""
    box = {"size": (0.04, 0.03, 0.025), "xy": (0.0, 0.0), "yaw": 0.7, "rgb": (200, 120, 60)}
    near, _ = render([box], level_table(0.3), seed=6)
    far, _ = render([{**box, "yaw": -0.4}], level_table(0.4), seed=7, exposure=0.7)
    (a,), (b,) = object_candidates(near), object_candidates(far)
    for f in (a.features, b.features):
        # Short of the top's 1200 mm² by the one- or two-pixel rim stereo leaves without depth all round.
        assert 0.75 * 0.04 * 0.03 < f.area_m2 < 0.04 * 0.03
        assert f.height_m == pytest.approx(0.025, abs=0.002)
        assert f.chromaticity == pytest.approx(np.array([200, 120]) / 380, abs=0.01)
    assert b.features.area_m2 == pytest.approx(a.features.area_m2, rel=0.1)
    # The outline compared by its Hu moments: turned and smaller in the image, it is still the same box.
    assert cv2.matchShapes(a.features.contour, b.features.contour, cv2.CONTOURS_MATCH_I2, 0.0) < 0.1


def test_a_demo_mask_is_described_as_the_candidate_it_covers(demo):
    """A segmentation mask also holds the rim stereo leaves without depth; the demo's object is described by the
    depth component under it, as a live candidate is, or every live match would look 10-30 % too small."""
    frame, mask = demo
    (candidate,) = object_candidates(frame)
    assert mask.sum() > 1.1 * candidate.mask.sum()
    assert demo_object(frame, mask).area_m2 == pytest.approx(candidate.features.area_m2, rel=1e-6)
