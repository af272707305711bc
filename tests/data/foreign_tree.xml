<?xml version="1.0" encoding="UTF-8"?>
<!--
  A tree in the style of another project (a mobile base that drives to a charging dock, in the
  manner of ROS 2 navigation trees), written for handloop's tests. It is valid BehaviorTree.CPP
  v4, but uses node types handloop does not provide: `handloop tree validate` must list each
  of them with its line, not crash.
-->
<root BTCPP_format="4" main_tree_to_execute="DriveToDock">
  <BehaviorTree ID="DriveToDock">
    <RecoveryNode number_of_retries="3" name="DockWithRecovery">
      <PipelineSequence name="PlanAndFollow">
        <RateController hz="2.0">
          <ComputePathToPose goal="{dock_pose}" path="{path}" planner_id="GridBased"/>
        </RateController>
        <FollowPath path="{path}" controller_id="FollowPath"/>
      </PipelineSequence>
      <ReactiveFallback name="RecoveryActions">
        <GoalUpdated/>
        <Sequence>
          <ClearEntireCostmap service_name="local_costmap/clear_entirely_local_costmap"/>
          <Wait wait_duration="2"/>
          <BackUp backup_dist="0.3" backup_speed="0.05"/>
        </Sequence>
      </ReactiveFallback>
    </RecoveryNode>
  </BehaviorTree>
</root>
