"""The wrist camera on TinyRenderer: intrinsics, metric depth, projection against segmentation, the Observation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pybullet as p
import pytest
import yaml

from robots.camera import CameraFrame, backproject, backproject_image, project
from robots.config import DATA_DIR, load_robot_spec, pose_from_xyz_rpy
from robots.protocol import Observation, Robot
from robots.sim.arm import SimRobot
from robots.sim.camera import WristCamera, intrinsics_from_projection
from robots.sim.world import SimWorld

TABLE_HALF = (0.6, 0.6, 0.02)
TABLE_CENTRE = (0.35, 0.0, -0.02)     # top face at z = 0, as in the task scenes


def _looking_down(xyz) -> np.ndarray:
    """Camera (OpenCV axes) at xyz looking along -world z: image x = world x, image y = world -y."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


def _to_world(T_world_cam: np.ndarray, pts_cam: np.ndarray) -> np.ndarray:
    return pts_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]


@pytest.fixture
def world():
    w = SimWorld()
    try:
        yield w
    finally:
        w.close()


@pytest.fixture
def camera(world) -> WristCamera:
    return WristCamera(load_robot_spec("iiwa").camera, world.client)


def _sphere(world: SimWorld, centre, radius: float = 0.012) -> int:
    vis = p.createVisualShape(p.GEOM_SPHERE, radius=radius, rgbaColor=[0.1, 0.9, 0.2, 1],
                              physicsClientId=world.client)
    return p.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vis,
                             basePosition=list(centre), physicsClientId=world.client)


# ------------------------------------------------------------------------------------------------ intrinsics


def test_intrinsics_of_a_256_square_camera(camera):
    spec = camera.spec
    assert (camera.width, camera.height) == (256, 256)
    K = camera.K
    assert K[0, 2] == pytest.approx(128.0, abs=1e-9)
    assert K[1, 2] == pytest.approx(127.0, abs=1e-9)
    f = (spec.height / 2) / math.tan(math.radians(spec.vertical_fov_deg) / 2)
    assert K[0, 0] == pytest.approx(f, rel=1e-6)
    assert K[1, 1] == pytest.approx(f, rel=1e-6)
    assert K[0, 1] == 0 and K[1, 0] == 0 and K[2, 2] == 1 and np.all(K[2, :2] == 0)


def test_intrinsics_follow_the_design_formula_for_an_off_centre_projection():
    """cx = W/2 (1 - P[8]), cy = H/2 (1 + P[9]) - 1, with P column-major (DESIGN.md section 3)."""
    P = p.computeProjectionMatrix(left=-0.03, right=0.05, bottom=-0.02, top=0.04, nearVal=0.1, farVal=3.0)
    W, H = 320, 240
    K = intrinsics_from_projection(P, W, H)
    assert K[0, 0] == pytest.approx(P[0] * W / 2)
    assert K[1, 1] == pytest.approx(P[5] * H / 2)
    assert K[0, 2] == pytest.approx(W / 2 * (1 - P[8]))
    assert K[1, 2] == pytest.approx(H / 2 * (1 + P[9]) - 1)
    assert P[8] != 0 and P[9] != 0


# ------------------------------------------------------------------------------------------------ depth


def test_backprojected_table_depth_lies_on_the_plane(world, camera):
    world.add_box(TABLE_HALF, TABLE_CENTRE)
    for xyz, dz in (((0.35, 0.0, 0.45), 0.45), ((0.5, -0.1, 0.3), 0.30), ((0.2, 0.15, 0.6), 0.6)):
        T_world_cam = _looking_down(xyz)
        frame, seg = camera.render(T_world_cam)
        assert isinstance(frame, CameraFrame)
        assert frame.depth.dtype == np.float32 and frame.depth.shape == (256, 256)
        assert frame.rgb.dtype == np.uint8 and frame.rgb.shape == (256, 256, 3)
        np.testing.assert_array_equal(frame.K, camera.K)
        assert np.all(frame.depth > 0), "the table fills the view: every pixel must have a depth"
        assert np.all(seg == world.table_id) or np.all(seg >= 0)
        # Looking straight down, metric depth is the height everywhere (depth is along the optical axis).
        assert np.abs(frame.depth - dz).max() <= 1e-3
        pts = _to_world(T_world_cam, backproject_image(frame.depth, frame.K).reshape(-1, 3))
        assert np.abs(pts[:, 2]).max() <= 1e-3, f"back-projected table off the plane by {np.abs(pts[:, 2]).max():.2e} m"
        # The view covers the expected patch of table: the corner pixels land where the FOV says.
        half = dz * math.tan(math.radians(camera.spec.vertical_fov_deg) / 2)
        assert np.ptp(pts[:, 0]) == pytest.approx(2 * half, rel=0.02)
        assert np.ptp(pts[:, 1]) == pytest.approx(2 * half, rel=0.02)


