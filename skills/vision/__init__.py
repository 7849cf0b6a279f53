"""Flow backends, flow-based 3D correspondences and the robust rigid fit (no simulator imports here)."""

from skills.vision.correspondence import Correspondences, correspondences
from skills.vision.flow import (
    DEFAULT_DIS_PRESET,
    FLOW_BACKENDS,
    DISFlow,
    FlowBackend,
    OracleFlow,
    RAFTFlow,
    make_flow,
    oracle_flow,
)
from skills.vision.rigid import RigidFit, kabsch, ransac_iterations, ransac_rigid

__all__ = [
    "Correspondences",
    "DEFAULT_DIS_PRESET",
    "DISFlow",
    "FLOW_BACKENDS",
    "FlowBackend",
    "OracleFlow",
    "RAFTFlow",
    "RigidFit",
    "correspondences",
    "kabsch",
    "make_flow",
    "oracle_flow",
    "ransac_iterations",
    "ransac_rigid",
]
