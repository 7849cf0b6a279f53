"""Cutting demos into parts: contiguous keyframe ranges, each labelled with the skills it performs.

Parts of one demo share their boundary keyframe (part k ends where part k+1 starts) so that the
graph can compare the end of one part with the start of another at the same kind of moment.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from skills.memory.errors import BankError
from skills.memory.schema import Demonstration

PARTITIONS = (1, 2, 3)

# The skill that ends each task; the locate and grasp skills are common to both.
_FINISH = {"shape_sort": "insert", "pick_and_place": "place"}

# Keyframe names at which a demo is cut, per part count.
_BOUNDARIES: dict[int, tuple[str, ...]] = {1: (), 2: ("over_target",), 3: ("locate_high", "over_target")}


@dataclass(frozen=True)
class Part:
    """Keyframes start..end (inclusive) of demo demo_id; index is its position within the demo."""

    demo_id: str
    index: int
    skills: tuple[str, ...]
    start: int
    end: int


def _finish_skill(task: str) -> str:
    if task not in _FINISH:
        raise BankError(f"unknown task {task!r}; expected one of {tuple(_FINISH)}")
    return _FINISH[task]


def _check_parts(parts: int) -> None:
    if parts not in PARTITIONS:
        raise BankError(f"unknown partition into {parts!r} parts; expected one of {PARTITIONS}")


# The keyframes a demonstration of either task holds, in order, as the scripted expert records them:
# (name, kind, gripper action, mask label); FINISH is the task's finishing skill and FIXTURE its fixture.
_EXPERT_KEYFRAMES = (("start", "skip", "none", "target_shape"), ("locate_high", "servo", "none", "target_shape"),
                     ("pre_grasp", "servo", "none", "target_shape"), ("grasp", "skip", "none", "target_shape"),
                     ("gripper_close", "skip", "close", "target_shape"), ("lift", "skip", "none", "FIXTURE"),
                     ("over_target", "servo", "none", "FIXTURE"), ("FINISH", "servo", "none", "FIXTURE"),
                     ("gripper_open", "skip", "open", "FIXTURE"), ("retreat", "skip", "none", "FIXTURE+target_shape"))
_FIXTURE = {"shape_sort": "sorter", "pick_and_place": "surface"}


def expert_keyframes(task: str) -> list[tuple[str, str, str, str]]:
    """(name, kind, gripper action, mask label) of each keyframe the scripted expert records for `task`."""
    finish = _finish_skill(task)
    return [(n.replace("FINISH", finish), k, g, m.replace("FIXTURE", _FIXTURE[task])) for n, k, g, m in _EXPERT_KEYFRAMES]


def skill_sequence(task: str, parts: int) -> list[tuple[str, ...]]:
    """The ordered skill labels of the parts, e.g. [("locate", "grasp"), ("insert",)] for 2-P shape_sort."""
    _check_parts(parts)
    finish = _finish_skill(task)
    if parts == 1:
        return [("locate", "grasp", finish)]
    if parts == 2:
        return [("locate", "grasp"), (finish,)]
    return [("locate",), ("grasp",), (finish,)]


def partition_names(names: Sequence[str], task: str, demo_id: str, parts: int) -> list[Part]:
    """Partition from keyframe names alone, so bank summaries need not load images."""
    labels = skill_sequence(task, parts)
    if not names:
        raise BankError(f"demo {demo_id} has no keyframes to partition")
    cuts = [0]
    for boundary in _BOUNDARIES[parts]:
        # Search after the previous cut so repeated names cannot produce a backwards range.
        later = [i for i in range(cuts[-1], len(names)) if names[i] == boundary]
        if not later:
            raise BankError(
                f"demo {demo_id}: cannot cut into {parts} parts, keyframe {boundary!r} is missing "
                f"(keyframes are {list(names)})"
            )
        cuts.append(later[0])
    cuts.append(len(names) - 1)
    for k in range(parts):
        # A part must move the robot somewhere: a single-keyframe part has no start/end distinction.
        if cuts[k] >= cuts[k + 1]:
            raise BankError(
                f"demo {demo_id}: cannot cut into {parts} parts, part {k} ({'+'.join(labels[k])}) would span "
                f"keyframes {cuts[k]}..{cuts[k + 1]} (keyframes are {list(names)})"
            )
    return [
        Part(demo_id=demo_id, index=k, skills=labels[k], start=cuts[k], end=cuts[k + 1])
        for k in range(parts)
    ]


def partition(demo: Demonstration, demo_id: str, parts: int) -> list[Part]:
    """Cut demo into 1, 2 or 3 parts at its named boundary keyframes (see module docstring)."""
    return partition_names(demo.keyframe_names, demo.task, demo_id, parts)
