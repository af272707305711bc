<?xml version="1.0" encoding="UTF-8"?>
<!--
  box_to_box: level 3 of the paper ("5+5 Steps of the Material Handling Loop", 3.2.2).
  Open the sink box, open the source box, move the block from one to the other, close the
  sink box, then the source box, and leave at the safe height: the full loop of all ten steps,
  PreSink, PreSource, Approach, Pickup, Move, Placedown, Leave, PostSink, PostSource, SafeMove.
  (The paper orders them so that the robot moves least between preparing the source and the
  pick, and between placing and closing the sink.)

  Blackboard keys the caller sets: source, sink (box ids), object, skill. Every step reads the
  keys of its ports' names (the ports' defaults); the SubTrees see the caller's keys through
  _autoremap.
-->
<root BTCPP_format="4" main_tree_to_execute="BoxToBox">

  <BehaviorTree ID="BoxToBox">
    <Sequence name="box_to_box">
      <!-- Locate source and sink first (camera, or the sim's ground truth); a task whose
           containers are not reliably located does not start. -->
      <Observe/>
      <PreSink/>
      <PreSource/>
      <SubTree ID="Pick" _autoremap="true"/>
      <Move/>
      <SubTree ID="Place" _autoremap="true"/>
      <PostSink/>
      <PostSource/>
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
