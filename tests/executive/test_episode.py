"""Whole episodes: the result's fields, reproducibility, a tree written here from the shipped nodes, faults."""
import json

import numpy as np
import pytest

from executive.evaluation.episode import EpisodeConfig, run_episode, without_wall_times
from executive.evaluation.faults import FaultyCamera, parse_fault
from robots.errors import CompservoError

pytestmark = pytest.mark.slow


def test_shape_sort_episode_succeeds_and_reports_every_plan_and_part(small_bank):
    r = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=0))
    assert r["success"] and r["tree_status"] == "SUCCESS" and r["failure_reason"] == ""
    assert r["stages"] == {"position": True, "grasp": True, "orientation": True, "success": True}
    assert [p["why"] for p in r["plans"]][0] == "initial" and len(r["plans"]) == 3   # initial + after parts 1, 2
    assert [p["event"] for p in r["parts"]] == ["part_done"] * 3
    assert [p["skills"] for p in r["parts"]] == [["locate"], ["grasp"], ["insert"]]
    assert r["ticks"] > 3 and r["sim_seconds"] > 1.0 and r["wall_seconds"] > 0
    json.dumps(r, allow_nan=False)                          # strict JSON as it is


def test_same_seed_twice_gives_the_same_result_apart_from_wall_times(small_bank):
    a = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=3))
    b = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=3))
    assert without_wall_times(a) == without_wall_times(b)


def test_a_tree_written_here_from_shipped_nodes_runs(small_bank, tmp_path):
    # Home first, then a 2-P plan followed with replanning, then release and home again.
    tree = tmp_path / "sort_then_home.xml"
    tree.write_text('''<root BTCPP_format="4" main_tree_to_execute="Main">
      <BehaviorTree ID="Main"><SubTree ID="SortThenHome" task="shape_sort" partition="2"/></BehaviorTree>
      <BehaviorTree ID="SortThenHome">
        <Sequence name="sort_then_home">
          <MoveHome name="home_first"/>
          <PlanPath name="plan" partition="{partition}" similarity="keypoints" plan="{plan}"/>
          <ReplanAfterPart name="parts" retries="1" plan="{plan}"><ServoPart name="servo" plan="{plan}"/></ReplanAfterPart>
          <Gripper name="release" action="open"/>
          <MoveHome name="home_last"/>
        </Sequence>
      </BehaviorTree></root>''')
    r = run_episode(EpisodeConfig(tree, bank=small_bank, seed=1))
    assert r["success"], r["failure_reason"]
    assert [e["event"] for e in r["events"]] == ["home", "gripper", "home"]
    assert [p["skills"] for p in r["parts"]] == [["locate", "grasp"], ["insert"]]


def test_flowcontrol_follows_one_random_demo_and_its_result_is_strict_json(small_bank):
    r = run_episode(EpisodeConfig("flowcontrol", bank=small_bank, seed=2))
    assert len(r["plans"]) == 1 and r["plans"][0]["cost"] is None and r["plans"][0]["combiner"] == "random"
    assert len({p["demo_id"] for p in r["plans"][0]["parts"]}) == 1
    json.dumps(r, allow_nan=False)


def test_the_tick_budget_of_the_episode_ends_it(small_bank):
    r = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=0, max_ticks=3))
    assert not r["success"] and r["ticks"] == 3
    assert r["failure_reason"] == "episode tick budget of 3 spent"


def test_a_push_is_applied_at_its_time_and_logged(small_bank):
    # 0.1 s into the episode is the third tick at the 20 Hz control rate.
    r = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=0, max_ticks=4,
                                  faults=[parse_fault("push@0.1:0.03,-0.02,10")]))
    assert [e for e in r["events"] if e["event"] == "fault"] == [{"tick": 2, "event": "fault",
                                                                  "fault": "push@0.1:0.03,-0.02,10"}]
    assert r["faults"] == ["push@0.1:0.03,-0.02,10"]
    assert r["ticks"] == 4 and r["sim_seconds"] >= 4 * 0.05


def test_a_push_after_a_part_comes_once_that_part_is_done(small_bank):
    r = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=0, max_ticks=400,
                                  faults=[parse_fault("push@part1:0.02,0.0")]))
    done = [e["tick"] for e in r["parts"] if e["event"] == "part_done"]
    push = [e for e in r["events"] if e["event"] == "fault"]
    assert done and push == [{"tick": done[0] + 1, "event": "fault", "fault": "push@part1:0.02,0"}]


def test_wrong_task_bank_and_bad_goal_size_are_clear_errors(small_bank):
    with pytest.raises(CompservoError, match="is a shape_sort bank but the tree's task is pick_and_place"):
        run_episode(EpisodeConfig("pick_and_place", bank=small_bank))
    from robots.camera import CameraFrame
    goal = CameraFrame(np.zeros((48, 64, 3), np.uint8), None, None)
    with pytest.raises(CompservoError, match="goal image is 64x48 but the bank's frames are 256x256"):
        run_episode(EpisodeConfig("shape_sort", bank=small_bank, goal=goal))


