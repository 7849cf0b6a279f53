<?xml version="1.0" encoding="UTF-8"?>
<!-- FlowControl baseline (Argus et al. 2020): one randomly chosen whole demonstration, servoed keyframe by
     keyframe, no replanning. The partition only cuts where a new reference object starts; it is 1 by default. -->
<root BTCPP_format="4" main_tree_to_execute="FlowControl">
  <BehaviorTree ID="FlowControl" task="shape_sort" partition="1" similarity="fs">
    <Sequence name="flowcontrol">
      <PlanPath name="random_demo" partition="{partition}" similarity="{similarity}" selection="random" plan="{plan}"/>
      <TickBudget name="budget" ticks="400">
        <FollowPlan name="follow_plan" plan="{plan}">
          <ServoPart name="servo_part" plan="{plan}"/>
        </FollowPlan>
      </TickBudget>
    </Sequence>
  </BehaviorTree>
</root>