def test_backprojected_tilted_view_lies_on_the_plane(world, camera):
    """Depth is along the optical axis, not along the ray: a tilted view tells the two apart."""
    world.add_box(TABLE_HALF, TABLE_CENTRE)
    T = _looking_down((0.3, 0.0, 0.4))
    c, s = math.cos(0.4), math.sin(0.4)
    T[:3, :3] = T[:3, :3] @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    frame = camera.render(T).frame
    valid = frame.depth > 0
    assert valid.mean() > 0.9
    pts = _to_world(T, backproject_image(frame.depth, frame.K)[valid])
    assert np.abs(pts[:, 2]).max() <= 1e-3
    assert np.ptp(frame.depth[valid]) > 0.05


def test_depth_is_zero_where_nothing_is_hit(world, camera):
    box = world.add_box((0.05, 0.05, 0.01), (0.0, 0.0, -0.01))
    frame, seg = camera.render(_looking_down((0.0, 0.0, 0.5)))
    hit = seg >= 0
    assert 0.05 < hit.mean() < 0.5
    assert np.all(seg[hit] == box)
    assert np.all(frame.depth[~hit] == 0.0)
    assert np.all(frame.depth[hit] > 0.0)
    np.testing.assert_allclose(frame.depth[hit], 0.5, atol=1e-3)


# ------------------------------------------------------------------------------------------------ projection


def test_projected_sphere_centre_matches_its_segmentation_centroid(world, camera):
    world.add_box(TABLE_HALF, TABLE_CENTRE)
    T_world_cam = _looking_down((0.35, 0.0, 0.45))
    T_cam_world = np.linalg.inv(T_world_cam)
    points = [(0.35, 0.0, 0.05), (0.42, 0.05, 0.03), (0.28, -0.06, 0.08), (0.45, -0.09, 0.02), (0.25, 0.11, 0.06)]
    offsets = []
    for centre in points:
        body = _sphere(world, centre)
        frame, seg = camera.render(T_world_cam)
        p.removeBody(body, physicsClientId=world.client)
        v, u = np.nonzero(seg == body)
        assert len(u) > 100, f"sphere at {centre} hardly visible ({len(u)} px)"
        uv = project((T_cam_world @ np.append(centre, 1.0))[None, :3], camera.K)[0]
        err = np.hypot(u.mean() - uv[0], v.mean() - uv[1])
        offsets.append((u.mean() - uv[0], v.mean() - uv[1]))
        assert err <= 0.5, f"sphere at {centre}: projection {uv} vs centroid {(u.mean(), v.mean())} ({err:.2f} px)"
        # The depth of the sphere's nearest pixel is its top: the centre height minus the radius.
        assert frame.depth[v, u].min() == pytest.approx(0.45 - centre[2] - 0.012, abs=1.5e-3)
    # No systematic offset either (a half-pixel error in cx or cy would show here even when each point passes).
    bias = np.abs(np.mean(offsets, axis=0))
    assert np.all(bias <= 0.2), f"mean projection offset {bias} px"


def test_project_inverts_backproject(camera):
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.2, 1.5, (256, 256)).astype(np.float32)
    pts = backproject_image(depth, camera.K).reshape(-1, 3)
    uv = project(pts, camera.K)
    v, u = np.mgrid[0:256, 0:256]
    np.testing.assert_allclose(uv[:, 0], u.ravel(), atol=1e-6)
    np.testing.assert_allclose(uv[:, 1], v.ravel(), atol=1e-6)


