"""Whole-task feasibility: plan every rule of a task, chained, before the first one moves.

A step plans only its own rule when it starts, so a task whose sixth rule cannot be planned would
stop half-way: the block already moved, a lid left open. :func:`check_task` plans all rules in
the order the tree runs them, each from the planned end state of the one before (joint state,
held object, finger opening, lid angles), against the same planner and the same segments the
steps will use. A task is started only when every rule plans; otherwise the report names the
first rule that does not, and why.

What is chained is what the planner models: after a grasp the block rides with the TCP, after a
release it stays where the TCP put it, and after a rule that opens or closes a lid (pre_/post_
source or sink) the lid stands where the handle was let go. What the physics will do differently
(a slipping grasp, a block settling) is still checked by each step's end state B when it runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from handloop.executive import causes
from handloop.executive.motion.allowed import allowed_contacts
from handloop.executive.motion.collision import Lid
from handloop.executive.motion.planner import PlanningError, TrajectoryPlanner
from handloop.executive.rules import Roles
from handloop.executive.scene import ContainerSpec
from handloop.executive.segment import CartesianPath, Frames, GripperAction, NoSegment, SegmentProvider
from handloop.executive.world import WorldState

LID_STEPS = {"pre_source": "source", "post_source": "source", "pre_sink": "sink", "post_sink": "sink"}


@dataclass
class RuleCheck:
    """How one rule planned in the chain."""

    step: str
    ok: bool
    plan_ms: float
    reason: str = ""
    cause: str = ""  # why it cannot be planned (executive.causes), "" when it can
    repair: str = ""  # what a repair changed to make the rule plan ("" when planned as taught)


@dataclass
class Feasibility:
    """The verdict over a task's rules: ``ok`` when every rule planned from the one before."""

    rules: list[RuleCheck] = field(default_factory=list)
    ms: float = 0.0

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.rules)

    @property
    def failed(self) -> RuleCheck | None:
        return next((r for r in self.rules if not r.ok), None)

    @property
    def reason(self) -> str:
        f = self.failed
        if f is None:
            return ""
        planned = [r.step for r in self.rules if r.ok]
        before = f" (planned before it: {', '.join(planned)})" if planned else ""
        return f"task not feasible, nothing moved: rule {f.step} cannot be planned{before}: {f.reason}"

    def as_dict(self) -> dict:
        return {"ok": self.ok, "ms": round(self.ms, 2), "reason": self.reason,
                "rules": [{"step": r.step, "ok": r.ok, "plan_ms": round(r.plan_ms, 2), "reason": r.reason,
                           "repair": r.repair} for r in self.rules]}


def tree_steps(root) -> list[str]:
    """The steps of a built tree's step nodes, in the order a first pass ticks them."""
    from handloop.executive.steps import step_nodes

    return [n.step for n in step_nodes(root)]


def check_tree(root, ctx, inputs) -> Feasibility | None:
    """:func:`check_task` over a built tree's steps, with the run's context and blackboard inputs.

    None when the context's planner is not the motion pipeline (a test double plans nothing to chain),
    or when the tree chooses its object while it runs (an object loop: each object's rules are
    planned when it is chosen).
    """
    from handloop.executive.object_frames import step_frames
    from handloop.executive.symmetric_grasp import choose

    planner = getattr(ctx.planner, "planner", None)
    if not isinstance(planner, TrajectoryPlanner) or not inputs.get("object"):
        return None
    roles = Roles(inputs.get("source"), inputs.get("sink"), inputs.get("object"))
    steps, skill = tree_steps(root), str(inputs.get("skill", ""))

    def check() -> Feasibility:  # with the frames the steps will run in (a symmetric grasp turn, once chosen)
        return check_task(steps, ctx.world, ctx.segments, planner, roles, skill, lambda step: step_frames(ctx, step, roles))

    return choose(check(), check, ctx, roles, skill, steps)  # refused as taught: the block's symmetric grasps


def check_task(steps: list[str], world: WorldState, segments: SegmentProvider, planner: TrajectoryPlanner, roles: Roles,
               skill: str, frames_of: Callable[[str], Frames] | None = None) -> Feasibility:
    """Plan ``steps`` in order from the world as observed now, each from the planned end of the last.

    ``frames_of``: the frames a step runs in (default: source and sink where they were observed)."""
    from handloop.executive.planning import planning_scene

    t0 = time.perf_counter()
    frames = Frames(_pose(world, roles.source), _pose(world, roles.sink))
    q = np.asarray(world.robot.q, float).copy()
    scene = planning_scene(world)
    out = Feasibility()
    for step in steps:
        t = time.perf_counter()
        try:
            parts = segments.parts(skill, step, frames_of(step) if frames_of else frames, planner.panda.fk(q))
            plan = planner.plan(step, parts, q, scene, allowed_contacts(step, roles.source or "", roles.sink or "", roles.object))
        except (PlanningError, NoSegment) as e:
            out.rules.append(RuleCheck(step, False, (time.perf_counter() - t) * 1e3, str(e), causes.of_planning(e)))
            break
        out.rules.append(RuleCheck(step, True, (time.perf_counter() - t) * 1e3, repair="; ".join(plan.repairs)))
        q, scene = plan.q_end, plan.scene
        cid = getattr(roles, LID_STEPS.get(step, ""), None) if step in LID_STEPS else None
        c = world.containers.get(cid) if cid else None
        if c is not None and c.spec.has_lid:  # where the hand let the handle go (as the planner had it, if it knew)
            scene = scene.with_lid(c.id, lid_let_go(c.spec, c.T_world, _release_tcp(parts, planner.panda.fk(q))))
    out.ms = (time.perf_counter() - t0) * 1e3
    return out


def _pose(world: WorldState, cid: str | None) -> np.ndarray:
    c = world.containers.get(cid) if cid else None
    return c.T_world if c is not None else np.eye(4)


def _release_tcp(parts: list, fallback: np.ndarray) -> np.ndarray:
    """The wanted TCP pose where the rule's last release lets the handle go (``fallback`` if none)."""
    at = fallback
    for before, part in zip(parts, parts[1:]):
        if isinstance(part, GripperAction) and part.kind in ("release", "open") and isinstance(before, CartesianPath):
            at = before.T[-1]
    return at


def lid_let_go(c: ContainerSpec, T_world_container: np.ndarray, T_world_tcp: np.ndarray) -> float:
    """The lid angle (rad) of box ``c`` standing at ``T_world_container`` whose handle is nearest the TCP that let it go."""
    return Lid(c, T_world_container).let_go(T_world_tcp[:3, 3])
