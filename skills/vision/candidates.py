"""Object candidates from depth: what stands on the table, described so that a demo's object can be recognised.

Plain-coloured shapes on a plain table give the flow nothing but outlines, and a servo can settle on a plain
distractor or on a patch of table. Wherever the view has depth (the D435 measures nothing nearer than 0.195 m, so
the high keyframes, `locate_high` and `over_target`, but not the close-ups), depth says what stands on the table:
the table plane and the connected components above it (`skills/vision/depth_masks.table_objects`, the project's
one plane fit). Each component is a candidate, described by features that do not depend on where it lies in the
image or on the light:

* area (m²): every pixel's footprint z²/(fx·fy) at its depth, summed: the same object seen from another height has
  the same area (pixels without depth inside the component take the component's median depth);
* height above the plane (m): the 95th percentile of its pixels' heights, a maximum robust to stray depth;
* silhouette: its outer contour (cv2.findContours), compared with cv2.matchShapes, i.e. Hu moments: invariant to
  the object's yaw, position and image scale;
* colour: rg chromaticity, r/(r+g+b) and g/(r+g+b) of the pixels' summed colour. Exposure, gain and shading scale
  the three channels together and cancel in the ratio (the profiles draw exposure, gain and light per episode);
  unlike hue it is defined and continuous for greys, and summing before dividing weighs pixels by brightness, so
  the noisy dark ones count least. A residual white-balance error shifts it a little: see `CandidateConfig`.

A demo keyframe's object is described the same way, from its mask and its own depth, and each live candidate is
scored against it (`score_candidate`): one similarity in [0, 1] per feature, exp(-distance / scale), combined as a
weighted geometric mean, so that a candidate must match in every feature (a distractor of the right colour but
the wrong outline scores low). `best_candidate` picks the best one above `min_score`. `object_coverage` says how
much of a live-image mask lies on something standing on the table: the servo's "no object there" gate.

Limits: objects touching each other form one candidate; an object cut by the image border has a truncated area
and outline (it is kept, flagged `at_border`); objects lower than the depth threshold (a few mm) are invisible;
a view without depth (nearer than the minimum range) has no candidates at all (None, not an empty list).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from robots.camera import CameraFrame, backproject
from robots.errors import CompservoError
from skills.vision.depth_masks import TableObjects, TablePlane, table_objects

FEATURES = ("silhouette", "area", "height", "colour")
# The plane from every other pixel of every other row: on two 256x256 views (harsh, seed 7440) the normal moved by
# 0.004 deg and the offset by 0.01 mm against all pixels, at a fifth of the time (3 ms instead of 14).
PLANE_STRIDE = 2


@dataclass(frozen=True)
class CandidateConfig:
    """How candidates are scored against a demo's object. Each scale is about the largest distance measured
    between a demo's shape and the same shape in another scene at `locate_high` (bench/candidates.py on the tuning
    seeds 7440-7459, harsh and plain, 40 views: the 90th percentile and the maximum are given), so the true object
    keeps about exp(-1) or more of every part; the validation seeds 7400-7419 are reported in
    docs/results/candidates.json."""
    silhouette_scale: float = 0.25     # cv2.matchShapes, CONTOURS_MATCH_I2: p90 0.22, max 0.44
    area_scale: float = 0.1            # |ln(area ratio)|: p90 0.04, max 0.10
    height_scale: float = 0.002        # metres: p90 0.7 mm, max 0.8 mm; not below two 1 mm depth units
    colour_scale: float = 0.03         # Euclidean distance in rg chromaticity: p90 0.022, max 0.030
    # Weights of the geometric mean: equal, as each scale already says how far one feature may stray.
    weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    # Below this a candidate is not taken for the demo's object: at locate_high on the tuning views the true shape
    # scored 0.57-1.0 and every distractor 0.21 or less.
    min_score: float = 0.4
    min_depth_px: int = 20             # a mask needs this many pixels with depth to be described at all

    def __post_init__(self):
        if min(self.silhouette_scale, self.area_scale, self.height_scale, self.colour_scale) <= 0:
            raise CompservoError("candidate scales must be > 0")
        if len(self.weights) != len(FEATURES) or min(self.weights) < 0 or sum(self.weights) <= 0:
            raise CompservoError(f"candidate weights: one non-negative weight per feature {FEATURES}, not all 0")


@dataclass(frozen=True)
class ObjectFeatures:
    area_m2: float
    height_m: float
    contour: np.ndarray          # (N, 1, 2) int32, the outer contour of the largest part, image pixels
    chromaticity: np.ndarray     # (2,) r/(r+g+b), g/(r+g+b)
    at_border: bool              # touches the image border: area and outline may be truncated


@dataclass(frozen=True)
class Candidate:
    mask: np.ndarray             # bool (H, W): one connected component above the table
    features: ObjectFeatures


@dataclass(frozen=True)
class ScoredCandidate:
    candidate: Candidate
    score: float                 # in [0, 1]
    parts: dict[str, float]      # the similarity of each feature scored, in [0, 1]


def object_features(frame: CameraFrame, mask: np.ndarray, plane: TablePlane,
                    min_depth_px: int = CandidateConfig.min_depth_px) -> ObjectFeatures | None:
    """The features of the object under `mask` (see the module docstring); None with too little depth there."""
    m8 = np.asarray(mask, dtype=np.uint8)
    x, y, w, h = cv2.boundingRect(m8)                       # everything below on the mask's box: a few % of the image
    if w == 0:
        return None
    at_border = x == 0 or y == 0 or x + w == m8.shape[1] or y + h == m8.shape[0]
    window = (slice(y, y + h), slice(x, x + w))
    m8, depth, K = m8[window], frame.depth[window], frame.K
    inside = m8.astype(bool)
    valid = inside & np.isfinite(depth) & (depth > 0)
    if int(valid.sum()) < min_depth_px:
        return None
    vs, us = np.nonzero(valid)
    z = depth[vs, us].astype(np.float64)
    z_all = np.where(valid[inside], depth[inside], np.median(z)).astype(np.float64)
    area = float(np.sum(z_all ** 2)) / (K[0, 0] * K[1, 1])
    height = float(np.percentile(plane.height(backproject(us + x, vs + y, z, K)), 95))
    contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(x, y))
    contour = max(contours, key=cv2.contourArea)
    # The outline's pixels mix in the table through the lens blur: colour from the interior where there is one.
    inner = cv2.erode(m8, np.ones((5, 5), np.uint8)).astype(bool)
    rgb = frame.rgb[window][inner if inner.sum() >= min_depth_px else inside].astype(np.float64).sum(axis=0)
    chroma = rgb[:2] / max(rgb.sum(), 1e-9)
    return ObjectFeatures(area, height, contour, chroma, bool(at_border))


def objects_in_view(frame: CameraFrame, seed: int = 0) -> TableObjects | None:
    """The table and what stands on it, or None when the view has too little depth for a table plane."""
    if frame.depth is None or frame.K is None:
        return None
    try:
        return table_objects(frame.depth, frame.K, seed=seed, plane_stride=PLANE_STRIDE)
    except CompservoError:                # only the plane fit raises: too little depth, or no table in view
        return None


def object_candidates(frame: CameraFrame, seed: int = 0, config: CandidateConfig = CandidateConfig(),
                      objects: TableObjects | None = None) -> list[Candidate] | None:
    """Every connected component above the table, with its features; None when the view has too little depth for
    a table plane (nearer than the camera's minimum range: depth cannot say what is there), [] on a bare table.
    `objects` reuses an `objects_in_view` result of the same frame."""
    objects = objects if objects is not None else objects_in_view(frame, seed)
    if objects is None:
        return None
    out = []
    for label in np.flatnonzero(objects.areas):
        mask = objects.labels == label
        features = object_features(frame, mask, objects.plane, config.min_depth_px)
        if features is not None:
            out.append(Candidate(mask, features))
    return out


def score_candidate(demo: ObjectFeatures, live: ObjectFeatures,
                    config: CandidateConfig = CandidateConfig()) -> tuple[float, dict[str, float]]:
    """(score in [0, 1], the similarity of each feature scored): how much `live` looks like the demo's object.

    An object cut by the image border on either side has the outline and area of the part in view only (a sorter
    seen from over a hole, a shape half out of the picture): they are not compared, and each counts as one scale
    off, so that a candidate wholly in view that matches beats one half out of it that may.
    """
    scaled = {"height": abs(live.height_m - demo.height_m) / config.height_scale,
              "colour": float(np.linalg.norm(live.chromaticity - demo.chromaticity)) / config.colour_scale}
    if not (demo.at_border or live.at_border):
        scaled["silhouette"] = cv2.matchShapes(demo.contour, live.contour, cv2.CONTOURS_MATCH_I2, 0.0) \
            / config.silhouette_scale
        scaled["area"] = abs(np.log(max(live.area_m2, 1e-12) / max(demo.area_m2, 1e-12))) / config.area_scale
    weights = dict(zip(FEATURES, config.weights))
    exponent = sum(weights[f] * scaled.get(f, 1.0) for f in FEATURES) / sum(weights.values())
    return float(np.exp(-exponent)), {f: float(np.exp(-d)) for f, d in scaled.items()}


def demo_object(frame: CameraFrame, mask: np.ndarray, seed: int = 0,
                config: CandidateConfig = CandidateConfig(),
                objects: TableObjects | None = None) -> ObjectFeatures | None:
    """The features of a demo keyframe's masked object, or None when its view has too little depth for them.

    Taken, like a live candidate's, from the depth components the mask covers (each at least half inside it): a
    segmentation or GrabCut mask also holds the rim that stereo leaves without depth, and its area was a median 12 %
    (plain) and 27 % (harsh: wider rims) larger than the same shape's live candidate on the tuning seeds of
    bench/candidates.py. The mask itself where no component lies under it. `objects` reuses an `objects_in_view`
    result of the same frame.
    """
    mask = np.asarray(mask, dtype=bool)
    if objects is None:
        objects = objects_in_view(frame, seed) if np.any(mask) else None
    if objects is None:
        return None
    return object_features(frame, demo_object_mask(mask, objects), objects.plane, config.min_depth_px)


def demo_object_mask(mask: np.ndarray, objects: TableObjects) -> np.ndarray:
    """The depth components a demo mask covers (each at least half inside it), or the mask itself where it covers
    none: the demo's object as a live candidate of it is seen (see `demo_object`)."""
    mask = np.asarray(mask, dtype=bool)
    inside = np.bincount(objects.labels[mask], minlength=len(objects.areas))
    covered = np.flatnonzero((objects.areas > 0) & (inside >= 0.5 * objects.areas))
    return np.isin(objects.labels, covered) if len(covered) else mask


def rank_candidates(demo: ObjectFeatures, candidates: list[Candidate],
                    config: CandidateConfig = CandidateConfig()) -> list[ScoredCandidate]:
    """Every candidate scored against the demo's object, best first."""
    scored = [ScoredCandidate(c, *score_candidate(demo, c.features, config)) for c in candidates]
    return sorted(scored, key=lambda s: -s.score)


def best_candidate(demo_frame: CameraFrame, demo_mask: np.ndarray, live_frame: CameraFrame, seed: int = 0,
                   config: CandidateConfig = CandidateConfig()) -> ScoredCandidate | None:
    """The live candidate that looks most like the demo keyframe's masked object (a DemoView gives the frame as
    CameraFrame(view.rgb, view.depth, view.K) and view.mask); None when either view lacks the depth to describe
    objects, nothing stands on the live table, or no candidate reaches `config.min_score`."""
    demo = demo_object(demo_frame, demo_mask, seed, config)
    candidates = object_candidates(live_frame, seed, config) if demo is not None else None
    if not candidates:
        return None
    best = rank_candidates(demo, candidates, config)[0]
    return best if best.score >= config.min_score else None


def object_coverage(mask: np.ndarray, objects: TableObjects, depth: np.ndarray,
                    min_depth_fraction: float) -> float | None:
    """The share of a live-image mask's pixels with depth that lie on something standing on the table, or None
    when fewer than `min_depth_fraction` of its pixels have depth (it is nearer than the camera's minimum range, or
    out of the image: depth cannot tell)."""
    mask = np.asarray(mask, dtype=bool)
    seen = mask & np.isfinite(depth) & (depth > 0)
    n = int(seen.sum())
    if n == 0 or n < min_depth_fraction * int(mask.sum()):
        return None
    return float(np.count_nonzero(seen & (objects.labels > 0))) / n
