"""Content checks a demo must pass to be written or read: numbers that the servo can trust.

Shapes, dtypes and labels are already enforced by the schema dataclasses; these checks need arithmetic.
Depth is not checked: the codec stores non-finite depth as 0 (invalid), so a decoded depth is never NaN.
"""

from __future__ import annotations

import numpy as np

from skills.memory.errors import BankError
from skills.memory.schema import Demonstration

ROTATION_TOL = 1e-6


def _pose_problem(T: np.ndarray) -> str | None:
    """Why a stack of 4x4 transforms (..., 4, 4) is not rigid, or None if every one is."""
    if not np.all(np.isfinite(T)):
        return "contains non-finite values (NaN or inf)"
    R = T[..., :3, :3]
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
    if np.any(err > ROTATION_TOL):
        worst = np.unravel_index(np.argmax(err), err.shape) if err.ndim else ()
        at = f" at index {tuple(int(i) for i in worst)}" if worst else ""
        return f"has a rotation that is not orthonormal{at} (|R^T R - I| = {err.max():.2e} > {ROTATION_TOL})"
    if np.any(np.linalg.det(R) < 0):
        return "has a rotation with determinant -1 (a reflection, not a rotation)"
    if np.any(np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) > ROTATION_TOL):
        return "has a last row other than [0, 0, 0, 1]"
    return None


def check_demo(demo: Demonstration, where: str) -> None:
    """Raise BankError '<where>: field <name> <problem>' for the first problem found."""

    def fail(field: str, problem: str) -> None:
        raise BankError(f"{where}: field {field} {problem}")

    for field in ("T_tcp_cam", "tcp_poses", "action_tcp_goal"):
        if problem := _pose_problem(getattr(demo, field)):
            fail(field, problem)
    for field in ("intrinsics", "gripper_opening", "joint_positions", "action_gripper"):
        if not np.all(np.isfinite(getattr(demo, field))):
            fail(field, "contains non-finite values (NaN or inf)")
    if np.any((demo.action_gripper < 0) | (demo.action_gripper > 1)):
        fail("action_gripper", "has values outside [0, 1] (1.0 = open, 0.0 = closed)")
    if np.any(demo.gripper_opening < 0):
        fail("gripper_opening", "has negative openings")
    K = demo.intrinsics
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0):
        fail("intrinsics", f"is not a pinhole K with fx, fy > 0 and K[2,2] = 1: {K.tolist()}")

    for i, kf in enumerate(demo.keyframes):
        if problem := _pose_problem(kf.rel_motion):
            fail(f"keyframes/{i}/rel_motion", problem)
        # A servo keyframe is aligned on its mask; a skip keyframe is dead-reckoned, and its mask may be
        # empty because the object it moves relative to can be out of view (e.g. while the hand lifts).
        if kf.kind == "servo" and not kf.mask.any():
            fail(f"keyframes/{i}/mask", "is empty (all False) on a servo keyframe")
    first = demo.keyframes[0].rel_motion
    if np.abs(first - np.eye(4)).max() > ROTATION_TOL:
        fail("keyframes/0/rel_motion", "must be the identity (the first keyframe has no predecessor)")
