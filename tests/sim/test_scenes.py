"""The task scenes: seeding, object placement, config errors, observations, masks and success checks."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pybullet as p
import pytest

from robots.errors import CompservoError
from robots.sim.shapes import get_shape
from robots.sim.experts import tool_down
from robots.sim.scene_config import LID_THICKNESS, PLACE_SPOTS, SORTER_SIZE, SURFACE_SIZE, SceneConfig, yaw_of, yaw_pose
from robots.sim.tasks import make_env

TASKS = ("shape_sort", "pick_and_place")
OBS_KEYS = {"rgb", "depth", "tcp_pose", "gripper_opening", "joint_positions"}


@contextmanager
def _env(task, robot="iiwa", **config):
    env = make_env(task, robot, **config)
    try:
        yield env
    finally:
        env.close()
        assert env.world is None


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _teleport(env, T: np.ndarray) -> None:
    body = env.truth.object_ids[env.truth.target]
    c = env.world.client
    p.resetBasePositionAndOrientation(body, T[:3, 3].tolist(), p.getQuaternionFromEuler([0, 0, yaw_of(T)]),
                                      physicsClientId=c)
    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=c)


# ------------------------------------------------------------------------------------------------ seeding


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_scene_and_image(task):
    with _env(task) as a, _env(task) as b:
        obs_a, info_a = a.reset(seed=5)
        obs_b, info_b = b.reset(seed=5)
        assert info_a["target"] == info_b["target"]
        assert info_a["object_poses"].keys() == info_b["object_poses"].keys()
        for name in info_a["object_poses"]:
            np.testing.assert_array_equal(info_a["object_poses"][name], info_b["object_poses"][name])
        np.testing.assert_array_equal(info_a["T_world_fixture"], info_b["T_world_fixture"])
        np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])
        np.testing.assert_array_equal(obs_a["depth"], obs_b["depth"])
        # Resetting the same env again with the seed rebuilds the same scene.
        obs_c, info_c = a.reset(seed=5)
        np.testing.assert_array_equal(obs_a["rgb"], obs_c["rgb"])
        np.testing.assert_array_equal(info_a["object_poses"][info_a["target"]], info_c["object_poses"][info_c["target"]])


@pytest.mark.parametrize("task", TASKS)
def test_different_seeds_different_scenes(task):
    with _env(task) as env:
        poses, fixtures = [], []
        for seed in (0, 1, 2):
            _, info = env.reset(seed=seed)
            poses.append(info["object_poses"][info["target"]])
            fixtures.append(info["T_world_fixture"])
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.linalg.norm(poses[i][:2, 3] - poses[j][:2, 3]) > 1e-3 or \
                abs(_wrap(yaw_of(poses[i]) - yaw_of(poses[j]))) > 1e-3
            assert not np.allclose(fixtures[i], fixtures[j])


def test_random_target_is_drawn_per_seed_and_reproducible():
    with _env("shape_sort", target_object="random") as env:
        drawn = [env.reset(seed=s)[1]["target"] for s in range(6)]
        again = [env.reset(seed=s)[1]["target"] for s in (0, 1)]
    assert set(drawn) <= {"trapeze", "oval", "semicircle"}
    assert len(set(drawn)) > 1
    assert again == drawn[:2]


# ------------------------------------------------------------------------------------------------ placement


@pytest.mark.parametrize("task", TASKS)
def test_target_yaw_within_the_easy_range_about_the_fixture(task):
    easy = SceneConfig.named_yaw_range("easy")
    assert easy == pytest.approx(np.pi / 6)
    offsets = []
    with _env(task, yaw_range=easy) as env:
        for seed in range(5):
            _, info = env.reset(seed=seed)
            d = _wrap(yaw_of(info["object_poses"][info["target"]]) - yaw_of(info["T_world_fixture"]))
            offsets.append(float(d))
            # Position within the configured range about the robot's object centre.
            xy = info["object_poses"][info["target"]][:2, 3]
            assert np.all(np.abs(xy - env.spec_robot.object_center) <= env.config.position_range + 1e-3)
    offsets = np.abs(offsets)
    assert np.all(offsets <= easy + 1e-3), offsets
    assert offsets.max() > 0.3 * easy, "the yaw is not randomised"


def test_hard_yaw_range_is_wider_than_easy():
    hard = SceneConfig.named_yaw_range("hard")
    assert SceneConfig().yaw_range == hard == pytest.approx(np.pi / 2)
    offsets = []
    with _env("shape_sort", "ur3") as env:
        for seed in range(6):
            _, info = env.reset(seed=seed)
            offsets.append(abs(float(_wrap(yaw_of(info["object_poses"][info["target"]]) -
                                           yaw_of(info["T_world_fixture"])))))
    assert max(offsets) <= hard + 1e-3
    assert max(offsets) > np.pi / 6, "hard yaw range never leaves the easy one"


def test_multi_object_placement_keeps_objects_apart():
    objects = ("trapeze", "oval", "semicircle")
    with _env("pick_and_place", "iiwa", objects=objects, target_object="oval") as env:
        for seed in range(3):
            obs, info = env.reset(seed=seed)
            assert info["target"] == "oval"
            assert set(info["object_poses"]) == set(objects)
            assert len(set(env.truth.object_ids.values())) == 3
            xy = np.array([T[:2, 3] for T in info["object_poses"].values()])
            d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(3, 1)]
            # Placement draws centres >= min_object_distance apart; settling may move them by micrometres.
            assert d.min() >= env.config.min_object_distance - 1e-4, d
            for T in info["object_poses"].values():    # all resting upright on the table
                assert T[2, 2] > 0.999
                assert abs(T[2, 3] - get_shape("oval").height / 2) < 2e-3


# ------------------------------------------------------------------------------------------------ errors


@pytest.mark.parametrize("args, kwargs", [
    (("bogus_task", "iiwa"), {}),
    (("shape_sort", "panda"), {}),
    (("shape_sort", "iiwa"), {"target_object": "star"}),
    (("pick_and_place", "ur3"), {"objects": ("trapeze", "hexagon"), "target_object": "trapeze"}),
    (("pick_and_place", "iiwa"), {"objects": ("trapeze", "semicircle"), "target_object": "oval"}),
    (("shape_sort", "iiwa"), {"yaw_range": 4.0}),
])
def test_bad_scene_config_raises_our_error(args, kwargs):
    with pytest.raises(CompservoError):
        make_env(*args, **kwargs)


def test_unknown_yaw_range_name_raises():
    with pytest.raises(CompservoError, match="medium"):
        SceneConfig.named_yaw_range("medium")


# ------------------------------------------------------------------------------------------------ observations


@pytest.mark.parametrize("task", TASKS)
def test_observations_carry_no_masks_or_object_poses(task):
    with _env(task) as env:
        obs, info = env.reset(seed=0)
        assert set(obs) == OBS_KEYS == set(env.observation_space.spaces)
        for key in obs:
            assert not any(w in key.lower() for w in ("mask", "seg", "object", "fixture"))
        h, w = env.spec_robot.camera.height, env.spec_robot.camera.width
        assert obs["rgb"].shape == (h, w, 3) and obs["rgb"].dtype == np.uint8
        assert obs["depth"].shape == (h, w) and obs["depth"].dtype == np.float32
        # The pose the frame was captured at (the colour latency ago); the arm at rest has not moved since.
        np.testing.assert_allclose(obs["tcp_pose"], env.robot.tcp_pose(), atol=1e-9)
        # (gripper_opening comes as a Python float; gymnasium would warn when casting it, so cast it here.)
        assert env.observation_space.contains({**obs, "gripper_opening": np.asarray(obs["gripper_opening"])})
        # A no-op step keeps the contract and reports the stages in info only.
        obs2, reward, terminated, truncated, info2 = env.step({"tcp_pose": None, "gripper": None})
        assert set(obs2) == OBS_KEYS
        assert reward == 0.0 and terminated is False and truncated is False
        assert "stages" in info2 and info2["moved"] is True


@pytest.mark.parametrize("robot", ("iiwa", "ur3"))
def test_foreground_mask_excludes_the_robot(robot):
    with _env("shape_sort", robot) as env:
        env.reset(seed=1)
        rob = env.robot
        T_obj = env.object_pose()
        h = get_shape(env.truth.target).height
        # Gripper low over the object, fingers half open, so the fingers are in the camera's view.
        goal = tool_down([T_obj[0, 3], T_obj[1, 3], h + 0.025], yaw_of(rob.tcp_pose()))
        res = rob.solve_ik(goal)
        assert res.success
        rob.reset(res.q, opening=0.05)
        seg = rob.render().segmentation
        robot_px = seg == rob.body
        assert robot_px.sum() > 200, "fingers not in view: the test would prove nothing"
        mask = env.foreground_mask(seg, "target_shape")
        assert mask.sum() > 200
        assert not np.any(mask & robot_px)
        assert np.all(seg[mask] == env.truth.object_ids[env.truth.target])
        # The fixture label covers the sorter (lid and walls) and nothing else; look at it from above.
        T_fix = env.truth.T_world_fixture
        over = env.robot.solve_ik(tool_down([T_fix[0, 3], T_fix[1, 3] + 0.045, 0.3], yaw_of(rob.tcp_pose())))
        assert over.success
        rob.reset(over.q)
        seg = rob.render().segmentation
        fixture = env.foreground_mask(seg, "sorter")
        assert fixture.sum() > 1000
        assert set(np.unique(seg[fixture])) <= set(env.truth.fixture_ids)
        assert not np.any(fixture & (seg == rob.body))


# ------------------------------------------------------------------------------------------------ success checks


@pytest.mark.parametrize("robot", ("iiwa", "ur3"))
@pytest.mark.parametrize("target", ("trapeze", "semicircle"))
def test_shape_sort_success_when_inside_the_box_below_the_lid(robot, target):
    with _env("shape_sort", robot, target_object=target) as env:
        _, info = env.reset(seed=2)
        assert info["success"] is False and env.stages()["success"] is False
        h = get_shape(target).height
        T_hole = env.truth.holes[target]
        # Inside the box, resting on the table below the lid (as after a successful insertion).
        T = T_hole.copy()
        T[2, 3] = h / 2 + 5e-4
        assert T[2, 3] + h / 2 < env.truth.lid_top_z - LID_THICKNESS
        _teleport(env, T)
        assert env.stages()["success"] is True
        env.world.step(30)
        assert env.stages()["success"] is True
        assert env.step({"tcp_pose": None, "gripper": None})[1] == 1.0
        # Stuck in the hole, or lying on top of the lid: not through.
        for z in (env.truth.lid_top_z - LID_THICKNESS / 2, env.truth.lid_top_z + h / 2):
            T[2, 3] = z
            _teleport(env, T)
            assert env.stages()["success"] is False, z
        # On the table beside the box, and back where it started.
        side = env.truth.T_world_fixture @ yaw_pose([0.0, SORTER_SIZE[1] / 2 + 0.04, 0.0], 0.0)
        side[2, 3] = h / 2 + 5e-4
        _teleport(env, side)
        env.world.step(10)
        assert env.stages()["success"] is False
        _teleport(env, info["object_poses"][target])
        assert env.stages()["success"] is False


@pytest.mark.parametrize("robot", ("iiwa", "ur3"))
def test_pick_and_place_success_needs_the_shape_on_the_surface_and_the_gripper_open(robot):
    with _env("pick_and_place", robot, target_object="oval") as env:
        _, info = env.reset(seed=3)
        assert env.stages()["success"] is False
        h = get_shape("oval").height
        T = env.truth.T_world_fixture @ yaw_pose([0.02, -0.015, 0.0], 0.4)
        T[2, 3] = env.truth.surface_top_z + h / 2 + 5e-4
        _teleport(env, T)
        env.world.step(40)
        assert env.robot.gripper_opening() > 0.5 * env.spec_robot.gripper.max_opening
        assert env.stages()["success"] is True
        env.robot.close_gripper()
        assert env.robot.gripper_opening() < 0.01
        assert env.stages()["success"] is False
        env.robot.open_gripper()
        assert env.stages()["success"] is True
        # Beside the surface on the table: no success.
        side = env.truth.T_world_fixture @ yaw_pose([SURFACE_SIZE[0] / 2 + 0.04, 0.0, 0.0], 0.0)
        side[2, 3] = h / 2 + 5e-4
        _teleport(env, side)
        env.world.step(20)
        assert env.stages()["success"] is False
        # Hovering well above the surface centre: not resting on it.
        T[2, 3] = env.truth.surface_top_z + h / 2 + 0.05
        _teleport(env, T)
        assert env.stages()["success"] is False


def test_a_scene_of_several_targets_is_done_when_every_one_is():
    env = make_env("shape_sort", "iiwa", objects=("trapeze", "oval"), target_object="all", realism="ideal")
    try:
        env.reset(seed=3)
        assert env.targets == ("trapeze", "oval")
        assert env.stages()["objects"] == {"trapeze": False, "oval": False}
        env.drop_into_hole("trapeze")
        assert env.stages()["objects"] == {"trapeze": True, "oval": False} and env.stages()["success"] is False
        env.drop_into_hole("oval")
        assert env.stages()["success"] is True
    finally:
        env.close()


def test_shapes_put_on_their_spots_are_placed():
    env = make_env("pick_and_place", "iiwa", objects=("trapeze", "oval"), target_object="all", place_spots=True,
                   realism="ideal")
    try:
        env.reset(seed=3)
        env.put_on_spot("trapeze")
        assert env.stages()["objects"] == {"trapeze": True, "oval": False}
        env.put_on_spot("oval")
        assert env.stages()["success"] is True
        local = {n: (np.linalg.inv(env.truth.T_world_fixture) @ env.object_pose(n))[:2, 3] for n in env.targets}
        for n in env.targets:
            assert np.allclose(local[n], PLACE_SPOTS[n], atol=2e-3)
    finally:
        env.close()


def test_more_objects_than_fit_and_repeated_shapes_are_clear_errors():
    env = make_env("shape_sort", "iiwa", objects=("trapeze", "oval", "semicircle"), target_object="all",
                   min_object_distance=0.3, realism="ideal")
    try:
        with pytest.raises(CompservoError, match="3 objects do not fit on the table 30.0 cm apart"):
            env.reset(seed=0)
    finally:
        env.close()
    with pytest.raises(CompservoError, match="each shape can be on the table once"):
        make_env("shape_sort", "iiwa", objects=("oval", "oval"), target_object="all")
    with pytest.raises(CompservoError, match="target_object 'all' needs the objects on the table"):
        make_env("shape_sort", "iiwa", target_object="all")


def test_a_placed_shape_counts_as_let_go_once_out_of_the_fingers_when_there_are_several_targets():
    env = make_env("pick_and_place", "iiwa", objects=("trapeze", "oval"), target_object="all", realism="ideal")
    try:
        env.reset(seed=0)
        spot = env.truth.T_world_fixture @ np.array([*PLACE_SPOTS["trapeze"], 0.0, 1.0])
        h = get_shape("trapeze").height
        quat = p.getQuaternionFromEuler([0.0, 0.0, yaw_of(env.truth.T_world_fixture)])
        p.resetBasePositionAndOrientation(env.truth.object_ids["trapeze"],
                                          [spot[0], spot[1], env.truth.surface_top_z + h / 2 + 1e-4], quat,
                                          physicsClientId=env.world.client)
        env.robot.close_gripper()          # the gripper closed (on the next shape, say): the trapeze is still placed
        env.robot.advance(0.3)
        assert env.stages()["objects"] == {"trapeze": True, "oval": False}
    finally:
        env.close()
