"""The real cell's arm code (robots/real/arm.py) on ur-rtde stand-ins that move the PyBullet UR3.

A whole shape-sort episode runs through it; a protective stop mid-move, a lost connection and a goal outside the
workspace box end the running motion with the reason; a frame of a camera 100 ms late is paired with the arm as it
was at its capture; the real ur-rtde library, with no controller listening, fails in one line within the time-out.
"""
import dataclasses
import time

import numpy as np
import pytest
from py_trees.common import Status

from executive.evaluation.episode import EpisodeConfig, run_episode
from executive.testing import bank_for_tests, context_for, plan_for, prepare_node, scene, tick
from robots.errors import CompservoError
from robots.real.cell import load_cell, pose_matrix, pose_vector
from robots.real.standin import standin_robot
from robots.sim.profiles import ColourProfile, load_profile
from robots.sim.tasks import make_env
from executive.nodes.actions import ServoPart

pytestmark = pytest.mark.slow


@pytest.fixture
def ur3_scene():
    env = scene("shape_sort", "ur3", seed=1)
    yield env
    env.close()


def test_pose_vectors_are_ur_s_axis_angle_convention():
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]       # 90 degrees about z
    T[:3, 3] = [0.1, 0.2, 0.3]
    v = pose_vector(T)
    assert np.allclose(v, [0.1, 0.2, 0.3, 0.0, 0.0, np.pi / 2])
    assert np.allclose(pose_matrix(v), T)


def test_a_shape_sort_episode_succeeds_through_the_real_robot_code_path():
    r = run_episode(EpisodeConfig("shape_sort", robot="ur3", bank=bank_for_tests("shape_sort", "ur3", 3), seed=1,
                                  driver="ur-rtde-standin"))
    assert r["success"], r["failure_reason"]


def _moving_servo_part(env):
    robot = standin_robot(env.robot, load_cell("ur3-real"))
    ctx = context_for(env, bank_for_tests("shape_sort", "ur3", 3), robot=robot)
    node = prepare_node(ServoPart, ctx, plan=plan_for(ctx, partition=3))
    t = 0
    while not robot.motion_state().moving:
        assert tick(node, ctx, t) is Status.RUNNING, node.feedback_message
        t += 1
        assert t < 200
    return robot, ctx, node, t


def test_a_protective_stop_mid_move_fails_the_part_with_the_reason(ur3_scene):
    robot, ctx, node, t = _moving_servo_part(ur3_scene)
    robot.control.triggerProtectiveStop()
    assert tick(node, ctx, t) is Status.FAILURE
    failed = [e for e in ctx.events if e["event"] == "part_failed"]
    assert len(failed) == 1 and "protective stop on the UR controller" in failed[0]["reason"]


def test_a_lost_connection_mid_move_fails_the_part_with_the_reason(ur3_scene):
    robot, ctx, node, t = _moving_servo_part(ur3_scene)
    robot.control.disconnect()
    assert tick(node, ctx, t) is Status.FAILURE
    assert "lost the RTDE connection to the UR controller" in node.feedback_message


def test_a_goal_outside_the_workspace_box_moves_nothing_and_says_why(ur3_scene):
    robot = standin_robot(ur3_scene.robot, load_cell("ur3-real"))
    q = robot.joint_state()[0]
    T = robot.tcp_pose()
    T[2, 3] = 0.8
    assert robot.start_move(T)
    state = robot.motion_state()
    assert not state.moving and "outside the workspace box" in state.error
    robot.advance(0.2)
    assert np.allclose(robot.joint_state()[0], q, atol=1e-4)


def test_a_halt_stops_the_controller_move(ur3_scene):
    robot = standin_robot(ur3_scene.robot, load_cell("ur3-real"))
    T = robot.tcp_pose()
    T[0, 3] += 0.08
    assert robot.start_move(T)
    robot.advance(0.2)
    assert robot.motion_state().moving
    robot.stop()
    assert robot.control.calls[-1] == "stopJ" and not robot.motion_state().moving
    robot.advance(0.5)
    assert np.linalg.norm(robot.tcp_pose()[:3, 3] - T[:3, 3]) > 0.01       # stopped short of the goal


