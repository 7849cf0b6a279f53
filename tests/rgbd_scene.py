"""A synthetic wrist-camera RGB-D view: convex prisms (boxes, shape outlines) on a table, ray-cast exactly, then
measured with the realistic profile's D435 depth model (noise, holes, rims, occlusion shadows). No simulator scene.

An object is {"xy": table-frame centre, "yaw": rad, "rgb": colour} with either "size": (x, y, z) metres (a box) or
"outline": (N, 2) convex counter-clockwise metres and "height" (a prism, e.g. a shape of robots/sim/shapes.py).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from robots.camera import CameraFrame, backproject_image
from robots.sim.profiles import load_profile

SIZE = 256
K = np.array([[300.0, 0.0, 128.0], [0.0, 300.0, 127.0], [0.0, 0.0, 1.0]])
TABLE_COLOUR = (150, 120, 90)
D435 = load_profile("realistic").depth


def tilted_table(distance: float = 0.3) -> np.ndarray:
    """T_cam_table: the table's z axis points at the camera, tilted 12 and 5 degrees off the optical axis."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [180 + 12, 5, 20], degrees=True).as_matrix()
    T[:3, 3] = [0.01, -0.02, distance]
    return T


def level_table(distance: float = 0.3) -> np.ndarray:
    """T_cam_table for a camera looking straight down from `distance` above the table's origin."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.0, distance]
    return T


def _half_spaces(obj: dict) -> tuple[np.ndarray, np.ndarray]:
    """(normals (M, 3), offsets (M,)) of the prism as n·x <= c in its own frame (bottom face at z = 0)."""
    if "size" in obj:
        sx, sy, height = obj["size"][0] / 2, obj["size"][1] / 2, obj["size"][2]
        outline = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]])
    else:
        outline, height = np.asarray(obj["outline"], dtype=float), float(obj["height"])
    edges = np.roll(outline, -1, axis=0) - outline
    sides = np.column_stack([edges[:, 1], -edges[:, 0], np.zeros(len(edges))])     # outward for a CCW outline
    sides /= np.linalg.norm(sides, axis=1, keepdims=True)
    normals = np.vstack([sides, [0, 0, 1.0], [0, 0, -1.0]])
    offsets = np.concatenate([np.einsum("ij,ij->i", sides[:, :2], outline), [height, 0.0]])
    return normals, offsets


def render(objects: list[dict], T_cam_table: np.ndarray | None = None, seed: int = 0, noise: float = 12.0,
           exposure: float = 1.0) -> tuple[CameraFrame, list[np.ndarray]]:
    """(CameraFrame, [true mask of each object]): exact ray casting, then the D435 model's noise, holes and shadows.

    `noise` is the colour noise std (grey levels); `exposure` scales every colour (another light or gain).
    """
    rng = np.random.default_rng(seed)
    T_cam_table = tilted_table() if T_cam_table is None else T_cam_table
    rays = backproject_image(np.ones((SIZE, SIZE)), K)                  # depth 1 along each pixel's ray
    up, origin = T_cam_table[:3, 2], T_cam_table[:3, 3]
    depth = (up @ origin) / (rays @ up)                                 # the table plane along each ray
    rgb = np.clip(exposure * np.array(TABLE_COLOUR) + rng.normal(0, noise, (SIZE, SIZE, 3)), 0, 255)
    hits = []
    for obj in objects:
        T_table_obj = np.eye(4)
        T_table_obj[:3, :3] = Rotation.from_euler("z", obj.get("yaw", 0.0)).as_matrix()
        T_table_obj[:2, 3] = obj["xy"]
        T_obj_cam = np.linalg.inv(T_cam_table @ T_table_obj)
        o = T_obj_cam[:3, 3]                                            # the camera centre in the object frame
        d = rays @ T_obj_cam[:3, :3].T
        normals, offsets = _half_spaces(obj)
        along, room = d @ normals.T, offsets - normals @ o              # ray t enters/leaves where along·t = room
        with np.errstate(divide="ignore", invalid="ignore"):
            t = room / along
        entry = np.where(along < 0, t, -np.inf).max(axis=-1)
        leave = np.where(along > 0, t, np.inf).min(axis=-1)
        parallel_outside = ((along == 0) & (room < 0)).any(axis=-1)
        hit = (entry <= leave) & (entry > 0) & (entry < depth) & ~parallel_outside
        depth = np.where(hit, entry, depth)
        rgb[hit] = np.clip(exposure * np.array(obj["rgb"]) + rng.normal(0, noise, (int(hit.sum()), 3)), 0, 255)
        hits = [h & ~hit for h in hits] + [hit]
    rgb = rgb.astype(np.uint8)
    grey = rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    measured = D435.apply(depth.astype(np.float32), grey, K[0, 0], rng)
    return CameraFrame(rgb, measured, K), hits
