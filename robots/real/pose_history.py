"""The arm's joint states of the last moments, sampled from RTDE, looked up at a camera frame's capture time.

A colour frame is 60-140 ms old when it arrives (robots/data/realism/realistic.yaml, `colour.latency_s`); while
the arm moves, the frame must be paired with the joints of when it was captured, not of when it arrived.
`robots/real/arm.py: URRobot` samples the joints whenever it reads them and while it lets time pass (at the RTDE
rate), and looks up a frame's capture time here: linear between the samples on either side (at 125 Hz and the
cell's 1.4 rad/s^2, off by at most a dt^2 / 8 = 0.01 mrad).
"""
from __future__ import annotations

from collections import deque

import numpy as np


class PoseHistory:
    """(time, q, dq) samples of the last `seconds`; times on the camera's clock, increasing."""

    def __init__(self, seconds: float = 0.5):
        self.seconds = seconds
        self._samples: deque[tuple[float, np.ndarray, np.ndarray]] = deque()

    def __len__(self) -> int:
        return len(self._samples)

    def add(self, t: float, q: np.ndarray, dq: np.ndarray) -> None:
        if self._samples and t <= self._samples[-1][0]:
            return                        # the same instant read twice: keep the first
        self._samples.append((float(t), np.asarray(q, dtype=float), np.asarray(dq, dtype=float)))
        while self._samples[0][0] < t - self.seconds:
            self._samples.popleft()

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(q, dq) at time `t`, interpolated; None when `t` is not between the first and the last sample."""
        s = self._samples
        if not s or not s[0][0] <= t <= s[-1][0]:
            return None
        times = [x[0] for x in s]
        i = int(np.searchsorted(times, t, side="right"))
        if i >= len(s):
            return s[-1][1].copy(), s[-1][2].copy()
        (t0, q0, dq0), (t1, q1, dq1) = s[i - 1], s[i]
        w = (t - t0) / (t1 - t0)
        return q0 + w * (q1 - q0), dq0 + w * (dq1 - dq0)
