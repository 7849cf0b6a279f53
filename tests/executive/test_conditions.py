"""The condition nodes on the simulator: each answers both ways in one tick and never moves the robot."""
import re

import numpy as np
import pytest
from py_trees.common import Status

from executive.testing import prepare_node
from robots.errors import CompservoError
from robots.sim.experts import ScriptedExpert
from executive.nodes.conditions import GoalReached, IsHolding

pytestmark = pytest.mark.slow


def _still(robot):
    """The arm's joint positions (a condition must leave them as they are)."""
    return robot.joint_state()[0].copy()


def test_is_holding_fails_open_and_closed_on_nothing_and_succeeds_on_a_grasped_shape(skill_context, sim_env):
    robot = sim_env.robot
    node = prepare_node(IsHolding, skill_context)
    node.tick_once()
    assert node.status is Status.FAILURE and "opening" in node.feedback_message            # open
    robot.close_gripper()
    node.tick_once()
    assert node.status is Status.FAILURE                                                    # closed on nothing
    robot.open_gripper()
    for wp in ScriptedExpert(sim_env).waypoints():                                          # the expert grasps
        sim_env.step(wp.action())
        if wp.name == "lift":
            break
    q = _still(robot)
    node.tick_once()
    assert node.status is Status.SUCCESS, node.feedback_message
    assert np.array_equal(_still(robot), q) and not robot.motion_state().moving


@pytest.mark.parametrize("similarity, threshold", [("keypoints", 0.14), ("objects", 0.28)])
def test_goal_reached_sees_the_shape_on_the_table_and_not_once_it_is_sorted(skill_context, sim_env, similarity,
                                                                             threshold):
    robot = sim_env.robot
    node = prepare_node(GoalReached, skill_context, goal="bank:trapeze:start", similarity=similarity,
                        threshold=threshold)
    q = _still(robot)
    node.tick_once()
    on_table = node.get_last_output("score")
    assert node.status is Status.SUCCESS, node.feedback_message
    assert np.array_equal(_still(robot), q) and not robot.motion_state().moving
    sim_env.drop_into_hole("trapeze")
    node.tick_once()
    assert node.status is Status.FAILURE, node.feedback_message
    assert node.get_last_output("score") < on_table
    assert "bank:trapeze:start: score" in node.feedback_message


@pytest.mark.parametrize("goal, message", [
    ("bank:semicircle", "the bank has no demo of 'semicircle' (its shapes: trapeze)"),
    ("bank:trapeze:nowhere", "the demos have no keyframe 'nowhere'"),
    ("nowhere", "goal 'nowhere' names no goal file and is not bank:SHAPE[:KEYFRAME]"),
    ("missing.png", "goal image missing.png not found"),
    ("", "no goal (set its goal port, or give the episode one)"),
])
def test_a_goal_that_names_nothing_is_one_clear_error(skill_context, goal, message):
    node = prepare_node(GoalReached, skill_context, goal=goal)
    with pytest.raises(CompservoError, match=re.escape(message)):
        node.tick_once()
