"""Small helpers on demo masks shared by flow-based code."""
from __future__ import annotations

import numpy as np


def mask_window(mask: np.ndarray, margin: int) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1): the mask's bounding box grown by `margin` pixels, clipped to the image."""
    ys, xs = np.nonzero(mask)
    h, w = mask.shape
    return (max(int(ys.min()) - margin, 0), min(int(ys.max()) + margin + 1, h),
            max(int(xs.min()) - margin, 0), min(int(xs.max()) + margin + 1, w))
