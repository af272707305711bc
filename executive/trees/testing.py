"""Scripted nodes for tick-by-tick tests of trees, without robot, world or skills.

``<Script name="a" script="RRS"/>`` returns RUNNING, RUNNING, SUCCESS on its first three
updates and then repeats its last letter (R, S, F). Every node writes what happens to it into a
shared :class:`Journal` (the tree's context): ticks with their status, and halts (terminate
with INVALID while RUNNING), so a test can assert on exactly which nodes ran when. A Journal
also carries a manual clock for Timeout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import py_trees
from py_trees.common import Status

from handloop.executive.registry import NodeArgs, NodeModel, Port, Registry
from handloop.executive.trees.builtins import builtin_models

_LETTERS = {"R": Status.RUNNING, "S": Status.SUCCESS, "F": Status.FAILURE}


@dataclass
class ManualClock:
    """A clock that only moves when told (seconds)."""

    t: float = 0.0

    def now(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


@dataclass
class Journal:
    """The context of scripted trees: what happened, in order, and the clock."""

    events: list[tuple[Any, ...]] = field(default_factory=list)
    clock: ManualClock = field(default_factory=ManualClock)

    def ticks(self) -> list[str]:
        """Names of the scripted nodes in the order they were ticked."""
        return [e[1] for e in self.events if e[0] == "tick"]

    def halts(self) -> list[str]:
        """Names of the scripted nodes that were halted while RUNNING, in order."""
        return [e[1] for e in self.events if e[0] == "halt"]

    def clear(self) -> None:
        self.events.clear()


class Script(py_trees.behaviour.Behaviour):
    """A leaf that plays back a status script and journals ticks, reads and halts."""

    def __init__(self, args: NodeArgs):
        super().__init__(name=args.name)
        self.ports = args.ports
        self.journal: Journal = args.context
        self.script = str(self.ports["script"].get())
        self.played = 0

    def update(self) -> Status:
        letter = self.script[min(self.played, len(self.script) - 1)]
        self.played += 1
        status = _LETTERS[letter]
        value = self.ports["value"].get()
        if value is not None:
            self.journal.events.append(("read", self.name, value))
        self.ports["out"].set(f"{self.name}#{self.played}")
        self.journal.events.append(("tick", self.name, status))
        return status

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.status == Status.RUNNING:
            self.journal.events.append(("halt", self.name))


def _script_factory(args: NodeArgs) -> Script:
    script = str(args.ports["script"].get())
    if not script or set(script) - set(_LETTERS):
        raise ValueError(f"Script: script={script!r} must be letters R, S, F")
    return Script(args)


SCRIPT_PORTS = (
    Port("script", str, description="statuses to return, one letter per update: R, S, F"),
    Port("value", str, required=False, description="a value to read and journal at every tick"),
    Port("out", str, direction="output", required=False, description="written NAME#N at every tick"),
)


def scripted_registry(extra: list[NodeModel] | None = None) -> Registry:
    """The BT.CPP built-ins plus ``Script`` (an Action) and ``Check`` (the same, as a Condition)."""
    reg = Registry()
    for m in [*builtin_models(), *(extra or [])]:
        reg.add(m)
    reg.add(NodeModel("Script", "Action", _script_factory, SCRIPT_PORTS, "plays back a status script"))
    reg.add(NodeModel("Check", "Condition", _script_factory, SCRIPT_PORTS, "plays back a status script"))
    return reg
