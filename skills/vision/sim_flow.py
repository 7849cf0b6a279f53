"""FS, the paper's flow-based similarity: how well, and how far, the query must move to look like the demo.

For each candidate (demo) frame c with mask m: flow from c to the query q, the query warped into the demo view,
    d = mean_m ‖q(x + u(x)) − c(x)‖ + k · mean_m ‖u(x)‖,
the photometric error in grey levels (RGB L2, 0–255 scale) plus k times the mean flow magnitude in pixels
(k = 0.5, the paper's value). One fixed normalisation maps it to a score,
    score = exp(−d / scale),
so that scores of different candidate sets (live vs part starts, part ends vs part starts, goal vs part ends)
are comparable inside one graph: the authors' per-set min–max landed in [0, 0.5] and was not. Measured on the
first home view of the shape-sort scene (camera 0.49 m up, the shape ~45 px wide), with the shape moved against the demo's:
same pose d = 0.6 (score 0.99); 5 mm / 2° d = 42 (0.43); 1 cm / 5° d = 62 (0.29); 2 cm / 10° d = 109 (0.11);
3 cm / 20° and beyond d ≥ 133 (≤ 0.07). scale = 50 keeps a product over three or four edges informative.

Flow is computed per pair (DIS "fast", on the mask's window only); the warping and the masked errors are then
batched over all candidates' mask pixels in one flat numpy pass.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from skills.vision.flow import DISFlow
from skills.vision.masks import mask_window
from skills.vision.similarity import Frame, check_inputs

_CROP_MARGIN = 48   # pixels around the candidate's mask: flow is only needed there


class FlowSimilarity:
    name = "fs"

    def __init__(self, k: float = 0.5, scale: float = 50.0, preset: str = "fast"):
        self.k, self.scale, self.preset = float(k), float(scale), preset
        self._flow = DISFlow(preset)

    def key(self) -> str:
        return f"fs(k={self.k:g},scale={self.scale:g},flow=dis-{self.preset},crop={_CROP_MARGIN})"

    def distances(self, query: Frame, candidates: Sequence[Frame], masks: Sequence[np.ndarray]) -> np.ndarray:
        """The paper's d_RP + k·d_MF per candidate (before normalisation)."""
        check_inputs(query, candidates, masks, "fs")
        h, w = query.size
        idx, ys, xs, fu, fv, demo_px = [], [], [], [], [], []
        for i, (c, m) in enumerate(zip(candidates, masks)):
            my, mx = np.nonzero(m)
            y0, y1, x0, x1 = mask_window(m, _CROP_MARGIN)
            flow = self._flow.flow(np.ascontiguousarray(c.rgb[y0:y1, x0:x1]),
                                   np.ascontiguousarray(query.rgb[y0:y1, x0:x1]))
            f = flow[my - y0, mx - x0]
            idx.append(np.full(my.size, i))
            ys.append(my)
            xs.append(mx)
            fu.append(f[:, 0])
            fv.append(f[:, 1])
            demo_px.append(c.rgb[my, mx])
        # All candidates' mask pixels in one flat batch: bilinear lookup of the query at x + u(x).
        idx, ys, xs = np.concatenate(idx), np.concatenate(ys), np.concatenate(xs)
        fu, fv = np.concatenate(fu).astype(np.float64), np.concatenate(fv).astype(np.float64)
        demo_px = np.concatenate(demo_px).astype(np.float64)
        qx, qy = xs + fu, ys + fv
        inside = (qx >= 0) & (qx <= w - 1) & (qy >= 0) & (qy <= h - 1)
        x0 = np.clip(np.floor(qx), 0, w - 2).astype(np.int64)
        y0 = np.clip(np.floor(qy), 0, h - 2).astype(np.int64)
        ax, ay = np.clip(qx - x0, 0, 1)[:, None], np.clip(qy - y0, 0, 1)[:, None]
        img = query.rgb.astype(np.float64)
        warped = ((1 - ay) * ((1 - ax) * img[y0, x0] + ax * img[y0, x0 + 1])
                  + ay * ((1 - ax) * img[y0 + 1, x0] + ax * img[y0 + 1, x0 + 1]))
        photometric = np.linalg.norm(warped - demo_px, axis=1)
        # A pixel that flows out of the query's view gets the largest photometric error it could have.
        photometric[~inside] = 255.0 * np.sqrt(3.0)
        magnitude = np.hypot(fu, fv)
        n = np.bincount(idx, minlength=len(candidates))
        d_rp = np.bincount(idx, weights=photometric, minlength=len(candidates)) / n
        d_mf = np.bincount(idx, weights=magnitude, minlength=len(candidates)) / n
        return d_rp + self.k * d_mf

    def score(self, query: Frame, candidates: Sequence[Frame], masks: Sequence[np.ndarray]) -> np.ndarray:
        if len(candidates) == 0:
            return np.zeros(0)
        return np.exp(-self.distances(query, candidates, masks) / self.scale)
