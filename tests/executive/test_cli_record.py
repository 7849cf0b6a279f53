"""The recorder and the CLI verbs record / bank info / bank validate / expert, end to end on the simulator."""
import json

import numpy as np
import pytest

from executive.cli import main
from skills.memory import Bank, partition

KEYFRAMES = ["start", "locate_high", "pre_grasp", "grasp", "gripper_close", "lift", "over_target", "insert",
             "gripper_open", "retreat"]


def _json_tail(capsys) -> dict:
    out = capsys.readouterr().out.strip().splitlines()
    return json.loads(out[-1])


@pytest.fixture(scope="module")
def recorded_bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("bank") / "ss"
    assert main(["record", "shape_sort", "--robot", "iiwa", "--demos", "2", "--seed", "5", "--out", str(out),
                 "--json"]) == 0
    return out


@pytest.mark.slow
def test_record_writes_valid_small_demos(recorded_bank, capsys):
    bank = Bank.open(recorded_bank)
    assert bank.ids == ["demo_0000", "demo_0001"]
    demo = bank.load("demo_0000")
    assert [k.name for k in demo.keyframes] == KEYFRAMES
    assert demo.robot == "iiwa" and demo.task == "shape_sort" and demo.seed == 5
    # Frames at the control rate: TCP poses follow the recorded joint states.
    assert demo.control_rate_hz == pytest.approx(10.0)
    assert demo.num_frames > 40
    for kf in demo.keyframes:
        if kf.kind == "servo":
            assert kf.mask.sum() > 200, kf.name
    # Masks: the shape until grasped, the sorter after.
    assert demo.keyframes[1].mask_label == "target_shape"
    assert demo.keyframes[6].mask_label == "sorter"
    # Relative motions chain up to the recorded keyframe poses.
    T = demo.tcp_poses[demo.keyframes[0].frame]
    for kf in demo.keyframes[1:]:
        T = T @ kf.rel_motion
        np.testing.assert_allclose(T, demo.tcp_poses[kf.frame], atol=1e-9)
    assert [len(partition(demo, "demo_0000", p)) for p in (1, 2, 3)] == [1, 2, 3]
    for demo_id in bank.ids:
        assert bank.path(demo_id).stat().st_size <= 2_000_000


@pytest.mark.slow
def test_bank_info_and_validate(recorded_bank, capsys):
    capsys.readouterr()
    assert main(["bank", "info", str(recorded_bank), "--json"]) == 0
    info = _json_tail(capsys)
    assert info["demos"] == 2 and info["parts_per_partition"] == {"1": 2, "2": 4, "3": 6}
    assert info["recorded"] == 2 and info["attempted"] >= 2
    assert main(["bank", "validate", str(recorded_bank), "--json"]) == 0
    assert _json_tail(capsys)["valid"] == 2


@pytest.mark.slow
def test_validate_names_a_corrupt_file(recorded_bank, tmp_path, capsys):
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(recorded_bank, bad)
    f = bad / "demo_0001.h5"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    assert main(["bank", "validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "demo_0001.h5" in err[0]


def test_record_refuses_to_mix_into_an_existing_bank(recorded_bank, capsys):
    assert main(["record", "shape_sort", "--demos", "1", "--out", str(recorded_bank)]) == 2
    assert "--append" in capsys.readouterr().err


@pytest.mark.parametrize("argv, needle", [
    (["record", "stack_blocks", "--demos", "1"], "unknown task 'stack_blocks'"),
    (["record", "shape_sort", "--robot", "ur5", "--demos", "1"], "unknown robot 'ur5'"),
    (["expert", "shape_sort", "--episodes", "0"], "--episodes must be at least 1"),
    (["bank", "info", "/nonexistent/bank"], "does not exist"),
])
def test_user_errors_exit_2_with_one_line(argv, needle, capsys, tmp_path):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


@pytest.mark.slow
def test_expert_verb_reports_success_rate(capsys):
    assert main(["expert", "pick_and_place", "--robot", "ur3", "--episodes", "2", "--seed", "3", "--json"]) == 0
    res = _json_tail(capsys)
    assert res["episodes"] == 2 and 0.0 <= res["success_rate"] <= 1.0
    assert res["success_rate"] == 1.0, res["failures"]