def test_faulty_camera_drops_frames_and_punches_depth_holes(sim_env):
    cam = FaultyCamera(sim_env.robot, [parse_fault("drop:1"), parse_fault("holes:1,10")], seed=0)
    first = cam.observe()
    assert (first.depth == 0).sum() > 200 and cam.holed == 1
    again = cam.observe()                                    # every later frame is "lost": the previous one again
    assert again is first and cam.dropped == 1
    assert cam.tcp_pose().shape == (4, 4)                   # everything else passes through


def test_push_moves_the_target_shape_on_the_table(sim_env):
    before = sim_env.object_pose()
    sim_env.push_object(0.03, -0.02, np.deg2rad(10))
    after = sim_env.object_pose()
    assert np.allclose(after[:2, 3] - before[:2, 3], [0.03, -0.02], atol=2e-3)
    assert abs(after[2, 3] - before[2, 3]) < 2e-3              # settled back onto the table


@pytest.mark.parametrize("text", ["push@x:1,2", "push@3:1", "push@part0:1,2", "push@partx:1,2", "drop:2",
                                  "holes:0.5,-1", "wobble:1"])
def test_bad_fault_specs_are_rejected(text):
    with pytest.raises(CompservoError, match="bad fault"):
        parse_fault(text)


def test_a_bank_recorded_under_another_robot_setup_is_refused(small_bank, tmp_path):
    import shutil

    from executive.context import open_bank
    from robots.config import load_robot_spec
    from skills.memory import Bank
    info = Bank.open(small_bank).info()
    assert info["robot_setup"] == {"iiwa": load_robot_spec("iiwa").view_fingerprint()}   # recorded with the bank
    assert len(open_bank(small_bank, "shape_sort", "iiwa")) == 3
    stale = tmp_path / "stale"
    shutil.copytree(small_bank, stale)
    Bank.open(stale).write_info(robot_setup={"iiwa": "0123456789ab"})   # as if the home pose had moved since
    with pytest.raises(CompservoError, match="recorded with another iiwa setup .* record it again"):
        open_bank(stale, "shape_sort", "iiwa")


def test_a_bank_recorded_under_another_realism_profile_is_refused_with_how_to_fix_it(small_bank, tmp_path):
    import json
    import shutil

    from executive.evaluation.banks import open_bank_in_world
    from robots.sim.profiles import bank_realism, load_profile
    from skills.memory import Bank
    from skills.memory.bank import INFO_FILE
    assert Bank.open(small_bank).info()["realism"] == bank_realism(load_profile("realistic"))
    assert len(open_bank_in_world(small_bank, "shape_sort", "iiwa", "realistic")) == 3
    with pytest.raises(CompservoError, match="recorded under realism profile 'realistic' but the episode runs under "
                                             "'ideal'; pass --realism realistic, or record a bank"):
        open_bank_in_world(small_bank, "shape_sort", "iiwa", "ideal")
    old = tmp_path / "old"                       # a bank from before the profiles: recorded in the ideal world
    shutil.copytree(small_bank, old)
    info = Bank.open(old).info()
    info.pop("realism")
    (old / INFO_FILE).write_text(json.dumps(info))
    assert len(open_bank_in_world(old, "shape_sort", "iiwa", "ideal")) == 3
    with pytest.raises(CompservoError, match="'ideal' but the episode runs under 'realistic'"):
        open_bank_in_world(old, "shape_sort", "iiwa", "realistic")


def test_a_video_shows_every_tick_and_leaves_the_episode_unchanged(small_bank, tmp_path):
    import av
    plain = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=1))
    filmed = run_episode(EpisodeConfig("shape_sort", bank=small_bank, seed=1, video=tmp_path / "ep.mp4"))
    assert filmed["video_frames"] == filmed["ticks"]
    with av.open(filmed.pop("video")) as container:
        stream = container.streams.video[0]
        frames = list(container.decode(stream))
    assert len(frames) == filmed.pop("video_frames") and (stream.width, stream.height) == (768, 480)
    assert without_wall_times(filmed) == without_wall_times(plain)


def test_a_btcpp_timeout_counts_simulated_time(small_bank, tmp_path):
    tree = tmp_path / "timeout.xml"
    tree.write_text('''<root BTCPP_format="4" main_tree_to_execute="Main">
      <BehaviorTree ID="Main"><SubTree ID="T" task="shape_sort" partition="3"/></BehaviorTree>
      <BehaviorTree ID="T">
        <Sequence name="steps">
          <PlanPath name="plan" partition="{partition}" plan="{plan}"/>
          <Timeout name="limit" msec="400">
            <FollowPlan name="follow" plan="{plan}"><ServoPart name="servo" plan="{plan}"/></FollowPlan>
          </Timeout>
        </Sequence>
      </BehaviorTree></root>''')
    r = run_episode(EpisodeConfig(tree, bank=small_bank, seed=1))
    assert not r["success"] and "timed out after 400 ms" in r["failure_reason"]
    assert 0.4 <= r["sim_seconds"] < 5.0 and r["ticks"] < 20
