<?xml version="1.0" encoding="UTF-8"?>
<!--
  empty_crate: the material handling loop repeated until the source is empty
  ("5+5 Steps of the Material Handling Loop", 3.1-3.2: O(o_j) while the source holds an object,
  I(.) while the sink has room).

  One taught transfer (crate_to_crate) is replayed for every object, object-relative: NextObject
  chooses the next object o_j (not blocked, reachable, nearest the source's entry), with the
  symmetric turn of its grasp and the free place (at a turn) its transfer plans into, and writes
  it to {object}; FreePlace gives it that place in the sink. A transfer that fails is followed by
  the subtree Recover (docs/objects.md, executive/recovery.py): if the object is still held,
  PutBack sets it down where it was picked (the way since the grasp backwards, open on the
  source floor, approach backwards); Retreat opens the empty hand and takes it out of a container
  the way it came in; SafeMove and Observe. Every motion of it is the failed transfer's own path
  retraced, planned and checked before it moves. ObjectGone then looks where the object lies: in
  the source it is chosen again at its new pose and retried once; fallen into the sink or out of
  both containers it is reported as dropped (where, and the failure). A second failure gives the
  object up (SkipObject, with the step and its unmet condition), and the loop goes on.
  Every cycle begins with Observe (with the camera: the containers and every object located
  afresh, so each transfer starts from a new picture; with ground truth it does nothing) and ends
  with SafeMove, the paper's safe transition back to the source. The loop ends
  when NextObject finds no next object (empty(source), or nothing left can be picked or brought
  to a free place) or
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

  <!-- One object: look, choose it and its place, transfer it (recovered and retried once) or give
       it up, safemove. -->
  <BehaviorTree ID="Cycle">
    <Sequence name="cycle">
      <Observe/>
      <NextObject/>
      <FreePlace/>
      <Fallback name="transfer_or_skip">
        <RetryUntilSuccessful num_attempts="2">
          <Fallback name="transfer_or_recover">
            <Sequence name="transfer">
              <Approach/>
              <Pickup/>
              <Move/>
              <Placedown/>
              <Leave/>
            </Sequence>
            <!-- The attempt failed: back to a state an approach can start from. ObjectGone fails
                 (the retry runs) while the object lies in the source, chosen again at its pose. -->
            <Sequence name="recover_then_retry">
              <SubTree ID="Recover" _autoremap="true"/>
              <ObjectGone/>
            </Sequence>
          </Fallback>
        </RetryUntilSuccessful>
        <SkipObject/>
      </Fallback>
      <SafeMove/>
    </Sequence>
  </BehaviorTree>

  <!-- After a failed attempt: the object out of the hand, put back where it was picked (never
       released in mid air), the hand out of every container, at the safe pose, a new picture.
       Fails (nothing sent) when a way back does not plan: the loop then breaks off with the reason. -->
  <BehaviorTree ID="Recover">
    <Sequence name="recover">
      <Fallback name="put_back_if_held">
        <GripperEmpty/>
        <PutBack/>
      </Fallback>
      <Retreat/>
      <SafeMove/>
      <Observe/>
    </Sequence>
  </BehaviorTree>

</root>
