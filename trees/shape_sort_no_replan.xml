<?xml version="1.0" encoding="UTF-8"?>
<!-- Shape sorting without ReplanAfterPart (the ablation of the faults experiment): plan once from the first
     view, then servo the parts of that plan in order; a failed part ends the episode. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="ShapeSortNoReplan" name="shape_sort_no_replan" task="shape_sort" partition="3" similarity="fs" combiner="product"/>
  </BehaviorTree>
  <BehaviorTree ID="ShapeSortNoReplan">
    <Sequence name="steps">
      <PlanPath name="plan_path" partition="{partition}" similarity="{similarity}" combiner="{combiner}" plan="{plan}"/>
      <Timeout name="budget" msec="200000">
        <FollowPlan name="follow_plan" plan="{plan}">
          <ServoPart name="servo_part" plan="{plan}"/>
        </FollowPlan>
      </Timeout>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="ShapeSortNoReplan">
      <input_port name="task" default="shape_sort">the task the bank's demos show: shape_sort or pick_and_place</input_port>
      <input_port name="partition" default="3">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
      <input_port name="combiner" default="product">path cost: product or inverted_sum</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
