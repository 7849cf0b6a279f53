"""Each behaviour and decorator driven against the simulator, through executive.testing."""
import numpy as np
import pytest
from py_trees.common import Status

from executive.nodes.replanning import ReplanAfterPart
from executive.context import GraphCache
from executive.testing import plan_for, prepare_node, tick, tick_until
from executive.nodes.actions import Gripper, MoveHome, PlanPath, ServoPart
from executive.nodes.ports import PlanProgress
from skills.servoing.tracking import TrackingConfig

pytestmark = pytest.mark.slow


def test_plan_path_writes_a_plan_over_the_three_skills(skill_context):
    node = prepare_node(PlanPath, skill_context)
    assert tick_until(node, Status.SUCCESS, max_ticks=1) == 1
    progress = node.get_last_output("plan")
    assert isinstance(progress, PlanProgress)
    assert [n.part.skills for n in progress.plan.nodes] == [("locate",), ("grasp",), ("insert",)]
    assert progress.layer == 0 and not progress.finished
    assert skill_context.events[-1]["event"] == "plan" and skill_context.events[-1]["why"] == "initial"


def test_plan_path_fails_with_the_reason_when_no_part_has_the_skill(skill_context):
    # A shape-sort bank asked for the pick-and-place skill sequence: no part is labelled "place".
    skill_context.make_graph = GraphCache(skill_context.demos, skill_context.make_graph.bank_dir, "pick_and_place")
    node = prepare_node(PlanPath, skill_context)
    node.tick_once()
    assert node.status is Status.FAILURE
    assert "no part in the bank carries the skill(s) place" in node.feedback_message


def test_random_selection_follows_one_whole_demo(skill_context):
    progress = plan_for(skill_context, partition=3, selection="random")
    assert len({n.demo_id for n in progress.plan.nodes}) == 1
    assert [n.part.index for n in progress.plan.nodes] == [0, 1, 2]


def test_servo_part_converges_on_the_locate_part(skill_context, sim_env):
    progress = plan_for(skill_context, partition=3)
    node = prepare_node(ServoPart, skill_context, plan=progress)
    ticks = tick_until(node, Status.SUCCESS, max_ticks=400, ctx=skill_context)
    assert ticks > 10                      # motions run across ticks, not the whole part at once
    assert progress.layer == 1 and progress.completed == [progress.plan.nodes[0].key]
    # The live camera now sees the shape where the demo saw it at the part's last keyframe (locate_high).
    node_ = progress.plan.nodes[0]
    kf = skill_context.demos[node_.demo_id].keyframes[node_.part.end]
    obs = sim_env.robot.observe()
    p_cam = np.linalg.inv(obs.T_world_cam) @ sim_env.object_pose()[:, 3]
    u, v = (obs.intrinsics @ p_cam[:3])[:2] / p_cam[2]
    ys, xs = np.nonzero(kf.mask)
    assert np.hypot(u - xs.mean(), v - ys.mean()) < 8.0


def test_servo_part_reports_a_feed_forward_it_could_not_reach(skill_context, sim_env, monkeypatch):
    start_move, refused = sim_env.robot.start_move, []

    def refuse_the_first(T_world_tcp, linear=False):      # the dead-reckoned move to locate_high: an IK failure
        if not refused:
            refused.append(T_world_tcp)
            return False
        return start_move(T_world_tcp, linear=linear)

    monkeypatch.setattr(sim_env.robot, "start_move", refuse_the_first)
    progress = plan_for(skill_context, partition=3)
    node = prepare_node(ServoPart, skill_context, plan=progress)
    tick_until(node, Status.SUCCESS, max_ticks=400, ctx=skill_context)
    assert refused and skill_context.events[-1]["event"] == "part_done"
    assert skill_context.events[-1]["unreachable_feed_forward"] == ["locate_high"]


