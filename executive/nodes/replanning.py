"""Decorators of the executive: follow a plan part by part, and replan after each part.

`FollowPlan` re-runs its child (a `ServoPart`) for each part of the plan, without replanning: the FlowControl
and 1-P selection baselines. `ReplanAfterPart` is the paper's recovery from accumulated error: after each part it
plans the remaining skills again from the latest observation, and after a failed part it replans excluding that
part and retries, up to `retries` times. A time budget is BehaviorTree.CPP's `Timeout` (executive/nodes/btcpp.py).
"""

import time

import numpy as np
import py_trees
from py_trees.common import Status
from py_trees.ports import PortInformation, PortsMixin

from executive.context import SkillContext
from executive.nodes.actions import make_plan, plan_event
from executive.nodes.ports import PORTS, PlanProgress
from robots.errors import CompservoError
from robots.protocol import gripper_open

# A retry goes back to where its part began when the arm is farther than this from there (metres).
BACK_OFF_M = 0.005
RETRIES = PortInformation(int, description="replans of a failed part without it, before giving up", default_value=2)
RESTART = PortInformation(bool, description="after the last retry, with nothing held: go home and plan the whole "
                                            "task again (once per episode)", default_value=False)


class FollowPlan(PortsMixin, py_trees.decorators.Decorator):
    """Tick the child once per part of the plan: RUNNING between parts, SUCCESS after the last, FAILURE on one."""

    INPUT_PORTS = {"plan": PORTS["plan"]}
    OUTPUT_PORTS: dict = {}

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, context: SkillContext, **kwargs):
        super().__init__(name=name, child=child, **kwargs)
        self.ctx = context

    def update(self) -> Status:
        status = self.decorated.status
        if status is Status.RUNNING:
            return Status.RUNNING
        progress: PlanProgress = self.get_input("plan")
        if status is Status.SUCCESS:
            return Status.SUCCESS if progress.finished else self.after_success(progress)
        return self.after_failure(progress)

    def after_success(self, progress: PlanProgress) -> Status:
        self.feedback_message = f"next part: {progress.current.key}"
        return Status.RUNNING            # the child re-initialises on the next tick for the next part

    def after_failure(self, progress: PlanProgress) -> Status:
        self.feedback_message = f"part failed: {self.decorated.feedback_message}"
        return Status.FAILURE


