"""Fault injection for episodes: push the target object, drop camera frames, punch holes into depth.

Faults are given as short strings (the CLI's --fault, the eval sweeps):
    push@T:DX,DY[,DYAW]   T seconds into the episode (robot clock), move the target object by (DX, DY) metres (and DYAW
                          degrees)
    push@partN:DX,DY[,DYAW]   the same as soon as N parts have been servoed (push@part1: right after the locate
                          part, before the grasp part's first motion: where a push finds the arm above the shape)
    drop:P                each camera frame is lost with probability P (the robot sees the previous one again)
    holes:P[,R]           each frame gets, with probability P, 1-4 depth holes of radius R pixels (default 12)
Random faults draw from their own generator seeded by the episode seed, so an episode stays reproducible.
"""
from dataclasses import dataclass, replace

import cv2
import numpy as np

from robots.errors import CompservoError
from robots.protocol import Observation

FAULT_HELP = "push@SECONDS:DX,DY[,DYAW_DEG] | push@partN:DX,DY[,DYAW_DEG] | drop:P | holes:P[,RADIUS_PX]"


@dataclass(frozen=True)
class Fault:
    kind: str                       # "push", "drop" or "holes"
    at: float = -1.0                # push: seconds into the episode; it happens before the first tick from then on
    values: tuple[float, ...] = ()
    after_parts: int = 0            # push@partN: once N parts are done (then `at` is unused)

    def spec(self) -> str:
        vals = ",".join(f"{v:g}" for v in self.values)
        if self.kind != "push":
            return f"{self.kind}:{vals}"
        return f"push@part{self.after_parts}:{vals}" if self.after_parts else f"push@{self.at:g}:{vals}"

    def due(self, seconds: float, parts_done: int) -> bool:
        """Whether a push happens before the next tick, `seconds` into the episode with `parts_done` parts done."""
        return parts_done >= self.after_parts if self.after_parts else seconds >= self.at - 1e-9


def parse_fault(text: str) -> Fault:
    t = text.strip()
    try:
        if t.startswith("push@"):
            at, rest = t[5:].split(":", 1)
            vals = tuple(float(v) for v in rest.split(","))
            if len(vals) not in (2, 3):
                raise ValueError
            if at.startswith("part"):
                if int(at[4:]) < 1:
                    raise ValueError
                return Fault("push", values=vals, after_parts=int(at[4:]))
            if not float(at) >= 0:
                raise ValueError
            return Fault("push", float(at), vals)
        kind, rest = t.split(":", 1)
        vals = tuple(float(v) for v in rest.split(","))
        if kind == "drop" and len(vals) == 1 and 0 <= vals[0] <= 1:
            return Fault("drop", values=vals)
        if kind == "holes" and len(vals) in (1, 2) and 0 <= vals[0] <= 1 and (len(vals) == 1 or vals[1] > 0):
            return Fault("holes", values=vals)
    except ValueError:
        pass
    raise CompservoError(f"bad fault '{text}'; expected {FAULT_HELP}")


class FaultyCamera:
    """Wraps a Robot: its observe() loses frames and punches depth holes as the faults say; the rest passes through."""

    def __init__(self, robot, faults: list[Fault], seed: int):
        self._robot = robot
        self._rng = np.random.default_rng([seed, 7])
        self._drop = next((f.values[0] for f in faults if f.kind == "drop"), 0.0)
        holes = next((f for f in faults if f.kind == "holes"), None)
        self._holes = (holes.values[0], holes.values[1] if len(holes.values) > 1 else 12.0) if holes else None
        self._last: Observation | None = None
        self.dropped = 0
        self.holed = 0

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def observe(self) -> Observation:
        if self._last is not None and self._drop > 0 and self._rng.random() < self._drop:
            self.dropped += 1
            return self._last        # a lost frame: the previous image, and the proprioception that came with it
        obs = self._robot.observe()
        if self._holes is not None and self._rng.random() < self._holes[0]:
            depth = obs.depth.copy()
            h, w = depth.shape
            hole = np.zeros((h, w), np.uint8)
            for _ in range(int(self._rng.integers(1, 5))):
                centre = (int(self._rng.integers(w)), int(self._rng.integers(h)))
                cv2.circle(hole, centre, int(self._holes[1]), 1, -1)
            depth[hole > 0] = 0.0       # 0 = invalid depth, as a real sensor reports it
            obs = replace(obs, depth=depth)
            self.holed += 1
        self._last = obs
        return obs
