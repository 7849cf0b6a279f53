<?xml version="1.0" encoding="UTF-8"?>
<!-- compservo's node models, generated from its node registry by the models option of `compservo tree` (do not edit). Load it in Groot2 beside a tree, or register it with BehaviorTree.CPP's factory (registerBehaviorTreeFromFile). -->
<root BTCPP_format="4">
  <TreeNodesModel>
    <Decorator ID="FollowPlan">
      <inout_port name="plan" type="PlanProgress">the plan being followed (PlanPath writes it)</inout_port>
    </Decorator>
    <Condition ID="GoalReached">
      <input_port name="goal" type="std::string">the goal to compare the live view with: a goal image file (PNG or .npz), bank:SHAPE[:KEYFRAME] (that view of the bank's demos of the shape; default keyframe: the last), or a blackboard entry; empty: the episode's goal</input_port>
      <output_port name="score" type="double">the best similarity of the live view to the goal</output_port>
      <input_port name="similarity" type="std::string" default="keypoints">keypoints (evidence that the goal's objects are seen, wherever they lie), objects (the goal's object standing on the table, from depth: plain shapes too), fs or vinn</input_port>
      <input_port name="threshold" type="double" default="0.14">score in [0, 1] at which the goal counts as reached (the default is measured for keypoints; objects: 0.28)</input_port>
    </Condition>
    <Action ID="Gripper">
      <input_port name="action" type="std::string" default="open">open or close</input_port>
    </Action>
    <Condition ID="IsHolding">
      <input_port name="min_opening" type="double" default="0.004">metres between the pads below which the fingers closed on nothing</input_port>
    </Condition>
    <Action ID="MoveHome" />
    <Action ID="PlanPath">
      <input_port name="combiner" type="std::string" default="product">path cost: product (of similarities) or inverted_sum (of 1 - similarity, the paper's cross-task experiment)</input_port>
      <input_port name="goal" type="std::string" default="">what to plan towards: a goal image file (PNG or .npz), bank:SHAPE[:KEYFRAME] (that view of the bank's demos of the shape; default keyframe: the last), or a blackboard entry; empty: the episode's goal</input_port>
      <input_port name="partition" type="int" default="3">1, 2 or 3 parts per demo</input_port>
      <output_port name="plan" type="PlanProgress">the plan being followed (PlanPath writes it)</output_port>
      <input_port name="selection" type="std::string" default="graph">graph (best path) or random (one random demo)</input_port>
      <input_port name="shape" type="std::string" default="">plan over the bank's demos of this shape only (a task step about one object); empty: every demo</input_port>
      <input_port name="similarity" type="std::string" default="fs">fs, keypoints or vinn</input_port>
      <input_port name="use_goal" type="bool" default="true">condition the plan on the goal (false: plan without one)</input_port>
    </Action>
    <Decorator ID="ReplanAfterPart">
      <inout_port name="plan" type="PlanProgress">the plan being followed (PlanPath writes it)</inout_port>
      <input_port name="restart_from_home" type="bool" default="false">after the last retry, with nothing held: go home and plan the whole task again (once per episode)</input_port>
      <input_port name="retries" type="int" default="2">replans of a failed part without it, before giving up</input_port>
    </Decorator>
    <Action ID="ServoPart">
      <inout_port name="plan" type="PlanProgress">the plan being followed (PlanPath writes it)</inout_port>
    </Action>
  </TreeNodesModel>
</root>
