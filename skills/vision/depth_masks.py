"""Object masks from a wrist camera's depth image, refined with GrabCut: demonstration masks on a real robot.

A real cell has no segmentation buffer, so a keyframe's mask (the object the robot moves relative to) is found from
the image itself:

1. The table plane is fitted to the depth image back-projected with K: seeded RANSAC over the valid pixels, then least
   squares on its inliers. The table is the lowest large plane in view, so when many points lie below the first plane
   found (a sorter lid that fills more of the view than the table) the fit is repeated on those points.
2. Pixels more than a height threshold above the plane are "above the table". The threshold is `noise_factor` times
   the depth noise measured on the plane (robust std of the inliers' residuals), and never less than `min_height`
   (two 1 mm depth units of a RealSense D4xx: one unit of rounding is not height). Given the camera's minimum range,
   pixels without depth where an object of ordinary height would be too near to measure count too. Opening removes
   noise specks, closing bridges the one-pixel rims of invalid depth that stereo leaves at depth steps.
3. Connected components of that map; the hint picks one or several (see `pick_components`).
4. cv2.grabCut, initialised from the component (sure foreground: the component eroded by a pixel, where depth saw
   it above the table; probable foreground: the component and its invalid rim; probable background: a ring around
   it and the pixels without depth a little farther out; sure background: elsewhere), decides by colour what depth
   cannot: the invalid rims, occlusion shadows cast on the object, dropouts, and objects too near to measure.

Limits: the table must fill a fair part of the view (at least `min_valid_fraction` of the pixels must have depth,
and the lowest plane must hold `min_plane_points` of them), so a view from nearer than the camera's minimum range
(a D435 measures nothing closer than about 0.2 m) gives no mask at all; objects lower than the threshold (a few mm)
are invisible to step 2; an object too near to measure is found only by colour, and only when the caller gives the
minimum range (it cannot be told apart from a held object or the table's own out-of-range corner, so the hint must
point at it); objects touching each other above the table form one component; a sliver at the image border smaller
than `min_component_px` is dropped as noise; the table is assumed flat (lens distortion of a few mm across the view
would have to be corrected first). GrabCut seeds OpenCV's global RNG from `seed`, so the same inputs give the same
mask.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import cv2
import numpy as np

from robots.camera import CameraFrame, backproject, backproject_image, project
from robots.errors import CompservoError
from skills.vision.masks import mask_window

Pixel = tuple[float, float]


@dataclass(frozen=True)
class TablePlane:
    """The table in camera coordinates: height(p) = normal·p + offset, positive towards the camera."""
    normal: np.ndarray          # (3,) unit normal pointing at the camera
    offset: float               # metres
    noise_sigma: float          # robust std of the inliers' distances to the plane, metres
    inliers: int                # valid pixels within the RANSAC tolerance of the plane

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height above the plane (metres) of camera-frame points (..., 3)."""
        return points @ self.normal + self.offset


def fit_table_plane(depth: np.ndarray, K: np.ndarray, seed: int = 0, tolerance: float = 0.002,
                    iterations: int = 200, sample_size: int = 4000, min_valid_fraction: float = 0.05,
                    min_plane_points: int | None = None, max_below_fraction: float = 0.1,
                    stride: int = 1) -> TablePlane:
    """The table plane of a metric depth image (0 = invalid), the lowest plane holding enough of the points.

    `tolerance` is the RANSAC inlier distance; hypotheses are scored on `sample_size` points drawn with `seed`.
    `min_plane_points` defaults to `min_valid_fraction` of the image; when more than `max_below_fraction` of the
    valid points (and at least `min_plane_points`) lie below a fitted plane, the fit is repeated on them.
    `stride` fits on every stride-th pixel of every stride-th row (point counts, `min_plane_points` and the
    plane's `inliers`, then count those pixels): a quarter of the work at 2 for a fast caller.
    """
    depth = np.asarray(depth)
    valid = np.isfinite(depth) & (depth > 0)
    needed = int(np.ceil(min_valid_fraction * depth.size))
    min_plane_points = needed if min_plane_points is None else int(min_plane_points)
    if valid.sum() < needed:
        raise CompservoError(f"depth image has {int(valid.sum())} valid pixels ({valid.mean():.1%}), fewer than the "
                             f"{needed} ({min_valid_fraction:.0%}) needed to fit the table plane: the camera may be "
                             "closer to the scene than its minimum range; take the mask from a view farther away")
    if stride > 1:
        valid, depth = valid[::stride, ::stride], depth[::stride, ::stride]
        min_plane_points = int(np.ceil(min_plane_points / stride ** 2))
    vs, us = np.nonzero(valid)
    points = backproject(us * stride, vs * stride, depth[valid], K)
    rng = np.random.default_rng(seed)
    candidates = points
    for _ in range(4):    # a lid, then the table: a few levels at most
        plane = _ransac_plane(candidates, rng, tolerance, iterations, sample_size, min_plane_points)
        below = plane.height(points) < -tolerance
        if below.sum() <= max(max_below_fraction * len(points), min_plane_points):
            return plane
        candidates = points[below]
    raise CompservoError("could not find the table plane: every plane fitted to the depth image had many points "
                         "below it; is the table in view?")


