"""Object-relative frames: the one taught transfer replayed for an object anywhere in the source.

The paper runs approach and pickup in the source frame and placedown and leave in the sink frame
(3.2.3). With one object at the taught spot that is enough; with many, each lies elsewhere in the
source and goes to another place in the sink. As MimicGen replays object-centric segments, the
taught segment is mapped from the taught object pose to the current one: the frame a pick step
runs in is

    T_world_source @ T_source_object(now) @ inv(T_source_object(taught))

so a TCP pose taught in the source frame, relative to the taught object, lands at the same pose
relative to the object now; likewise place steps (and move, whose goal is placedown's start) run
in ``T_world_sink @ T_sink_place @ inv(T_sink_object(taught))``. Both maps are planar (x, y, yaw
on the floor): the taught heights, and with them the clearances to floor and walls, stay as they
were. The container walls and the other objects are still the planner's obstacles, so a mapped
segment that would touch them is refused, not run.

Out of a container entered from the front (a shelf) the way out is the container's, not the
object's: pickup's path runs in :func:`pull_out_frame`, the source frame moved along its opening
to the object, while its start (the grasp, where approach left the hand) follows the object. The
lip, the board and the floor are the same all along the opening, so moved along it the taught
way out keeps its taught clearances to each; moved in depth or turned with the object it would
not (a block 1 cm deeper takes the tilted hand about 7 mm nearer the board, one turned by 5 deg
swings a corner of the 20 cm hand by 9 mm). The DMP's start adaptation joins the grasp to it,
most of the way before the block is over the lip (docs/dmp.md: 95 % of a start offset is gone
after 37 % of the segment).

A block looks the same turned by its symmetry (90 degrees for a square footprint, 180 for an
oblong one), so "the object's pose now" is any of those turns; :func:`grasp_yaws` lists them all,
the least turn of the hand from the taught grasp first, and the loop takes the first whose fingers
fit and whose transfer plans (:mod:`executive.transfer_choice`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.container_kinds import container_kind
from handloop.executive.grasp_slide import offset_in_object, slid
from handloop.executive.rules import Roles
from handloop.executive.segment import Frames

PICK_STEPS = frozenset({"approach", "pickup"})
PLACE_STEPS = frozenset({"move", "placedown", "leave"})
PULL_OUT_STEPS = frozenset({"pickup"})  # out of a container entered from the front: the container's way out
SQUARE_TOLERANCE = 0.001  # m: footprints whose sides differ by less are square (symmetric under 90 deg)


@dataclass(frozen=True)
class TaughtObject:
    """The object of the taught transfer, from the demonstration.

    ``T_source_object``: where it stood in the source frame; ``T_sink_object``: where it was set
    down in the sink frame; ``grasp_yaw``: the hand's yaw relative to the object when it grasped
    it; ``release_yaw``: the hand's yaw in the sink frame when it let go; ``opening``: how wide
    the fingers stood around it (the gripper's width before the grasp and after the release);
    ``size``: the object's extent.
    """

    size: tuple[float, float, float]
    T_source_object: np.ndarray
    T_sink_object: np.ndarray
    grasp_yaw: float
    release_yaw: float
    opening: float

    @property
    def symmetry(self) -> float:
        """The turn (rad) under which the object's footprint looks the same."""
        return symmetry_of(self.size)


def symmetry_of(size: tuple[float, ...]) -> float:
    """The turn (rad) about its vertical axis under which a block of ``size`` looks the same."""
    return np.pi / 2 if abs(size[0] - size[1]) < SQUARE_TOLERANCE else np.pi


def planar(T: np.ndarray) -> np.ndarray:
    """The planar part (x, y, yaw about z) of a pose, at z = 0."""
    return g.planar(*g.planar_of(T))


def grasp_yaws(taught: TaughtObject, yaw_now: float) -> list[float]:
    """The object's equivalent yaws now (in the source frame, rad): every turn of its symmetry,
    ordered by the turn of the hand from the taught grasp each costs, least first (as far either
    way: in the order of the turns). The planner has the last word on each (joint limits, walls):
    a slanted approach turned by a half turn comes in from the other side."""
    taught_yaw = g.planar_of(taught.T_source_object)[2]
    s = taught.symmetry
    turns = [g.wrap(yaw_now + k * s - taught_yaw) for k in range(int(round(2 * np.pi / s)))]
    return [taught_yaw + t for t in sorted(turns, key=abs)]


def pick_turn(taught: TaughtObject, yaw: float) -> float:
    """How far (rad, wrapped) the pick frame at grasp yaw ``yaw`` turns the taught pick: the hand's
    turn from the taught grasp."""
    return g.wrap(yaw - g.planar_of(taught.T_source_object)[2])


def place_turn(taught: TaughtObject, T_sink_place: np.ndarray) -> float:
    """How far (rad, wrapped) the place frame of a place at ``T_sink_place`` turns the taught
    placedown: the hand's turn from the taught release."""
    return g.wrap(g.planar_of(T_sink_place)[2] - g.planar_of(taught.T_sink_object)[2])


def equivalent_yaw(taught: TaughtObject, yaw_now: float, wanted: float) -> float:
    """Of the object's equivalent yaws now, the one nearest ``wanted`` (the yaw chosen for it)."""
    s = taught.symmetry
    k = np.round((wanted - yaw_now) / s)
    return float(yaw_now + k * s)


def pick_frame(T_world_source: np.ndarray, T_source_object_now: np.ndarray, taught: TaughtObject) -> np.ndarray:
    """The frame the source's rules run in for an object lying at ``T_source_object_now``."""
    return T_world_source @ planar(T_source_object_now) @ g.inverse(planar(taught.T_source_object))


def pull_out_frame(T_world_source: np.ndarray, T_source_object_now: np.ndarray, taught: TaughtObject) -> np.ndarray:
    """The frame pickup runs in out of a container entered from the front (along its x) for an object
    lying at ``T_source_object_now``: the source frame moved across the opening (its y) by as much as
    the object lies beside the taught one; depth, heights and direction of the way out stay as taught."""
    dy = float(T_source_object_now[1, 3] - taught.T_source_object[1, 3])
    return T_world_source @ g.planar(0.0, dy, 0.0)


def place_frame(T_world_sink: np.ndarray, T_sink_place: np.ndarray, taught: TaughtObject) -> np.ndarray:
    """The frame the sink's rules run in for an object set down at ``T_sink_place``."""
    raised = g.planar(*g.planar_of(T_sink_place), float(T_sink_place[2, 3]))  # a stacked place is raised
    return T_world_sink @ raised @ g.inverse(planar(taught.T_sink_object))


@dataclass
class Assignment:
    """What the loop chose for one object: its grasp yaw in the source frame, its place, and where
    along the pads the hand holds it (``slide``, m along the hand's x: :mod:`executive.grasp_slide`)."""

    object: str
    yaw: float
    T_sink_place: np.ndarray | None = None
    slide: float = 0.0


class ObjectTargets(Protocol):
    """Where the object-relative frames come from: the taught object and each object's assignment
    (:class:`executive.object_loop.ObjectLoop` is the one the loop's nodes fill in)."""

    taught: TaughtObject

    def assignment(self, obj: str | None) -> Assignment | None: ...


OBJECTS = "objects"
"""The key of the object loop in the context's services."""
GRASP_TURN = "grasp_turn"
"""The key of a single-object task's symmetric grasp turn in the context's services
(:class:`executive.symmetric_grasp.GraspTurn`, chosen by the whole-task check)."""


def step_frames(ctx: Any, step: str, roles: Roles) -> Frames:
    """The frames a step's segment runs in now: the source and sink where they were observed,
    mapped to the chosen object and its place when the context runs an object loop, or turned by
    the symmetric grasp turn the whole-task check chose for a single object."""
    world = ctx.world
    source = _pose(world, roles.source)
    sink = _pose(world, roles.sink)
    services = getattr(ctx, "services", None) or {}
    loop: ObjectTargets | None = services.get(OBJECTS)
    a = loop.assignment(roles.object) if loop is not None else None
    if a is None:
        turn = services.get(GRASP_TURN)
        return turn.frames(step, Frames(source, sink)) if turn is not None else Frames(source, sink)
    taught = loop.taught
    if step in PICK_STEPS and roles.object in world.blocks:
        T_now = g.inverse(source) @ world.blocks[roles.object].T_world
        x, y, yaw = g.planar_of(T_now)
        T_source_object = g.planar(x, y, equivalent_yaw(taught, yaw, a.yaw))
        mapped = pull_out_frame if step in PULL_OUT_STEPS and _entered_from_front(world, roles.source) else pick_frame
        source = mapped(source, T_source_object, taught)
        if a.slide and mapped is pick_frame:
            source = slid(source, planar(taught.T_source_object), offset_in_object(taught.grasp_yaw, a.slide))
    if step in PLACE_STEPS and a.T_sink_place is not None:
        sink = place_frame(sink, a.T_sink_place, taught)
        if a.slide:  # held slid, let go slid: the object lands at its place
            sink = slid(sink, planar(taught.T_sink_object), offset_in_object(taught.grasp_yaw, a.slide))
    return Frames(source, sink)


def frames_repair(ctx: Any, step: str) -> str:
    """What the symmetric grasp turn changed for ``step`` ("" when it runs as taught), for its feedback."""
    turn = (getattr(ctx, "services", None) or {}).get(GRASP_TURN)
    return turn.note if turn is not None and step in PICK_STEPS | PLACE_STEPS else ""


def _entered_from_front(world: Any, cid: str | None) -> bool:
    c = world.containers.get(cid) if cid else None
    return c is not None and container_kind(c.spec.kind).entry == "front"


def _pose(world: Any, cid: str | None) -> np.ndarray:
    c = world.containers.get(cid) if cid else None
    return c.T_world if c is not None else np.eye(4)
