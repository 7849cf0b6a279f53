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
  features memoised); DIS computes the residual in the query warped back by S and the two are composed. A prior
  is kept only if it matches the query photometrically better than no motion (a wrong fit on the pick-and-place
  surface otherwise threw goal scores to 0). Without a prior (too few agreeing features, or rejected) the flow
  starts from zero, as before. `prior=False` is the old behaviour.
* `magnitude="split"` (default) measures the flow as |ū| + mean ‖u − ū‖: how far the object moved plus how far
  its pixels moved about that. The paper's mean ‖u‖ (`magnitude="mean"`) is the same for a pure shift or a pure
  turn, but when both occur the turn's zero-mean field adds only to second order (mean ‖t + v‖ ≈ |t| for
  |v| < |t|): a shape 3 cm away scored the same at 0° and 90°. On 40 development scenes (seeds 7000+, 20 demos)
  the demo chosen for the first part had position / yaw errors of 0.28 / 0.55 of a random choice's with "mean"
  and 0.32 / 0.43 with "split" (without the prior, the old FS: 0.21 / 0.88).

The photometric error is taken on images blurred by σ = 1 px: TinyRenderer samples textures without mipmapping,
and the aliased texture otherwise left a floor of ~25 grey levels on any re-rendered pose (~12 blurred), which
is noise next to the flow term.

d measured with the shape moved against the demo's (defaults): same pose 0 (score 1.0); 5 mm / 2° 17 (0.72);
1 cm / 5° 17 (0.72); 2 cm / 10° 24 (0.62); 3 cm / 20° 34 (0.51); 4 cm / 30° 43 (0.43); 3 cm / 90° 53 (0.35);
without a prior the flow stays ~0 and such offsets give 100–140 (≤ 0.14). Differences under ~5 grey levels
(here 5 mm vs 1 cm) are re-rendering noise. With the product combiner the chosen path does not depend on
`scale` (costs are d / scale); it sets how the inverted-sum combiner weighs edges.

