"""What a top-down parallel grasp of a block occupies on a container's floor, seen from above.

The fingers of an open gripper stand on both sides of the block along the hand's closing axis
(the TCP's y axis, as on the Panda), so a block can be grasped only where there is room for them:
away from the walls and from the other blocks. Three consumers share this one footprint so that
they agree: the sim's scene generator (every generated source can be emptied), the free places of
the sink (:mod:`executive.sink_places`: a block set down leaves room for the fingers that let it
go, and for the next one) and the next-object choice (:mod:`executive.object_loop`), which ranks
the candidates before the planner has the last word.

Sizes are read from the Panda URDF's finger collision boxes: a finger is 22 mm wide and reaches
up to 26 mm outward from its inner face (15 mm at the pad, 25-26 mm at its upper boxes, which at
a 4 cm block's grasp height pass at the height of a neighbour's top and of the crate's walls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handloop.executive import geometry as g

FINGER_WIDTH = 0.022  # m: across the closing axis
FINGER_OUT = 0.026  # m: from a finger's inner face to its outermost collision box
CLEARANCE = 0.003  # m: the planner's clearance
SETTLE = 0.003  # m: what a block may shift while it settles after it is let go
MARGIN = CLEARANCE + SETTLE  # m: kept around a block where one is still to be set down or grasped


@dataclass(frozen=True)
class GraspFootprint:
    """The footprint of a block and the open fingers around it.

    ``size``: the block's extent (x, y) in its own frame; ``opening``: how far apart the fingers
    stand while they are around it (the width the gripper is open to on approach and release).
    A grasp is described by its frame on the floor: ``(x, y, yaw)`` of the TCP projected down,
    the fingers closing along its y axis.
    """

    size: tuple[float, float]
    opening: float
    finger_width: float = FINGER_WIDTH
    finger_out: float = FINGER_OUT

    def block(self, x: float, y: float, yaw: float, grow: float = 0.0) -> np.ndarray:
        """The block's outline (4, 2) at ``(x, y, yaw)``, grown by ``grow`` on every side."""
        return g.rectangle(x, y, yaw, (self.size[0] / 2 + grow, self.size[1] / 2 + grow))

    def fingers(self, x: float, y: float, yaw: float) -> list[np.ndarray]:
        """The two open fingers' outlines (4, 2 each) around a grasp frame at ``(x, y, yaw)``."""
        offset = self.opening / 2 + self.finger_out / 2
        n = np.array([-np.sin(yaw), np.cos(yaw)])  # the closing axis (the grasp frame's y)
        half = (self.finger_width / 2, self.finger_out / 2)
        return [g.rectangle(x + s * offset * n[0], y + s * offset * n[1], yaw, half) for s in (-1.0, 1.0)]

    def reach(self) -> float:
        """How far the open fingers reach from the grasp centre along the closing axis."""
        return self.opening / 2 + self.finger_out


def inside(outline: np.ndarray, half: tuple[float, float], margin: float = 0.0) -> bool:
    """Whether an outline (N, 2) lies in the axis-aligned rectangle ``|x| <= half[0] - margin``,
    ``|y| <= half[1] - margin`` (a container's inner floor in its own frame)."""
    return bool(np.all(np.abs(outline[:, 0]) <= half[0] - margin) and np.all(np.abs(outline[:, 1]) <= half[1] - margin))


def grasp_blocked(fp: GraspFootprint, grasp: tuple[float, float, float], floor_half: tuple[float, float],
                  others: dict[str, np.ndarray], margin: float = MARGIN) -> str | None:
    """Why the open fingers of a grasp at ``grasp`` (x, y, yaw in the container frame) do not fit,
    or None when they do: a wall, or the first other block (id -> outline) they would touch."""
    for finger in fp.fingers(*grasp):
        if not inside(finger, floor_half, margin):
            return "a finger would touch a wall"
        for oid, outline in others.items():
            if not g.convex_apart(finger, outline, margin):
                return f"a finger would touch {oid}"
    return None
