<?xml version="1.0" encoding="UTF-8"?>
<!-- Sort every shape on the table (run with objects on it: compservo run sort_all - -objects trapeze,oval).
     One step per shape, in a fixed order: a shape that the home view does not show lying on the table (already
     sorted, or not in this scene; "objects": the shape's demo-start object among what depth shows standing on the
     table, so plain shapes count too) is skipped; otherwise plan over that shape's demos towards its goal (the bank's view of it in
     its hole), servo the plan part by part with replanning and retries, and go home to look for the next. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="SortAll" name="sort_all" task="shape_sort" partition="3" similarity="fs" combiner="product"/>
  </BehaviorTree>
  <BehaviorTree ID="SortAll">
    <Sequence name="shapes">
      <SubTree ID="SortShape" name="trapeze" shape="trapeze" goal="bank:trapeze" on_table="bank:trapeze:start"
               partition="{partition}" similarity="{similarity}" combiner="{combiner}"/>
      <SubTree ID="SortShape" name="oval" shape="oval" goal="bank:oval" on_table="bank:oval:start"
               partition="{partition}" similarity="{similarity}" combiner="{combiner}"/>
      <SubTree ID="SortShape" name="semicircle" shape="semicircle" goal="bank:semicircle" on_table="bank:semicircle:start"
               partition="{partition}" similarity="{similarity}" combiner="{combiner}"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="SortShape">
    <Fallback name="skip_or_sort">
      <Inverter name="not_on_table">
        <GoalReached name="on_table" goal="{on_table}" similarity="objects" threshold="0.28"
                     score="{on_table_score}"/>
      </Inverter>
      <Sequence name="sort">
        <PlanPath name="plan_path" shape="{shape}" goal="{goal}" partition="{partition}" similarity="{similarity}"
                  combiner="{combiner}" plan="{plan}"/>
        <Timeout name="budget" msec="200000">
          <ReplanAfterPart name="replan_after_part" retries="2" restart_from_home="true" plan="{plan}">
            <ServoPart name="servo_part" plan="{plan}"/>
          </ReplanAfterPart>
        </Timeout>
        <MoveHome name="home"/>
      </Sequence>
    </Fallback>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="SortAll">
      <input_port name="task" default="shape_sort">the task the bank's demos show: shape_sort or pick_and_place</input_port>
      <input_port name="partition" default="3">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
      <input_port name="combiner" default="product">path cost: product or inverted_sum</input_port>
    </SubTree>
    <SubTree ID="SortShape">
      <input_port name="shape">the shape this step is about: its demos are planned over</input_port>
      <input_port name="goal">what to plan towards: the shape's view in its hole (bank:SHAPE)</input_port>
      <input_port name="on_table">the shape lying on the table as the demos start (bank:SHAPE:start)</input_port>
      <input_port name="partition" default="3">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
      <input_port name="combiner" default="product">path cost: product or inverted_sum</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