class ReplanAfterPart(FollowPlan):
    """FollowPlan that replans the remaining skills after every part and retries failed parts `retries` times.

    With `restart_from_home`, a part that still fails after its retries while the gripper is open (nothing held)
    sends the robot home and the whole task is planned again from the home view, once per episode. Retries start
    where the failed part did: the arm goes back to the TCP pose it had when that part began (a grasp that closed on
    nothing leaves the camera too near the table to see anything, nearer than the depth camera's minimum range), and
    the remaining task is planned again from there. When the object has left that view (pushed away, say), no part
    can align there.
    """

    INPUT_PORTS = {"plan": PORTS["plan"], "retries": RETRIES, "restart_from_home": RESTART}

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, context: SkillContext, **kwargs):
        super().__init__(name=name, child=child, context=context, **kwargs)
        self.retries, self.restart_from_home = 0, False
        self.retried = 0
        self.restarted = False
        self.homing = ""              # the failed part's key while going home to restart
        self.backing = ""             # the failed part's key while going back to where it began, to retry it
        self.part_start: np.ndarray | None = None      # the TCP pose at which the current part began

    def initialise(self) -> None:
        self.retries, self.restart_from_home = self.get_input("retries"), self.get_input("restart_from_home")
        if self.retries < 0:
            raise CompservoError(f"ReplanAfterPart '{self.name}': retries must be >= 0, got {self.retries}")
        self.retried = 0
        self.restarted = False
        self.homing = self.backing = ""
        self.part_start = self.ctx.robot.tcp_pose()

    def _replan(self, progress: PlanProgress, why: str) -> Status:
        t0 = time.perf_counter()
        try:
            plan = make_plan(self.ctx, progress.partition, progress.similarity, progress.selection, progress.goal,
                             start_layer=progress.layer, exclude=progress.failed, combiner=progress.combiner,
                             shape=progress.shape)
        except CompservoError as e:
            self.feedback_message = f"replanning failed: {e}"
            self.ctx.record("replan_failed", node=self.name, why=why, reason=str(e))
            return Status.FAILURE
        progress.plan, progress.start_layer = plan, progress.layer
        self.ctx.record("replan", node=self.name, **plan_event(progress, why, time.perf_counter() - t0))
        self.feedback_message = f"{why}; replanned: {' -> '.join(n.key for n in plan.nodes)}"
        return Status.RUNNING

    def after_success(self, progress: PlanProgress) -> Status:
        self.part_start = self.ctx.robot.tcp_pose()
        return self._replan(progress, f"part {progress.completed[-1]} done")

    def after_failure(self, progress: PlanProgress) -> Status:
        if progress.finished:         # ticked again after the plan's last part: no part to retry (e.g. under Repeat)
            return super().after_failure(progress)
        if self.retried >= self.retries:
            if self.restart_from_home and not self.restarted and self._holding_nothing():
                return self._restart(progress)
            self.feedback_message = (f"part failed after {self.retried} retries: {self.decorated.feedback_message}")
            return Status.FAILURE
        self.retried += 1
        failed = progress.plan.nodes[progress.layer - progress.start_layer].key
        start = self.part_start
        if start is not None and np.linalg.norm(self.ctx.robot.tcp_pose()[:3, 3] - start[:3, 3]) > BACK_OFF_M \
                and self.ctx.robot.start_move(start, linear=True):
            self.backing = failed
            self.feedback_message = f"part {failed} failed: back to where it began, to retry it"
            return Status.RUNNING
        return self._replan(progress, f"part {failed} failed (retry {self.retried} of {self.retries})")

    def _holding_nothing(self) -> bool:
        robot = self.ctx.robot
        return gripper_open(robot.gripper_opening(), robot.max_gripper_opening)

    def _restart(self, progress: PlanProgress) -> Status:
        self.homing = progress.plan.nodes[progress.layer - progress.start_layer].key
        self.restarted, self.retried = True, 0
        self.ctx.robot.start_home()
        self.feedback_message = f"part {self.homing} failed after {self.retries} retries: going home"
        return Status.RUNNING

    def tick(self):
        if self.backing and self.status is Status.RUNNING:
            # Back to where the failed part began: the child is not ticked until the retry has been planned.
            state = self.ctx.robot.motion_state()
            if state.done:
                failed, self.backing = self.backing, ""
                self.ctx.record("back_off", node=self.name, part=failed, error=state.error)
                self.status = self._replan(self.get_input("plan"),
                                           f"part {failed} failed (retry {self.retried} of {self.retries})")
                if self.status is not Status.RUNNING:
                    self.stop(self.status)
            yield self
            return
        if not (self.homing and self.status is Status.RUNNING):
            yield from super().tick()
            return
        # Going home to restart: the child is not ticked until the whole task has been planned again.
        state = self.ctx.robot.motion_state()
        if state.done:
            failed, self.homing = self.homing, ""
            self.ctx.record("home", node=self.name)
            progress: PlanProgress = self.get_input("plan")
            progress.layer, progress.completed = 0, []
            self.status = self._replan(progress, f"part {failed} failed after {self.retries} retries: "
                                                 f"restarted from home") if not state.error else Status.FAILURE
            if state.error:
                self.feedback_message = f"going home failed: {state.error}"
            if self.status is not Status.RUNNING:
                self.stop(self.status)
        yield self

    def terminate(self, new_status: Status) -> None:
        if (self.homing or self.backing) and new_status is Status.INVALID:   # halted on the way: stop the arm
            self.ctx.robot.stop()
        self.homing = self.backing = ""


DECORATORS = (FollowPlan, ReplanAfterPart)
