"""`compservo run` and `compservo tree`: a full episode, and every bad input as one line with exit status 2."""
import json
import subprocess
import sys

import numpy as np
import pytest

from executive.cli import main


def _tail(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.slow
def test_run_prints_the_episode_as_json(small_bank, capsys):
    assert main(["run", "trees/shape_sort.xml", "--robot", "iiwa", "--bank", str(small_bank), "--seed", "0",
                 "--json"]) == 0
    r = _tail(capsys)
    assert r["success"] and r["inputs"] == {"partition": "3", "similarity": "fs", "combiner": "product"}
    assert set(r["stages"]) == {"position", "grasp", "orientation", "success"}


@pytest.mark.slow
def test_run_overrides_partition_and_shows_the_tree(small_bank, capsys):
    assert main(["run", "shape_sort", "--bank", str(small_bank), "--seed", "0", "--partition", "1",
                 "--show-tree"]) == 0
    out, err = capsys.readouterr()
    assert "SUCCESS: shape_sort on the iiwa" in out and "[locate+grasp+insert] done" in out
    assert "--- tick 1\n{-} shape_sort.steps [*]" in err and "plan_path [✓]" in err


def test_tree_verb_prints_and_renders(tmp_path, capsys):
    out = tmp_path / "tree.svg"
    assert main(["tree", "pick_and_place", "--render", str(out), "--json"]) == 0
    payload = _tail(capsys)
    assert payload["inputs"]["task"] == "pick_and_place" and out.stat().st_size > 500
    assert {n["type"] for n in payload["nodes"]} >= {"PlanPath", "ReplanAfterPart", "ServoPart"}
    assert main(["tree", "flowcontrol", "--ascii"]) == 0
    assert "servo_part" in capsys.readouterr().out


def _bad(tmp_path, small_bank):
    malformed = tmp_path / "malformed.xml"
    malformed.write_text("<root><BehaviorTree ID='T'>")
    unknown = tmp_path / "unknown.xml"
    call = '<BehaviorTree ID="Main"><SubTree ID="T" task="shape_sort"/></BehaviorTree><BehaviorTree ID="T">'
    unknown.write_text(f'<root BTCPP_format="4">{call}<Sequence><Levitate/></Sequence></BehaviorTree></root>')
    noport = tmp_path / "noport.xml"
    noport.write_text(f'<root BTCPP_format="4">{call}<Sequence><ServoPart name="servo"/></Sequence></BehaviorTree></root>')
    goal = tmp_path / "goal.png"
    goal.write_bytes(b"not a png")
    nan_goal = tmp_path / "nan_goal.npz"
    np.savez(nan_goal, rgb=np.zeros((256, 256, 3), np.uint8), depth=np.full((256, 256), np.nan, np.float32))
    nogoal = tmp_path / "nogoal.xml"
    nogoal.write_text(f'<root BTCPP_format="4">{call}<Sequence><PlanPath goal="somewhere" plan="{{plan}}"/>'
                      f'</Sequence></BehaviorTree></root>')
    condition = tmp_path / "condition.xml"
    condition.write_text(f'<root BTCPP_format="4">{call}<Sequence><GoalReached name="done"/></Sequence>'
                         f'</BehaviorTree></root>')
    script = tmp_path / "script.xml"
    script.write_text(f'<root BTCPP_format="4">{call}<Sequence><Script code="a:=1"/></Sequence></BehaviorTree></root>')
    return [
        (["run", str(tmp_path / "missing.xml")], "missing.xml not found"),
        (["run", str(malformed)], "malformed XML"),
        (["run", str(unknown)], "<Levitate> 'Levitate': unknown node"),
        (["run", str(noport)], "<ServoPart> 'servo': missing port 'plan'"),
        (["run", "shape_sort", "--robot", "panda"], "unknown robot 'panda'"),
        (["run", "pick_and_place", "--bank", str(small_bank)], "is a shape_sort bank but the tree's task is pick_and_place"),
        (["run", "shape_sort", "--bank", str(small_bank), "--goal", str(goal)], "is not a readable image"),
        (["run", "shape_sort", "--fault", "shake:1"], "bad fault 'shake:1'"),
        (["run", "shape_sort", "--bank", str(small_bank), "--seed", "-5"], "a scene seed is a non-negative integer"),
        (["run", "shape_sort", "--bank", str(small_bank), "--goal", str(nan_goal)],
         "65536 depth values are NaN, infinite or negative"),
        (["run", str(script), "--bank", str(small_bank)], "unsupported BehaviorTree.CPP feature: the Script node"),
        (["tree", str(unknown)], "unknown node"),
        (["run", str(nogoal), "--bank", str(small_bank)], "goal 'somewhere' names no goal file and is not bank:SHAPE"),
        (["run", str(condition), "--bank", str(small_bank)], "<GoalReached> 'done': missing port 'goal'"),
        (["run", "sort_all", "--objects", "trapeze,oval,oval"], "each shape can be on the table once"),
        (["run", "sort_all", "--objects", "trapeze,star"], "star"),
        (["eval", "--task", "shape_sort", "--out", str(tmp_path / "e"), "--objects", "trapeze,oval", "--demos", "2,3"],
         "with --objects, --demos is one number"),
    ]


def test_bad_inputs_are_one_line_with_exit_2(tmp_path, small_bank, capsys):
    for argv, message in _bad(tmp_path, small_bank):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("compservo: error:") and message in err[0], (argv, err)


def test_the_console_script_exits_2_without_a_traceback(tmp_path):
    p = subprocess.run([sys.executable, "-m", "executive.cli", "run", str(tmp_path / "none.xml")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and "none.xml not found" in p.stderr