Flow is computed per pair (DIS "fast", on the mask's window only); the warping and the masked errors are then
batched over all candidates' mask pixels in one flat numpy pass.
"""
from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from robots.camera import CameraFrame
from robots.errors import CompservoError
from skills.planning.cache import FeatureCache, code_digest
from skills.vision.flow import DISFlow
from skills.vision.global_motion import ObjectFeatureMotion
from skills.vision.masks import mask_window
from skills.vision.photometric import photometric_residuals
from skills.vision.similarity.base import check_inputs


_CROP_MARGIN = 48   # pixels around the candidate's mask: flow is only needed there
_PRIOR_CROP_MARGIN = 32   # after a prior only a small residual is left: a smaller window for DIS
_MEMO_SIZE = 512    # demo sides kept (≤ ~0.6 MB each for a 30k-pixel mask): a 20-demo bank needs < 100
MAGNITUDES = ("split", "mean")


def _smooth(rgb: np.ndarray) -> np.ndarray:
    return cv2.GaussianBlur(rgb, (0, 0), 1.0)


@dataclass(frozen=True)
class _DemoSide:
    """What FS needs of one demo frame and mask; computed once per content (a planner rescores the same starts)."""
    ys: np.ndarray                 # mask pixel rows
    xs: np.ndarray                 # mask pixel columns
    window: tuple[int, int, int, int]
    grey: np.ndarray               # the window, grey: DIS input
    prior_window: tuple[int, int, int, int]
    prior_grey: np.ndarray         # the smaller window used after a prior
    pixels: np.ndarray             # (n, 3) float32 blurred RGB at the mask pixels
    features: tuple | None         # masked SIFT for the prior


class FlowSimilarity:
    name = "fs"

    def __init__(self, k: float = 0.5, scale: float = 50.0, preset: str = "fast", prior: bool = True,
                 magnitude: str = "split", features: str | Path | None = None):
        """`features`: an HDF5 file that keeps the demo frames' prior features between runs (a bank's: the runner
        passes $BANK/feature_cache.h5); None describes them again in every run."""
        if magnitude not in MAGNITUDES:
            raise CompservoError(f"fs: unknown flow magnitude '{magnitude}'; choose one of: {', '.join(MAGNITUDES)}")
        self.k, self.scale, self.preset, self.magnitude = float(k), float(scale), preset, magnitude
        # Raw grey: FS's normalisation (`scale`) and its goal weight were measured on raw-grey DIS flows.
        self._flow = DISFlow(preset, contrast_sigma=0.0)
        self._prior = ObjectFeatureMotion() if prior else None
        self._memo: dict[str, _DemoSide] = {}
        self._features = FeatureCache(features) if features is not None and self._prior is not None else None

    def key(self) -> str:
        prior = self._prior.key() if self._prior is not None else "none"
        return (f"fs(k={self.k:g},scale={self.scale:g},flow=dis-{self.preset},"
                f"crop={_CROP_MARGIN}/{_PRIOR_CROP_MARGIN},prior={prior},magnitude={self.magnitude})")

    def _demo_side(self, frame: CameraFrame, mask: np.ndarray) -> _DemoSide:
        """The demo side, memoised by content (a pure cache: same pixels and mask, same result)."""
        key = hashlib.sha1(np.ascontiguousarray(frame.rgb).tobytes())
        key.update(np.packbits(np.ascontiguousarray(mask, dtype=bool)).tobytes())
        k = key.hexdigest()
        side = self._memo.get(k)
        if side is None:
            ys, xs = (a.astype(np.int32) for a in np.nonzero(mask))
            grey = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
            crop = lambda b: np.ascontiguousarray(grey[b[0]:b[1], b[2]:b[3]])  # noqa: E731
            window, prior_window = mask_window(mask, _CROP_MARGIN), mask_window(mask, _PRIOR_CROP_MARGIN)
            feats = self._describe(k, grey, mask)
            side = _DemoSide(ys, xs, window, crop(window), prior_window, crop(prior_window),
                             _smooth(frame.rgb)[ys, xs].astype(np.float32), feats)
            if len(self._memo) >= _MEMO_SIZE:
                self._memo.pop(next(iter(self._memo)))       # oldest first: dicts keep insertion order
            self._memo[k] = side
        return side

    def _describe(self, content: str, grey: np.ndarray, mask: np.ndarray) -> tuple | None:
        """The prior's features of a demo frame: from the feature cache when it has them (the same arrays)."""
        if self._prior is None:
            return None
        key = f"{self._prior.key()}|{code_digest()}|{content}"
        feats = self._features.get(key) if self._features is not None else None
        if feats is None:
            feats = self._prior.describe(grey, mask)
            if self._features is not None:
                self._features.put(key, *feats)
        return feats

    def _sides(self, candidates: Sequence[CameraFrame], masks: Sequence[np.ndarray]) -> list[_DemoSide]:
        sides = [self._demo_side(c, m) for c, m in zip(candidates, masks)]
        if self._features is not None:
            self._features.save()           # only writes when a side was new
        return sides

    def priors(self, query: CameraFrame, candidates: Sequence[CameraFrame], masks: Sequence[np.ndarray]) -> list:
        """Per candidate, the similarity S (query ≈ S · demo) that starts its flow, or None (flow from zero)."""
        return self._priors(cv2.cvtColor(query.rgb, cv2.COLOR_RGB2GRAY), _smooth(query.rgb).astype(np.float32),
                            self._sides(candidates, masks))

    def _priors(self, query_grey: np.ndarray, query_px: np.ndarray, sides: list[_DemoSide]) -> list:
        if self._prior is None or not sides:
            return [None] * len(sides)
        fits = self._prior.estimate_many([s.features for s in sides], self._prior.describe(query_grey))
        return [S if S is not None and self._explains(S, d, query_px) else None for S, d in zip(fits, sides)]

    @staticmethod
    def _explains(S: np.ndarray, d: _DemoSide, query_px: np.ndarray) -> bool:
        """Whether the prior matches the query better than no motion at all. A wrong fit (features matched on
        repeated structure) would otherwise throw the flow, and the score, far off; ~500 evenly spread mask
        pixels are plenty to tell."""
        sub = slice(None, None, max(1, d.xs.size // 512))
        still, spx = np.stack([d.xs[sub], d.ys[sub]]), d.pixels[sub]
        moved = S[:, :2] @ still + S[:, 2:]
        return bool(photometric_residuals(spx, query_px, moved.T).mean()
                    < photometric_residuals(spx, query_px, still.T).mean())

    def terms(self, query: CameraFrame, candidates: Sequence[CameraFrame],
              masks: Sequence[np.ndarray]) -> dict[str, np.ndarray]:
        """Per candidate: photometric error `d_rp` (grey levels), the paper's mean flow magnitude `d_mf`, and
        its split into `shift` (magnitude of the mean flow) and `turn` (mean magnitude of flow minus its mean), px."""
        check_inputs(query, candidates, masks, "fs")
        sides = self._sides(candidates, masks)
        query_grey = cv2.cvtColor(query.rgb, cv2.COLOR_RGB2GRAY)
        query_px = _smooth(query.rgb).astype(np.float32)
        idx, fu, fv = [], [], []
        for i, (d, S) in enumerate(zip(sides, self._priors(query_grey, query_px, sides))):
            my, mx = d.ys, d.xs
            y0, y1, x0, x1 = d.window if S is None else d.prior_window
            if S is None:
                demo, target = d.grey, query_grey[y0:y1, x0:x1]
            else:
                # The query warped back by S, on the window only: crop pixel p samples the query at S·(p + origin).
                S_crop = S.copy()
                S_crop[:, 2] += S[:, :2] @ np.array([x0, y0], dtype=float)
                demo = d.prior_grey
                target = cv2.warpAffine(query_grey, S_crop, (x1 - x0, y1 - y0),
                                        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
            f = self._flow.flow(demo, np.ascontiguousarray(target))[my - y0, mx - x0].astype(np.float64)
            if S is not None:
                # Residual in the warped-back query composed with the prior: demo x -> query S·(x + r(x)).
                px, py = mx + f[:, 0], my + f[:, 1]
                f = np.stack([S[0, 0] * px + S[0, 1] * py + S[0, 2] - mx,
                              S[1, 0] * px + S[1, 1] * py + S[1, 2] - my], axis=1)
            idx.append(np.full(my.size, i))
            fu.append(f[:, 0])
            fv.append(f[:, 1])
        # All candidates' mask pixels in one flat batch.
        idx, fu, fv = np.concatenate(idx), np.concatenate(fu), np.concatenate(fv)
        xs, ys = np.concatenate([d.xs for d in sides]), np.concatenate([d.ys for d in sides])
        photometric = photometric_residuals(np.concatenate([d.pixels for d in sides]), query_px,
                                            np.stack([xs + fu, ys + fv], axis=1))
        n = len(candidates)
        count = np.bincount(idx, minlength=n)
        mean = lambda v: np.bincount(idx, weights=v, minlength=n) / count  # noqa: E731
        mu, mv = mean(fu), mean(fv)
        return {"d_rp": mean(photometric), "d_mf": mean(np.hypot(fu, fv)), "shift": np.hypot(mu, mv),
                "turn": mean(np.hypot(fu - mu[idx], fv - mv[idx]))}

    def distances(self, query: CameraFrame, candidates: Sequence[CameraFrame],
                  masks: Sequence[np.ndarray]) -> np.ndarray:
        """d_RP + k · flow magnitude per candidate (before normalisation); see the module notes for `magnitude`."""
        t = self.terms(query, candidates, masks)
        flow = t["d_mf"] if self.magnitude == "mean" else t["shift"] + t["turn"]
        return t["d_rp"] + self.k * flow

    def score(self, query: CameraFrame, candidates: Sequence[CameraFrame], masks: Sequence[np.ndarray]) -> np.ndarray:
        if len(candidates) == 0:
            return np.zeros(0)
        return np.exp(-self.distances(query, candidates, masks) / self.scale)
