"""The action nodes, thin py_trees behaviours over the skills: plan a path through the demonstration graph, servo
its parts, gripper, home.

Each behaviour is a thin wrapper and each tick does a bounded amount of work and never waits: one plan query, one
servo iteration (one alignment, starting one motion) or a poll of the running motion. Motions run across ticks
(the robot's `start_*` / `motion_state()`), the node is RUNNING meanwhile, and a halted node stops the arm in
`terminate`, so a reactive parent can interrupt it.

Data between nodes travels on typed ports (`py_trees.ports`), so BehaviorTree.CPP XML wires them; the ports every
tree uses are declared once (executive/nodes/ports.py), and each behaviour registers them for reading (INPUT_PORTS)
or writing (OUTPUT_PORTS). What is not tree data (the robot, the bank, the flow backend, the goal frame) is the
run's `SkillContext` (executive/context.py), given to each node's constructor (the tree loader binds it with
functools.partial).
"""

import time
from dataclasses import replace

import py_trees
from py_trees.common import Status
from py_trees.ports import PortsMixin

from executive.context import SkillContext
from executive.nodes.ports import PORTS, PlanProgress
from robots.errors import CompservoError
from skills.goals import Goal
from skills.memory import partition
from skills.memory.parts import Part
from skills.planning.graph import Node, Plan
from skills.servoing.tracking import PartServo
from skills.servoing.tracking import Status as ServoStatus

SELECTIONS = ("graph", "random")


def make_plan(ctx: SkillContext, partition_: int, similarity: str, selection: str, goal: Goal | None,
              start_layer: int = 0, exclude: set[str] = frozenset(), combiner: str = "product",
              shape: str = "") -> Plan:
    """A plan from the live view over the skill layers from `start_layer` on (graph search or a random demo);
    with `shape`, over the demos of that shape only."""
    if selection not in SELECTIONS:
        raise CompservoError(f"unknown selection '{selection}'; choose one of: {', '.join(SELECTIONS)}")
    if shape:
        if not any(d.target_object == shape for d in ctx.demos.values()):
            shapes = sorted({d.target_object for d in ctx.demos.values()})
            raise CompservoError(f"the bank has no demo of '{shape}' (its shapes: {', '.join(shapes)})")
        exclude = set(exclude) | {f"{i}/{p.index}" for i, d in ctx.demos.items() if d.target_object != shape
                                  for p in partition(d, i, partition_)}
    graph = ctx.make_graph(partition_, similarity)
    if selection == "random":
        # FlowControl's baseline: one whole demo, chosen at random, followed part by part.
        ids = [i for i in sorted(ctx.demos)
               if not any(f"{i}/{p.index}" in exclude for p in partition(ctx.demos[i], i, partition_))]
        if not ids:
            raise CompservoError("every demo has a failed part; nothing left to try")
        demo_id = ids[int(ctx.rng.integers(len(ids)))]
        nodes = [next(n for n in layer if n.demo_id == demo_id) for layer in graph.layers[start_layer:]]
        return Plan(nodes, [float("nan")] * len(nodes), None, float("nan"), "random")
    return graph.plan(ctx.live_frame(), goal=None if goal is None else goal.frame, start_layer=start_layer,
                      exclude=exclude, combiner=combiner)


def plan_event(progress: PlanProgress, why: str, seconds: float) -> dict:
    return {"why": why, "layer": progress.layer, "ms": round(seconds * 1e3, 2), **progress.plan.to_json()}


# --- behaviours ---------------------------------------------------------------------------------------------------
class PlanPath(PortsMixin, py_trees.behaviour.Behaviour):
    """Plan from the current observation towards the goal (the `goal` port's, else the episode's, if any);
    SUCCESS once the plan is written."""

    INPUT_PORTS = {k: PORTS[k] for k in ("partition", "similarity", "selection", "use_goal", "combiner", "goal",
                                         "shape")}
    OUTPUT_PORTS = {"plan": PORTS["plan"]}

    def __init__(self, name: str, context: SkillContext, **kwargs):
        super().__init__(name=name, **kwargs)
        self.ctx = context

    def update(self) -> Status:
        parts, sim = self.get_input("partition"), self.get_input("similarity")
        selection, use_goal = self.get_input("selection"), self.get_input("use_goal")
        combiner = self.get_input("combiner")
        goal = self.ctx.goal_named(self.get_input("goal")) if use_goal else None
        shape = self.get_input("shape")
        t0 = time.perf_counter()
        try:
            plan = make_plan(self.ctx, parts, sim, selection, goal, combiner=combiner, shape=shape)
        except CompservoError as e:
            self.feedback_message = f"planning failed: {e}"
            self.ctx.record("plan_failed", node=self.name, reason=str(e))
            return Status.FAILURE
        progress = PlanProgress(plan, 0, len(plan.nodes), parts, sim, selection, use_goal, combiner, goal, shape)
        self._set_output("plan", progress)
        self.ctx.record("plan", node=self.name, **plan_event(progress, "initial", time.perf_counter() - t0))
        self.feedback_message = " -> ".join(n.key for n in plan.nodes)
        return Status.SUCCESS


