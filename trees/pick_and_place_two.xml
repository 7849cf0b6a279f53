<?xml version="1.0" encoding="UTF-8"?>
<!-- Put the trapeze and then the oval on the red surface, each on its own spot (run with both on the table:
     compservo run pick_and_place_two - -objects trapeze,oval). A shape that the home view does not show lying on
     the table (already placed, or not in this scene; "objects": seen by depth, so plain shapes count too) is skipped; otherwise plan over that shape's demos towards its goal (the
     bank's view of it on its spot), servo the plan part by part with replanning and retries, and go home. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="PlaceTwo" name="pick_and_place_two" task="pick_and_place" partition="3" similarity="fs" combiner="product"/>
  </BehaviorTree>
  <BehaviorTree ID="PlaceTwo">
    <Sequence name="shapes">
      <SubTree ID="PlaceShape" name="trapeze" shape="trapeze" goal="bank:trapeze" on_table="bank:trapeze:start"
               partition="{partition}" similarity="{similarity}" combiner="{combiner}"/>
      <SubTree ID="PlaceShape" name="oval" shape="oval" goal="bank:oval" on_table="bank:oval:start"
               partition="{partition}" similarity="{similarity}" combiner="{combiner}"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="PlaceShape">
    <Fallback name="skip_or_place">
      <Inverter name="not_on_table">
        <GoalReached name="on_table" goal="{on_table}" similarity="objects" threshold="0.28"
                     score="{on_table_score}"/>
      </Inverter>
      <Sequence name="place">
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
    <SubTree ID="PlaceTwo">
      <input_port name="task" default="shape_sort">the task the bank's demos show: shape_sort or pick_and_place</input_port>
      <input_port name="partition" default="3">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
      <input_port name="combiner" default="product">path cost: product or inverted_sum</input_port>
    </SubTree>
    <SubTree ID="PlaceShape">
      <input_port name="shape">the shape this step is about: its demos are planned over</input_port>
      <input_port name="goal">what to plan towards: the shape's view on its spot of the surface (bank:SHAPE)</input_port>
      <input_port name="on_table">the shape lying on the table as the demos start (bank:SHAPE:start)</input_port>
      <input_port name="partition" default="3">parts per demo: 1, 2 or 3</input_port>
      <input_port name="similarity" default="fs">edge weights of the demonstration graph: fs, keypoints or vinn</input_port>
      <input_port name="combiner" default="product">path cost: product or inverted_sum</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
