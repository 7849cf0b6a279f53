<?xml version="1.0" encoding="UTF-8"?>
<!-- 1-P selection baseline (Izquierdo et al.): the whole demonstration whose start looks most like the live
     view (by the chosen similarity), servoed without replanning. -->
<root BTCPP_format="4" main_tree_to_execute="Selection1P">
  <BehaviorTree ID="Selection1P" task="shape_sort" partition="1" similarity="fs">
    <Sequence name="selection_1p">
      <PlanPath name="most_similar_demo" partition="{partition}" similarity="{similarity}" plan="{plan}"/>
      <TickBudget name="budget" ticks="400">
        <FollowPlan name="follow_plan" plan="{plan}">
          <ServoPart name="servo_part" plan="{plan}"/>
        </FollowPlan>
      </TickBudget>
    </Sequence>
  </BehaviorTree>
</root>
