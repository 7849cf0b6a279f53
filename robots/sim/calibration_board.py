"""A printed ChArUco board on the simulated table, for the hand-eye calibration (robots/calibration.py) only;
and the calibration run in that scene, scored against the simulator's true camera mount.

The board is a flat textured quad (an OBJ with explicit texture coordinates, so the print's orientation on it is
ours to fix, not a box mesh's); its body frame is the board frame of `CharucoBoard`. The mapping was checked on
rendered views: with `v = 1 - y / height` (OBJ's convention, v up) the detector reads the markers and the corners
it finds lie a median 0.45 px from where the placed board projects, what TinyRenderer's unsmoothed edges leave
(tests/robots/test_robots_calibration.py keeps it so); the other way up, it read two markers and no corner.
"""
from __future__ import annotations

import cv2
import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from robots.atomic import write_bytes_atomic
from robots.calibration import DEFAULT_POSES, CharucoBoard, HandEyeResult, calibrate_hand_eye, fit_chain, pose_error
from robots.paths import cache_dir
from robots.sim.assets import Mesh, param_hash, write_obj
from robots.sim.scenes import TaskEnv
from robots.sim.tasks import make_env
from robots.sim.world import SimWorld


MARGIN_M = 0.01              # white paper around the squares: the outer markers need a quiet zone
TEXELS_PER_M = 10_000        # 0.1 mm texels: much finer than a 256-px view (~0.7 mm per pixel at 0.24 m)
LIFT_M = 5e-4                # above the table top, so the two surfaces never fight over a pixel
PLACEMENT_JITTER_M = 0.01    # the board is put down by hand: where it lies is not where it was meant to
PLACEMENT_YAW_JITTER_DEG = 5.0


def _extent(board: CharucoBoard) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of the printed sheet in the board frame."""
    w, h = board.size_m
    return -MARGIN_M, -MARGIN_M, w + MARGIN_M, h + MARGIN_M


def board_texture(board: CharucoBoard):
    """The cached PNG of the print (squares, markers and margin), generated on first use."""
    x0, y0, x1, y1 = _extent(board)
    size = (int(round((x1 - x0) * TEXELS_PER_M)), int(round((y1 - y0) * TEXELS_PER_M)))
    key = param_hash({"charuco": [board.squares_x, board.squares_y, board.square_m, board.marker_m,
                                   board.dictionary], "margin": MARGIN_M, "texels_per_m": TEXELS_PER_M})
    path = cache_dir("assets") / f"charuco_{key}.png"
    if not path.exists():
        grey = board.opencv().generateImage(size, marginSize=int(round(MARGIN_M * TEXELS_PER_M)), borderBits=1)
        ok, buf = cv2.imencode(".png", cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
        if not ok:
            raise RuntimeError(f"PNG encoding failed for {path.name}")
        write_bytes_atomic(path, buf.tobytes())
    return path


def board_mesh(board: CharucoBoard):
    """The cached OBJ of the sheet: one quad in the board's z = 0 plane, facing -z (towards a viewer)."""
    x0, y0, x1, y1 = _extent(board)
    key = param_hash({"charuco_sheet": [x0, y0, x1, y1]})
    path = cache_dir("assets") / f"charuco_sheet_{key}.obj"
    if not path.exists():
        vertices = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
        # Image row 0 (board y0) at v = 1: OBJ's v runs up the image, TinyRenderer honours it.
        uvs = np.column_stack([(vertices[:, 0] - x0) / (x1 - x0), 1.0 - (vertices[:, 1] - y0) / (y1 - y0)])
        normals = np.tile([0.0, 0.0, -1.0], (4, 1))
        write_obj(path, Mesh(vertices, uvs, normals, np.array([[0, 2, 1], [0, 3, 2]])), comment="charuco sheet")
    return path


def place_board(world: SimWorld, board: CharucoBoard, T_world_board: np.ndarray) -> int:
    """Put the print at `T_world_board` (visual only: nothing touches it). Returns its body id."""
    c = world.client
    vis = p.createVisualShape(p.GEOM_MESH, fileName=str(board_mesh(board)), physicsClientId=c)
    body = p.createMultiBody(0, -1, vis, basePosition=T_world_board[:3, 3].tolist(),
                             baseOrientation=Rotation.from_matrix(T_world_board[:3, :3]).as_quat().tolist(),
                             physicsClientId=c)
    p.changeVisualShape(body, -1, textureUniqueId=world.load_texture(board_texture(board)), rgbaColor=[1, 1, 1, 1],
                        physicsClientId=c)
    return body