def _ransac_plane(points: np.ndarray, rng: np.random.Generator, tolerance: float, iterations: int,
                  sample_size: int, min_plane_points: int) -> TablePlane:
    """Seeded RANSAC plane, refined by least squares on all its inliers (twice, as the inlier set settles)."""
    if len(points) < min_plane_points:
        raise CompservoError(f"only {len(points)} depth points are left to fit the table plane, fewer than "
                             f"{min_plane_points}; is the table in view?")
    sample = points[rng.choice(len(points), size=min(sample_size, len(points)), replace=False)]
    triples = sample[rng.integers(0, len(sample), size=(iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-12                               # collinear draws define no plane
    if not usable.any():
        raise CompservoError("the depth points are degenerate (all on a line); cannot fit the table plane")
    normals = normals[usable] / lengths[usable, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[usable, 0])
    # Scoring was half the fit's time in float64 (3.6 ms at 256x256), 1.1 ms in float32 in place; the distances
    # compared are ~1e-3 m, far above float32's precision.
    distances = sample.astype(np.float32) @ normals.T.astype(np.float32)
    distances += offsets.astype(np.float32)
    scores = (np.abs(distances, out=distances) < tolerance).sum(axis=0)
    normal, offset = normals[np.argmax(scores)], offsets[np.argmax(scores)]
    for _ in range(2):
        inliers = points[np.abs(points @ normal + offset) < tolerance]
        if len(inliers) < 3:
            break
        centre = inliers.mean(axis=0)
        # The least-squares normal: the scatter matrix's smallest eigenvector (an SVD of the inliers took 10x longer).
        spread = inliers.T @ inliers - len(inliers) * np.outer(centre, centre)
        normal = np.linalg.eigh(spread)[1][:, 0]
        offset = -float(normal @ centre)
    if offset < 0:                                          # the camera (origin) is above the table: height(0) > 0
        normal, offset = -normal, -offset
    residuals = points @ normal + offset
    close = np.abs(residuals) < tolerance
    if close.sum() < min_plane_points:
        raise CompservoError(f"the best plane in the depth image holds {int(close.sum())} points, fewer than "
                             f"{min_plane_points}; is the table in view?")
    sigma = 1.4826 * float(np.median(np.abs(residuals[close] - np.median(residuals[close]))))
    return TablePlane(normal=normal, offset=float(offset), noise_sigma=sigma, inliers=int(close.sum()))


def above_table(depth: np.ndarray, K: np.ndarray, plane: TablePlane, threshold: float) -> np.ndarray:
    """bool (H, W): valid pixels more than `threshold` metres above the plane (no morphology)."""
    valid = np.isfinite(depth) & (depth > 0)
    # A pixel's point is z times its ray at depth 1, so its height is z · (normal · ray) + offset: one product per
    # pixel instead of lifting every pixel to 3D (a tenth of the time at 256x256).
    towards = _rays(depth.shape, K) @ plane.normal
    return valid & (np.where(valid, depth, 0.0) * towards + plane.offset > threshold)


@lru_cache(maxsize=8)
def _rays_cached(shape: tuple[int, int], K: tuple[float, ...]) -> np.ndarray:
    rays = backproject_image(np.ones(shape), np.array(K).reshape(3, 3))
    rays.setflags(write=False)
    return rays


def _rays(shape: tuple[int, int], K: np.ndarray) -> np.ndarray:
    """(H, W, 3) every pixel's ray, the point at depth 1 (kept per image size and intrinsics)."""
    return _rays_cached(tuple(shape), tuple(np.asarray(K, dtype=np.float64).ravel()))


def too_close(depth: np.ndarray, K: np.ndarray, plane: TablePlane, min_range: float,
              max_object_height: float) -> np.ndarray:
    """bool (H, W): invalid pixels where an object no taller than `max_object_height` would be nearer than
    `min_range` (the camera's minimum depth range), so missing depth there may be an object rather than a dropout.

    Along a pixel's ray a point at height h above the plane lies at depth z_table·(1 - h/d), d the camera's height
    above the plane, so it is out of range once h > d·(1 - min_range / z_table).
    """
    towards_table = _rays(depth.shape, K) @ plane.normal         # rays: the points at depth 1 along each pixel's ray
    with np.errstate(divide="ignore", invalid="ignore"):
        z_table = np.where(towards_table < 0, -plane.offset / towards_table, np.inf)
        hidden_above = plane.offset * (1.0 - min_range / z_table)
    invalid = ~(np.isfinite(depth) & (depth > 0))
    return invalid & (hidden_above <= max_object_height)


def _clean(candidates: np.ndarray) -> np.ndarray:
    """Opening removes noise specks; closing bridges the one-pixel rims of invalid depth stereo leaves at steps."""
    m = cv2.morphologyEx(candidates.astype(np.uint8), cv2.MORPH_OPEN, _disc(1))
    return cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disc(2)).astype(bool)


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def pick_components(labels: np.ndarray, areas: np.ndarray, hint: Pixel | Sequence[Pixel] | None) -> np.ndarray:
    """bool (H, W): the components of `labels` (0 = none) the hint selects.

    hint None: the largest component (a demonstration looks at the object it moves relative to, and on a cleared
    table that is the biggest thing in view). hint (u, v): the component under that pixel, or if there is none, the
    component with the pixel nearest to it. A list of pixels: the union of the components each one picks (a fixture
    with a shape in it that depth sees as two components).
    """
    if hint is None:
        return labels == 1 + int(np.argmax(areas[1:]))
    hints = [hint] if np.ndim(hint) == 1 else list(hint)
    h, w = labels.shape
    ys, xs = np.nonzero(labels)
    chosen = set()
    for u, v in hints:
        if not (0 <= u < w and 0 <= v < h):
            raise CompservoError(f"mask hint ({u:.1f}, {v:.1f}) lies outside the {w}x{h} image")
        under = labels[int(v), int(u)]
        chosen.add(int(under) if under else int(labels[ys, xs][np.argmin((xs - u) ** 2 + (ys - v) ** 2)]))
    return np.isin(labels, sorted(chosen))


@dataclass(frozen=True)
class TableObjects:
    """What stands on the table in one depth image (steps 1-3 of the module docstring)."""
    plane: TablePlane
    threshold: float            # metres above the plane: max(min_height, noise_factor · plane noise)
    measured: np.ndarray        # bool (H, W): valid pixels above the threshold, before morphology
    labels: np.ndarray          # int32 (H, W): connected components of the cleaned map, 0 = none or too small
    areas: np.ndarray           # (count,) pixels per label, 0 for the background and the dropped ones

    @property
    def any(self) -> bool:
        return bool(self.areas[1:].max(initial=0) > 0)


def table_objects(depth: np.ndarray, K: np.ndarray, seed: int = 0, min_height: float = 0.002,
                  noise_factor: float = 4.0, min_range: float | None = None, max_object_height: float = 0.1,
                  min_component_px: int = 30, plane_stride: int = 1) -> TableObjects:
    """The table plane and the connected components above it (see `depth_mask` for the parameters; the plane is
    fitted with `fit_table_plane`'s `stride` = `plane_stride`).

    Raises CompservoError when the table plane cannot be fitted (too little depth: see `fit_table_plane`).
    """
    plane = fit_table_plane(depth, K, seed=seed, stride=plane_stride)
    threshold = max(min_height, noise_factor * plane.noise_sigma)
    measured = above_table(depth, K, plane, threshold)
    candidates = measured
    if min_range is not None:
        candidates = measured | too_close(depth, K, plane, min_range, max_object_height)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(_clean(candidates).astype(np.uint8), connectivity=8)
    areas = stats[:, cv2.CC_STAT_AREA].copy()
    small = np.nonzero(areas < min_component_px)[0]
    labels[np.isin(labels, small[small > 0])] = 0
    areas[small] = 0
    areas[0] = 0
    return TableObjects(plane, threshold, measured, labels, areas)


def depth_mask(frame: CameraFrame, hint: Pixel | Sequence[Pixel] | None = None, seed: int = 0,
               min_height: float = 0.002, noise_factor: float = 4.0, min_range: float | None = None,
               max_object_height: float = 0.1, min_component_px: int = 30, ring_px: int = 8,
               reach_px: int = 40, grabcut_iterations: int = 4) -> np.ndarray:
    """bool (H, W) mask of the object above the table that `hint` points at (see `pick_components`).

    `frame` needs rgb, depth and K. Height threshold: max(min_height, noise_factor · measured plane noise).
    `min_range` (the camera's minimum depth range, metres) also counts missing depth as a possible object where
    the table is within `max_object_height` of being out of range (see `too_close`): give it only when nothing is
    in the gripper, whose held object would otherwise be taken for one. Such pixels are never sure foreground:
    GrabCut decides them by colour. Components smaller than `min_component_px` are noise. GrabCut may grow the mask
    `ring_px` into its surroundings, and `reach_px` into missing depth (an occlusion shadow cast on the object by a
    nearer one); `grabcut_iterations=0` returns the depth component unrefined.
    Raises CompservoError when the table plane cannot be fitted or nothing stands above it.
    """
    if frame.depth is None or frame.K is None:
        raise CompservoError("depth_mask needs a camera frame with depth and intrinsics K")
    if frame.depth.shape != frame.rgb.shape[:2]:
        raise CompservoError(f"depth {frame.depth.shape} and colour {frame.rgb.shape[:2]} images differ in size; "
                             "align depth to the colour camera first")
    objects = table_objects(frame.depth, frame.K, seed, min_height, noise_factor, min_range, max_object_height,
                            min_component_px)
    if not objects.any:
        raise CompservoError(f"nothing stands more than {objects.threshold * 1e3:.1f} mm above the table in this "
                             "view (or it is closer than the camera's minimum range); no mask can be taken from depth")
    component = pick_components(objects.labels, objects.areas, hint)
    if grabcut_iterations <= 0:
        return component
    missing = ~(np.isfinite(frame.depth) & (frame.depth > 0))
    return _grabcut(frame.rgb, component, component & objects.measured, missing, ring_px, reach_px,
                    grabcut_iterations, seed)


def _grabcut(rgb: np.ndarray, component: np.ndarray, measured: np.ndarray, missing: np.ndarray, ring_px: int,
             reach_px: int, iterations: int, seed: int) -> np.ndarray:
    """GrabCut in a window around the component, seeded from it; the component itself if GrabCut has no samples.

    Sure foreground is the component eroded, where depth measured it above the table; the component and a one-pixel
    rim (the invalid band stereo leaves at the object's edge) are probable foreground; a ring around it, and the
    pixels without depth a little farther out, are probable background; the rest is sure background.
    """
    comp = component.astype(np.uint8)
    sure_fg = cv2.erode(comp, _disc(1)).astype(bool) & measured
    probable_fg = cv2.dilate(comp, _disc(1)).astype(bool)
    ring = cv2.dilate(comp, _disc(ring_px)).astype(bool)
    ring |= missing & cv2.dilate(comp, _disc(reach_px)).astype(bool)    # depth has no say there: let colour decide
    y0, y1, x0, x1 = mask_window(ring, 2 * ring_px)         # background colours from the object's neighbourhood
    gc = np.full(component.shape, cv2.GC_BGD, np.uint8)
    gc[ring] = cv2.GC_PR_BGD
    gc[probable_fg] = cv2.GC_PR_FGD
    gc[sure_fg] = cv2.GC_FGD
    window = np.ascontiguousarray(gc[y0:y1, x0:x1])
    if not np.isin(window, (cv2.GC_BGD, cv2.GC_PR_BGD)).any():
        return component                                     # the object fills the window: nothing to learn bg from
    cv2.setRNGSeed(seed)                                     # GrabCut's k-means draws from OpenCV's global RNG
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(np.ascontiguousarray(rgb[y0:y1, x0:x1]), window, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    mask = np.zeros(component.shape, dtype=bool)
    mask[y0:y1, x0:x1] = np.isin(window, (cv2.GC_FGD, cv2.GC_PR_FGD))
    return mask


def object_point(mask: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """(3,) camera-frame median of the mask's pixels with valid depth (a hint for the next view), or None."""
    valid = mask & np.isfinite(depth) & (depth > 0)
    if not valid.any():
        return None
    vs, us = np.nonzero(valid)
    return np.median(backproject(us, vs, depth[valid], K), axis=0)


def point_in_view(point_cam: np.ndarray, K: np.ndarray, image_size: tuple[int, int]) -> Pixel | None:
    """(u, v) of a camera-frame point, or None when it is behind the camera or outside the (H, W) image."""
    if point_cam[2] <= 0:
        return None
    u, v = project(np.asarray(point_cam, dtype=float)[None], K)[0]
    h, w = image_size
    return (float(u), float(v)) if 0 <= u < w and 0 <= v < h else None
