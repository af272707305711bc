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
from typing import IO, Iterator

import py_trees
from py_trees.common import Status

from executive.world import WorldState


def _walk(node: py_trees.behaviour.Behaviour, prefix: str = "") -> Iterator[tuple[str, py_trees.behaviour.Behaviour]]:
    path = f"{prefix}/{node.name}"
    yield path, node
    for child in node.children:
        yield from _walk(child, path)


class TransitionLog:
    """Appends status transitions of a tree to a JSON-lines file (or keeps them in memory)."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path else None
        self._out: IO[str] | None = self.path.open("w") if self.path else None
        self._last: dict[int, Status] = {}
        self.entries: list[dict] = []

    def record(self, root: py_trees.behaviour.Behaviour, t: float, world: WorldState, note: str = "") -> None:
        """Compare every node's status with the previous tick and log the changes."""
        boundary = False
        starts, ends = [], []
        for path, node in _walk(root):
            old = self._last.get(id(node), Status.INVALID)
            if node.status != old:
                entry = {"t": round(t, 4), "node": path, "from": old.name, "to": node.status.name,
                         "feedback": node.feedback_message}
                (ends if node.status in (Status.SUCCESS, Status.FAILURE) else starts).append(entry)
                self._last[id(node)] = node.status
                boundary |= hasattr(node, "step")
        # Parents start before their children and finish after them, as a reader expects.
        for entry in starts + ends[::-1]:
            self._write(entry)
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
        if "world" in e:
            if show_world:
                w = e["world"]["robot"]
                lines.append(f"{e['t']:9.3f}s   world: holding={w['holding']} tcp in={w['inside']} width={w['gripper_width']}")
            continue
        mark = "x" if e["to"] == "FAILURE" else ("+" if e["to"] == "SUCCESS" else " ")
        fb = f"  -- {e['feedback']}" if e.get("feedback") else ""
        lines.append(f"{e['t']:9.3f}s {mark} {e['node']}: {e['from']} -> {e['to']}{fb}")
    return lines
