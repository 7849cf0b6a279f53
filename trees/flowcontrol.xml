<?xml version="1.0" encoding="UTF-8"?>
<!-- FlowControl baseline (Argus et al. 2020): one randomly chosen whole demonstration, servoed keyframe by
     keyframe, no replanning. The partition only cuts where a new reference object starts; it is 1 by default. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="FlowControl" name="flowcontrol" task="shape_sort" partition="1" similarity="fs"/>
  </BehaviorTree>
  <BehaviorTree ID="FlowControl">
    <Sequence name="steps">
      <PlanPath name="random_demo" partition="{partition}" similarity="{similarity}" selection="random" plan="{plan}"/>
      <Timeout name="budget" msec="200000">
        <FollowPlan name="follow_plan" plan="{plan}">
          <ServoPart name="servo_part" plan="{plan}"/>
        </FollowPlan>
      </Timeout>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="FlowControl">
      <input_port name="task" default="shape_sort">the task the bank's demos show: shape_sort or pick_and_place</input_port>
      <input_port name="partition" default="1">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
