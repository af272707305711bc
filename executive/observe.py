"""The Observe node: refresh source and sink poses from the camera before (or during) a task.

With ``--perception camera`` the world state does not get container poses from the sim's
ground truth; this node is the only way they enter. It asks the perception service (see
:mod:`executive.perception`) to locate the containers, writes every located pose into the world
state, and marks the rest as not located, so a step that reaches into them fails its start
state (``located(crate_a)``) instead of driving into a wall at a stale pose.

Where the run also has an object perception service (``services["object_perception"]``,
:class:`executive.perception.objects.ObjectLocator`), the node then locates every object in the
located containers and writes their poses into the world state; an object it cannot locate
(not seen, or rejected with the reason) fails the node, as a container does. The object loop
observes at the start of every cycle, so each transfer starts from a fresh picture.
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol

import numpy as np
import py_trees
from py_trees.common import Status

from handloop.executive import geometry as g
from handloop.executive import causes
from handloop.executive.context import Context, StepRecord
from handloop.executive.registry import NodeArgs, NodeModel, Port


class ContainerEstimate(Protocol):
    id: str
    status: str  # "located" | "not_seen" | "rejected"
    pose: tuple[float, float, float] | None  # x, y (m), yaw (rad)
    reason: str


class Locator(Protocol):
    def locate(self) -> list[ContainerEstimate]: ...


class ObjectEstimate(Protocol):
    id: str
    status: str  # "located" | "not_seen" | "rejected"
    reason: str

    @property
    def T_world(self) -> np.ndarray | None: ...


class ObjectLocator(Protocol):
    def locate(self, containers: Mapping[str, np.ndarray]) -> list[ObjectEstimate]: ...


class Observe(py_trees.behaviour.Behaviour):
    """Locates the named containers; SUCCESS when all are located, FAILURE naming those that are not."""

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(name=args.name or "Observe")
        self.ports = args.ports
        self.ctx: Context = args.context
        self.objects_located: int | None = None  # by the last tick, when the run locates objects

    def _wanted(self) -> list[str]:
        names: list[Any] = [p.get() for k, p in self.ports.items() if k in ("source", "sink")]
        return [n for n in names if n]

    def update(self) -> Status:
        locator: Locator | None = self.ctx.services.get("perception")
        if locator is None:
            self.feedback_message = "observe: ground truth (no camera configured)"
            return Status.SUCCESS
        estimates = {e.id: e for e in locator.locate()}
        world = self.ctx.world
        problems = []
        for cid in self._wanted():
            e = estimates.get(cid)
            if e is None or e.status != "located" or e.pose is None:
                world.set_located(cid, False)
                problems.append(f"{cid} {e.status.replace('_', ' ') if e else 'not seen'}" + (f" ({e.reason})" if e and e.reason else ""))
                continue
            if not np.all(np.isfinite(e.pose)):  # a broken estimate must not move a container
                world.set_located(cid, False)
                problems.append(f"{cid} rejected (pose {tuple(e.pose)} is not finite)")
                continue
            world.containers[cid].T_world = g.planar(*e.pose)
            world.set_located(cid, True)
        if not problems:
            problems = self._objects()
        world.update_derived()
        if problems:
            self.feedback_message = "observe: " + "; ".join(problems)
            # Recorded like a failed step, so a report says the camera stopped the task before anything moved.
            now = self.ctx.clock.now()
            self.ctx.records.append(StepRecord("observe", self.name, "FAILURE", now, now, self.feedback_message,
                                               cause=causes.PERCEPTION_REJECTED))
            return Status.FAILURE
        self.feedback_message = "observe: " + ", ".join(
            f"{cid} at ({world.containers[cid].T_world[0, 3]:.3f}, {world.containers[cid].T_world[1, 3]:.3f}, "
            f"{np.degrees(g.planar_of(world.containers[cid].T_world)[2]):.1f} deg)" for cid in self._wanted()) + (
            f"; {self.objects_located} objects located" if self.objects_located is not None else "")
        return Status.SUCCESS

    def _objects(self) -> list[str]:
        """Locate the objects in the located containers and write their poses; why some could not be."""
        locator: ObjectLocator | None = self.ctx.services.get("object_perception")
        if locator is None:
            return []
        world = self.ctx.world
        located = {cid: c.T_world for cid, c in world.containers.items() if c.located}
        problems = []
        for e in locator.locate(located):
            if e.id == world.robot.holding or e.id not in world.blocks:
                continue  # a held object is where the grip is (the fingers hide its marker)
            T = e.T_world
            if e.status != "located" or T is None:
                problems.append(f"{e.id} {e.status.replace('_', ' ')}" + (f" ({e.reason})" if e.reason else ""))
            elif not np.all(np.isfinite(T)):
                problems.append(f"{e.id} rejected (pose is not finite)")
            else:
                world.blocks[e.id].T_world = T
        self.objects_located = None if problems else len(world.blocks) - (world.robot.holding is not None)
        return problems


def observe_models() -> list[NodeModel]:
    ports = (Port("source", str, required=False, default="{source}", description="id of the source container to locate"),
             Port("sink", str, required=False, default="{sink}", description="id of the sink container to locate"))
    return [NodeModel("Observe", "Action", Observe, ports, Observe.__doc__ or "")]
