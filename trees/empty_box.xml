<?xml version="1.0" encoding="UTF-8"?>
<!--
  empty_box: the material handling loop repeated until the source box is empty
  ("5+5 Steps of the Material Handling Loop", 3.2.2: pre- and post-processing of source and sink).

  One taught transfer (box_to_box) is replayed for every object, object-relative: the loop of
  empty_crate.xml, included, its tree EmptyCrate run as a SubTree. The boxes are opened once
  before the loop (PreSink, then PreSource, in the paper's order) and closed once after it
  (PostSink, then PostSource): opening and closing a lid for every object would only cost time, and the
  lids stay open, out of the way behind the boxes, while the loop runs. With the camera, the arm is
  taken out of its view before the loop's first picture (ViewClear, else SafeMove). A transfer that fails is
  recovered (the block put back, the hand out of the boxes) and retried once, as in empty_crate.xml;
  its paths back are the failed transfer's own, so they pass the open lids as it did. A final SafeMove leaves
  at the safe height, as in box_to_box. If the loop breaks off, the lids stay open and the tree
  fails with the reason.

  Blackboard keys the caller sets: source, sink (box ids), skill (the learned box_to_box
  transfer), optionally stack (never, when_full, always); {object} is written by NextObject. The
  run supplies the object loop (services["objects"]) with the taught object (docs/objects.md).
-->
<root BTCPP_format="4" main_tree_to_execute="EmptyBox">

  <include path="empty_crate.xml"/>

  <BehaviorTree ID="EmptyBox">
    <Sequence name="empty_box">
      <Observe/>
      <PreSink/>
      <PreSource/>
      <!-- The loop's first picture must show the source: PreSource leaves the hand at the open
           lid, over the box, where it hides the blocks from the camera above. If the arm covers
           anything of source or sink in the camera's picture, SafeMove takes it out of the view
           first (as every later cycle begins); with ground truth there is no picture, and
           nothing moves here. -->
      <Fallback name="view_clear_or_safemove">
        <ViewClear/>
        <SafeMove/>
      </Fallback>
      <SubTree ID="EmptyCrate" _autoremap="true"/>
      <PostSink/>
      <PostSource/>
      <SafeMove/>
    </Sequence>
  </BehaviorTree>

</root>
