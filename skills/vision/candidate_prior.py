"""The candidate prior: where the demo's object lies in the live image, found by depth, as a 2-D similarity.

On a plain object on a plain table the appearance priors (the object's template matched by NCC, the scene's ORB or
SIFT matches) have nothing to hold on to, and DIS started from zero follows only a few pixels. Depth still says
what stands on the table (skills/vision/candidates.py): the live candidate that looks most like the demo's object
(area, height, outline, colour) is where the object is. Its outline is laid onto the demo object's by a 2-D
similarity, live ≈ S · demo: the centroids matched, the scale from the two areas in pixels, and the rotation that
makes the two silhouettes overlap most (both ways, on a sample of their pixels, every 5° and then every 1°). The
flow is started from S (skills/vision/flow.py) and the rigid fit then lifts its matches with depth, so S need only
be within DIS's reach (a few pixels, a few degrees), not exact; a chamfer fit of the two outlines refines it to a
fraction of a pixel (`refine_outline`), so that on a plain object, where DIS finds nothing inside the outline to
follow, S itself can stand in for the flow (the servo's "outline" attempt, skills/servoing/alignment.py).

A shape with a symmetry (the oval's half turn) overlaps equally at both angles; the first best is taken, and the
flow and fit that follow are as good at either. Without depth in either view (nearer than the camera's minimum
range) there is no candidate and no prior.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.optimize import least_squares

from robots.camera import CameraFrame
from skills.vision.candidates import (CandidateConfig, ScoredCandidate, demo_object_mask, object_candidates,
                                      object_features, rank_candidates)
from skills.vision.depth_masks import TableObjects

COARSE_STEP_DEG = 5.0
FINE_STEP_DEG = 1.0
SAMPLE_PIXELS = 400


@dataclass(frozen=True)
class CandidatePrior:
    S: np.ndarray                    # 2x3, live ≈ S · demo
    candidate: ScoredCandidate       # the live candidate taken for the demo's object
    overlap: float                   # the silhouettes' overlap at S, in [0, 1] (mean of both directions)
    demo_mask: np.ndarray            # bool (H, W): the demo's object as its candidate is seen (`demo_object_mask`)

    def refined(self) -> np.ndarray:
        """S refined by the outlines' chamfer fit (`refine_outline`)."""
        return refine_outline(self.S, self.demo_mask, self.candidate.candidate.mask)


def candidate_prior(demo_frame: CameraFrame, demo_mask: np.ndarray, demo_objects: TableObjects | None,
                    live_frame: CameraFrame, live_objects: TableObjects | None,
                    config: CandidateConfig = CandidateConfig(), seed: int = 0,
                    refine: bool = True) -> CandidatePrior | None:
    """The similarity that lays the demo's object onto its best live candidate; None without depth in either view,
    with nothing on the live table, or when no candidate looks enough like the demo's object (`config.min_score`).
    `demo_objects` and `live_objects` are `objects_in_view` of the two frames (found once by the caller). `refine`
    False leaves S at the silhouettes' overlap search (to within a degree and a pixel or two: enough to start DIS),
    and `CandidatePrior.refined` refines it when needed."""
    if demo_objects is None or live_objects is None:
        return None
    demo_px = demo_object_mask(demo_mask, demo_objects)
    demo = object_features(demo_frame, demo_px, demo_objects.plane, config.min_depth_px)
    candidates = object_candidates(live_frame, seed, config, live_objects) if demo is not None else None
    if not candidates:
        return None
    best = rank_candidates(demo, candidates, config)[0]
    if best.score < config.min_score:
        return None
    S, overlap = outline_similarity(demo_px, best.candidate.mask, seed)
    found = CandidatePrior(S, best, overlap, demo_px)
    return replace(found, S=found.refined()) if refine else found