class ServoPart(PortsMixin, py_trees.behaviour.Behaviour):
    """Servo the plan's current part: frame alignment + sequence tracking, the arm moving across ticks.

    RUNNING while servoing; SUCCESS at the part's end (the plan moves on to its next part); FAILURE with the
    reason on an exhausted keyframe budget, repeated fit failures or a grasp that closed on nothing (the part is
    marked failed in the plan). The event of the part's end names the servo keyframes whose feed-forward goal was
    not reachable, if any (`unreachable_feed_forward`).
    """

    INPUT_PORTS = {"plan": PORTS["plan"]}
    OUTPUT_PORTS: dict = {}

    def __init__(self, name: str, context: SkillContext, **kwargs):
        super().__init__(name=name, **kwargs)
        self.ctx = context
        self.servo: PartServo | None = None
        self.node: Node | None = None
        self.started_tick = 0

    def initialise(self) -> None:
        self.servo = None
        progress: PlanProgress = self.get_input("plan")
        if progress.finished:
            return
        self.node = progress.current
        self.started_tick = self.ctx.tick
        self.servo = PartServo(self.ctx.robot, self.ctx.demos[self.node.demo_id], self._servoed(progress),
                               self.ctx.flow, self.ctx.alignment, self.ctx.tracking)

    def _servoed(self, progress: PlanProgress) -> Part:
        """The part, or all of it but its end when the next part starts on another reference object.

        A part's end keyframe is where the next part begins. When both are views of the same object (the
        sorter, say) servoing to this demo's end first is harmless; when the next part comes from a demo of
        another task (a shape-sort grasp before a pick-and-place placement), this end view shows an object that
        is not in the scene, and the next part's own start keyframe must take over.
        """
        part = self.node.part
        i = progress.layer - progress.start_layer
        if i + 1 >= len(progress.plan.nodes) or part.end == part.start:
            return part
        nxt = progress.plan.nodes[i + 1]
        end_label = self.ctx.demos[self.node.demo_id].keyframes[part.end].mask_label
        next_label = self.ctx.demos[nxt.demo_id].keyframes[nxt.part.start].mask_label
        return part if end_label == next_label else replace(part, end=part.end - 1)

    def terminate(self, new_status: Status) -> None:
        if new_status is Status.INVALID and self.servo is not None:     # halted by a parent: stop the arm
            self.servo.stop()
            self.ctx.record("halted", node=self.name, part=self.node.key)

    def update(self) -> Status:
        if self.servo is None:
            self.feedback_message = "the plan has no part left to servo"
            return Status.FAILURE
        report = self.servo.step()
        self.feedback_message = f"{self.node.key} {report.keyframe_name} it {report.iteration} loss {report.loss:.4f}"
        if report.status is ServoStatus.RUNNING:
            return Status.RUNNING
        progress: PlanProgress = self.get_input("plan")
        outcome = {"node": self.name, "part": self.node.key, "skills": list(self.node.part.skills),
                   "layer": progress.layer, "steps": self.servo.steps, "ticks": self.ctx.tick - self.started_tick + 1,
                   "keyframe": report.keyframe_name}
        # Each servo iteration: the motion prior its alignment took and its compute (alignment, clip, IK, smoothing)
        # in ms, "wall": the machine's, not the episode's, so comparisons of results leave it out
        # (executive/evaluation/episode.without_wall_times).
        outcome["servo_steps"] = [{"prior": a.prior, "wall_ms": round(t * 1e3, 2)}
                                  for a, t in zip(self.servo.alignments, self.servo.servo_wall_seconds)]
        if self.servo.unreachable_feed_forward:         # aligned to from where the arm was: worth a look
            outcome["unreachable_feed_forward"] = list(self.servo.unreachable_feed_forward)
        if report.status is ServoStatus.SUCCESS:
            progress.completed.append(self.node.key)
            progress.layer += 1
            self.ctx.record("part_done", **outcome)
            return Status.SUCCESS
        progress.failed.add(self.node.key)
        self.feedback_message = f"{self.node.key} failed: {report.reason}"
        self.ctx.record("part_failed", reason=report.reason, **outcome)
        return Status.FAILURE


class RobotMotion(PortsMixin, py_trees.behaviour.Behaviour, register=False):
    """A motion started in `initialise`, RUNNING while it runs, SUCCESS when it finished (FAILURE with the robot's
    reason if it ended early), stopped in `terminate` when the node is halted. Subclasses say what to start."""

    INPUT_PORTS: dict = {}
    OUTPUT_PORTS: dict = {}
    event = "motion"

    def __init__(self, name: str, context: SkillContext, **kwargs):
        super().__init__(name=name, **kwargs)
        self.ctx = context

    def start(self) -> dict:
        """Start the motion; the fields of the event recorded when it ends."""
        raise NotImplementedError

    def initialise(self) -> None:
        self.fields = self.start()

    def update(self) -> Status:
        state = self.ctx.robot.motion_state()
        if state.moving:
            return Status.RUNNING
        if state.error:
            self.feedback_message = f"{self.event} failed: {state.error}"
            self.ctx.record(f"{self.event}_failed", node=self.name, reason=state.error, **self.fields)
            return Status.FAILURE
        self.ctx.record(self.event, node=self.name, **self.fields)
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        if new_status is Status.INVALID and self.ctx.robot.motion_state().moving:
            self.ctx.robot.stop()
            self.ctx.record("halted", node=self.name)


class Gripper(RobotMotion):
    """Open or close the gripper; RUNNING until the fingers stop; `action` is "open" or "close"."""

    INPUT_PORTS = {"action": PORTS["action"]}
    OUTPUT_PORTS: dict = {}
    event = "gripper"

    def start(self) -> dict:
        action = self.get_input("action")
        if action not in ("open", "close"):
            raise CompservoError(f"Gripper '{self.name}': action must be 'open' or 'close', got '{action}'")
        self.ctx.robot.start_gripper(close=action == "close")
        return {"action": action}


class MoveHome(RobotMotion):
    """Jerk-limited joint move to the robot's home pose; RUNNING until the arm is there."""

    INPUT_PORTS: dict = {}
    OUTPUT_PORTS: dict = {}
    event = "home"

    def start(self) -> dict:
        self.ctx.robot.start_home()
        return {}


ACTIONS = (PlanPath, ServoPart, Gripper, MoveHome)
