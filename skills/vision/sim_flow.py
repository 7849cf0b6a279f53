"""FS, the paper's flow-based similarity: how well, and how far, the query must move to look like the demo.

For each candidate (demo) frame c with mask m: flow u from c to the query q, the query warped into the demo view,
    d = mean_m ‖q(x + u(x)) − c(x)‖ + k · |u|_m,
the photometric error in grey levels (RGB L2, 0–255 scale) plus k times the flow magnitude in pixels (k = 0.5,
the paper's value). One fixed normalisation maps it to a score,
    score = exp(−d / scale),
so that scores of different candidate sets (live vs part starts, part ends vs part starts, goal vs part ends)
are comparable inside one graph: the authors' per-set min–max landed in [0, 0.5] and was not.

Two departures from the paper, both measured on the shape-sort home view (camera 0.49 m up, the shape ~45 px):

* The flow starts from a prior. The paper's FlowNet2 follows large motions; DIS does not (its coarsest level at
  256×256 returns ~0 flow for a shape moved a few cm or turned tens of degrees, and FS then degenerated to a
  masked template difference that ranked yaw no better than chance). Masked SIFT of the demo against the whole
  query gives the object's in-plane similarity S (`ObjectFeatureMotion`, computed once per query; demo-side
  features memoised); DIS computes the residual in the query warped back by S and the two are composed. Without
  a prior (too few agreeing features) the flow starts from zero, as before. `prior=False` is the old behaviour.
* `magnitude="split"` (default) measures the flow as |ū| + mean ‖u − ū‖: how far the object moved plus how far
  its pixels moved about that. The paper's mean ‖u‖ (`magnitude="mean"`) is the same for a pure shift or a pure
  turn, but when both occur the turn's zero-mean field adds only to second order (mean ‖t + v‖ ≈ |t| for
  |v| < |t|): a shape 3 cm away scored the same at 0° and 90°. On 40 development scenes (seeds 7000+, 20 demos)
  the demo chosen for the first part had position / yaw errors of 0.28 / 0.55 of a random choice's with "mean"
  and 0.30 / 0.46 with "split" (without the prior: 0.24 / 0.95).

The photometric error is taken on images blurred by σ = 1 px: TinyRenderer samples textures without mipmapping,
and the aliased texture otherwise left a floor of ~25 grey levels on any re-rendered pose (~12 blurred), which
is noise next to the flow term.

d measured with the shape moved against the demo's (defaults): same pose 0 (score 1.0); 5 mm / 2° 17 (0.71);
1 cm / 5° 16 (0.72); 2 cm / 10° 24 (0.62); 3 cm / 20° 34 (0.51); 4 cm / 30° 43 (0.42); 3 cm / 90° 54 (0.34);
without a prior the flow stays ~0 and such offsets give 100–140 (≤ 0.14). Differences under ~5 grey levels
(here 5 mm vs 1 cm) are re-rendering noise. With the product combiner the chosen path does not depend on
`scale` (costs are d / scale); it sets how the inverted-sum combiner weighs edges.

Flow is computed per pair (DIS "fast", on the mask's window only); the warping and the masked errors are then
batched over all candidates' mask pixels in one flat numpy pass.
"""
from __future__ import annotations

import hashlib
from collections.abc import Sequence

import cv2
import numpy as np

from robots.errors import CompservoError
from skills.vision.flow import DISFlow
from skills.vision.global_motion import ObjectFeatureMotion, warp_back
from skills.vision.masks import mask_window
from skills.vision.similarity import Frame, check_inputs

_CROP_MARGIN = 48   # pixels around the candidate's mask: flow is only needed there
_MEMO_SIZE = 4096   # demo-side feature sets kept for the prior
MAGNITUDES = ("split", "mean")


def _smooth(rgb: np.ndarray) -> np.ndarray:
    return cv2.GaussianBlur(rgb, (0, 0), 1.0)


