"""A demo keyframe as frame alignment sees it, and what every servo step would otherwise derive from it again.

A servo aligns many live frames against one keyframe: its grey image, its eroded mask, the table objects its depth
shows and the masked object's height are derived once per keyframe (`alignment.prepare` does it ahead, e.g. while
the arm still moves towards the keyframe) and kept.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from robots.camera import CameraFrame
from skills.vision.candidates import demo_object, object_coverage, objects_in_view
from skills.vision.depth_masks import TableObjects


def servo_mask(mask: np.ndarray, erosion_px: int, min_pixels: int) -> np.ndarray:
    """The demo mask eroded by up to `erosion_px`, keeping at least `min_pixels` where the mask has them."""
    m = mask.astype(np.uint8)
    for r in range(erosion_px, 0, -1):
        eroded = cv2.erode(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
        if int(eroded.sum()) >= min_pixels:
            return eroded.astype(bool)
    return mask.astype(bool)


@dataclass
class DemoView:
    """What alignment needs of a demo keyframe."""
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    T_world_tcp: np.ndarray      # the demo's TCP pose there (only its orientation is used, for gravity)
    T_tcp_cam: np.ndarray        # the camera mount the demo was recorded with (its calibration then)
    # Depth of the masked surface (metres) when the keyframe's own depth is missing or sparse: used where neither
    # view has depth at the mask (closer than the camera's minimum range), see `correspondence.planar_correspondences`.
    depth_prior: float | None = None
    # What every servo step would otherwise derive from this keyframe again (the eroded mask, the demo mask's own
    # object coverage), keyed by the settings they depend on.
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @cached_property
    def grey(self) -> np.ndarray:
        return cv2.cvtColor(self.rgb, cv2.COLOR_RGB2GRAY)

    def servo_mask(self, erosion_px: int, min_pixels: int) -> np.ndarray:
        key = ("servo_mask", erosion_px, min_pixels)
        if key not in self._derived:
            self._derived[key] = servo_mask(self.mask, erosion_px, min_pixels)
        return self._derived[key]

    def own_object_coverage(self, min_depth_fraction: float) -> float | None:
        """`object_coverage` of the demo mask in its own view (None without the depth to say)."""
        key = ("coverage", min_depth_fraction)
        if key not in self._derived:
            objects = self.table_objects
            self._derived[key] = None if objects is None else object_coverage(self.mask, objects, self.depth,
                                                                               min_depth_fraction)
        return self._derived[key]

    @cached_property
    def table_objects(self) -> TableObjects | None:
        """What depth shows standing on the table in this view (None without enough depth), found once."""
        return objects_in_view(CameraFrame(self.rgb, self.depth, self.K))

    @cached_property
    def object_height(self) -> float | None:
        """How far the masked object stands above the table (metres; None without the depth to say)."""
        objects = self.table_objects
        f = None if objects is None else demo_object(CameraFrame(self.rgb, self.depth, self.K), self.mask,
                                                     objects=objects)
        return None if f is None else f.height_m
