"""The scripted expert solves both tasks with both robots on the hard (default) yaw range."""

from __future__ import annotations

import numpy as np
import pytest

from robots.sim.experts import run_expert
from robots.sim.scenes import SceneConfig, make_env

SEEDS = (0, 1, 2)
EXPECTED = {
    "shape_sort": ["start", "locate_high", "pre_grasp", "grasp", "gripper_close", "lift", "over_target", "insert",
                   "gripper_open", "retreat"],
    "pick_and_place": ["start", "locate_high", "pre_grasp", "grasp", "gripper_close", "lift", "over_target", "place",
                       "gripper_open", "retreat"],
}


@pytest.mark.slow
@pytest.mark.parametrize("robot", ("iiwa", "ur3"))
@pytest.mark.parametrize("task", ("shape_sort", "pick_and_place"))
def test_expert_succeeds_on_hard_yaw(task, robot):
    env = make_env(task, robot)
    try:
        assert env.config.yaw_range == SceneConfig.named_yaw_range("hard")
        for seed in SEEDS:
            _, info0 = env.reset(seed=seed)
            assert info0["success"] is False
            start = info0["object_poses"][info0["target"]]
            seen: dict[str, dict] = {}
            info = run_expert(env, on_waypoint=lambda wp, inf: seen.__setitem__(wp.name, inf["stages"]))
            assert info["success"] is True, f"{task}/{robot} seed {seed}: failed at {info.get('failed_at')}"
            assert info["failed_at"] is None
            assert "stages" in info and info["stages"]["success"] is True
            assert set(info["stages"]) >= {"grasped", "success"}
            assert list(seen) == EXPECTED[task]
            # The object really was carried: grasped and lifted after the lift waypoint, not pushed over.
            assert seen["lift"]["grasped"] is True, f"{task}/{robot} seed {seed}: not holding the object after lift"
            assert seen["grasp"]["success"] is False
            end = info["object_poses"][info["target"]]
            assert np.linalg.norm(end[:2, 3] - start[:2, 3]) > 0.1
            # The gripper ends open and released.
            assert env.robot.gripper_opening() > 0.5 * env.spec_robot.gripper.max_opening
    finally:
        env.close()
