"""Active-stereo depth as an Intel RealSense D4xx measures it, applied to the renderer's exact depth.

A D435 triangulates depth from the disparity between two IR imagers a baseline B apart, z = f·B / d, so its error
is an error in disparity: the sub-pixel matching RMS σ_d gives σ_z = z²·σ_d / (f·B), growing with the square of
the distance (Intel, "Tuning depth cameras for best performance"). Matching compares windows, so neighbouring pixels
share their error: the disparity noise is white noise smoothed over a few pixels, not independent per pixel. Depth
is reported in whole depth units, through the camera's own calibration of f·B: a camera whose f·B is off by a
fraction reads every depth off by that fraction (the depth-scale bias, drawn once per camera). A pixel has no depth (0) when it is closer than the minimum range (the largest
disparity the matcher searches), beyond the maximum range, in the occlusion shadow (seen by one imager but hidden
from the other behind a nearer surface), on the band around a depth discontinuity where the matching windows mix
two surfaces, and, with some probability, on surfaces too dark or too bright (specular) to return the projector's
pattern.

`f` and σ_d are the depth imager's own, at its native resolution; the rendered image (the colour camera's view, to
which RealSense aligns depth) has its own focal length, so lengths in native pixels are converted by the ratio.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtri


@dataclass(frozen=True)
class StereoDepthModel:
    baseline: float              # metres between the two IR imagers
    focal_px: float              # depth imager focal length at its native resolution, pixels
    subpixel_rms: float          # disparity RMS, native pixels
    correlation_px: float        # std of the Gaussian over which disparity noise is correlated, native pixels
    depth_unit: float            # metres per reported depth step
    min_z: float                 # metres; closer is invalid
    max_z: float                 # metres; farther is invalid
    edge_band_px: int            # invalid band (rendered pixels) around a depth discontinuity
    edge_jump: float             # relative depth step between neighbours that counts as a discontinuity
    occlusion_shadow: bool       # invalidate the stereo pair's occlusion shadow
    dark_level: float            # grey level (0-255) under which the return is too weak; 0 disables
    dark_invalid: float          # probability that such a pixel is invalid
    specular_level: float        # grey level over which the surface counts as a highlight; 255 disables
    specular_invalid: float      # probability that such a pixel is invalid
    scale_error: float = 0.0     # relative std of the camera's depth-scale bias (drawn per camera by Realism)

    def sigma_z(self, z: np.ndarray | float) -> np.ndarray | float:
        """The model's depth noise std at distance z (metres), before quantisation."""
        return np.asarray(z) ** 2 * self.subpixel_rms / (self.focal_px * self.baseline)

    def apply(self, depth: np.ndarray, grey: np.ndarray, fx_render: float, rng: np.random.Generator,
              scale: float = 1.0) -> np.ndarray:
        """Measured depth (float32 metres, 0 = invalid) from exact `depth` and the scene's grey image (0-255).

        `fx_render` is the rendered image's focal length in pixels; `rng` draws this frame's noise; `scale` is this
        camera's depth-scale bias (measured / true, before noise).
        """
        z = depth.astype(np.float64)
        valid = z > 0
        to_render = fx_render / self.focal_px                    # rendered pixels per native pixel
        noise = rng.standard_normal(z.shape)
        sigma = self.correlation_px * to_render
        if sigma > 0.3:
            noise = cv2.GaussianBlur(noise, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
            noise /= _smoothed_std(sigma)                        # unit variance again after smoothing
        fb = self.focal_px * self.baseline
        with np.errstate(divide="ignore", invalid="ignore"):
            disparity = np.where(valid, fb / np.where(valid, z, 1.0), 0.0) + self.subpixel_rms * noise
            measured = np.where(disparity > 0, scale * fb / disparity, 0.0)
        measured = np.rint(measured / self.depth_unit) * self.depth_unit
        invalid = ~valid | (z < self.min_z) | (z > self.max_z) | (measured <= 0)
        invalid |= self._edges(z, valid)
        if self.occlusion_shadow:
            invalid |= occlusion_shadow(z, fx_render * self.baseline)
        invalid |= self._surface_dropouts(grey, rng)
        return np.where(invalid, 0.0, measured).astype(np.float32)

    def _edges(self, z: np.ndarray, valid: np.ndarray) -> np.ndarray:
        if self.edge_band_px <= 0:
            return np.zeros(z.shape, dtype=bool)
        zf = np.where(valid, z, 0.0).astype(np.float32)
        kernel = np.ones((3, 3), np.uint8)
        hi = cv2.dilate(zf, kernel)
        lo = cv2.erode(np.where(valid, zf, np.float32(np.inf)), kernel)
        step = (hi - lo) > self.edge_jump * np.maximum(lo, 1e-6)
        if self.edge_band_px > 1:
            size = 2 * (self.edge_band_px - 1) + 1
            step = cv2.dilate(step.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
        return step & valid

    def _surface_dropouts(self, grey: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Dark or highlight pixels that lose their depth, in blobs (the matcher fails over a window, not a pixel)."""
        weak = np.zeros(grey.shape, dtype=bool)
        p = np.zeros(grey.shape)
        if self.dark_level > 0 and self.dark_invalid > 0:
            dark = grey < self.dark_level
            p[dark] = self.dark_invalid
            weak |= dark
        if self.specular_level < 255 and self.specular_invalid > 0:
            bright = grey > self.specular_level
            p[bright] = self.specular_invalid
            weak |= bright
        if not weak.any():
            return weak
        u = cv2.GaussianBlur(rng.standard_normal(grey.shape), (0, 0), 2.0) / _smoothed_std(2.0)
        # Per-pixel probability p, made blob-like by thresholding a smooth unit-variance field at its p-quantile.
        with np.errstate(divide="ignore"):
            return weak & (u < ndtri(np.clip(p, 0.0, 1.0)))


def occlusion_shadow(z: np.ndarray, f_times_baseline: float) -> np.ndarray:
    """Pixels seen by the reference imager but hidden from the second one (B to its right) by a nearer surface.

    A pixel at column u with disparity d lands at u - d in the second imager; it is hidden when a pixel to its right
    lands at or left of it, i.e. when u - d exceeds the smallest u' - d' over the columns u' > u. The shadow lies to
    the left of near objects, as on a D435's depth image.
    """
    h, w = z.shape
    valid = z > 0
    with np.errstate(divide="ignore"):
        d = np.where(valid, f_times_baseline / np.where(valid, z, 1.0), 0.0)
    r = np.arange(w)[None, :] - d
    r = np.where(valid, r, np.inf)
    # Suffix minimum over the columns strictly to the right of each pixel.
    right_min = np.minimum.accumulate(r[:, ::-1], axis=1)[:, ::-1]
    right_min = np.concatenate([right_min[:, 1:], np.full((h, 1), np.inf)], axis=1)
    return valid & (r > right_min + 0.5)


def _smoothed_std(sigma: float) -> float:
    """Std of unit white noise after cv2.GaussianBlur(ksize=(0, 0), sigma) on float images (separable kernel)."""
    k = cv2.getGaussianKernel(int(round(sigma * 8 + 1)) | 1, sigma)
    return float((k ** 2).sum())