def test_backproject_lifts_sub_pixels_with_a_skewed_K_as_its_inverse_does():
    """Sub-pixel points and a general pinhole K (skew, fx != fy): the same points as K^-1 [u, v, 1] * z."""
    K = np.array([[300.0, 2.5, 161.3], [0.0, 290.0, 118.7], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(1)
    u, v, z = rng.uniform(0, 320, 50), rng.uniform(0, 240, 50), rng.uniform(0.1, 2.0, 50)
    pts = backproject(u, v, z, K)
    assert pts.shape == (50, 3) and pts.dtype == np.float64
    np.testing.assert_allclose(pts, (np.stack([u, v, np.ones(50)], axis=1) @ np.linalg.inv(K).T) * z[:, None],
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(project(pts, K), np.stack([u, v], axis=1), atol=1e-9)


# ------------------------------------------------------------------------------------------------ the robot's view


@pytest.fixture(scope="module", params=("iiwa", "ur3"))
def robot_on_table(request):
    w = SimWorld()
    try:
        w.table_id = w.add_box(TABLE_HALF, TABLE_CENTRE)
        yield w, SimRobot(w, request.param)
    finally:
        w.close()


def test_observation_types_and_camera_mount(robot_on_table):
    world, robot = robot_on_table
    obs = robot.observe()
    assert isinstance(obs, Observation)
    h, w = robot.spec.camera.height, robot.spec.camera.width
    assert obs.rgb.dtype == np.uint8 and obs.rgb.shape == (h, w, 3)
    assert obs.depth.dtype == np.float32 and obs.depth.shape == (h, w)
    assert obs.intrinsics.shape == (3, 3)
    np.testing.assert_array_equal(obs.intrinsics, robot.camera.K)
    # T_tcp_cam is the one in the data file (read here independently of robots.config).
    with open(DATA_DIR / f"{robot.name}.yaml") as f:
        cam = yaml.safe_load(f)["camera"]
    np.testing.assert_allclose(obs.T_tcp_cam, pose_from_xyz_rpy(cam["xyz"], cam["rpy"]), atol=1e-12)
    # The camera frame of the observation is the camera link PyBullet moves with the arm.
    np.testing.assert_allclose(obs.T_world_cam, robot.link_pose(robot.camera_link), atol=1e-6)
    np.testing.assert_allclose(obs.T_world_tcp, robot.link_pose(robot.tcp_link), atol=1e-6)
    q, dq = robot.joint_state()
    np.testing.assert_array_equal(obs.joint_positions, q)
    np.testing.assert_array_equal(obs.joint_velocities, dq)
    assert obs.gripper_opening == pytest.approx(robot.spec.gripper.max_opening, abs=1e-3)


def test_observation_depth_of_the_table_from_home(robot_on_table):
    """End to end: the robot's depth image, back-projected with its own K and pose, lies on the table."""
    world, robot = robot_on_table
    robot.reset(robot.spec.home)
    obs = robot.observe()
    seg = robot.render().segmentation
    table = (seg == world.table_id) & (obs.depth > 0)
    assert table.mean() > 0.5
    pts = _to_world(obs.T_world_cam, backproject_image(obs.depth, obs.intrinsics)[table])
    assert np.abs(pts[:, 2]).max() <= 1e-3


def test_robot_protocol_and_no_privileged_fields(robot_on_table):
    _, robot = robot_on_table
    assert isinstance(robot, Robot)
    obs = robot.observe()
    fields = {f.name for f in dataclasses.fields(obs)}
    assert fields == {"rgb", "depth", "T_world_tcp", "gripper_opening", "joint_positions", "joint_velocities",
                      "intrinsics", "T_tcp_cam", "captured_at"}      # the frame's own timestamp, no ground truth
    for name in ("segmentation", "seg", "mask", "masks", "object_pose", "object_poses", "objects"):
        assert not hasattr(obs, name), name
    assert not any(k in n.lower() for n in dir(obs) for k in ("seg", "mask", "object"))


def test_observation_rejects_bad_images():
    good = dict(depth=np.zeros((4, 5), np.float32), T_world_tcp=np.eye(4), gripper_opening=0.0,
                joint_positions=np.zeros(6), joint_velocities=np.zeros(6), intrinsics=np.eye(3), T_tcp_cam=np.eye(4))
    Observation(rgb=np.zeros((4, 5, 3), np.uint8), **good)
    with pytest.raises(ValueError):
        Observation(rgb=np.zeros((4, 5, 3), np.float32), **good)
    with pytest.raises(ValueError):
        Observation(rgb=np.zeros((5, 4, 3), np.uint8), **good)
    with pytest.raises(ValueError):
        Observation(rgb=np.zeros((4, 5, 3), np.uint8), **{**good, "depth": np.zeros((4, 5), np.float64)})
