import pytest

from skills.memory import PARTITIONS, BankError, partition, partition_names, skill_sequence


def test_partition_counts_and_labels(demo):
    assert PARTITIONS == (1, 2, 3)
    one = partition(demo, "demo_0000", 1)
    assert [(p.start, p.end, p.skills) for p in one] == [(0, 9, ("locate", "grasp", "insert"))]
    two = partition(demo, "demo_0000", 2)
    assert [(p.start, p.end, p.skills) for p in two] == [(0, 6, ("locate", "grasp")), (6, 9, ("insert",))]
    three = partition(demo, "demo_0000", 3)
    assert [(p.start, p.end, p.skills) for p in three] == [
        (0, 1, ("locate",)), (1, 6, ("grasp",)), (6, 9, ("insert",))]
    assert [p.index for p in three] == [0, 1, 2]
    assert {p.demo_id for p in three} == {"demo_0000"}


@pytest.mark.parametrize("parts", PARTITIONS)
def test_parts_share_boundaries_and_cover_the_demo(demo, parts):
    ps = partition(demo, "d", parts)
    assert len(ps) == parts
    assert ps[0].start == 0 and ps[-1].end == len(demo.keyframes) - 1
    for a, b in zip(ps, ps[1:]):
        assert a.end == b.start
    assert [p.skills for p in ps] == skill_sequence(demo.task, parts)


def test_pick_and_place_finishes_with_place():
    assert skill_sequence("pick_and_place", 1) == [("locate", "grasp", "place")]
    assert skill_sequence("pick_and_place", 3)[-1] == ("place",)


def test_missing_boundary_names_demo_and_keyframe(make_demo):
    names = ("start", "locate_high", "pre_grasp", "grasp", "gripper_close", "lift", "insert", "gripper_open")
    demo = make_demo(names=names)
    assert len(partition(demo, "demo_0007", 1)) == 1  # 1-P needs no boundary
    for parts in (2, 3):
        with pytest.raises(BankError, match=r"demo_0007.*'over_target' is missing"):
            partition(demo, "demo_0007", parts)


def test_unknown_part_count_and_task():
    with pytest.raises(BankError, match="4 parts"):
        partition_names(["start", "end"], "shape_sort", "d", 4)
    with pytest.raises(BankError, match="unknown task 'juggle'"):
        skill_sequence("juggle", 2)


def test_degenerate_part_is_rejected():
    # over_target as the last keyframe would leave the finish part with a single keyframe.
    with pytest.raises(BankError, match="part 1"):
        partition_names(["start", "locate_high", "over_target"], "shape_sort", "d", 2)
