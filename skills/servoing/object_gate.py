"""The object gate: a fit whose aligned demo mask lies on nothing standing on the live table is no alignment.

Plain shapes on a plain table give the flow only outlines, and a fit can converge, consistently, on the patch of
table where the demo's shape lay. The demo mask, moved into the live image by the fit's 2-D similarity through its
inlier pixel pairs, must then lie on something standing on the live table (skills/vision/candidates.py). The
settings and their measured basis are `AlignmentConfig`'s object gate fields (skills/servoing/alignment.py).
"""
from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from robots.protocol import Observation
from skills.servoing.demo_view import DemoView
from skills.vision.candidates import object_coverage
from skills.vision.depth_masks import TableObjects


def aligned_coverage(view: DemoView, obs: Observation, similarity: Callable[[], np.ndarray | None],
                     live_objects: Callable[[], TableObjects | None], min_depth: float, min_coverage: float,
                     min_height: float, max_table_shift: float) -> float | None:
    """The share of the demo mask, moved into the live image by the fit's similarity (live ≈ S · demo, found only
    when judged), that stands on a live table object; None where the gate cannot judge: without depth at either
    mask, where the demo mask is not seen standing in its own view, or where the live table plane lies off where
    the camera's motion puts the demo's."""
    demo = view.table_objects
    seen = (view.own_object_coverage(min_depth) or 0.0) >= min_coverage and (view.object_height or 0.0) >= min_height
    live = live_objects() if seen else None
    if live is None:
        return None
    # A plane's offset is the camera's height above it: over one level table it changes as the camera's height.
    rise = obs.T_world_cam[2, 3] - (view.T_world_tcp @ view.T_tcp_cam)[2, 3]
    S = similarity() if abs(live.plane.offset - demo.plane.offset - rise) <= max_table_shift else None
    if S is None:
        return None
    h, w = view.mask.shape
    aligned = cv2.warpAffine(view.mask.astype(np.uint8), S, (w, h), flags=cv2.INTER_NEAREST).astype(bool)
    return object_coverage(aligned, live, obs.depth, min_depth)
