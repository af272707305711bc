<?xml version="1.0" encoding="UTF-8"?>
<!--
  empty_shelf: the material handling loop repeated until a shelf compartment is empty
  ("5+5 Steps of the Material Handling Loop", 3.1-3.2), clearing it into a crate.

  One taught transfer (shelf_to_crate) is replayed for every object, object-relative: the loop of
  empty_crate.xml, included, its tree EmptyCrate run as a SubTree. The objects stand in a row
  across the compartment's front, where the hand reaching in horizontally gets them; NextObject
  takes the one nearest the entry first. What makes it a shelf task (in at block height, lift
  over the lip, pull out) is in the learned skill's segments, which run in the shelf's frame
  mapped to each object. A block taken out of a shelf hangs tilted from the leaning hand, so the
  sink's places are spaced for its longer shadow (docs/objects.md). A transfer that fails is
  recovered and retried once, as in empty_crate.xml: a held block is put back into the shelf along
  the way it came out (lift over the lip backwards), the empty hand pulled out of the shelf the way
  it went in.

  Blackboard keys the caller sets: source (the shelf), sink (the crate), skill (the learned
  shelf_to_crate transfer), optionally stack (never, when_full, always); {object} is written by
  NextObject. The run supplies the object loop (services["objects"]) with the taught object.
-->
<root BTCPP_format="4" main_tree_to_execute="EmptyShelf">

  <include path="empty_crate.xml"/>

  <BehaviorTree ID="EmptyShelf">
    <SubTree ID="EmptyCrate" _autoremap="true"/>
  </BehaviorTree>

</root>
