"""Frame alignment: one demo keyframe + one live observation -> relative transform, TCP goal and loss.

Flow from the demo RGB to the live RGB is read at the demo mask's pixels, both sides are lifted to 3D with their
own depth and intrinsics, and a rigid transform T = T_livecam_democam (live = T · demo) is fitted robustly. The
TCP must go where the demo's TCP was against the scene, so the TCP goal is

    T_world_tcp_goal = T_world_tcp_live · T_tcp_cam_live · T · T_tcp_cam_demo⁻¹,

each side with the camera mount it was calibrated with. With one mount this returns the camera to the demo camera's
pose; after a re-mount and a new hand-eye calibration it returns the tool, which is what the task needs.

Yaw mode (the paper's simulation mode) fits only x, y, z and yaw in gravity-aligned frames, so the tool keeps
pointing down and tilt noise cannot leak into the translation; 6-DoF mode fits the full transform.

Loss (metres): ‖Δp‖ + r·|Δθ| for the TCP motion Δ the fit asks for, with r = `lever_arm` (5 cm, the size of the
objects): the largest displacement the error causes at a point of the held object. It replaces the authors'
unit-less ‖(100dx, 100dy)‖ + 50|dz|/3 + 45|yaw|, which weighs z three times less than x and y for no stated reason.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cache

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from robots.errors import CompservoError
from robots.protocol import Observation
from robots.camera import CameraFrame
from skills.servoing.demo_view import DemoView
from skills.servoing.object_gate import aligned_coverage
from skills.servoing.warm_start import follows, predicted_transform, turn_beyond_deg
from skills.vision.candidate_prior import CandidatePrior, candidate_prior
from skills.vision.candidates import objects_in_view
from skills.vision.correspondence import correspondences, planar_correspondences
from skills.vision.flow import FlowBackend
from skills.vision.global_motion import (SceneMotion, compose_flow, object_similarity, predicted_similarity,
                                         warp_back)
from skills.vision.masks import mask_window
from skills.vision.photometric import median_match_error
from skills.vision.rigid import RigidFit, ransac_rigid, ransac_yaw

ALIGNMENT_MODES = ("yaw", "6dof")
PREALIGN_MODES = ("never", "on_failure", "always")
SEARCH_MODES = ("exhaustive", "tracking")
EXHAUSTIVE_POINTS, TRACKING_POINTS = 4000, 2000
# Search "tracking" fits a 2-D similarity (the refine look's start, the object gate's mask move) by LMedS on at
# most this many of a fit's inlier pixel pairs, spread over them; "exhaustive" on all of them.
TRACKING_SIMILARITY_PAIRS = 1000


# The any-yaw object search also tries the object 12% smaller and larger: a new part's first keyframe is often
# seen from another height than the live view (the home pose vs the demo's locate_high view, about 0.9).
ANY_YAW_SCALES = (0.88, 1.0, 1.12)


@dataclass(frozen=True)
class AlignmentConfig:
    mode: str = "yaw"
    ransac_threshold: float = 0.002      # inlier distance, metres (the authors' value)
    min_points: int = 32                 # the authors' minimum
    # Correct fits on rendered pairs had inlier ratios of 0.6-0.99; wrong ones that DIS produced far from the
    # demo reached 0.3-0.47, so 0.5 separates them.
    min_inlier_ratio: float = 0.5
    prealign: str = "on_failure"         # coarse motion prior for the flow: "never", "on_failure" or "always"
    # A fit at least this consistent is taken without trying a prior. Far from the demo, plain DIS gave wrong
    # fits with inlier ratios of 0.53-0.73 that converged 45 mm off; right fits had 0.95-1.0.
    trusted_inlier_ratio: float = 0.85
    # The object prior searches the demo object's yaw within ±30°; when nothing matches, a last resort searches
    # any yaw (~0.1 s). False keeps the ±30° search only, like a servo without it (the e1 ablation).
    any_yaw_prior: bool = True
    # The demo object's best depth candidate in the live view as the first prior (skills/vision/candidate_prior.py).
    candidate_prior: bool = True
    # The matches must look like the demo object. A flow that found no object (the robot fed forward to where the
    # demo's shape lay; the live shape lies elsewhere) still fits consistently: table texture under the old
    # outline, explained as a move of the object's height. Median grey-level differences of the inlier matches
    # were 1-9 on correct alignments (12 dev episodes) and 17-21 on those; above this the attempt fails. The
    # oval's texture gave 15 on correct object-prior matches, so attempts from an object prior (whose template
    # match checked the appearance already) are not gated.
    max_photometric_error: float = 12.0
    # DIS's patches are translational, so it underestimates an image rotation (one-shot yaw error ~5% of the
    # rotation). Above this rotation the flow is computed once more against the live image turned back by the
    # first estimate: a second look, not a second motion.
    refine_above_deg: float = 3.0
    # Flow is only read inside the mask, so the plain attempt computes it on the mask's bounding box grown by this
    # margin (pixels) in both images: about a third of the work for a shape seen from above. Motion beyond the
    # margin fails that attempt, and the prior attempts then run on the whole image. 0 = always whole image.
    flow_crop_margin: int = 40
    # Flow within a few pixels of the mask's outline is dragged along by the background (DIS works on 8 px
    # patches); on a rendered pair, eroding by 5 px raised the share of object pixels with < 1 px error from
    # about 0.5 to 0.85-0.99. Small masks are eroded less, so that `min_mask_pixels` remain.
    mask_erosion_px: int = 5
    min_mask_pixels: int = 300
    # Correspondences per fit. None: 4000 in search "exhaustive" (as it was measured), 2000 in "tracking", whose
    # fits start from a prediction: half the points halve the fit's time, and a fit's statistical error on
    # thousands of inliers is far below the systematic ones (flow, depth, mount).
    max_points: int | None = None
    seed: int = 0
    lever_arm: float = 0.05              # metres per radian in the loss
    # The object gate: plain shapes on a plain table give the flow only outlines, and a fit can converge on a patch
    # of table. The demo mask moved into the live image by the fit (a 2-D similarity through its inlier pixel pairs)
    # must lie on something standing on the live table (skills/vision/candidates.py): `min_object_coverage` of its
    # pixels with depth. On 80 plain and harsh views (docs/results/candidates.json) a perfect fit's mask covered
    # 0.99-1.00 and one moved onto bare table 0.00; a converged DIS fit in the realistic world (tests) over 0.9.
    # Silent where either mask has depth at fewer than `object_gate_min_depth` of its pixels (half, as the depth
    # prior of tracking.py asks: nearer than the camera's minimum range), where the demo mask is not seen standing
    # in its own view (a 4 mm surface filling the view is taken for the table), or where the live table plane lies
    # over `max_table_shift` from where the camera's motion puts the demo's (a 65 mm lid filling a close view;
    # re-mount and depth-scale errors move it a few mm).
    object_gate: bool = True
    min_object_coverage: float = 0.5
    object_gate_min_depth: float = 0.5
    max_table_shift: float = 0.01        # metres
    # Only objects standing clear of the table are judged: where a thin one (pick and place's 4 mm surface) fills
    # most of the live view, the plane fit takes it for the table, within `max_table_shift` of where the table
    # should be, and nothing would stand under the mask. Above this height a plane fitted to an object's top lies
    # farther than `max_table_shift` from the table's and the gate is silent; the shapes stand 30 mm, the lid 65.
    object_gate_min_height: float = 0.015  # metres
    # Where neither view has depth at the mask (a close-up), the planar correspondences hold the camera's height,
    # and this holds its yaw too: the similarity's rotation inside a plain mask is no measurement
    # (skills/vision/correspondence.py: planar_correspondences). The yaw was set at the last keyframe with depth.
    hold_yaw_without_depth: bool = True
    # "exhaustive": each frame afresh, from no motion, then each prior until a fit is trusted. "tracking": a frame
    # starts where the last fit (`align`'s `previous`) and the arm's motion since put the object (its flow on the
    # mask's window, like the plain attempt's; the priors' stay whole: a crop narrows DIS's reach); a fit asking for
    # over `accept_beyond` of TCP motion (the servo's step clip) is taken, as the arm moves only the clipped step
    # before it looks again; the second look for a rotation comes only when the flow turned the object over
    # `refine_above_deg` beyond its prior.
    search: str = "exhaustive"
    accept_beyond: float = 0.03

    @property
    def points(self) -> int:
        """The correspondences per fit, `max_points` resolved for the search."""
        return self.max_points or (TRACKING_POINTS if self.search == "tracking" else EXHAUSTIVE_POINTS)

    def __post_init__(self):
        if self.mode not in ALIGNMENT_MODES:
            raise CompservoError(f"unknown alignment mode '{self.mode}'; choose one of: {', '.join(ALIGNMENT_MODES)}")
        if self.prealign not in PREALIGN_MODES:
            raise CompservoError(f"unknown prealign mode '{self.prealign}'; choose one of: {', '.join(PREALIGN_MODES)}")
        if self.search not in SEARCH_MODES:
            raise CompservoError(f"unknown search mode '{self.search}'; choose one of: {', '.join(SEARCH_MODES)}")
        if not self.ransac_threshold > 0 or not self.lever_arm >= 0:
            raise CompservoError("ransac_threshold must be > 0 and lever_arm >= 0")
        if not (0 <= self.min_object_coverage <= 1 and 0 <= self.object_gate_min_depth <= 1):
            raise CompservoError("min_object_coverage and object_gate_min_depth are fractions in [0, 1]")


@dataclass
class Alignment:
    success: bool
    reason: str
    T_live_demo: np.ndarray          # camera transform, live = T · demo
    T_world_tcp_goal: np.ndarray     # where the TCP must go; the live TCP pose when success is False
    loss: float                      # metres (see module docstring); inf when success is False
    translation: float               # ‖Δp‖ of the TCP motion asked for, metres
    rotation: float                  # its rotation angle, radians
    n_points: int
    fit: RigidFit | None = None
    timings: dict[str, float] = field(default_factory=dict)
    prior: str = "none"              # the flow's motion prior: none, object or scene, "+refine" for a second look
    pixel_pairs: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)  # inlier (demo, live) px
    photometric: float = float("nan")  # median grey-level difference of the inlier matches
    object_coverage: float | None = None  # share of the aligned demo mask on an object (None: the gate did not judge)
    T_world_cam: np.ndarray | None = field(default=None, repr=False)  # the live camera pose it was computed from


def tcp_motion_loss(T_delta: np.ndarray, lever_arm: float) -> tuple[float, float, float]:
    dp = float(np.linalg.norm(T_delta[:3, 3]))
    dr = float(Rotation.from_matrix(T_delta[:3, :3]).magnitude())
    return dp + lever_arm * dr, dp, dr


def _failed(reason: str, obs: Observation, n: int, fit=None, timings=None) -> Alignment:
    return Alignment(False, reason, np.eye(4), obs.T_world_tcp.copy(), float("inf"), float("nan"), float("nan"), n,
                     fit, timings or {})


def prepare(view: DemoView, config: AlignmentConfig = AlignmentConfig()) -> DemoView:
    """`view`, with what `align` reads of it derived now (its grey image, eroded mask, table objects and the
    object's height), e.g. while the arm still moves towards the keyframe; `align` derives whatever is missing."""
    _ = view.grey, view.object_height                # cached properties: reading them derives them
    view.servo_mask(config.mask_erosion_px, config.min_mask_pixels)
    if config.object_gate:
        view.own_object_coverage(config.object_gate_min_depth)
    return view


def align(view: DemoView, obs: Observation, flow: FlowBackend, config: AlignmentConfig = AlignmentConfig(),
          scene_motion: SceneMotion | None = None, previous: Alignment | None = None) -> Alignment:
    """Estimate where the TCP must go for the live view to match the demo keyframe. Never moves anything.

    With prealign "on_failure", a fit that fails or is not clearly consistent (inlier ratio below
    `trusted_inlier_ratio`) is tried again with the flow started from a coarse motion prior: first the demo object
    matched into the live image (it may have moved against the table), then the whole scene's ORB similarity (the
    camera moved far). The most consistent successful fit wins. `previous`: the last successful alignment to the
    same keyframe, which search "tracking" starts from.
    """
    if view.rgb.shape != obs.rgb.shape:
        raise CompservoError(f"demo image {view.rgb.shape[1]}x{view.rgb.shape[0]} and live image "
                             f"{obs.rgb.shape[1]}x{obs.rgb.shape[0]} differ in size; record and servo with the "
                             f"same camera resolution")
    if not np.any(view.mask):
        return _failed("demo mask is empty", obs, 0)
    mask = view.servo_mask(config.mask_erosion_px, config.min_mask_pixels)
    attempts: list[Alignment] = []
    live_objects = cache(lambda: objects_in_view(CameraFrame(obs.rgb, obs.depth, obs.intrinsics)))
    tracking, priors_of = config.search == "tracking", {}

    def attempt(prior: np.ndarray | None, name: str) -> Alignment:
        priors_of[name] = prior
        a = _align_once(view, mask, obs, flow, config, prior, name)
        if a.success and warm is not None and previous.object_coverage is not None and follows(a.T_live_demo, T_pred):
            a.object_coverage = previous.object_coverage    # the object the gate judged last step, moved along
            return a
        return _object_gate(a, view, obs, config, live_objects)

    def trusted() -> bool:
        a = attempts[-1] if attempts else None
        return a is not None and a.success and (a.fit.inlier_ratio >= config.trusted_inlier_ratio
                                                or (tracking and a.translation > config.accept_beyond))

    T_pred = (predicted_transform(obs.T_world_cam, previous.T_world_cam, previous.T_live_demo)
              if tracking and previous is not None and previous.success and previous.T_world_cam is not None else None)
    warm = None if T_pred is None else predicted_similarity(view.depth, mask, view.K, obs.intrinsics, T_pred,
                                                            view.depth_prior)
    if warm is not None:
        attempts.append(attempt(warm, "warm"))
    # A fresh look where the warm start gave no trusted fit: a last fit that was wrong must not carry on.
    if config.prealign != "always" and not trusted():
        attempts.append(attempt(None, "none"))
    prior_time = 0.0
    if config.prealign != "never" and not trusted():
        g0, g1 = view.grey, cv2.cvtColor(obs.rgb, cv2.COLOR_RGB2GRAY)
        # When the ±30° object search fails, the demo object may lie at a very different yaw (a new part, hard
        # yaw range, few demos): the search over any yaw (~0.1 s) comes before the scene's motion, because the
        # scene prior aligns the table and the sorter, and the flow then fits the table texture where the shape
        # lay in the demo (consistently, so the fit is trusted, and the grasp misses).
        # Depth's candidates first: cheap (a few ms) and blind to texture, where the appearance priors see nothing
        # on a plain shape on a plain table.
        # Tracking starts the flow from the candidate's coarse similarity; the outline attempt refines it if needed.
        found = cache(lambda: _candidate_prior(view, obs, live_objects, refine=not tracking))
        priors = [("candidate", lambda: found() and found().S)] if config.candidate_prior else []
        priors.append(("object", lambda: object_similarity(g0, view.mask, g1, around=warm)))
        # Tracking from a last fit, the object cannot have turned far, nor the camera moved far, since.
        if config.any_yaw_prior and warm is None:
            priors.append(("object-any-yaw", lambda: object_similarity(g0, view.mask, g1, max_angle_deg=180.0,
                                                                      scales=ANY_YAW_SCALES)))
        if warm is None:
            priors.append(("scene", lambda: (scene_motion or SceneMotion()).estimate(g0, g1)))
        for name, estimate in priors:
            t = time.perf_counter()
            S = estimate()
            prior_time += time.perf_counter() - t
            if S is not None:
                attempts.append(attempt(S, name))
                if trusted():
                    break
        # A plain object gives DIS nothing to follow inside its outline: when no flow gave a fit, the outlines'
        # own fit stands in for the flow. Last, as its matches agree by construction (inlier ratio ~1), whether
        # the outline was laid on right or not (a trapeze turned half round overlaps it almost as well).
        if config.candidate_prior and found() is not None and not any(a.success for a in attempts):
            attempts.append(attempt(found().refined() if tracking else found().S, "outline"))
    if not attempts:
        return _failed("no coarse motion prior could be found for the flow", obs, 0)
    good = [a for a in attempts if a.success]
    out = max(good, key=lambda a: a.fit.inlier_ratio) if good else attempts[-1]
    if out.success and np.rad2deg(out.rotation) > config.refine_above_deg and out.pixel_pairs is not None:
        S = _pairs_similarity(out.pixel_pairs, config)
        if S is not None and tracking and turn_beyond_deg(S, priors_of.get(out.prior)) <= config.refine_above_deg:
            S = None                                 # the prior carried the rotation: DIS had little to turn
        if S is not None:
            refined = attempt(S, f"{out.prior}+refine")
            attempts.append(refined)
            if refined.success and refined.fit.inlier_ratio >= out.fit.inlier_ratio - 0.05:
                out = refined
    out.timings = {k: sum(a.timings.get(k, 0.0) for a in attempts) for k in ("flow", "fit", "gate")}
    out.timings["prior"], out.T_world_cam = prior_time, obs.T_world_cam.copy()
    if len(attempts) > 1 and not out.success:
        out.reason = "; ".join(f"{a.prior} prior: {a.reason}" for a in attempts)
    return out


def _pairs_similarity(pairs: tuple[np.ndarray, np.ndarray], config: AlignmentConfig) -> np.ndarray | None:
    """The 2-D similarity through a fit's inlier pixel pairs, LMedS: with least squares instead, a refine look on a
    realistic servo-check start (dev seed 8900, trial 17) kept 0.69 of its inliers and the servo went on to track a
    wrong fit (perspective: the pairs are not one similarity). Search "tracking" takes TRACKING_SIMILARITY_PAIRS."""
    step = max(1, len(pairs[0]) // TRACKING_SIMILARITY_PAIRS) if config.search == "tracking" else 1
    return cv2.estimateAffinePartial2D(pairs[0][::step].astype(np.float32), pairs[1][::step].astype(np.float32),
                                       method=cv2.LMEDS)[0]


def _candidate_prior(view: DemoView, obs: Observation, live_objects, refine: bool) -> CandidatePrior | None:
    return candidate_prior(CameraFrame(view.rgb, view.depth, view.K), view.mask, view.table_objects,
                           CameraFrame(obs.rgb, obs.depth, obs.intrinsics), live_objects(), refine=refine)


def _cropped_flow(demo_rgb: np.ndarray, live_rgb: np.ndarray, mask: np.ndarray, flow: FlowBackend,
                  margin: int, prior: np.ndarray | None = None) -> np.ndarray:
    """Flow on the same window of both images, NaN outside it (with a prior: of the live image warped back by it)."""
    h, w = mask.shape
    y0, y1, x0, x1 = mask_window(mask, margin)
    if (y1 - y0) * (x1 - x0) > 0.8 * h * w:
        return flow.flow(demo_rgb, live_rgb, prior=prior)
    live = live_rgb if prior is None else warp_back(live_rgb, prior)
    out = np.full((h, w, 2), np.nan, dtype=np.float32)
    out[y0:y1, x0:x1] = flow.flow(np.ascontiguousarray(demo_rgb[y0:y1, x0:x1]),
                                  np.ascontiguousarray(live[y0:y1, x0:x1]))
    return out if prior is None else compose_flow(prior, out)


def _align_once(view: DemoView, mask: np.ndarray, obs: Observation, flow: FlowBackend, config: AlignmentConfig,
                prior: np.ndarray | None, prior_name: str) -> Alignment:
    t0 = time.perf_counter()
    if prior_name == "outline":                      # the prior's motion itself, no flow
        uv = compose_flow(prior, np.zeros(view.mask.shape + (2,), np.float32))
    elif config.flow_crop_margin > 0 and (prior is None or prior_name == "warm"):
        uv = _cropped_flow(view.rgb, obs.rgb, view.mask, flow, config.flow_crop_margin, prior)
    else:
        uv = flow.flow(view.rgb, obs.rgb, prior=prior)
    t1 = time.perf_counter()
    corr = correspondences(view.depth, mask, view.K, uv, obs.depth, obs.intrinsics,
                           max_points=config.points, rng=config.seed)
    timings = {"flow": t1 - t0}
    if len(corr) < config.min_points:
        planar = planar_correspondences(view.depth, mask, view.K, uv, obs.intrinsics, view.depth_prior,
                                        config.min_points, config.points, config.seed,
                                        fit_pixels=config.points if config.search == "tracking" else None)
        if planar is not None:
            corr, prior_name = planar, f"{prior_name}+planar"
    if len(corr) < config.min_points:
        timings["fit"] = time.perf_counter() - t1
        out = _failed(corr.reason or f"only {len(corr)} valid correspondences", obs, len(corr), timings=timings)
        out.prior = prior_name
        return out
    fit_args = dict(threshold=config.ransac_threshold, min_points=config.min_points,
                    min_inlier_ratio=config.min_inlier_ratio, seed=config.seed)
    if config.mode == "yaw":
        # Gravity-aligned camera frames: rotate each side by its own camera-to-world rotation.
        R_d = (view.T_world_tcp @ view.T_tcp_cam)[:3, :3]
        R_l = obs.T_world_cam[:3, :3]
        # Held (a close-up without depth): the live camera keeps its yaw, so the fit may only translate it.
        R_ld = R_l @ R_d.T
        held = np.arctan2(R_ld[1, 0], R_ld[0, 0]) if corr.held and config.hold_yaw_without_depth else None
        fit = ransac_yaw(corr.demo_points @ R_d.T, corr.live_points @ R_l.T, fixed_yaw=held, **fit_args)
        T_g = fit.T
        T_live_demo = np.eye(4)
        T_live_demo[:3, :3] = R_l.T @ T_g[:3, :3] @ R_d
        T_live_demo[:3, 3] = R_l.T @ T_g[:3, 3]
    else:
        fit = ransac_rigid(corr.demo_points, corr.live_points, **fit_args)
        T_live_demo = fit.T
    timings["fit"] = time.perf_counter() - t1
    if not fit.success:
        out = _failed(f"rigid fit failed: {fit.reason}", obs, len(corr), fit, timings)
        out.prior = prior_name
        return out
    T_delta = obs.T_tcp_cam @ T_live_demo @ np.linalg.inv(view.T_tcp_cam)   # TCP motion in the live TCP frame
    loss, dp, dr = tcp_motion_loss(T_delta, config.lever_arm)
    out = Alignment(True, "", T_live_demo, obs.T_world_tcp @ T_delta, loss, dp, dr, len(corr), fit, timings,
                    prior_name)
    inl = fit.inliers
    out.pixel_pairs = (corr.demo_pixels[inl], corr.live_pixels[inl])
    out.photometric = median_match_error(view.grey, obs.rgb, *out.pixel_pairs)
    # Object priors matched the demo object's appearance already (NCC); the gate is for the flows that did not:
    # the plain attempt and the scene prior.
    if not prior_name.startswith("object") and out.photometric > config.max_photometric_error:
        out = _failed(f"the matches do not look like the demo object (median grey difference {out.photometric:.0f} "
                      f"> {config.max_photometric_error:g})", obs, len(corr), fit, timings)
        out.prior = prior_name
    return out


def _object_gate(a: Alignment, view: DemoView, obs: Observation, config: AlignmentConfig,
                 live_objects) -> Alignment:
    """The attempt, or a failure when its aligned demo mask lies on no object on the table (AlignmentConfig:
    object_gate). `live_objects()` gives the live view's table objects, found once per align."""
    if not (config.object_gate and a.success and a.pixel_pairs is not None and len(a.pixel_pairs[0]) >= 3):
        return a
    t0 = time.perf_counter()
    a.object_coverage = aligned_coverage(view, obs, lambda: _pairs_similarity(a.pixel_pairs, config), live_objects,
                                         config.object_gate_min_depth, config.min_object_coverage,
                                         config.object_gate_min_height, config.max_table_shift)
    a.timings["gate"] = time.perf_counter() - t0
    if a.object_coverage is None or a.object_coverage >= config.min_object_coverage:
        return a
    out = _failed(f"no object under the aligned demo mask: {a.object_coverage:.0%} of it stands above the table "
                  f"(< {config.min_object_coverage:.0%}); the fit settled on a patch of table", obs, a.n_points,
                  a.fit, a.timings)
    out.prior, out.object_coverage, out.photometric = a.prior, a.object_coverage, a.photometric
    return out
