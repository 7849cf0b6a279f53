<?xml version="1.0" encoding="UTF-8"?>
<!-- Shape sorting (the paper's main task): plan a path through the demonstration graph from the live view,
     servo it part by part, and replan the remaining skills after every part (retrying a failed part twice,
     without it; if it still fails with nothing in the gripper, once per episode: home, and plan the whole task
     again from there). Inputs: partition (1, 2 or 3 parts per demo), similarity (fs, keypoints, vinn) and
     combiner (the path cost: product or inverted_sum). -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="ShapeSort" name="shape_sort" task="shape_sort" partition="3" similarity="fs" combiner="product"/>
  </BehaviorTree>
  <BehaviorTree ID="ShapeSort">
    <Sequence name="steps">
      <PlanPath name="plan_path" partition="{partition}" similarity="{similarity}" combiner="{combiner}" plan="{plan}"/>
      <Timeout name="budget" msec="200000">
        <ReplanAfterPart name="replan_after_part" retries="2" restart_from_home="true" plan="{plan}">
          <ServoPart name="servo_part" plan="{plan}"/>
        </ReplanAfterPart>
      </Timeout>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="ShapeSort">
      <input_port name="task" default="shape_sort">the task the bank's demos show: shape_sort or pick_and_place</input_port>
      <input_port name="partition" default="3">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
      <input_port name="combiner" default="product">path cost: product or inverted_sum</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
