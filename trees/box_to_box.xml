<?xml version="1.0" encoding="UTF-8"?>
<!--
  box_to_box: level 3 of the paper ("5+5 Steps of the Material Handling Loop", 3.2.2).
  Open the sink box, open the source box, move the block from one to the other, close the
  sink box, then the source box, and leave at the safe height: the full loop of all ten steps,
  PreSink, PreSource, Approach, Pickup, Move, Placedown, Leave, PostSink, PostSource, SafeMove.
  (The paper orders them so that the robot moves least between preparing the source and the
  pick, and between placing and closing the sink.)

  Blackboard keys the caller sets: source, sink (box ids), object, skill.
-->
<root BTCPP_format="4" main_tree_to_execute="BoxToBox">

  <BehaviorTree ID="BoxToBox">
    <Sequence name="box_to_box">
      <!-- Locate source and sink first (camera, or the sim's ground truth); a task whose
           containers are not reliably located does not start. -->
      <Observe source="{source}" sink="{sink}"/>
      <PreSink source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <PreSource source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <SubTree ID="Pick" source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <Move source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <SubTree ID="Place" source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <PostSink source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
      <PostSource source="{source}" sink="{sink}" object="{object}" skill="{skill}"/>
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
