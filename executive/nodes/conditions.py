"""Condition nodes (BT.CPP's `Condition` type): they answer SUCCESS or FAILURE in one tick and never move the robot.

`IsHolding` reads the gripper opening alone: closed on something is neither fully closed (nothing between the
fingers) nor open. `GoalReached` scores the live view against a goal (skills/goals.py) and succeeds when the best
score over the goal's views reaches `threshold`; the score goes to its `score` output port, so a later node (or a
person reading the blackboard) sees how close it was.

GoalReached's default measure is keypoint evidence without localisation: SIFT inliers of the goal's masked views in
the live view under one rigid motion, 1 - exp(-inliers / 30), wherever the object lies. A condition asks whether
what the goal shows is there; how near its pose is to a demo's (which the graph's keypoint score also weighs, to
choose among demos) does not matter, and FS, an appearance difference on the goal's mask, scores an absent yellow
shape on a brownish table as similar (bench/goal_reached.py measured both).

Keypoints need texture: on plain shapes (`--realism plain`) they score 0 for a shape on the table and a sorted one
alike. The trees that skip a shape already done (`sort_all`, `pick_and_place_two`) ask with `similarity="objects"`
(skills/vision/similarity/objects.py: the goal view's object among what depth shows standing on the table) and
`threshold="0.28"`, measured with bench/goal_reached.py on 40 development scenes per task and world (the
home view): a shape on the table scored 0.29-0.97 and a done one 0.002-0.27, but for one each under harsh, where
plain distractors stand beside the shapes (0.17 on the table, 0.35 placed).
"""
import py_trees
from py_trees.common import Status
from py_trees.ports import PortInformation, PortsMixin

from robots.errors import CompservoError
from robots.protocol import MIN_HOLD_OPENING, gripper_holding
from executive.context import SkillContext
from skills.goals import GOAL_FORMS, Goal

# GoalReached's default threshold (keypoints): on 12 development scenes (seeds 7100-7111, trapeze and oval, the
# home view; bench/goal_reached.py) a shape on the table scored 0.15-0.47 and a sorted one 0-0.125.
GOAL_REACHED_THRESHOLD = 0.14


class IsHolding(PortsMixin, py_trees.behaviour.Behaviour):
    """SUCCESS when the gripper is closed on something: its opening above `min_opening` and below
    OPEN_FRACTION of full."""

    BTCPP_TYPE = "Condition"
    INPUT_PORTS = {"min_opening": PortInformation(float, description="metres between the pads below which the "
                                                                     "fingers closed on nothing",
                                                  default_value=MIN_HOLD_OPENING)}
    OUTPUT_PORTS: dict = {}

    def __init__(self, name: str, context: SkillContext, **kwargs):
        super().__init__(name=name, **kwargs)
        self.ctx = context

    def update(self) -> Status:
        opening, full = self.ctx.robot.gripper_opening(), self.ctx.robot.max_gripper_opening
        holding = gripper_holding(opening, full, self.get_input("min_opening"))
        self.feedback_message = f"opening {opening * 1e3:.1f} mm of {full * 1e3:.0f} mm"
        return Status.SUCCESS if holding else Status.FAILURE


class GoalReached(PortsMixin, py_trees.behaviour.Behaviour):
    """SUCCESS when the live view matches the goal: the best similarity over its views is at least `threshold`."""

    BTCPP_TYPE = "Condition"
    INPUT_PORTS = {
        "goal": PortInformation(str | Goal, description=f"the goal to compare the live view with: {GOAL_FORMS}"),
        "similarity": PortInformation(str, description="keypoints (evidence that the goal's objects are seen, "
                                                       "wherever they lie), objects (the goal's object standing on "
                                                       "the table, from depth: plain shapes too), fs or vinn",
                                      default_value="keypoints"),
        "threshold": PortInformation(float, description="score in [0, 1] at which the goal counts as reached (the "
                                                        "default is measured for keypoints; objects: 0.28)",
                                     default_value=GOAL_REACHED_THRESHOLD),
    }
    OUTPUT_PORTS = {"score": PortInformation(float, description="the best similarity of the live view to the goal")}

    def __init__(self, name: str, context: SkillContext, **kwargs):
        super().__init__(name=name, **kwargs)
        self.ctx = context

    def update(self) -> Status:
        goal = self.ctx.goal_named(self.get_input("goal"))
        if goal is None:
            raise CompservoError(f"GoalReached '{self.name}': no goal (set its goal port, or give the episode one)")
        threshold = self.get_input("threshold")
        name = self.get_input("similarity")
        similarity = self.ctx.similarity(name, localisation=None) if name == "keypoints" else self.ctx.similarity(name)
        score = float(similarity.score(self.ctx.live_frame(), list(goal.frames), list(goal.masks)).max())
        self._set_output("score", score)
        self.feedback_message = f"{goal.name}: score {score:.3f} (threshold {threshold:g})"
        return Status.SUCCESS if score >= threshold else Status.FAILURE


CONDITIONS = (IsHolding, GoalReached)
