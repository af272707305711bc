<?xml version="1.0" encoding="UTF-8"?>
<!--
  crate_to_crate: level 1 of the paper ("5+5 Steps of the Material Handling Loop", 3.2.1).
  Pick a block from the source crate and place it in the sink crate, then leave at the safe
  height. Uses only the five essential steps plus SafeMove.

  Blackboard keys the caller sets: source, sink (container ids), object (the block's id),
  skill (the learned skill to reproduce). Every step reads the keys of its ports' names (the
  ports' defaults); the SubTrees see the caller's keys through _autoremap.
-->
<root BTCPP_format="4" main_tree_to_execute="CrateToCrate">

  <BehaviorTree ID="CrateToCrate">
    <Sequence name="crate_to_crate">
      <!-- Locate source and sink first (camera, or the sim's ground truth); a task whose
           containers are not reliably located does not start. -->
      <Observe/>
      <SubTree ID="Pick" _autoremap="true"/>
      <Move/>
      <SubTree ID="Place" _autoremap="true"/>
      <SafeMove/>
    </Sequence>
  </BehaviorTree>

  <!-- Pick = approach + pickup; a failed pickup is retried once by approaching again. -->
  <BehaviorTree ID="Pick">
    <RetryUntilSuccessful num_attempts="2">
      <Sequence name="pick">
        <Approach/>
        <Pickup/>
      </Sequence>
    </RetryUntilSuccessful>
  </BehaviorTree>

  <!-- Place = placedown + leave. -->
  <BehaviorTree ID="Place">
    <Sequence name="place">
      <Placedown/>
      <Leave/>
    </Sequence>
  </BehaviorTree>

</root>
