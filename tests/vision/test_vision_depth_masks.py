"""Depth masks: boxes on a tilted table under the D435 depth model, hints, unions, the error cases, one sim view."""

from __future__ import annotations

import numpy as np
import pytest

from rgbd_scene import D435, K, SIZE, render, tilted_table

from robots.camera import CameraFrame
from robots.errors import CompservoError
from robots.sim.tasks import make_env
from skills.vision.depth_masks import depth_mask, fit_table_plane


def _render(boxes: list[dict], table_distance: float = 0.3, seed: int = 0):
    """(CameraFrame, [true mask of each box]) of boxes on the tilted table (tests/rgbd_scene.py)."""
    return render(boxes, tilted_table(table_distance), seed)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.logical_and(a, b).sum() / np.logical_or(a, b).sum())


def _centre_pixel(mask: np.ndarray) -> tuple[float, float]:
    ys, xs = np.nonzero(mask)
    return float(xs.mean()), float(ys.mean())


BLUE_BOX = {"xy": (0.0, 0.0), "size": (0.045, 0.03, 0.03), "yaw": 0.4, "rgb": (60, 110, 200)}
GREEN_BOX = {"xy": (0.07, 0.05), "size": (0.03, 0.025, 0.02), "yaw": -0.3, "rgb": (60, 170, 80)}


def test_a_box_on_a_tilted_noisy_table_gets_its_mask():
    frame, (truth,) = _render([BLUE_BOX])
    assert (frame.depth == 0).any()                                    # the model left holes and rims
    assert _iou(depth_mask(frame), truth) >= 0.95
    # Depth alone finds it, short of the one-pixel invalid rim around it that GrabCut gives back.
    assert _iou(depth_mask(frame, grabcut_iterations=0), truth) >= 0.8


def test_the_plane_fit_finds_the_tilted_table_and_its_noise():
    frame, _ = _render([BLUE_BOX])
    plane = fit_table_plane(frame.depth, K)
    T = tilted_table()
    up = T[:3, 2]
    assert np.degrees(np.arccos(min(1.0, abs(plane.normal @ up)))) < 0.3
    assert plane.offset == pytest.approx(-up @ T[:3, 3], abs=5e-4)   # the camera's height above the table
    assert 0 < plane.noise_sigma < 1e-3                                # D435 noise and 1 mm steps at 0.3 m


def test_the_hint_picks_the_box_it_points_at():
    frame, (blue, green) = _render([BLUE_BOX, GREEN_BOX])
    at_green = depth_mask(frame, hint=_centre_pixel(green))
    assert _iou(at_green, green) >= 0.9 and not (at_green & blue).any()
    at_blue = depth_mask(frame, hint=_centre_pixel(blue))
    assert _iou(at_blue, blue) >= 0.9 and not (at_blue & green).any()
    assert _iou(depth_mask(frame), blue) >= 0.9                        # no hint: the largest


def test_a_hint_beside_a_box_picks_the_nearest_one():
    frame, (blue, green) = _render([BLUE_BOX, GREEN_BOX])
    _, v = _centre_pixel(green)
    xs = np.nonzero(green)[1]
    beside = (float(xs.min() - 6), v)                                  # on the table, just left of the green box
    assert not (green | blue)[int(beside[1]), int(beside[0])]
    assert _iou(depth_mask(frame, hint=beside), green) >= 0.9


def test_several_hints_give_the_union_of_their_components():
    frame, (blue, green) = _render([BLUE_BOX, GREEN_BOX])
    both = depth_mask(frame, hint=[_centre_pixel(blue), _centre_pixel(green)])
    assert _iou(both, blue | green) >= 0.9


def test_the_table_is_the_lowest_plane_even_under_a_larger_slab():
    """A lid-like slab filling most of the view is not taken for the table, and the box on the table is found."""
    slab = {"xy": (-0.04, -0.02), "size": (0.19, 0.19, 0.02), "yaw": 0.0, "rgb": (200, 70, 40)}
    box = {**GREEN_BOX, "xy": (0.08, 0.0)}                                # 8 mm clear of the slab
    frame, (slab_mask, box_mask) = _render([slab, box])
    assert slab_mask.sum() > 0.5 * (frame.depth > 0).sum()
    plane = fit_table_plane(frame.depth, K)
    T = tilted_table()
    assert plane.offset == pytest.approx(-T[:3, 2] @ T[:3, 3], abs=5e-4)
    assert _iou(depth_mask(frame, hint=_centre_pixel(box_mask)), box_mask) >= 0.9


def test_an_object_nearer_than_the_minimum_range_is_found_only_when_asked():
    """The camera 0.21 m from the table: the 3 cm box's top is inside the D435's minimum range and has no depth."""
    frame, (truth,) = _render([BLUE_BOX], table_distance=0.21)
    assert not (frame.depth[truth] > 0).any()
    with pytest.raises(CompservoError, match="nothing stands"):
        depth_mask(frame)
    # The hint is needed: the near corner of the tilted table is out of range too, and so looks the same.
    assert _iou(depth_mask(frame, hint=_centre_pixel(truth), min_range=D435.min_z), truth) >= 0.9


def test_the_same_seed_gives_the_same_mask():
    frame, _ = _render([BLUE_BOX, GREEN_BOX])
    assert np.array_equal(depth_mask(frame, seed=3), depth_mask(frame, seed=3))


def test_too_little_depth_is_a_clear_error():
    frame, _ = _render([BLUE_BOX])
    empty = CameraFrame(frame.rgb, np.zeros_like(frame.depth), K)
    with pytest.raises(CompservoError, match="valid pixels"):
        depth_mask(empty)


def test_a_bare_table_is_a_clear_error():
    frame, _ = _render([])
    with pytest.raises(CompservoError, match="nothing stands"):
        depth_mask(frame)


def test_a_hint_outside_the_image_is_a_clear_error():
    frame, _ = _render([BLUE_BOX])
    with pytest.raises(CompservoError, match="outside"):
        depth_mask(frame, hint=(SIZE + 5.0, 10.0))


def test_a_frame_without_depth_is_a_clear_error():
    frame, _ = _render([BLUE_BOX])
    with pytest.raises(CompservoError, match="depth"):
        depth_mask(CameraFrame(frame.rgb, None, K))


@pytest.mark.slow
def test_a_simulated_start_view_reaches_iou_09():
    """The UR-3's first keyframe view in the realistic world, demo-style (no distractors), against segmentation."""
    env = make_env("pick_and_place", "ur3")
    try:
        env.reset(seed=0, options={"distractors": False})
        frame, segmentation = env.robot.render()
        truth = env.foreground_mask(segmentation, "target_shape")
        mask = depth_mask(CameraFrame(frame.rgb, frame.depth, env.robot.camera.K))
    finally:
        env.close()
    assert truth.sum() > 500
    assert _iou(mask, truth) >= 0.9