@pytest.fixture
def late_scene():
    """The UR3 scene of the ideal world (no noise: frames compare bit for bit) with a colour stream 100 ms late."""
    profile = dataclasses.replace(load_profile("ideal"), colour=ColourProfile(latency_s=(0.1, 0.1)))
    env = make_env("shape_sort", "ur3", realism=profile)
    env.reset(seed=1)
    yield env
    env.close()


def _start_moving(env):
    robot = standin_robot(env.robot, load_cell("ur3-real"))
    goal = robot.tcp_pose()
    goal[0, 3] += 0.05
    assert robot.start_move(goal)
    return robot


def test_an_observe_right_after_a_motion_is_of_a_frame_captured_after_it_ended(late_scene):
    sim = late_scene.robot
    robot = _start_moving(late_scene)
    while robot.motion_state().moving:
        robot.advance(0.05)
    ended = robot.now()
    delivered_now = sim.render().frame.rgb             # what arrives at this moment: captured 100 ms ago, mid-motion
    obs = robot.observe()
    at_rest = sim.render(age_s=0.0).frame.rgb
    # The frame delivered as the motion is seen to end shows the arm still on its way (0.2 mm off here).
    assert np.any(delivered_now != at_rest, axis=-1).mean() > 0.02
    np.testing.assert_array_equal(obs.rgb, at_rest)
    np.testing.assert_array_equal(obs.joint_positions, sim.joint_state()[0])
    captured = robot.camera.frames * robot.camera.period
    assert captured > ended and obs.captured_at == pytest.approx(captured)
    # It waited for that frame's delivery: the latency, and at most one frame period more.
    assert 0.1 <= robot.now() - ended <= 0.1 + robot.camera.period + 2 * sim.world.dt


def test_an_observe_while_moving_pairs_the_frame_with_the_joints_of_its_capture(late_scene):
    sim = late_scene.robot
    truth = []                                          # (time, joints) after every physics tick
    late_scene.world.add_tick_listener(lambda tick: truth.append((sim.now(), sim.joint_state()[0])))
    robot = _start_moving(late_scene)
    robot.advance(0.3)
    assert robot.motion_state().moving
    obs = robot.observe()
    captured = robot.camera.frames * robot.camera.period
    assert robot.now() - captured >= 0.1 and obs.captured_at == pytest.approx(captured)
    times, joints = np.array([t for t, _ in truth]), np.array([q for _, q in truth])
    then = np.array([np.interp(captured, times, joints[:, j]) for j in range(joints.shape[1])])
    np.testing.assert_allclose(obs.joint_positions, then, atol=1e-4)
    np.testing.assert_allclose(obs.T_world_tcp, robot.kin.fk(obs.joint_positions), atol=1e-12)
    assert np.max(np.abs(sim.joint_state()[0] - then)) > 0.01        # the joints now are far from those


def test_the_real_ur_rtde_library_without_a_controller_fails_in_one_line():
    rtde_receive = pytest.importorskip("rtde_receive", reason="ur-rtde is in the `real` extra")
    from robots.real.drivers import connect_arm
    t0 = time.monotonic()
    with pytest.raises(CompservoError, match=r"UR controller at 127.0.0.1: .*(refused|connect)"):
        connect_arm(load_cell("ur3-real").with_host("127.0.0.1"))
    assert time.monotonic() - t0 < 5.0
    assert rtde_receive is not None


def test_run_on_robot_runs_a_tree_on_a_robot_without_a_scene(ur3_scene):
    from executive.runner import run_on_robot
    robot = standin_robot(ur3_scene.robot, load_cell("ur3-real"))
    r = run_on_robot("shape_sort", robot, bank_for_tests("shape_sort", "ur3", 3))
    assert r["tree_status"] == "SUCCESS", r["failure_reason"]
    assert r["robot"] == "ur3-real" and r["ticks"] > 0 and r["robot_seconds"] > 0
    assert [p["event"] for p in r["parts"]] == ["part_done"] * 3
    assert ur3_scene.stages()["success"]               # the scene's own check, which run_on_robot never reads
