"""The way the current transfer came: the paths its steps were given, and that way retraced.

A transfer that fails half-way leaves the robot somewhere on the paths of the rules it ran
(approach, pickup, move, ...). The way back to a pose whose start state is known (the grasp
pose, where the object stood; a point clear of every container) is that way itself, travelled
backwards: a path that came from the demonstration (each rule's DMP rollout, mapped into the
object's frames), that the robot has just travelled, and that the planner checks again like any
segment before anything moves (:mod:`executive.recovery`).

:class:`Trail` keeps the parts each step of the current attempt was given, in rule order (the
object loop's segment provider records them, :class:`executive.object_loop.LoopSegments`);
:func:`retrace` turns the samples from the start of a stretch of them up to where the robot is
into one :class:`~executive.segment.CartesianPath` that runs backwards, at the taught timing
reversed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handloop.executive.segment import CartesianPath, GripperAction, Part

TRANSFER = ("approach", "pickup", "move", "placedown", "leave")
"""The rules of one transfer in the order they run (a trail's steps are kept in this order)."""

ON_TRAIL = 0.02  # m: the TCP this close to a sample of the trail is on it (a stop mid-path brakes within this)


class OffTrail(LookupError):
    """The robot is not on the way it came (or nothing was recorded): there is no way back to retrace."""


@dataclass
class Trail:
    """The parts each step of the current attempt was given (the latest, where a step asked twice)."""

    parts: dict[str, list[Part]] = field(default_factory=dict)

    def record(self, step: str, parts: list[Part]) -> None:
        """Keep ``step``'s parts; an approach begins a new attempt, and with it a new trail."""
        if step == "approach":
            self.parts.clear()
        if step in TRANSFER:
            self.parts[step] = list(parts)

    def paths(self, steps: tuple[str, ...] = TRANSFER) -> list[CartesianPath]:
        """The Cartesian paths of ``steps`` (those recorded), in rule order."""
        return [p for s in TRANSFER if s in steps for p in self.parts.get(s, []) if isinstance(p, CartesianPath)]

    def held(self) -> list[CartesianPath]:
        """The paths travelled with the object in the hand: pickup's after its grasp, then move's and
        placedown's. Their first sample is the grasp pose, where the object stood."""
        after: list[CartesianPath] = []
        grasped = False
        for p in self.parts.get("pickup", []):
            grasped = grasped or (isinstance(p, GripperAction) and p.kind == "grasp")
            if grasped and isinstance(p, CartesianPath):
                after.append(p)
        return after + self.paths(("move", "placedown")) if after else []


def samples(paths: list[CartesianPath]) -> tuple[np.ndarray, np.ndarray]:
    """The paths joined end to end: times (from 0, each path after the one before) and poses.

    Each path starts where the one before ended, so the joint's repeated sample is dropped.
    """
    ts: list[np.ndarray] = []
    Ts: list[np.ndarray] = []
    t0 = 0.0
    for p in paths:
        t = np.asarray(p.t, float) - float(p.t[0]) + t0
        T = np.asarray(p.T, float)
        if ts:
            t, T = t[1:], T[1:]
        if len(t):
            ts.append(t)
            Ts.append(T)
            t0 = float(t[-1])
    if not ts:
        return np.zeros(0), np.zeros((0, 4, 4))
    return np.concatenate(ts), np.concatenate(Ts)


def nearest(T: np.ndarray, tcp: np.ndarray) -> tuple[int, float]:
    """The sample of ``T`` nearest the TCP position (the latest of equally near ones: a stop at a
    path's end is at the next path's start) and its distance (m)."""
    d = np.linalg.norm(T[:, :3, 3] - tcp[:3, 3], axis=1)
    i = int(np.flatnonzero(d <= d.min() + 1e-4)[-1])
    return i, float(d[i])


def retrace(name: str, paths: list[CartesianPath], tcp: np.ndarray, back_to: int = 0) -> CartesianPath | None:
    """The way ``paths`` came, backwards, from where the TCP is (``tcp``) to their sample
    ``back_to`` (0: their start), at the taught timing reversed; None when the TCP is there already.

    Raises :class:`OffTrail` when nothing was recorded or the TCP is farther than
    :data:`ON_TRAIL` from every sample of the way.
    """
    t, T = samples(paths)
    if not len(t):
        raise OffTrail(f"{name}: no path of this transfer was recorded, so there is no way back to retrace")
    i, d = nearest(T, tcp)
    if d > ON_TRAIL:
        raise OffTrail(f"{name}: the TCP is {d * 1000:.0f} mm from the way this transfer came "
                       f"(at most {ON_TRAIL * 1000:.0f} mm), so there is no way back to retrace")
    if i <= back_to:
        return None
    back = T[back_to:i + 1][::-1].copy()
    back[0] = tcp  # from where the robot is (within ON_TRAIL of the sample)
    times = t[i] - t[back_to:i + 1][::-1]
    return CartesianPath(name, times, back)


def first_before(T: np.ndarray, i: int, outside) -> int:
    """The latest sample before ``i`` (going back from it) for which ``outside(position)`` holds; 0
    when none does."""
    for k in range(i, -1, -1):
        if outside(T[k, :3, 3]):
            return k
    return 0
