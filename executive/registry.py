"""Node models: what a tree file may name, which ports each node has, and how it is built.

The XML layer (:mod:`executive.trees`) reads ``<Approach source="{source}" .../>``, looks the tag
up in a :class:`Registry`, checks the attributes against the model's :class:`Port` list, and calls
the model's factory with a :class:`NodeArgs`. The same models are exported as a Groot2
``TreeNodesModel`` so trees can be edited visually.

A port value is either a literal (``num_attempts="3"``) or a blackboard reference
(``source="{source}"``); both arrive as a :class:`PortValue` that a node reads when it ticks, so
a reference sees the value current at that tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Protocol

import py_trees

Direction = Literal["input", "output", "inout"]
Category = Literal["Action", "Condition", "Control", "Decorator"]


@dataclass(frozen=True)
class Port:
    """One declared port of a node model."""

    name: str
    type: type = str
    direction: Direction = "input"
    required: bool = True
    default: Any = None
    description: str = ""


class PortValue(Protocol):
    """A port as a node sees it at run time."""

    def get(self) -> Any:
        """The current value (literal converted to the port's type, or read from the blackboard)."""

    def set(self, value: Any) -> None:
        """Write an output port (only valid for blackboard references)."""


@dataclass
class NodeArgs:
    """Everything a factory needs to build one node of a tree."""

    name: str
    ports: dict[str, PortValue]
    children: list[py_trees.behaviour.Behaviour] = field(default_factory=list)
    context: Any = None  # the executive's runtime services (executive.context.Context)


@dataclass(frozen=True)
class NodeModel:
    """A node type as tree files see it: tag, category, ports, and how to build it."""

    type_name: str
    category: Category
    factory: Callable[[NodeArgs], py_trees.behaviour.Behaviour]
    ports: tuple[Port, ...] = ()
    description: str = ""
    min_children: int = 0
    max_children: int | None = 0  # None: any number

    def port(self, name: str) -> Port | None:
        for p in self.ports:
            if p.name == name:
                return p
        return None


class Registry:
    """The set of node models a tree may use, keyed by XML tag."""

    def __init__(self) -> None:
        self._models: dict[str, NodeModel] = {}

    def add(self, model: NodeModel) -> None:
        if model.type_name in self._models:
            raise ValueError(f"node type {model.type_name!r} registered twice")
        self._models[model.type_name] = model

    def get(self, type_name: str) -> NodeModel | None:
        return self._models.get(type_name)

    def names(self) -> list[str]:
        return sorted(self._models)

    def models(self) -> list[NodeModel]:
        return [self._models[n] for n in self.names()]

    def __contains__(self, type_name: str) -> bool:
        return type_name in self._models
