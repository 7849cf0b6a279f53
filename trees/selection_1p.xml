<?xml version="1.0" encoding="UTF-8"?>
<!-- 1-P selection baseline (Izquierdo et al.): the whole demonstration whose start looks most like the live
     view (by the chosen similarity), servoed without replanning. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="Selection1P" name="selection_1p" task="shape_sort" partition="1" similarity="fs"/>
  </BehaviorTree>
  <BehaviorTree ID="Selection1P">
    <Sequence name="steps">
      <PlanPath name="most_similar_demo" partition="{partition}" similarity="{similarity}" plan="{plan}"/>
      <Timeout name="budget" msec="200000">
        <FollowPlan name="follow_plan" plan="{plan}">
          <ServoPart name="servo_part" plan="{plan}"/>
        </FollowPlan>
      </Timeout>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="Selection1P">
      <input_port name="task" default="shape_sort">the task the bank's demos show: shape_sort or pick_and_place</input_port>
      <input_port name="partition" default="1">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
