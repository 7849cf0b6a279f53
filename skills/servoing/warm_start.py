"""Warm start: a servo's next frame begins where its last fit, carried along by the arm's own motion, puts the object.

Between two frames of one servo the arm moved by a step it was commanded, and kinematics says by how much. The last
frame's fit T_live_demo (live camera = T · demo camera), moved by that camera motion, predicts the present one;
projected into the image (`global_motion.predicted_similarity`) it starts the flow, so DIS is left the few pixels
the step did not do as commanded, and a fit that lands where the prediction said is on the object the last step's
object gate judged (search "tracking", skills/servoing/alignment.py).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

# A fit this close to the prediction follows the last step's object: the shapes are 30 mm and more across, and the
# patch of table a wrong fit settles on is where the demo's shape lay, farther off.
FOLLOW_SHIFT = 0.005          # metres
FOLLOW_TURN_DEG = 3.0


def predicted_transform(T_world_cam: np.ndarray, T_world_cam_then: np.ndarray,
                        T_live_demo_then: np.ndarray) -> np.ndarray:
    """T_live_demo now, as the fit `T_live_demo_then` (made with the camera at `T_world_cam_then`) predicts it."""
    return np.linalg.inv(T_world_cam) @ T_world_cam_then @ T_live_demo_then


def follows(T_live_demo: np.ndarray, T_predicted: np.ndarray) -> bool:
    """The fit lies within FOLLOW_SHIFT and FOLLOW_TURN_DEG of the prediction."""
    T = np.linalg.inv(T_predicted) @ T_live_demo
    return (np.linalg.norm(T[:3, 3]) <= FOLLOW_SHIFT
            and np.rad2deg(Rotation.from_matrix(T[:3, :3]).magnitude()) <= FOLLOW_TURN_DEG)


def turn_beyond_deg(S: np.ndarray, prior: np.ndarray | None) -> float:
    """How far (degrees) the 2-D similarity S turns beyond the prior's own rotation (none: beyond no turn)."""
    turn = np.arctan2(S[1, 0], S[0, 0]) - (0.0 if prior is None else np.arctan2(prior[1, 0], prior[0, 0]))
    return abs(np.rad2deg(np.angle(np.exp(1j * turn))))
