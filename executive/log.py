"""Transition logs: which node changed status when, and why; replayed as the tree's history.

The question users of behaviour-tree executives ask most is which node failed and why. Every
run writes JSON lines, one per status change::

    {"t": 3.41, "node": "/crate_to_crate/Pick/Approach", "from": "RUNNING", "to": "SUCCESS",
     "feedback": "approach: done"}

plus one ``{"t": ..., "world": {...}}`` line whenever a step node starts or ends (the world
state at each step boundary). ``handloop replay LOG`` prints them back.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO

import py_trees
from py_trees.common import Status

from handloop.executive.world import WorldState


class TransitionLog:
    """Appends status transitions of a tree to a JSON-lines file (or keeps them in memory)."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path else None
        self._out: IO[str] | None = self.path.open("w") if self.path else None
        self._last: dict[int, Status] = {}
        self.entries: list[dict] = []

    def record(self, root: py_trees.behaviour.Behaviour, t: float, world: WorldState, note: str = "") -> None:
        """Compare every node's status with the previous tick and log the changes."""
        changes: list[tuple[py_trees.behaviour.Behaviour, dict]] = []

        # Depth first: a node's start is written on the way down, its end on the way up, so an
        # earlier sibling finishes before a later one starts and children before their parent.
        def visit(node: py_trees.behaviour.Behaviour, path: str) -> None:
            old = self._last.get(id(node), Status.INVALID)
            changed = node.status != old
            entry = {"t": round(t, 4), "node": path, "from": old.name, "to": node.status.name,
                     "feedback": node.feedback_message}
            terminal = node.status in (Status.SUCCESS, Status.FAILURE)
            if changed and not terminal:
                changes.append((node, entry))
            for child in node.children:
                visit(child, f"{path}/{child.name}")
            if changed and terminal:
                changes.append((node, entry))
            self._last[id(node)] = node.status

        visit(root, f"/{root.name}")
        for _, entry in changes:
            self._write(entry)
        boundary = any(hasattr(node, "step") for node, _ in changes)
        if boundary or note:
            self._write({"t": round(t, 4), "world": world.snapshot(), **({"note": note} if note else {})})

    def _write(self, entry: dict) -> None:
        self.entries.append(entry)
        if self._out is not None:
            self._out.write(json.dumps(entry) + "\n")
            self._out.flush()

    def close(self) -> None:
        if self._out is not None:
            self._out.close()
            self._out = None


def replay(path: str | Path, show_world: bool = False) -> list[str]:
    """The lines of a transition log as a readable history, failures marked."""
    lines = []
    for n, raw in enumerate(Path(path).read_text().splitlines(), 1):
        if not raw.strip():
            continue
        try:
            e = json.loads(raw)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}:{n}: not a JSON line: {err.msg}") from None
        if not isinstance(e, dict) or ("world" not in e and not {"t", "node", "from", "to"} <= set(e)):
            raise ValueError(f"{path}:{n}: not a transition (needs t, node, from, to)")
        if "world" in e:
            if show_world:
                w = e["world"]["robot"]
                lines.append(f"{e['t']:9.3f}s   world: holding={w['holding']} tcp in={w['inside']} width={w['gripper_width']}")
            continue
        mark = "x" if e["to"] == "FAILURE" else ("+" if e["to"] == "SUCCESS" else " ")
        fb = f"  -- {e['feedback']}" if e.get("feedback") else ""
        lines.append(f"{e['t']:9.3f}s {mark} {e['node']}: {e['from']} -> {e['to']}{fb}")
    return lines