def test_replan_after_part_replans_the_remaining_skills_after_success(skill_context):
    progress = plan_for(skill_context, partition=3)
    servo = prepare_node(ServoPart, skill_context, plan=progress)
    node = prepare_node(ReplanAfterPart, skill_context, child=servo, plan=progress, retries=2)
    for t in range(600):
        tick(node, skill_context, t)
        if progress.layer == 1:
            break
    assert node.status is Status.RUNNING
    replans = [e for e in skill_context.events if e["event"] == "replan"]
    assert len(replans) == 1 and replans[0]["layer"] == 1 and "done" in replans[0]["why"]
    assert progress.start_layer == 1
    assert [n.part.skills for n in progress.plan.nodes] == [("grasp",), ("insert",)]


def test_replan_after_part_retries_without_the_failed_part_then_fails(skill_context):
    # An impossible threshold and a one-iteration budget: every part fails at its first servo keyframe.
    skill_context.tracking = TrackingConfig(threshold=1e-9, budget=1, grow_after=100)
    progress = plan_for(skill_context, partition=3)
    first = progress.current.key
    servo = prepare_node(ServoPart, skill_context, plan=progress)
    node = prepare_node(ReplanAfterPart, skill_context, child=servo, plan=progress, retries=1)
    for t in range(300):
        if tick(node, skill_context, t) is Status.FAILURE:
            break
    assert node.status is Status.FAILURE
    assert "after 1 retries" in node.feedback_message
    events = [e["event"] for e in skill_context.events]
    assert events.count("part_failed") == 2 and events.count("replan") == 1
    retry = next(e for e in skill_context.events if e["event"] == "replan")
    assert "failed (retry 1 of 1)" in retry["why"]
    assert first in progress.failed and retry["parts"][0]["demo_id"] + "/0" != first


def test_replan_after_part_over_a_finished_plan_fails_with_the_childs_reason(skill_context):
    """Ticked again after the plan's last part (a Repeat around it, say): FAILURE naming why, not an exception."""
    progress = plan_for(skill_context, partition=3)
    progress.layer = progress.n_layers
    servo = prepare_node(ServoPart, skill_context, plan=progress)
    node = prepare_node(ReplanAfterPart, skill_context, child=servo, plan=progress, retries=2)
    assert tick(node, skill_context, 0) is Status.FAILURE
    assert node.feedback_message == "part failed: the plan has no part left to servo"


def test_a_grasp_that_closes_on_nothing_fails_its_part_and_is_retried(skill_context, sim_env):
    progress = plan_for(skill_context, partition=3)
    servo = prepare_node(ServoPart, skill_context, plan=progress)
    node = prepare_node(ReplanAfterPart, skill_context, child=servo, plan=progress, retries=1)
    events, pushed = skill_context.events, False
    for t in range(1500):
        if tick(node, skill_context, t) in (Status.SUCCESS, Status.FAILURE):
            break
        if progress.layer == 0:
            part_start = skill_context.robot.tcp_pose()      # where the grasp part (layer 1) will begin
        if not pushed and progress.layer == 1 and "gripper_close" in servo.feedback_message:
            sim_env.push_object(0.0, 0.12)       # the shape leaves the open fingers before they close
            pushed = True
        if any(e["event"] == "replan" and "failed" in e["why"] for e in events):
            break
    assert pushed
    failed = [e for e in events if e["event"] == "part_failed"]
    assert len(failed) == 1 and failed[0]["skills"] == ["grasp"] and failed[0]["keyframe"] == "gripper_close"
    assert failed[0]["reason"] == "keyframe gripper_close: the fingers closed on nothing"
    assert failed[0]["part"] in progress.failed and progress.layer == 1
    retry = next(e for e in events if e["event"] == "replan" and "failed" in e["why"])
    assert retry["why"] == f"part {failed[0]['part']} failed (retry 1 of 1)" and node.status is Status.RUNNING
    assert failed[0]["part"] not in [n.key for n in progress.plan.nodes]
    # The retry is planned from where the failed part began (the closed fingers left the camera at the table).
    back = [e for e in events if e["event"] == "back_off"]
    assert len(back) == 1 and back[0]["part"] == failed[0]["part"] and not back[0]["error"]
    assert events.index(back[0]) < events.index(retry)
    np.testing.assert_allclose(skill_context.robot.tcp_pose()[:3, 3], part_start[:3, 3], atol=2e-3)


