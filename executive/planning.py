"""The step nodes' planner: the world state as a planning scene, then the motion pipeline.

:class:`WorldStepPlanner` is what :class:`executive.context.StepPlanner` names: it turns the
observed world (containers where they were located, lids at their observed angles, free blocks
where they were seen, the block in the gripper attached at its observed grip) into an
:class:`~executive.motion.collision.PlanningScene`, picks the contacts the step allows, and hands
the parts to :class:`~executive.motion.planner.TrajectoryPlanner` (IK, FCL, ruckig).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.context import StepPlan
from handloop.executive.motion.allowed import allowed_contacts
from handloop.executive.motion.blend import Leg, plan_blended
from handloop.executive.motion.collision import HeldObject, PlanningScene
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.motion.planner import TrajectoryPlanner
from handloop.executive.motion.repair import JoinRepair
from handloop.executive.robot_model import PANDA, RobotModel
from handloop.executive.rules import Roles
from handloop.executive.segment import Part
from handloop.executive.world import WorldState

CLEARANCE = 0.003
"""m: how close the planned robot may come to anything it is not allowed to touch. Below the
teacher's own margins (a demonstrated grasp passes crate walls at about 5 mm), above the sim's
tracking error (0.02 mm) and the perception error measured in the sim (0.2 mm)."""


def planning_scene(world: WorldState) -> PlanningScene:
    """What the planner must not hit, as the world state knows it now."""
    held = None
    holding = world.robot.holding
    if holding is not None:
        b = world.blocks[holding]
        held = HeldObject(b.id, tuple(0.5 * s for s in b.size), g.inverse(world.robot.T_world_tcp) @ b.T_world)
    lids = {c.id: c.lid_angle for c in world.containers.values() if c.lid_angle is not None}
    blocks = {b.id: b.T_world for b in world.blocks.values() if b.id != holding}
    scene = world.scene
    lost = {b.id for b in world.blocks.values() if b.lost}
    if lost:  # nowhere known (executive.world.BlockState.lost): no obstacle until it is found, not even where it was laid out
        scene = replace(scene, blocks=[b for b in scene.blocks if b.id not in lost])
    return PlanningScene.from_scene(scene, lids, blocks, held, finger_opening=world.robot.gripper_width,
                                    container_poses=world.container_poses())


class WorldStepPlanner:
    """Plans a step's parts against the observed world; raises ``PlanningError`` when it cannot."""

    def __init__(self, planner: TrajectoryPlanner | None = None, robot: RobotModel = PANDA, speed: float = 1.0) -> None:
        """``robot``: the arm to plan for, when no ``planner`` is given (its kinematics, limits, home);
        ``speed``: its pace (1: as taught, ``math.inf``: as fast as the limits allow, :mod:`executive.motion.pace`)."""
        self.planner = planner or TrajectoryPlanner(clearance=CLEARANCE, panda=ArmKinematics(robot), repair=JoinRepair(),
                                                    speed=speed)
        self._tick_kinematics: ArmKinematics | None = None

    def plan_step(self, step: str, parts: list[Part], q_start: np.ndarray, world: WorldState, roles: Roles) -> StepPlan:
        return self.plan_from(step, parts, q_start, planning_scene(world), roles)

    def plan_from(self, step: str, parts: list[Part], q_start: np.ndarray, scene: PlanningScene, roles: Roles) -> StepPlan:
        """Plan against ``scene`` instead of the observed world (a predicted one: planning ahead)."""
        allowed = allowed_contacts(step, roles.source or "", roles.sink or "", roles.object)
        p = self.planner.plan(step, parts, q_start, scene, allowed)
        # The deviation from the taught path is computed when read; only logs and benchmarks need it.
        return StepPlan(p.items, p.ms.get("total", 0.0), dict(p.ms), list(p.repairs), p.q_end, p.scene)

    @property
    def blends(self) -> bool:
        """Whether chained rules are blended (executive.blending): only when re-timed (``--speed``);
        at the taught speed every rule keeps the demonstration's own timing, which rests at its ends."""
        return self.planner.speed != 1.0

    def plan_blend(self, legs: list[tuple[str, list[Part], Roles]], q_start: np.ndarray, scene: PlanningScene) -> StepPlan:
        """Plan rules ``legs`` (step, parts, roles) as one motion (:mod:`executive.motion.blend`)."""
        chain = [Leg(step, parts, allowed_contacts(step, roles.source or "", roles.sink or "", roles.object))
                 for step, parts, roles in legs]
        b = plan_blended(self.planner, chain, q_start, scene)
        return StepPlan(b.items, b.ms["total"], dict(b.ms), [], b.q_end, b.scene,
                        legs=[(leg.step, t, q) for leg, t, q in zip(chain, b.junctions, b.q_junctions)])

    def fk(self, q: np.ndarray) -> np.ndarray:
        """The TCP pose at joints ``q`` (where a rule planned ahead starts).

        Asked on the tick's thread while the worker may plan: with kinematics of its own (one
        pinocchio ``Data`` is not thread-safe, :class:`~executive.motion.kinematics.ArmKinematics`).
        """
        if self._tick_kinematics is None:
            self._tick_kinematics = ArmKinematics(self.planner.panda.robot)
        return self._tick_kinematics.fk(q)

    def scene_of(self, world: WorldState) -> PlanningScene:
        return planning_scene(world)
