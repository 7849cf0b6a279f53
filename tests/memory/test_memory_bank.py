import json
import os

import pytest

from skills.memory import Bank, BankError


def test_open_missing_folder(tmp_path):
    with pytest.raises(BankError) as info:
        Bank.open(tmp_path / "nowhere")
    assert str(info.value) == (
        f"bank folder {tmp_path / 'nowhere'} does not exist; record one with `compservo record ...`")


def test_open_empty_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("not a demo")
    with pytest.raises(BankError, match="holds no demo files"):
        Bank.open(tmp_path)


def test_add_assigns_consecutive_ids_and_loads(tmp_path, make_demo):
    bank = Bank(tmp_path / "bank")
    ids = [bank.add(make_demo(seed=s, size=64)) for s in range(3)]
    assert ids == ["demo_0000", "demo_0001", "demo_0002"]
    assert bank.ids == ids and len(bank) == 3
    assert sorted(os.listdir(bank.folder)) == [f"{i}.h5" for i in ids]  # no temp files left
    assert bank.load("demo_0001").seed == 1
    assert [(i, d.seed) for i, d in Bank.open(bank.folder)] == [("demo_0000", 0), ("demo_0001", 1), ("demo_0002", 2)]


def test_add_skips_taken_ids_and_sorts_numerically(tmp_path, make_demo):
    bank = Bank(tmp_path)
    bank.write("demo_0009", make_demo(size=32))
    bank.write("demo_10000", make_demo(size=32))
    assert bank.ids == ["demo_0009", "demo_10000"]
    assert bank.add(make_demo(size=32)) == "demo_10001"


def test_load_unknown_id(tmp_path, make_demo):
    bank = Bank(tmp_path)
    bank.add(make_demo(size=32))
    with pytest.raises(BankError, match="has no demo 'demo_0042'"):
        bank.load("demo_0042")
    with pytest.raises(BankError, match="has no demo"):
        bank.load("../etc/passwd")


def test_add_refuses_invalid_demo(tmp_path, make_demo):
    demo = make_demo(size=32)
    demo.keyframes[0].mask[:] = False
    bank = Bank(tmp_path)
    with pytest.raises(BankError, match="keyframes/0/mask is empty"):
        bank.add(demo)
    assert os.listdir(tmp_path) == []


def test_validate_reports_each_file(tmp_path, make_demo):
    bank = Bank(tmp_path)
    bank.add(make_demo(size=32))
    bad = bank.add(make_demo(size=32))
    data = bank.path(bad).read_bytes()
    bank.path(bad).write_bytes(data[: len(data) // 2])
    results = bank.validate()
    assert results[0] == ("demo_0000", True, "ok")
    assert results[1][:2] == ("demo_0001", False) and "demo_0001.h5" in results[1][2]


def test_summary(tmp_path, make_demo):
    bank = Bank(tmp_path)
    for s in range(3):
        bank.add(make_demo(seed=s, size=64))
    short = ("start", "locate_high", "pre_grasp", "grasp", "gripper_close", "lift", "insert", "gripper_open")
    bank.add(make_demo(size=64, names=short, task="pick_and_place"))
    bank.write_info(recorded=4, attempted=5)
    s = bank.summary()
    assert s["demos"] == 4
    assert s["robots"] == ["kuka_iiwa"] and s["tasks"] == ["pick_and_place", "shape_sort"]
    assert s["target_objects"] == ["star"]
    assert s["keyframes_per_demo"] == {"min": 8, "median": 10, "max": 10}
    assert s["parts_per_partition"] == {1: 4, 2: 6, 3: 9}  # the short demo has no over_target
    assert s["bytes_total"] == sum(bank.path(i).stat().st_size for i in bank.ids)
    assert s["recorded"] == 4 and s["attempted"] == 5
    assert s["unreadable"] == {}
    json.dumps(s)  # the CLI prints it with --json


def test_write_info_merges_atomically(tmp_path):
    bank = Bank(tmp_path)
    bank.write_info(recorded=1)
    bank.write_info(attempted=3)
    assert bank.info() == {"recorded": 1, "attempted": 3}
    assert sorted(os.listdir(tmp_path)) == ["bank.json"]