def test_replan_after_part_restarts_from_home_once_when_a_part_fails_empty_handed(skill_context, sim_env):
    progress = plan_for(skill_context, partition=3)
    servo = prepare_node(ServoPart, skill_context, plan=progress)
    node = prepare_node(ReplanAfterPart, skill_context, child=servo, plan=progress, retries=0,
                        restart_from_home=True)
    for t in range(600):                         # the locate part succeeds; the robot is above the shape
        tick(node, skill_context, t)
        if progress.layer == 1:
            break
    assert progress.layer == 1
    # From here every part fails at its first servo keyframe (impossible threshold, one iteration).
    skill_context.tracking = TrackingConfig(threshold=1e-9, budget=1, grow_after=100)
    restarted_at = None
    for t in range(600, 1200):
        tick(node, skill_context, t)
        if restarted_at is None and any("restarted from home" in e.get("why", "") for e in skill_context.events):
            restarted_at = t
            assert progress.layer == 0 and progress.completed == [] and progress.start_layer == 0
            assert np.allclose(sim_env.robot.joint_state()[0], sim_env.robot.spec.home, atol=1e-2)
        if node.status is Status.FAILURE:
            break
    assert restarted_at is not None and node.status is Status.FAILURE     # once only: the next failure ends it
    assert "after 0 retries" in node.feedback_message
    assert [e["event"] for e in skill_context.events].count("home") == 1


def test_gripper_and_move_home_run_across_ticks(skill_context, sim_env):
    close = prepare_node(Gripper, skill_context, action="close")
    assert tick_until(close, Status.SUCCESS, max_ticks=40, ctx=skill_context) > 1     # RUNNING while it closes
    assert sim_env.robot.gripper_opening() < 0.005
    assert skill_context.events[-1] == {"tick": skill_context.tick, "event": "gripper", "node": "Gripper",
                                        "action": "close"}
    T_home = sim_env.robot.tcp_pose()
    sim_env.robot.move_to(T_home @ np.array([[1, 0, 0, 0.05], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    home = prepare_node(MoveHome, skill_context)
    assert tick_until(home, Status.SUCCESS, max_ticks=100, ctx=skill_context) > 1
    assert np.linalg.norm(sim_env.robot.tcp_pose()[:3, 3] - T_home[:3, 3]) < 1e-3
    assert not sim_env.robot.motion_state().moving


def test_gripper_rejects_an_unknown_action(skill_context):
    from robots.errors import CompservoError
    node = prepare_node(Gripper, skill_context, action="squeeze")
    with pytest.raises(CompservoError, match="action must be 'open' or 'close', got 'squeeze'"):
        node.tick_once()


def test_replanning_plans_as_the_first_plan_did_goal_and_combiner(skill_context):
    import dataclasses
    goal = skill_context.live_frame()                      # any frame serves as a goal here
    ctx = dataclasses.replace(skill_context, goal=goal, events=[])
    node = prepare_node(PlanPath, ctx, use_goal=False, combiner="inverted_sum")
    assert tick_until(node, Status.SUCCESS, max_ticks=1) == 1
    progress = node.get_last_output("plan")
    assert progress.plan.combiner == "inverted_sum" and progress.plan.goal_score is None
    assert progress.use_goal is False and progress.combiner == "inverted_sum"
    # The replan after the first part keeps both (it used to plan towards the goal with the product, always).
    replan = prepare_node(ReplanAfterPart, ctx, child=prepare_node(ServoPart, ctx, plan=progress), plan=progress)
    progress.completed.append(progress.current.key)
    progress.layer = 1
    assert replan._replan(progress, "part done") is Status.RUNNING
    assert progress.plan.combiner == "inverted_sum" and progress.plan.goal_score is None
    with_goal = plan_for(ctx, partition=3)                 # the default plans towards the goal with the product
    assert with_goal.plan.combiner == "product" and with_goal.plan.goal_score is not None
