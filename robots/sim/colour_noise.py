"""A colour camera's imperfections, applied to the renderer's exact RGB: defocus, exposure, white balance, noise.

The order is the light's: the lens blurs (defocus), the sensor integrates electrons, the pipeline applies gain and
white balance, and the result is quantised to 8 bits. Noise follows the EMVA 1288 sensor model: shot noise with
variance equal to the signal in electrons, plus read noise, both scaled by the gain. Signal and noise live in linear
light; the image goes back through the display gamma (sRGB approximated by γ = 2.2) at the end.

Noise belongs to the sensor's own pixels: a frame that is a crop of the native image resized down averages
`native_pixels` of them per frame pixel, which divides the noise std by its square root (independent pixels).

White balance is the camera's automatic one (a D435 streams colour with auto white balance on): it divides out the
illuminant, here the colour a neutral surface facing up takes under the renderer's light (`auto_white_balance`),
and what is left is the per-channel residual the profile draws.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

GAMMA = 2.2


@dataclass(frozen=True)
class ColourModel:
    full_well_e: float           # electrons at a full-scale native pixel (255) at unit gain
    read_noise_e: float          # electrons RMS per native pixel
    native_pixels: float = 1.0   # native sensor pixels averaged into one frame pixel

    def noise_sigma(self, linear: np.ndarray | float, gain: float) -> np.ndarray | float:
        """The model's noise std, in linear units (0-1 full scale), of a frame pixel of linear signal `linear`."""
        electrons = np.clip(linear, 0.0, 1.0) * (self.full_well_e / gain)
        return np.sqrt(electrons + self.read_noise_e ** 2) / np.sqrt(self.native_pixels) * (gain / self.full_well_e)

    def apply(self, rgb: np.ndarray, exposure: float, white_balance: np.ndarray, blur_sigma: float,
              gain: float, rng: np.random.Generator) -> np.ndarray:
        """The measured (H, W, 3) uint8 image of one frame.

        exposure: brightness multiplier of this episode's auto-exposure; white_balance: (3,) per-channel gains (the
        auto white balance times its residual); blur_sigma: defocus in pixels; gain: analog gain (1 = base ISO;
        noise grows with it); rng: this frame's noise.
        """
        img = rgb.astype(np.float32)
        if blur_sigma > 0.05:
            img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
        linear = (img / 255.0) ** GAMMA * (exposure * np.asarray(white_balance, dtype=np.float32))
        if self.full_well_e > 0:
            sigma = self.noise_sigma(linear, gain).astype(np.float32)
            linear = np.clip(linear, 0.0, 1.0) + sigma * rng.standard_normal(linear.shape, dtype=np.float32)
        out = np.clip(linear, 0.0, 1.0) ** (1.0 / GAMMA) * 255.0
        return np.rint(out).astype(np.uint8)


def auto_white_balance(light_colour, direction, ambient: float, diffuse: float, specular: float) -> np.ndarray:
    """(3,) linear gains (green = 1) that make a neutral surface facing up, lit by this light, neutral.

    TinyRenderer shades a pixel of colour c as c·(ambient + (diffuse·cos θ + specular·cos² θ)·light colour), the
    ambient untinted (bullet3, examples/TinyRenderer/TinyRenderer.cpp, Shader::fragment; the specular exponent is 2
    without a specular map). The table faces up and fills most of every view, so its illuminant stands in for what
    the camera's AWB estimates; surfaces turned from the light or in shadow keep part of the white ambient's
    cooler cast, as under a warm lamp with daylight fill.
    """
    d = np.asarray(direction, dtype=float)
    cos_t = max(0.0, d[2] / np.linalg.norm(d))
    illuminant = ambient + (diffuse * cos_t + specular * cos_t ** 2) * np.asarray(light_colour, dtype=float)
    # The renderer's values are display-encoded; the camera's gains act on linear light.
    return (illuminant[1] / illuminant) ** GAMMA