def board_on_table(board: CharucoBoard, centre_xy, yaw: float = 0.0) -> np.ndarray:
    """T_world_board of a board lying face up on the table with its centre at `centre_xy`, turned by `yaw`:
    board x along world x (at yaw 0), board z down into the table."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [centre_xy[0], centre_xy[1], LIFT_M]
    T[:3, 3] -= T[:3, :3] @ board.centre
    return T


def calibration_scene(robot: str, realism: str = "realistic", seed: int = 0, board: CharucoBoard | None = None,
                      demonstration: bool = False) -> tuple[TaskEnv, np.ndarray, np.ndarray]:
    """The robot's cell under `realism`, cleared of the task's objects, with a board put down by hand near the
    object area: (env, T_world_board meant, T_world_board true). Close the env when done.

    The task scene brings the table, light, camera and arm of the profile; its shapes, fixture and distractors are
    taken away, as one clears a table to calibrate. The meant pose is the guess a person would give the calibration;
    the true one (off by up to 1 cm and 5 deg, drawn from `seed`) is evaluation truth.
    """
    board = board or CharucoBoard()
    env = make_env("shape_sort", robot, realism=realism)
    env.reset(seed=seed, options={"distractors": False, "demonstration": demonstration})
    for body in (*env.truth.object_ids.values(), *env.truth.fixture_ids, *env.truth.distractor_ids):
        p.removeBody(body, physicsClientId=env.world.client)
    centre = env.spec_robot.object_center
    meant = board_on_table(board, centre)
    rng = np.random.default_rng([seed, 0xCA11B])
    true = board_on_table(board, centre + rng.uniform(-1, 1, 2) * PLACEMENT_JITTER_M,
                          np.deg2rad(rng.uniform(-1, 1) * PLACEMENT_YAW_JITTER_DEG))
    place_board(env.world, board, true)
    return env, meant, true


def _pinhole(K: np.ndarray) -> dict:
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2])}


def calibrate_in_sim(robot: str, realism: str = "realistic", seed: int = 0, n_poses: int = DEFAULT_POSES,
                     board: CharucoBoard | None = None, remount: np.ndarray | None = None,
                     demonstration: bool = False, **calibration_kwargs) -> tuple[HandEyeResult, dict]:
    """Calibrate the `robot`'s camera in its cell under `realism` (`seed`: scene, light, noise and viewpoints), and
    score the result against the truth: (result, scores). The camera is on episode `seed`'s mount, or with
    `demonstration` on the mount the demos were recorded with (the profile's re-mount not yet made). `remount`: put
    the camera back this far off that mount first.

    The calibration sees only the Robot protocol and the meant board pose; the scores read the simulator's true
    mount and intrinsics (evaluation only) and set the nominal mount's error beside the calibrated one's.
    """
    board = board or CharucoBoard()
    env, meant, true_board = calibration_scene(robot, realism, seed, board, demonstration)
    try:
        if remount is not None:
            env.robot.remount_camera(remount)
        result = calibrate_hand_eye(env.robot, board, meant, n_poses, seed, **calibration_kwargs)
        truth = env.robot.realism
        position, rotation = pose_error(result.T_tcp_cam, truth.T_tcp_cam)
        nominal_position, nominal_rotation = pose_error(env.spec_robot.camera.T_tcp_cam, truth.T_tcp_cam)
        board_position, board_rotation = pose_error(result.T_world_board, true_board)
        # The same views fitted with the reported K held fixed: what fitting the intrinsics is worth.
        T_fixed_k = fit_chain(result.views, result.closed_form[result.method], result.reported_intrinsics,
                              fit_intrinsics=False)[0]
        scores = {
            "position_error_mm": position, "rotation_error_deg": rotation,
            "nominal_position_error_mm": nominal_position, "nominal_rotation_error_deg": nominal_rotation,
            "intrinsics_error_px": _pinhole(result.intrinsics - truth.K),
            "nominal_intrinsics_error_px": _pinhole(truth.K_nominal - truth.K),
            "fixed_intrinsics": dict(zip(("position_error_mm", "rotation_error_deg"),
                                         pose_error(T_fixed_k, truth.T_tcp_cam))),
            "board_position_error_mm": board_position, "board_rotation_error_deg": board_rotation,
            "closed_form": {m: dict(zip(("position_error_mm", "rotation_error_deg"), pose_error(T, truth.T_tcp_cam)))
                            for m, T in result.closed_form.items()},
            "true_camera_offset": {k: truth.truth()[k] for k in ("camera_offset_mm", "camera_offset_deg")},
        }
    finally:
        env.close()
    return result, scores
