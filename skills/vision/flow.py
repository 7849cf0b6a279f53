"""Optical-flow backends behind one interface.

Every backend returns flow at DEMO pixels: demo pixel (u, v) corresponds to live pixel (u + f[v, u, 0],
v + f[v, u, 1]), as (H, W, 2) float32. Pixel centres sit at integer coordinates (the convention of
``robots.camera.backproject``). Backends are stateless: no flow from an earlier call warm-starts the next one,
so a result depends on the two images only.

* ``DISFlow``   OpenCV's Dense Inverse Search, the default (fast, CPU, no weights).
* ``RAFTFlow``  torchvision's RAFT from a local weights file (optional; torchvision is not a dependency).
* ``OracleFlow`` the exact flow of a static scene from the demo depth and both camera poses. It reads simulator
  ground truth and exists for ablations only; the method never uses it at run time (DESIGN.md §2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from robots.camera import backproject_image, project
from robots.errors import CompservoError
from skills.vision.global_motion import compose_flow, warp_back

FLOW_BACKENDS = ("dis", "raft", "oracle")


@runtime_checkable
class FlowBackend(Protocol):
    name: str

    def flow(self, demo_rgb: np.ndarray, live_rgb: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 2) float32 flow at demo pixels, demo pixel + flow = live pixel.

        `prior`: a 2×3 similarity with live ≈ prior · demo (see global_motion), for views far from the demo;
        backends that do not need one (RAFT's all-pairs correlation, the oracle) ignore it.
        """
        ...


def _size(a: np.ndarray) -> str:
    return f"{a.shape[1]}x{a.shape[0]}"


def _check_pair(demo_rgb: np.ndarray, live_rgb: np.ndarray) -> None:
    for label, img in (("demo", demo_rgb), ("live", live_rgb)):
        if not isinstance(img, np.ndarray) or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3)):
            shape = getattr(img, "shape", type(img).__name__)
            raise CompservoError(f"flow: {label} image must be an (H, W, 3) RGB or (H, W) grey array, got {shape}")
    if demo_rgb.shape[:2] != live_rgb.shape[:2]:
        raise CompservoError(f"flow: demo image is {_size(demo_rgb)} but live image is {_size(live_rgb)} (WxH); "
                             "both views must come from the same camera resolution")


def _to_grey_u8(img: np.ndarray, label: str) -> np.ndarray:
    if img.dtype != np.uint8:
        raise CompservoError(f"flow: {label} image must be uint8 (0-255), got {img.dtype}; convert it first")
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(img.reshape(img.shape[0], img.shape[1]))


# ---------------------------------------------------------------------------------------------------------------
# DIS
# ---------------------------------------------------------------------------------------------------------------

_DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}

# Default chosen by measurement (python bench/vision_flow.py): a rendered 256x256 pair (textured table +
# textured box, camera 0.3 m above; live view moved 5 mm, turned 2 deg, tilted 0.5 deg; ~8 px flow), one OpenCV
# thread, median end-point error on the box (3 px inside its outline) against the oracle flow:
#   ultrafast  0.35 px  0.6 ms  |  fast  0.25 px  1.1 ms  |  medium  0.10 px  6 ms
# Further from the demo the gap widens: 2 cm + 8 deg: 0.80 / 0.44 / 0.20 px; 15 deg yaw: 2.2 / 1.65 / 0.29 px;
# 4 cm shift: 36 / 14 / 0.12 px (only medium keeps track). "medium" is the default: the servo starts far from the
# demo, and 6 ms is small next to a control step. Tuning (finest scale 0, patch size 12, stride 4, more descent
# or refinement iterations) bought at most 0.04 px at 2-6x the time and no extra range, so the stock preset is
# used as is. Even medium degrades from ~20 deg yaw (1.2 px) and is lost at a 6 cm shift: the inlier gate of the
# rigid fit has to catch that.
DEFAULT_DIS_PRESET = "medium"


