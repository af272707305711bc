"""Condition nodes over the world state, for trees that branch on what is observed.

Each wraps one predicate of :class:`executive.world.WorldState`: SUCCESS when it holds, FAILURE
(with the predicate's reason as feedback) when not. They never send motion.
"""

from __future__ import annotations

from typing import Callable

import py_trees
from py_trees.common import Status

from handloop.executive.context import Context
from handloop.executive.registry import NodeArgs, NodeModel, Port
from handloop.executive.world import Check, WorldState


class WorldCondition(py_trees.behaviour.Behaviour):
    """Ticks a predicate of the observed world."""

    def __init__(self, args: NodeArgs, predicate: Callable[[WorldState, dict], Check]) -> None:
        super().__init__(name=args.name)
        self.ports = args.ports
        self.ctx: Context = args.context
        self.predicate = predicate

    def update(self) -> Status:
        values = {k: p.get() for k, p in self.ports.items()}
        try:
            check = self.predicate(self.ctx.world, values)
        except KeyError as e:
            self.feedback_message = str(e.args[0])
            return Status.FAILURE
        self.feedback_message = check.statement if check else f"{check.statement} does not hold: {check.detail}"
        return Status.SUCCESS if check else Status.FAILURE


_OBJECT = Port("object", str, description="id of the object")
_CONTAINER = Port("container", str, description="id of the container")

_CONDITIONS: tuple[tuple[str, tuple[Port, ...], Callable[[WorldState, dict], Check], str], ...] = (
    ("ObjectIn", (_OBJECT, _CONTAINER), lambda w, v: w.contains(v["container"], v["object"]), "the container holds the object"),
    ("GripperEmpty", (), lambda w, v: w.gripper_empty(), "the gripper holds nothing: R(.)"),
    ("Holding", (_OBJECT,), lambda w, v: w.holding(v["object"]), "the gripper holds the object: R(o_j)"),
    ("ContainerOpen", (_CONTAINER,), lambda w, v: w.is_open(v["container"]), "the container has no lid or its lid is open"),
    ("ContainerClosed", (_CONTAINER,), lambda w, v: w.is_closed(v["container"]), "the container's lid is closed"),
    ("ContainerLocated", (_CONTAINER,), lambda w, v: w.is_located(v["container"]), "perception trusts the container's pose"),
)


def condition_models() -> list[NodeModel]:
    """Node models of the world-state conditions."""
    return [
        NodeModel(name, "Condition", lambda a, p=pred: WorldCondition(a, p), ports, doc)
        for name, ports, pred, doc in _CONDITIONS
    ]
