<?xml version="1.0" encoding="UTF-8"?>
<!--
  empty_crate: the material handling loop repeated until the source is empty
  ("5+5 Steps of the Material Handling Loop", 3.1-3.2: O(o_j) while the source holds an object,
  I(.) while the sink has room).

  One taught transfer (crate_to_crate) is replayed for every object, object-relative: NextObject
  chooses the next object o_j (not blocked, reachable, nearest the source's entry) and writes it
  to {object}; FreePlace gives it a free place in the sink. A transfer that fails is retried
  once; a second failure gives the object up (SkipObject, with the reason) and the loop goes on.
  Every cycle begins with Observe (with the camera: the containers and every object located
  afresh, so each transfer starts from a new picture; with ground truth it does nothing) and ends
  with SafeMove, the paper's safe transition back to the source. The loop ends
  when NextObject finds no next object (empty(source), or nothing left can be picked) or
  FreePlace finds the sink full; LoopDone then succeeds with the reason, and fails only when a
  cycle broke off otherwise (e.g. SafeMove could not start).

  Blackboard keys the caller sets: source, sink (container ids), skill (the learned transfer);
  {object} is written by NextObject. The run supplies the object loop (services["objects"]) with
  the taught object (docs/objects.md).
-->
<root BTCPP_format="4" main_tree_to_execute="EmptyCrate">

  <BehaviorTree ID="EmptyCrate">
    <Fallback name="until_done">
      <Repeat num_cycles="-1">
        <SubTree ID="Cycle" _autoremap="true"/>
      </Repeat>
      <LoopDone/>
    </Fallback>
  </BehaviorTree>

  <!-- One object: look, choose it and its place, transfer it (retried once) or give it up, safemove. -->
  <BehaviorTree ID="Cycle">
    <Sequence name="cycle">
      <Observe/>
      <NextObject/>
      <FreePlace/>
      <Fallback name="transfer_or_skip">
        <RetryUntilSuccessful num_attempts="2">
          <Sequence name="transfer">
            <Approach/>
            <Pickup/>
            <Move/>
            <Placedown/>
            <Leave/>
          </Sequence>
        </RetryUntilSuccessful>
        <SkipObject/>
      </Fallback>
      <SafeMove/>
    </Sequence>
  </BehaviorTree>

</root>
