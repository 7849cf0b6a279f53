"""3D point correspondences between a demo frame and a live frame from masked optical flow.

At each demo-mask pixel the live position is pixel + flow (kept sub-pixel, unlike the authors' integer rounding),
the live depth is read bilinearly there, and both sides are lifted to 3D in their own camera frame with their own
intrinsics. Points whose lookup cannot be trusted are dropped rather than guessed; an empty result carries a
``reason`` and is never an exception, so the servo can decide to wait or fail.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from robots.camera import backproject
from robots.errors import CompservoError


@dataclass(frozen=True)
class Correspondences:
    """N matched points; row i of every array belongs to the same physical point."""

    demo_points: np.ndarray   # (N, 3) float64, demo camera frame (OpenCV axes), metres
    live_points: np.ndarray   # (N, 3) float64, live camera frame
    demo_pixels: np.ndarray   # (N, 2) float64 (u, v), integer-valued
    live_pixels: np.ndarray   # (N, 2) float64 (u, v), sub-pixel
    reason: str = ""          # why the set is empty (or "" when it is not)
    counts: dict[str, int] = field(default_factory=dict)  # how many mask pixels each check dropped
    held: bool = False        # planar, with depth in neither view: the servo holds the camera's height and yaw

    def __len__(self) -> int:
        return int(self.demo_points.shape[0])


def _empty(reason: str, counts: dict[str, int]) -> Correspondences:
    z3, z2 = np.zeros((0, 3)), np.zeros((0, 2))
    return Correspondences(z3, z3.copy(), z2, z2.copy(), reason, counts)


def _wh(shape: tuple[int, ...]) -> str:
    return f"{shape[1]}x{shape[0]}"


def correspondences(demo_depth: np.ndarray, demo_mask: np.ndarray, K_demo: np.ndarray, flow: np.ndarray,
                    live_depth: np.ndarray, K_live: np.ndarray, max_points: int | None = 4000,
                    rng: np.random.Generator | int | None = None, edge_abs: float = 0.01,
                    edge_rel: float = 0.02) -> Correspondences:
    """Demo-mask pixels matched into the live frame through ``flow`` (demo pixel + flow = live pixel).

    Dropped: invalid demo depth (<= 0 or non-finite); non-finite flow; live position outside the image or within
    1 px of its border; any of the 4 bilinear neighbours without depth; neighbours spanning a depth step larger
    than ``edge_abs + edge_rel * depth`` (bilinear depth across an object edge invents points in mid-air).
    More than ``max_points`` survivors → a seeded random subset (``rng``: Generator or int seed; None = seed 0).
    """
    demo_depth = np.asarray(demo_depth)
    demo_mask = np.asarray(demo_mask)
    flow = np.asarray(flow)
    live_depth = np.asarray(live_depth)
    if demo_depth.ndim != 2 or live_depth.ndim != 2:
        raise CompservoError(f"correspondences: depth images must be (H, W), got demo {demo_depth.shape} and "
                             f"live {live_depth.shape}")
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise CompservoError(f"correspondences: flow must be (H, W, 2), got {flow.shape}")
    if demo_mask.shape != demo_depth.shape:
        raise CompservoError(f"correspondences: demo mask is {_wh(demo_mask.shape)} but demo depth is "
                             f"{_wh(demo_depth.shape)} (WxH)")
    if flow.shape[:2] != demo_depth.shape:
        raise CompservoError(f"correspondences: flow is {_wh(flow.shape)} but demo depth is {_wh(demo_depth.shape)} "
                             "(WxH)")
    if live_depth.shape != demo_depth.shape:
        raise CompservoError(f"correspondences: demo depth is {_wh(demo_depth.shape)} but live depth is "
                             f"{_wh(live_depth.shape)} (WxH); both views must have the same resolution")
    K_demo = np.asarray(K_demo, dtype=np.float64)
    K_live = np.asarray(K_live, dtype=np.float64)
    if K_demo.shape != (3, 3) or K_live.shape != (3, 3):
        raise CompservoError(f"correspondences: K_demo and K_live must be 3x3, got {K_demo.shape} and {K_live.shape}")
    if max_points is not None and max_points < 1:
        raise CompservoError(f"correspondences: max_points must be >= 1 or None, got {max_points}")

    h, w = demo_depth.shape
    counts: dict[str, int] = {}
    v, u = np.nonzero(demo_mask)
    counts["mask"] = int(u.size)
    if u.size == 0:
        return _empty("demo mask is empty", counts)

    z_demo = demo_depth[v, u].astype(np.float64)
    keep = np.isfinite(z_demo) & (z_demo > 0)
    counts["no_demo_depth"] = int(np.count_nonzero(~keep))
    if not keep.any():
        return _empty("no valid demo depth inside the mask", counts)
    u, v, z_demo = u[keep], v[keep], z_demo[keep]

    f = flow[v, u].astype(np.float64)
    keep = np.all(np.isfinite(f), axis=1)
    counts["bad_flow"] = int(np.count_nonzero(~keep))
    u, v, z_demo, f = u[keep], v[keep], z_demo[keep], f[keep]
    if u.size == 0:
        return _empty("flow is non-finite at every masked pixel", counts)

    lu, lv = u + f[:, 0], v + f[:, 1]
    # A 1 px border keeps all 4 bilinear neighbours inside the image (floor(x) + 1 <= W - 1).
    keep = (lu >= 1.0) & (lu <= w - 2.0) & (lv >= 1.0) & (lv <= h - 2.0)
    counts["out_of_view"] = int(np.count_nonzero(~keep))
    u, v, z_demo, lu, lv = u[keep], v[keep], z_demo[keep], lu[keep], lv[keep]
    if u.size == 0:
        return _empty("flow moves every masked pixel out of the live view", counts)

    x0 = np.floor(lu).astype(np.intp)
    y0 = np.floor(lv).astype(np.intp)
    ax, ay = lu - x0, lv - y0
    ld = live_depth.astype(np.float64, copy=False)
    nb = np.stack([ld[y0, x0], ld[y0, x0 + 1], ld[y0 + 1, x0], ld[y0 + 1, x0 + 1]], axis=1)
    keep = np.all(np.isfinite(nb) & (nb > 0), axis=1)
    counts["no_live_depth"] = int(np.count_nonzero(~keep))
    with np.errstate(invalid="ignore"):
        span = nb.max(axis=1) - nb.min(axis=1)
        edge = keep & (span > edge_abs + edge_rel * nb.min(axis=1))
    counts["depth_edge"] = int(np.count_nonzero(edge))
    keep &= ~edge
    if not keep.any():
        return _empty("no masked pixel lands on valid, continuous live depth", counts)
    u, v, z_demo, lu, lv, ax, ay, nb = u[keep], v[keep], z_demo[keep], lu[keep], lv[keep], ax[keep], ay[keep], nb[keep]
    z_live = ((1 - ax) * (1 - ay) * nb[:, 0] + ax * (1 - ay) * nb[:, 1]
              + (1 - ax) * ay * nb[:, 2] + ax * ay * nb[:, 3])

    n = u.size
    if max_points is not None and n > max_points:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
        # Sorted so the subset keeps image order (row-major), which makes results easy to compare.
        pick = np.sort(gen.choice(n, size=max_points, replace=False))
        u, v, z_demo, lu, lv, z_live = u[pick], v[pick], z_demo[pick], lu[pick], lv[pick], z_live[pick]
    counts["kept"] = int(u.size)

    uf, vf = u.astype(np.float64), v.astype(np.float64)
    return Correspondences(
        demo_points=backproject(uf, vf, z_demo, K_demo),
        live_points=backproject(lu, lv, z_live, K_live),
        demo_pixels=np.stack([uf, vf], axis=1),
        live_pixels=np.stack([lu, lv], axis=1),
        reason="",
        counts=counts,
    )


def planar_correspondences(demo_depth: np.ndarray, mask: np.ndarray, K_demo: np.ndarray, uv: np.ndarray,
                           K_live: np.ndarray, depth_prior: float | None, min_points: int, max_points: int,
                           seed: int = 0, fit_pixels: int | None = None) -> Correspondences | None:
    """Correspondences without measured depth: the masked surface taken as a plane facing the camera.

    Below an active-stereo camera's minimum range (a close-up before a grasp or at an insertion) neither view has
    depth at the mask. The flow still gives the image motion; a 2-D similarity is fitted to it (RANSAC). The demo
    side is lifted at the keyframe's own masked median depth where it has one, else at `depth_prior` z.

    Which side lacks depth decides the height:
    - the keyframe has depth and the live view has none: the live camera is nearer than the keyframe's, and the live
      side is lifted at z / the similarity's scale, so the looming of the image moves the camera back up into range;
    - the keyframe has none either (a close-up demo keyframe): the live side is lifted at the same z and the servo
      holds the camera's height and yaw (`held`), which the feed-forward from the last keyframe with depth set. It
      then moves as image-based visual servoing with an estimated depth does (the estimate only scales the steps;
      where the flow is zero the views match). On a plain shape the scale and the rotation of a similarity fitted to
      DIS inside a uniform mask are no measurement: under harsh (dev seed 8804) the scale jumped between 0.84 and
      1.03 from step to step, up to 30 mm of height at 0.16 m, and pre_grasp never settled; holding the height it
      converged in 2 steps. Under plain on the UR3 (dev seed 8802) the yaw read 0.6° on a view 0° off and 0.8° on
      one 2° off; fitted, it swung ±1-2.6° from step to step, dragging the camera ±2-6 mm along with it over the
      tool's lever, and pre_grasp never settled; holding the yaw it converged in 3 steps.
    `fit_pixels`: fit the similarity to at most this many of the mask's pixels, spread over it (None: all of them).
    None when the flow cannot support it.
    """
    z = demo_depth[mask]
    z = z[np.isfinite(z) & (z > 0)]
    demo_has_depth = z.size >= max(min_points, 0.5 * np.count_nonzero(mask))
    z_prior = float(np.median(z)) if demo_has_depth else depth_prior
    if z_prior is None:
        return None
    v, u = np.nonzero(mask)
    f = uv[v, u]
    ok = np.all(np.isfinite(f), axis=1)
    h, w = mask.shape
    lu, lv = u + f[:, 0], v + f[:, 1]
    ok &= (lu >= 0) & (lu <= w - 1) & (lv >= 0) & (lv <= h - 1)
    if np.count_nonzero(ok) < min_points:
        return None
    if fit_pixels is not None and np.count_nonzero(ok) > fit_pixels:
        spread = np.flatnonzero(ok)[np.linspace(0, np.count_nonzero(ok) - 1, fit_pixels).astype(int)]
        ok = np.zeros_like(ok)
        ok[spread] = True
    demo_px = np.stack([u[ok], v[ok]], axis=1).astype(np.float64)
    live_px = np.stack([lu[ok], lv[ok]], axis=1).astype(np.float64)
    S, inliers = cv2.estimateAffinePartial2D(demo_px.astype(np.float32), live_px.astype(np.float32),
                                             method=cv2.RANSAC, ransacReprojThreshold=1.0)
    if S is None:
        return None
    scale = float(np.hypot(S[0, 0], S[1, 0]))
    if not 0.5 < scale < 2.0:
        return None
    keep = inliers.ravel().astype(bool)
    if np.count_nonzero(keep) > max_points:
        rng = np.random.default_rng(seed)
        keep[np.flatnonzero(keep)[np.sort(rng.choice(np.count_nonzero(keep), np.count_nonzero(keep)
                                                      - max_points, replace=False))]] = False
    demo_px, live_px = demo_px[keep], live_px[keep]
    z_demo = np.full(len(demo_px), z_prior)
    z_live = z_demo / scale if demo_has_depth else z_demo
    return Correspondences(backproject(demo_px[:, 0], demo_px[:, 1], z_demo, K_demo),
                           backproject(live_px[:, 0], live_px[:, 1], z_live, K_live),
                           demo_px, live_px, counts={"planar": int(len(demo_px))}, held=not demo_has_depth)