# Local contrast normalisation before DIS: each pixel's difference from its Gaussian neighbourhood mean over the
# neighbourhood's std. A demo and a live view lit differently (exposure, the light's direction, the arm's own soft
# shadow across the object) differ by a smooth gain and offset, which DIS's patch-mean normalisation only half
# removes; on a realistic-world servo (dev seed 1021) the fits near convergence kept 40 % inliers on raw grey and
# 99-100 % on normalised grey. 6 px is about the scale of the shapes' texture seen from the locate view.
CONTRAST_SIGMA_PX = 6.0


def local_contrast(grey: np.ndarray, sigma: float) -> np.ndarray:
    """uint8 image of (g - mean) / std over a Gaussian neighbourhood of `sigma` px, centred on 128."""
    g = grey.astype(np.float32)
    d = g - cv2.GaussianBlur(g, (0, 0), sigma)
    std = np.sqrt(cv2.GaussianBlur(d * d, (0, 0), sigma)) + 2.0      # +2 grey levels: flat areas stay flat
    return np.clip(128.0 + 40.0 * d / std, 0, 255).astype(np.uint8)


@dataclass
class DISFlow:
    """OpenCV DIS optical flow on grey images, one of the stock presets ("ultrafast", "fast", "medium").

    `contrast_sigma` > 0 normalises both images' local contrast first (see CONTRAST_SIGMA_PX); 0 feeds DIS the raw
    grey images. The OpenCV object keeps scratch buffers, so one ``DISFlow`` must not be shared between threads.
    """

    preset: str = DEFAULT_DIS_PRESET
    contrast_sigma: float = CONTRAST_SIGMA_PX
    name: str = field(default="dis", init=False)
    _dis: Any = field(default=None, init=False, repr=False, compare=False)
    # The last demo image and its DIS input: a servo aligns many frames against one keyframe (or the same crop of it).
    _demo_input: tuple = field(default=(None, None), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.preset not in _DIS_PRESETS:
            raise CompservoError(f"unknown DIS preset {self.preset!r}; choose one of {list(_DIS_PRESETS)}")
        if self.contrast_sigma < 0:
            raise CompservoError(f"DIS contrast_sigma must be >= 0, got {self.contrast_sigma}")
        self._dis = cv2.DISOpticalFlow_create(_DIS_PRESETS[self.preset])

    def flow(self, demo_rgb: np.ndarray, live_rgb: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
        _check_pair(demo_rgb, live_rgb)
        key = (demo_rgb.shape, demo_rgb.dtype.str, demo_rgb.tobytes())
        if self._demo_input[0] != key:
            self._demo_input = (key, self._input(demo_rgb, "demo"))
        g0, g1 = self._demo_input[1], self._input(live_rgb, "live")
        if prior is not None:
            # Flow to the live image warped back by the prior, then composed: DIS sees a small residual only.
            residual = self._dis.calc(g0, warp_back(g1, prior), None)
            return compose_flow(prior, residual)
        # flow=None: DIS warm-starts from (and writes into) a passed-in flow; passing none keeps calls independent.
        out = self._dis.calc(g0, g1, None)
        return np.ascontiguousarray(out, dtype=np.float32)

    def _input(self, image: np.ndarray, label: str) -> np.ndarray:
        grey = _to_grey_u8(image, label)
        return local_contrast(grey, self.contrast_sigma) if self.contrast_sigma > 0 else grey


# ---------------------------------------------------------------------------------------------------------------
# RAFT (optional)
# ---------------------------------------------------------------------------------------------------------------


def _pad_to_multiple(x: Any, multiple: int = 8) -> tuple[Any, tuple[int, int]]:
    """Replicate-pad a (B, C, H, W) tensor on the bottom/right to multiples of ``multiple`` (RAFT's 1/8 grid)."""
    import torch.nn.functional as F

    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph or pw:
        # Bottom/right only, so pixel coordinates (and thus flow values) of the original image are unchanged.
        x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    return x, (h, w)


@dataclass
class RAFTFlow:
    """torchvision RAFT (``raft_large`` or ``raft_small``) on CPU, loaded from a local state_dict file only.

    ``variant="auto"`` picks whichever architecture the state_dict fits. Weights are read with
    ``torch.load(..., weights_only=True)``: no pickled code is ever executed.
    """

    weights: str | Path
    variant: str = "auto"
    num_flow_updates: int = 12
    name: str = field(default="raft", init=False)
    _model: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.variant not in ("auto", "large", "small"):
            raise CompservoError(f"unknown RAFT variant {self.variant!r}; choose 'auto', 'large' or 'small'")
        if self.num_flow_updates < 1:
            raise CompservoError(f"RAFT num_flow_updates must be >= 1, got {self.num_flow_updates}")
        path = Path(self.weights).expanduser()
        if not path.is_file():
            raise CompservoError(f"RAFT weights file {str(path)!r} not found; pass the path of a local torchvision "
                                 "RAFT state_dict (.pth)")
        try:
            from torchvision.models.optical_flow import raft_large, raft_small
        except ImportError:
            raise CompservoError("RAFT needs torchvision (pip install torchvision) and a local weights file; "
                                 "use the 'dis' flow backend otherwise") from None
        import torch

        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several types for corrupt or pickle-only files
            raise CompservoError(f"RAFT weights file {str(path)!r} could not be read as a plain state_dict: "
                                 f"{type(exc).__name__}: {exc}") from None
        if not isinstance(state, dict):
            raise CompservoError(f"RAFT weights file {str(path)!r} holds a {type(state).__name__}, not a state_dict")
        builders = {"large": raft_large, "small": raft_small}
        order = ["large", "small"] if self.variant == "auto" else [self.variant]
        errors: list[str] = []
        for v in order:
            model = builders[v](weights=None, progress=False)
            try:
                model.load_state_dict(state, strict=True)
            except RuntimeError as exc:
                errors.append(f"{v}: {str(exc).splitlines()[0]}")
                continue
            self._model = model.eval()
            self.variant = v
            return
        raise CompservoError(f"RAFT weights file {str(path)!r} does not fit raft_{'/raft_'.join(order)} "
                             f"({'; '.join(errors)})")

    def flow(self, demo_rgb: np.ndarray, live_rgb: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
        import torch

        _check_pair(demo_rgb, live_rgb)

        def prep(img: np.ndarray, label: str) -> Any:
            if img.dtype != np.uint8:
                raise CompservoError(f"flow: {label} image must be uint8 (0-255), got {img.dtype}")
            rgb = img if img.ndim == 3 and img.shape[2] == 3 else np.repeat(img.reshape(*img.shape[:2], 1), 3, 2)
            t = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float()
            return t / 127.5 - 1.0  # RAFT was trained on images in [-1, 1]

        a, (h, w) = _pad_to_multiple(prep(demo_rgb, "demo"))
        b, _ = _pad_to_multiple(prep(live_rgb, "live"))
        with torch.inference_mode():
            # RAFT(img1, img2) returns flow at img1 pixels towards img2: demo first gives demo -> live.
            preds = self._model(a, b, num_flow_updates=self.num_flow_updates)
        f = preds[-1][0, :, :h, :w].permute(1, 2, 0).numpy()
        return np.ascontiguousarray(f, dtype=np.float32)


# ---------------------------------------------------------------------------------------------------------------
# Oracle (ground truth, ablations only)
# ---------------------------------------------------------------------------------------------------------------


def _check_K(K: np.ndarray, label: str) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CompservoError(f"{label} must be a finite 3x3 intrinsics matrix with positive focal lengths")
    return K


def _check_T(T: np.ndarray, label: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CompservoError(f"{label} must be a finite 4x4 transform, got shape {T.shape}")
    return T


def oracle_flow(demo_depth: np.ndarray, K_demo: np.ndarray, T_world_cam_demo: np.ndarray, K_live: np.ndarray,
                T_world_cam_live: np.ndarray) -> np.ndarray:
    """Exact flow of a static scene: lift demo pixels with their depth, move them into the live camera, project.

    Pixels without depth (<= 0 or non-finite) or landing behind the live camera get NaN. Occlusion in the live
    view is not modelled (a demo point hidden in the live view still gets its geometric flow).
    """
    depth = np.asarray(demo_depth)
    if depth.ndim != 2:
        raise CompservoError(f"oracle flow: demo_depth must be (H, W), got {depth.shape}")
    Kd, Kl = _check_K(K_demo, "K_demo"), _check_K(K_live, "K_live")
    T_live_demo = np.linalg.solve(_check_T(T_world_cam_live, "T_world_cam_live"),
                                  _check_T(T_world_cam_demo, "T_world_cam_demo"))
    h, w = depth.shape
    z = depth.astype(np.float64)
    pts = backproject_image(np.where(np.isfinite(z) & (z > 0), z, np.nan), Kd)
    pts_live = pts @ T_live_demo[:3, :3].T + T_live_demo[:3, 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = project(pts_live, Kl)
    uv[~(pts_live[..., 2] > 0)] = np.nan
    flow = uv - np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1)
    return flow.astype(np.float32)


@dataclass
class OracleFlow:
    """Ground-truth flow for ablations: reads the demo depth and BOTH camera poses (simulator truth).

    Build it per demo/live pair with ``OracleFlow.from_views(...)``; ``flow`` ignores the images' content and only
    checks that their size matches the demo depth.
    """

    demo_depth: np.ndarray
    K_demo: np.ndarray
    T_world_cam_demo: np.ndarray
    K_live: np.ndarray
    T_world_cam_live: np.ndarray
    name: str = field(default="oracle", init=False)

    @classmethod
    def from_views(cls, demo_depth: np.ndarray, K_demo: np.ndarray, T_world_cam_demo: np.ndarray,
                   K_live: np.ndarray, T_world_cam_live: np.ndarray) -> OracleFlow:
        return cls(np.asarray(demo_depth), _check_K(K_demo, "K_demo"), _check_T(T_world_cam_demo, "T_world_cam_demo"),
                   _check_K(K_live, "K_live"), _check_T(T_world_cam_live, "T_world_cam_live"))

    def flow(self, demo_rgb: np.ndarray, live_rgb: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
        _check_pair(demo_rgb, live_rgb)
        if demo_rgb.shape[:2] != self.demo_depth.shape[:2]:
            raise CompservoError(f"oracle flow: images are {_size(demo_rgb)} but the demo depth is "
                                 f"{_size(self.demo_depth)} (WxH)")
        return oracle_flow(self.demo_depth, self.K_demo, self.T_world_cam_demo, self.K_live, self.T_world_cam_live)


# ---------------------------------------------------------------------------------------------------------------
# Factory
# ---------------------------------------------------------------------------------------------------------------

_ORACLE_ARGS = ("demo_depth", "K_demo", "T_world_cam_demo", "K_live", "T_world_cam_live")


def make_flow(name: str = "dis", **kwargs: Any) -> FlowBackend:
    """A flow backend by name: "dis" (preset=...), "raft" (weights=path, variant=...), "oracle" (the view args)."""
    key = str(name).lower()
    if key == "dis":
        allowed: tuple[str, ...] = ("preset",)
    elif key == "raft":
        if "weights" not in kwargs:
            raise CompservoError("flow backend 'raft' needs weights=<path to a local torchvision RAFT state_dict>")
        allowed = ("weights", "variant", "num_flow_updates")
    elif key == "oracle":
        missing = [a for a in _ORACLE_ARGS if a not in kwargs]
        if missing:
            raise CompservoError(f"flow backend 'oracle' reads ground truth and needs {', '.join(missing)}")
        allowed = _ORACLE_ARGS
    else:
        raise CompservoError(f"unknown flow backend {name!r}; choose one of {list(FLOW_BACKENDS)}")
    extra = sorted(set(kwargs) - set(allowed))
    if extra:
        raise CompservoError(f"flow backend {key!r} does not take {', '.join(extra)}; it takes {', '.join(allowed)}")
    if key == "dis":
        return DISFlow(**kwargs)
    if key == "raft":
        return RAFTFlow(**kwargs)
    return OracleFlow.from_views(**kwargs)
