<?xml version="1.0" encoding="UTF-8"?>
<!-- compservo's node models, generated from its node registry by the models option of `compservo tree` (do not edit). Load it in Groot2 beside a tree, or register it with BehaviorTree.CPP's factory (registerBehaviorTreeFromFile). -->
<root BTCPP_format="4">
  <TreeNodesModel>
    <Decorator ID="FollowPlan">
      <inout_port name="plan" type="PlanProgress">the plan being followed (PlanPath writes it)</inout_port>
    </Decorator>
    <Action ID="Gripper">
      <input_port name="action" type="std::string" default="open">open or close</input_port>
    </Action>
    <Action ID="MoveHome" />
    <Action ID="PlanPath">
      <input_port name="combiner" type="std::string" default="product">path cost: product (of similarities) or inverted_sum (of 1 - similarity, the paper's cross-task experiment)</input_port>
      <input_port name="partition" type="int" default="3">1, 2 or 3 parts per demo</input_port>
      <output_port name="plan" type="PlanProgress">the plan being followed (PlanPath writes it)</output_port>
      <input_port name="selection" type="std::string" default="graph">graph (best path) or random (one random demo)</input_port>
      <input_port name="similarity" type="std::string" default="fs">fs, keypoints or vinn</input_port>
      <input_port name="use_goal" type="bool" default="true">condition the plan on the episode's goal frame</input_port>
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
