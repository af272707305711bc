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
import math
from pathlib import Path
from typing import IO

import py_trees
from py_trees.common import Status

from handloop.executive.input_limits import parse_json, read_lines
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
        last = self._last
        # Every tick visits every node: the statuses as locals (an Enum member's lookup is not free).
        invalid, success, failure = Status.INVALID, Status.SUCCESS, Status.FAILURE

        def visit(node: py_trees.behaviour.Behaviour, path: str) -> None:
            status = node.status
            old = last.get(id(node), invalid)
            entry = None
            if status is not old:  # most ticks change nothing: build the entry only for a change
                entry = {"t": round(t, 4), "node": path, "from": old.name, "to": status.name,
                         "feedback": node.feedback_message}
                last[id(node)] = status
            terminal = status is success or status is failure
            if entry is not None and not terminal:
                changes.append((node, entry))
            for child in node.children:
                visit(child, f"{path}/{child.name}")
            if entry is not None and terminal:
                changes.append((node, entry))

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


class LogError(ValueError):
    """A transition log that cannot be replayed; the message names the file, line and field."""


STATUSES = tuple(s.name for s in Status)


def replay(path: str | Path, show_world: bool = False) -> list[str]:
    """The lines of a transition log as a readable history, failures marked.

    The log may come from another machine or a crashed run, so every line is checked before it
    is printed; a bad one raises :class:`LogError` with ``FILE:LINE`` and the reason.
    """
    lines = []
    for n, raw in enumerate(read_lines(path, "MAX_LOG_FILE_BYTES", "MAX_LOG_LINE_BYTES", LogError), 1):
        if not raw.strip():
            continue
        e = parse_json(raw, LogError, f"{path}:{n}")
        if not isinstance(e, dict) or ("world" not in e and not {"t", "node", "from", "to"} <= set(e)):
            raise LogError(f"{path}:{n}: not a transition (needs t, node, from, to)")
        t = _time(e.get("t"), f"{path}:{n}")
        if "world" in e:
            if show_world:
                w = _field(_field(e, "world", path, n), "robot", path, n)
                lines.append(f"{t:9.3f}s   world: holding={_field(w, 'holding', path, n)} "
                             f"tcp in={_field(w, 'inside', path, n)} width={_field(w, 'gripper_width', path, n)}")
            continue
        for key in ("node", "from", "to"):
            if not isinstance(e[key], str):
                raise LogError(f"{path}:{n}: {key} must be a string, got {type(e[key]).__name__}")
        for key in ("from", "to"):
            if e[key] not in STATUSES:
                raise LogError(f"{path}:{n}: {key} must be one of {', '.join(STATUSES)}, got {e[key][:40]!r}")
        mark = "x" if e["to"] == "FAILURE" else ("+" if e["to"] == "SUCCESS" else " ")
        fb = f"  -- {e['feedback']}" if e.get("feedback") else ""
        lines.append(f"{t:9.3f}s {mark} {e['node']}: {e['from']} -> {e['to']}{fb}")
    return lines


# A run's time on the robot's clock; beyond a year it is no time a run of handloop takes.
MAX_LOG_TIME_S = 365 * 24 * 3600.0


def _time(v: object, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 <= v <= MAX_LOG_TIME_S:
        shown = "null" if v is None else (f"a JSON {type(v).__name__}" if isinstance(v, (list, dict, str)) else repr(v)[:40])
        raise LogError(f"{where}: t must be a time in seconds between 0 and {MAX_LOG_TIME_S:g}, got {shown}")
    return float(v)


def _field(d: object, key: str, path: str | Path, n: int) -> object:
    if not isinstance(d, dict) or key not in d:
        raise LogError(f"{path}:{n}: world entry has no {key!r}")
    return d[key]
