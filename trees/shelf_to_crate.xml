<?xml version="1.0" encoding="UTF-8"?>
<!--
  shelf_to_crate: level 2 of the paper ("5+5 Steps of the Material Handling Loop", 3.2.1 and
  experiment 2). Lift the block, pull it out of a shelf compartment and place it in a crate.
  The tree has the same steps as crate_to_crate: what makes it a shelf task (approaching into
  the compartment, lifting and pulling the block out) is in the learned skill's segments, which
  run in the shelf's frame.

  Blackboard keys the caller sets: source (the shelf), sink (the crate), object, skill. Every
  step reads the keys of its ports' names (the ports' defaults); the SubTrees see the caller's
  keys through _autoremap.
-->
<root BTCPP_format="4" main_tree_to_execute="ShelfToCrate">

  <BehaviorTree ID="ShelfToCrate">
    <Sequence name="shelf_to_crate">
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
