<?xml version="1.0" encoding="UTF-8"?>
<!--
  crate_to_crate: level 1 of the paper ("5+5 Steps of the Material Handling Loop", 3.2.1).
  Pick a block from the source crate and place it in the sink crate, then leave at the safe
  height. Uses only the five essential steps plus SafeMove.

  Blackboard keys the caller sets: source, sink (container ids), object (the block's id),
  skill (the learned skill to reproduce).
-->
<root BTCPP_format="4" main_tree_to_execute="CrateToCrate">

  <BehaviorTree ID="CrateToCrate">
    <Sequence name="crate_to_crate">
      <!-- Locate source and sink first (camera, or the sim's ground truth); a task whose
           containers are not reliably located does not start. -->
      <Observe source="{source}" sink="{sink}"/>
      <SubTree ID="Pick" source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <Move source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <SubTree ID="Place" source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <SafeMove source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
    </Sequence>
  </BehaviorTree>

  <!-- Pick = approach + pickup; a failed pickup is retried once by approaching again. -->
  <BehaviorTree ID="Pick">
    <RetryUntilSuccessful num_attempts="2">
      <Sequence name="pick">
        <Approach source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
        <Pickup source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      </Sequence>
    </RetryUntilSuccessful>
  </BehaviorTree>

  <!-- Place = placedown + leave. -->
  <BehaviorTree ID="Place">
    <Sequence name="place">
      <Placedown source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <Leave source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
    </Sequence>
  </BehaviorTree>

  <TreeNodesModel>
    <SubTree ID="Pick">
      <input_port name="source">id of the source container (O)</input_port>
      <input_port name="sink">id of the sink container (I)</input_port>
      <input_port name="object">id of the object o_j that is moved</input_port>
      <input_port name="skill">id of the learned skill in the library</input_port>
    </SubTree>
    <SubTree ID="Place">
      <input_port name="source">id of the source container (O)</input_port>
      <input_port name="sink">id of the sink container (I)</input_port>
      <input_port name="object">id of the object o_j that is moved</input_port>
      <input_port name="skill">id of the learned skill in the library</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