def refine_outline(S: np.ndarray, demo_mask: np.ndarray, live_mask: np.ndarray) -> np.ndarray:
    """S refined to sub-pixel by a chamfer fit of the two outlines: each outline's points moved onto the other's
    (through S and its inverse) and their distances to it, read from a distance transform, minimised over
    translation, rotation and scale (robust loss: rims that stereo left ragged count less). S itself when the fit
    cannot improve on it."""
    pd, pl = _outline(demo_mask), _outline(live_mask)
    if len(pd) < 8 or len(pl) < 8:
        return S
    dt_d, dt_l = _distance_to_outline(demo_mask), _distance_to_outline(live_mask)
    a0, s0 = np.arctan2(S[1, 0], S[0, 0]), np.hypot(S[0, 0], S[1, 0])

    def similarity(x):
        c, s_ = np.exp(x[3]) * np.cos(x[2]), np.exp(x[3]) * np.sin(x[2])
        return np.array([[c, -s_, x[0]], [s_, c, x[1]]])

    def residuals(x):
        M = similarity(x)
        fwd = pd @ M[:, :2].T + M[:, 2]
        Minv = cv2.invertAffineTransform(M)
        back = pl @ Minv[:, :2].T + Minv[:, 2]
        return np.concatenate([_sample(dt_l, fwd), _sample(dt_d, back)])

    x0 = np.array([S[0, 2], S[1, 2], a0, np.log(s0)])
    fit = least_squares(residuals, x0, loss="soft_l1", f_scale=1.5, max_nfev=60, x_scale=[5.0, 5.0, 0.05, 0.05])
    if not fit.success or np.sum(fit.fun ** 2) > np.sum(residuals(x0) ** 2):
        return S
    return similarity(fit.x)


def _outline(mask: np.ndarray) -> np.ndarray:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    return max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)


def _distance_to_outline(mask: np.ndarray) -> np.ndarray:
    """Distance (px) of every pixel to the mask's outline."""
    m = mask.astype(np.uint8)
    edge = m - cv2.erode(m, np.ones((3, 3), np.uint8))
    return cv2.distanceTransform((edge == 0).astype(np.uint8), cv2.DIST_L2, 5)


def _sample(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples of `image` at (u, v) points; points outside count as far (the image's largest value)."""
    out = cv2.remap(image, pts[:, 0].astype(np.float32).reshape(-1, 1), pts[:, 1].astype(np.float32).reshape(-1, 1),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=float(image.max()))
    return out.ravel().astype(np.float64)


def outline_similarity(demo_mask: np.ndarray, live_mask: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float]:
    """(S, overlap): the 2-D similarity live ≈ S · demo that lays one silhouette onto the other (see the module
    docstring), and their overlap there."""
    rng = np.random.default_rng(seed)
    d = _pixels(demo_mask, rng)
    l_ = _pixels(live_mask, rng)
    cd, cl = d.mean(axis=0), l_.mean(axis=0)
    scale = float(np.sqrt(np.count_nonzero(live_mask) / max(np.count_nonzero(demo_mask), 1)))

    def overlap(angles: np.ndarray) -> np.ndarray:
        c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
        x, y = d[:, 0] - cd[0], d[:, 1] - cd[1]                           # demo -> live
        fwd = _inside(live_mask, scale * (c * x - s * y) + cl[0], scale * (s * x + c * y) + cl[1])
        x, y = (l_[:, 0] - cl[0]) / scale, (l_[:, 1] - cl[1]) / scale      # live -> demo
        back = _inside(demo_mask, c * x + s * y + cd[0], -s * x + c * y + cd[1])
        return 0.5 * (fwd + back)

    coarse = np.deg2rad(np.arange(-180.0, 180.0, COARSE_STEP_DEG))
    o = overlap(coarse)
    a0 = coarse[int(np.argmax(o))]
    fine = a0 + np.deg2rad(np.arange(-COARSE_STEP_DEG, COARSE_STEP_DEG + 1e-9, FINE_STEP_DEG))
    of = overlap(fine)
    angle = fine[int(np.argmax(of))]
    c, s = np.cos(angle) * scale, np.sin(angle) * scale
    S = np.array([[c, -s, 0.0], [s, c, 0.0]])
    S[:, 2] = cl - S[:, :2] @ cd
    return S, float(of.max())


def _pixels(mask: np.ndarray, rng) -> np.ndarray:
    v, u = np.nonzero(mask)
    pts = np.stack([u, v], axis=1).astype(np.float64)
    if len(pts) > SAMPLE_PIXELS:
        pts = pts[rng.choice(len(pts), SAMPLE_PIXELS, replace=False)]
    return pts


def _inside(mask: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Per row of (angles, points) coordinates: the share of points that fall on the mask."""
    h, w = mask.shape
    ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    ok = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    hit = np.zeros(ui.shape, dtype=bool)
    hit[ok] = mask[vi[ok], ui[ok]]
    return hit.mean(axis=1)
