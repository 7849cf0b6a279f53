"""Goals: what a planning step plans towards and what `GoalReached` compares the live view with.

A goal is named on a node's `goal` port in one of three ways:

* a file: a PNG (RGB) or an `.npz` with `rgb` (and `depth`, `K`, and a boolean `mask` of the pixels that say
  the goal is met; without one the whole frame counts);
* a view from the bank: `bank:SHAPE` is the last keyframe (the shape put in its hole or on the surface, seen from
  the retreat pose) of the bank's demos of that shape; `bank:SHAPE:KEYFRAME` names another keyframe, e.g.
  `bank:oval:start`, the home view of an oval lying on the table;
* a blackboard entry another node wrote (`goal="{next_goal}"`), holding a `Goal`, a `CameraFrame` or one of the
  two strings above.

An empty value means the episode's goal (`compservo run --goal`), if it has one.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.camera import CameraFrame
from robots.errors import CompservoError
from skills.memory import Demonstration

BANK_PREFIX = "bank:"
GOAL_FORMS = ("a goal image file (PNG or .npz), bank:SHAPE[:KEYFRAME] (that view of the bank's demos of the shape; "
              "default keyframe: the last), or a blackboard entry; empty: the episode's goal")


@dataclass(frozen=True)
class Goal:
    """Views of a goal state: the planner plans towards the first; `GoalReached` takes the best match of all."""
    frames: tuple[CameraFrame, ...]
    masks: tuple[np.ndarray, ...]       # per frame, the pixels that say the goal is met
    name: str                           # where it came from: "bank:oval", a file path, "episode"

    @property
    def frame(self) -> CameraFrame:
        return self.frames[0]

    @classmethod
    def of_frame(cls, frame: CameraFrame, name: str, mask: np.ndarray | None = None) -> "Goal":
        return cls((frame,), (np.ones(frame.size, bool) if mask is None else mask,), name)


def load_goal(path: str | Path, size: tuple[int, int]) -> CameraFrame:
    """A goal frame from a PNG (RGB only) or an .npz with rgb (and depth, K for keypoints)."""
    return load_goal_file(path, size).frame


def load_goal_file(path: str | Path, size: tuple[int, int]) -> Goal:
    """A goal from a PNG (RGB only) or an .npz with rgb (and depth, K, mask), checked against the bank's size."""
    import cv2
    p = Path(path)
    if not p.exists():
        raise CompservoError(f"goal image {p} not found")
    mask = None
    if p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            if "rgb" not in z:
                raise CompservoError(f"goal file {p} has no 'rgb' array")
            rgb = z["rgb"]
            depth = z["depth"].astype(np.float32) if "depth" in z else None
            K = z["K"].astype(np.float64) if "K" in z else None
            mask = z["mask"] if "mask" in z else None
    else:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise CompservoError(f"goal image {p} is not a readable image")
        rgb, depth, K = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), None, None
    if rgb.ndim != 3 or rgb.shape[:2] != size or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        shape = f"{rgb.shape[1]}x{rgb.shape[0]}" + (f"x{rgb.shape[2]}" if rgb.ndim == 3 else "")
        raise CompservoError(f"goal image {p} is {shape} {rgb.dtype}; the bank's frames are {size[1]}x{size[0]}x3 "
                             f"uint8")
    if depth is not None:
        if depth.shape != size:
            raise CompservoError(f"goal file {p}: depth is {'x'.join(map(str, depth.shape))}, rgb is "
                                 f"{size[1]}x{size[0]}")
        bad = int(np.count_nonzero(~np.isfinite(depth) | (depth < 0)))
        if bad:
            raise CompservoError(f"goal file {p}: {bad} depth values are NaN, infinite or negative (invalid "
                                 f"depth is 0, in metres)")
    if K is not None and (K.shape != (3, 3) or not np.all(np.isfinite(K))):
        raise CompservoError(f"goal file {p}: K must be a finite 3x3 matrix")
    if mask is not None and (mask.shape != size or mask.dtype != bool or not mask.any()):
        raise CompservoError(f"goal file {p}: mask must be a non-empty {size[1]}x{size[0]} boolean array")
    return Goal.of_frame(CameraFrame(np.ascontiguousarray(rgb), depth, K), str(p), mask)


def bank_goal(demos: Mapping[str, Demonstration], spec: str) -> Goal:
    """`bank:SHAPE[:KEYFRAME]`: that keyframe (default: the last) of every demo of SHAPE, in demo id order."""
    parts = spec[len(BANK_PREFIX):].split(":")
    if len(parts) not in (1, 2) or not parts[0]:
        raise CompservoError(f"goal '{spec}': expected bank:SHAPE or bank:SHAPE:KEYFRAME")
    shape, keyframe = parts[0], parts[1] if len(parts) == 2 else None
    chosen = [demos[i] for i in sorted(demos) if demos[i].target_object == shape]
    if not chosen:
        shapes = sorted({d.target_object for d in demos.values()})
        raise CompservoError(f"goal '{spec}': the bank has no demo of '{shape}' (its shapes: {', '.join(shapes)})")
    frames, masks = [], []
    for d in chosen:
        names = [kf.name for kf in d.keyframes]
        if keyframe is not None and keyframe not in names:
            raise CompservoError(f"goal '{spec}': the demos have no keyframe '{keyframe}' (theirs: "
                                 f"{', '.join(names)})")
        kf = d.keyframes[names.index(keyframe) if keyframe is not None else -1]
        frames.append(CameraFrame(kf.rgb, kf.depth, d.intrinsics))
        masks.append(kf.mask)
    return Goal(tuple(frames), tuple(masks), spec)


def resolve_goal(value, demos: Mapping[str, Demonstration], episode_goal: CameraFrame | None,
                 size: tuple[int, int], cache: dict) -> Goal | None:
    """The goal a port value names (see the module docstring); None for "" when the episode has no goal."""
    if isinstance(value, Goal):
        return value
    if isinstance(value, CameraFrame):
        return Goal.of_frame(value, "blackboard")
    if not isinstance(value, str):
        raise CompservoError(f"a goal is a file path, bank:SHAPE[:KEYFRAME] or a goal frame, got "
                             f"{type(value).__name__}")
    value = value.strip()
    if not value:
        return None if episode_goal is None else Goal.of_frame(episode_goal, "episode")
    if value not in cache:
        if value.startswith(BANK_PREFIX):
            cache[value] = bank_goal(demos, value)
        elif Path(value).suffix.lower() in (".png", ".npz", ".jpg", ".jpeg") or Path(value).exists():
            cache[value] = load_goal_file(value, size)
        else:
            raise CompservoError(f"goal '{value}' names no goal file and is not bank:SHAPE[:KEYFRAME]")
    return cache[value]