class FlowSimilarity:
    name = "fs"

    def __init__(self, k: float = 0.5, scale: float = 50.0, preset: str = "fast", prior: bool = True,
                 magnitude: str = "split"):
        if magnitude not in MAGNITUDES:
            raise CompservoError(f"fs: unknown flow magnitude '{magnitude}'; choose one of: {', '.join(MAGNITUDES)}")
        self.k, self.scale, self.preset, self.magnitude = float(k), float(scale), preset, magnitude
        self._flow = DISFlow(preset)
        self._prior = ObjectFeatureMotion() if prior else None
        self._memo: dict[str, tuple] = {}

    def key(self) -> str:
        prior = self._prior.key() if self._prior is not None else "none"
        return (f"fs(k={self.k:g},scale={self.scale:g},flow=dis-{self.preset},crop={_CROP_MARGIN},prior={prior},"
                f"magnitude={self.magnitude})")

    def _demo_features(self, frame: Frame, mask: np.ndarray, grey: np.ndarray):
        """Masked SIFT of a demo frame, memoised by content: a planner scores the same starts at every replan."""
        key = hashlib.sha1(np.ascontiguousarray(frame.rgb).tobytes())
        key.update(np.packbits(np.ascontiguousarray(mask, dtype=bool)).tobytes())
        k = key.hexdigest()
        feats = self._memo.get(k)
        if feats is None:
            feats = self._prior.describe(grey, mask)
            if len(self._memo) >= _MEMO_SIZE:
                self._memo.pop(next(iter(self._memo)))
            self._memo[k] = feats
        return feats

    def priors(self, query: Frame, candidates: Sequence[Frame], masks: Sequence[np.ndarray]) -> list:
        """Per candidate, the similarity S (query ≈ S · demo) that starts its flow, or None (flow from zero)."""
        if self._prior is None or not candidates:
            return [None] * len(candidates)
        live = self._prior.describe(cv2.cvtColor(query.rgb, cv2.COLOR_RGB2GRAY))
        return [self._prior.estimate(self._demo_features(c, m, cv2.cvtColor(c.rgb, cv2.COLOR_RGB2GRAY)), live)
                for c, m in zip(candidates, masks)]

    def terms(self, query: Frame, candidates: Sequence[Frame], masks: Sequence[np.ndarray]) -> dict[str, np.ndarray]:
        """Per candidate: photometric error `d_rp` (grey levels), the paper's mean flow magnitude `d_mf`, and
        its split into `shift` (magnitude of the mean flow) and `turn` (mean magnitude of flow minus its mean), px."""
        check_inputs(query, candidates, masks, "fs")
        h, w = query.size
        idx, ys, xs, fu, fv, demo_px = [], [], [], [], [], []
        for i, (c, m, S) in enumerate(zip(candidates, masks, self.priors(query, candidates, masks))):
            my, mx = np.nonzero(m)
            y0, y1, x0, x1 = mask_window(m, _CROP_MARGIN)
            target = query.rgb if S is None else warp_back(query.rgb, S)
            flow = self._flow.flow(np.ascontiguousarray(c.rgb[y0:y1, x0:x1]),
                                   np.ascontiguousarray(target[y0:y1, x0:x1]))
            f = flow[my - y0, mx - x0].astype(np.float64)
            if S is not None:
                # Residual in the warped-back query composed with the prior: demo x -> query S·(x + r(x)).
                px, py = mx + f[:, 0], my + f[:, 1]
                f = np.stack([S[0, 0] * px + S[0, 1] * py + S[0, 2] - mx,
                              S[1, 0] * px + S[1, 1] * py + S[1, 2] - my], axis=1)
            idx.append(np.full(my.size, i))
            ys.append(my)
            xs.append(mx)
            fu.append(f[:, 0])
            fv.append(f[:, 1])
            demo_px.append(_smooth(c.rgb)[my, mx])
        # All candidates' mask pixels in one flat batch: bilinear lookup of the query at x + u(x).
        idx, ys, xs = np.concatenate(idx), np.concatenate(ys), np.concatenate(xs)
        fu, fv = np.concatenate(fu), np.concatenate(fv)
        demo_px = np.concatenate(demo_px).astype(np.float64)
        qx, qy = xs + fu, ys + fv
        inside = (qx >= 0) & (qx <= w - 1) & (qy >= 0) & (qy <= h - 1)
        x0 = np.clip(np.floor(qx), 0, w - 2).astype(np.int64)
        y0 = np.clip(np.floor(qy), 0, h - 2).astype(np.int64)
        ax, ay = np.clip(qx - x0, 0, 1)[:, None], np.clip(qy - y0, 0, 1)[:, None]
        img = _smooth(query.rgb).astype(np.float64)
        warped = ((1 - ay) * ((1 - ax) * img[y0, x0] + ax * img[y0, x0 + 1])
                  + ay * ((1 - ax) * img[y0 + 1, x0] + ax * img[y0 + 1, x0 + 1]))
        photometric = np.linalg.norm(warped - demo_px, axis=1)
        # A pixel that flows out of the query's view gets the largest photometric error it could have.
        photometric[~inside] = 255.0 * np.sqrt(3.0)
        n = len(candidates)
        count = np.bincount(idx, minlength=n)
        mean = lambda v: np.bincount(idx, weights=v, minlength=n) / count  # noqa: E731
        mu, mv = mean(fu), mean(fv)
        return {"d_rp": mean(photometric), "d_mf": mean(np.hypot(fu, fv)), "shift": np.hypot(mu, mv),
                "turn": mean(np.hypot(fu - mu[idx], fv - mv[idx]))}

    def distances(self, query: Frame, candidates: Sequence[Frame], masks: Sequence[np.ndarray]) -> np.ndarray:
        """d_RP + k · flow magnitude per candidate (before normalisation); see the module notes for `magnitude`."""
        t = self.terms(query, candidates, masks)
        flow = t["d_mf"] if self.magnitude == "mean" else t["shift"] + t["turn"]
        return t["d_rp"] + self.k * flow

    def score(self, query: Frame, candidates: Sequence[Frame], masks: Sequence[np.ndarray]) -> np.ndarray:
        if len(candidates) == 0:
            return np.zeros(0)
        return np.exp(-self.distances(query, candidates, masks) / self.scale)
