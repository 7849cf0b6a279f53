"""The photometric error of point matches: one definition for FS similarity and for the servo's appearance gate.

A match pairs a reference value (what a pixel of image a looks like) with a sub-pixel point in image b; its error
is the L2 norm over channels of image b sampled bilinearly there minus the reference. Images are grey (H, W) or
colour (H, W, C) on a 0–255 scale. Callers aggregate the residuals as their question needs (FS: mean over a mask;
the servo gate: median over RANSAC inliers, robust to the few matches that land on an edge).
"""
from __future__ import annotations

import cv2
import numpy as np

# cv2.remap is OpenCV's bilinear lookup; the points go in as rows of a map, whose sides must stay < 32767.
_MAP_COLS = 1024


def _xy32(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xy = np.asarray(xy)
    return xy[:, 0].astype(np.float32), xy[:, 1].astype(np.float32)


def sample_bilinear(image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """float32 values of `image` at the (N, 2) points xy = (x, y): (N,) for grey, (N, C) for colour.

    Points outside the image read its nearest border pixel.
    """
    img = np.asarray(image, dtype=np.float32)
    x, y = _xy32(xy)
    n = x.size
    if n == 0:
        return np.zeros((0, *img.shape[2:]), np.float32)
    rows = -(-n // _MAP_COLS)
    pad = rows * _MAP_COLS - n
    mx = np.pad(x, (0, pad)).reshape(rows, _MAP_COLS)
    my = np.pad(y, (0, pad)).reshape(rows, _MAP_COLS)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1, *img.shape[2:])[:n]


def photometric_residuals(reference: np.ndarray, image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N,) float32 ‖image(xy) − reference‖ per match; `reference` is (N,) for a grey image, (N, C) for colour.

    A point outside the image gets the largest error it could have, 255·√C: a match that left the view explains
    nothing, and dropping it would reward flows that push the object out of sight.
    """
    img = np.asarray(image, dtype=np.float32)
    channels = 1 if img.ndim == 2 else img.shape[2]
    x, y = _xy32(xy)
    h, w = img.shape[:2]
    sampled = sample_bilinear(img, xy).reshape(-1, channels)
    err = np.linalg.norm(sampled - np.asarray(reference, dtype=np.float32).reshape(-1, channels), axis=1)
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    err[~inside] = 255.0 * np.sqrt(channels)
    return err


# A camera's exposure, gain and white balance change between two days by tens of percent, not by factors of two.
EXPOSURE_GAIN_RANGE = (0.5, 2.0)


def match_exposure(reference: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """`reference` values mapped by the gain and offset (least squares, gain within EXPOSURE_GAIN_RANGE) that
    best explain `observed`: residuals against the result measure structure, not another exposure or light.

    The gain is bounded so that a match on a flat surface cannot be explained away by a gain of zero.
    """
    ref = np.asarray(reference, dtype=np.float64)
    obs = np.asarray(observed, dtype=np.float64)
    if ref.size < 2:
        return ref.astype(np.float32)
    var = ref.var()
    gain = float(np.clip(((ref - ref.mean()) * (obs - obs.mean())).mean() / var if var > 1e-9 else 1.0,
                         *EXPOSURE_GAIN_RANGE))
    return (gain * (ref - ref.mean()) + obs.mean()).astype(np.float32)


def median_match_error(demo_image: np.ndarray, live_image: np.ndarray, demo_px: np.ndarray,
                       live_px: np.ndarray) -> float:
    """Median grey-level difference between matched pixels: do the flow's matches look like the demo object?
    Either image may be RGB or already grey (a keyframe's grey is kept by the servo).

    The demo's grey levels are first brought to the live view's exposure (gain and offset): a demo taken under
    another light or exposure still looks like the object it is. The median over inliers is the statistic
    the servo's `max_photometric_error` was measured with (skills/servoing/alignment.py, AlignmentConfig).
    """
    if len(demo_px) == 0:
        return float("inf")
    demo_grey, live_grey = (img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
                            for img in (demo_image, live_image))
    demo_values = sample_bilinear(demo_grey, demo_px)
    demo_values = match_exposure(demo_values, sample_bilinear(live_grey, live_px))
    return float(np.median(photometric_residuals(demo_values, live_grey, live_px)))
