"""The registry of container kinds: everything that differs between a crate, a shelf and a box.

One :class:`ContainerKind` entry per kind says what the container is made of (its static parts,
and a lid with its handle if it has one), where its markers go, how a gripper enters it, which
routine of the scripted teacher works it, and the standard dimensions the sim's scenes give it.
The scene (:mod:`executive.scene`), the perception layout, the sim's scenes and the teacher
look a kind up here instead of switching on its name, so a new kind is one new entry in
:data:`CONTAINER_KINDS` plus, if no existing routine fits, its teacher script.

Geometry is returned as :data:`PartGeometry` tuples in the container's frame (x from the front,
the side a robot reaches in from, to the back; z up; the frame on the table at the centre of the
footprint); :class:`executive.scene.ContainerSpec` names and collects them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Protocol

import numpy as np

from handloop.executive import geometry as g

PartGeometry = tuple[str, tuple[float, float, float], np.ndarray, str]
"""(part name within the container, half extents (m), pose in the parent frame, role)."""


class Shape(Protocol):
    """The dimensions of one container that its kind's geometry is computed from."""

    inner: tuple[float, float, float]
    wall: float
    elevation: float
    lip: float

    @property
    def floor_z(self) -> float: ...


def _open_box(c: Shape) -> list[PartGeometry]:
    """Floor and four walls: open at the top."""
    l, w, h = c.inner
    t, z0 = c.wall, c.floor_z
    ox, oy = l / 2 + t, w / 2 + t
    return [
        ("floor", (ox, oy, t / 2), g.transform(p=[0, 0, c.elevation + t / 2]), "floor"),
        ("wall_left", (ox, t / 2, h / 2), g.transform(p=[0, oy - t / 2, z0 + h / 2]), "wall"),
        ("wall_right", (ox, t / 2, h / 2), g.transform(p=[0, -oy + t / 2, z0 + h / 2]), "wall"),
        ("wall_back", (t / 2, w / 2, h / 2), g.transform(p=[ox - t / 2, 0, z0 + h / 2]), "wall"),
        ("wall_front", (t / 2, w / 2, h / 2), g.transform(p=[-ox + t / 2, 0, z0 + h / 2]), "wall"),
    ]


def _compartment(c: Shape) -> list[PartGeometry]:
    """Floor, side and back walls, a board above, a lip along the open front, a solid base below."""
    l, w, h = c.inner
    t, z0 = c.wall, c.floor_z
    ox, oy = l / 2 + t, w / 2 + t
    parts = [p for p in _open_box(c) if p[0] != "wall_front"]
    parts.append(("board", (ox, oy, t / 2), g.transform(p=[0, 0, z0 + h + t / 2]), "board"))
    if c.lip > 0:
        parts.append(("lip", (t / 2, w / 2, c.lip / 2), g.transform(p=[-ox + t / 2, 0, z0 + c.lip / 2]), "lip"))
    if c.elevation > 0:
        parts.append(("base", (ox, oy, c.elevation / 2), g.transform(p=[0, 0, c.elevation / 2]), "base"))
    return parts


def _hinged_lid(c: Shape) -> list[PartGeometry]:
    """Lid plate and handle tab in the hinge frame (lid closed), the handle on the lid's front."""
    l, w, _ = c.inner
    t = c.wall
    ox, oy = l / 2 + t, w / 2 + t
    return [
        ("lid", (ox, oy, t / 2), g.transform(p=[-ox, 0, t / 2]), "lid"),
        ("handle", (0.005, 0.03, 0.015), g.transform(p=[-2 * ox + 0.02, 0, t + 0.015]), "handle"),
    ]


@dataclass(frozen=True)
class ContainerKind:
    """One kind of source or sink.

    ``body``: the static parts (the marker tab, common to all kinds, is added by the spec).
    ``lid``: lid plate and handle in the hinge frame, or None for a kind without a lid.
    ``markers``: where the perception layout prints the markers: ``"tab"`` (the flat plate on
    the table behind the back wall) or ``"top"`` (the top face of the body).
    ``entry``: how a gripper reaches what stands inside: ``"above"`` (down through the open
    top) or ``"front"`` (in through the open front, over the lip).
    ``teacher``: the scripted teacher's routine that takes a block out of this kind
    (``sim.teacher.PICKS``).
    ``inner``, ``elevation``, ``lip``, ``block_offset``: the standard dimensions the sim's
    scenes build it with and where a block stands in it (x, y (m), yaw (rad)).
    """

    name: str
    description: str
    body: Callable[[Shape], list[PartGeometry]]
    lid: Callable[[Shape], list[PartGeometry]] | None
    markers: Literal["tab", "top"]
    entry: Literal["above", "front"]
    teacher: str
    inner: tuple[float, float, float]
    elevation: float = 0.0
    lip: float = 0.0
    block_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def has_lid(self) -> bool:
        return self.lid is not None


# Crates and boxes: walls 6 cm high so the Panda hand (20.4 cm across its fingers' axis, longer
# than the crate) stays above the walls while its pads hold a 4 cm block.
_CRATE_INNER = (0.20, 0.16, 0.06)

CONTAINER_KINDS: dict[str, ContainerKind] = {
    k.name: k
    for k in (
        ContainerKind("crate", "an open box; blocks stand on its floor and are taken out from above",
                      _open_box, None, "tab", "above", "pick_from_above", _CRATE_INNER),
        # The shelf is 26 cm tall: an overhead camera would lose the near half of a tab behind
        # it at many turns, while its top board is in plain view.
        # In it the block stands near the front, so the fingers reach it over the lip while the
        # hand stays in front of the shelf; it must be lifted over the lip before it comes out.
        ContainerKind("shelf", "one compartment on a solid base, open at the front (-x), with a board above "
                      "and a low lip at the front edge, so a block must be lifted over the lip and pulled out",
                      _compartment, None, "top", "front", "pick_from_shelf", (0.20, 0.26, 0.14),
                      elevation=0.10, lip=0.015, block_offset=(-0.072, 0.0, 0.0)),
        ContainerKind("box", "a crate with a lid hinged along its back top edge and a handle tab on the lid's front",
                      _open_box, _hinged_lid, "tab", "above", "pick_from_above", _CRATE_INNER),
    )
}
KINDS: tuple[str, ...] = tuple(CONTAINER_KINDS)


class UnknownKind(ValueError):
    """A container kind that is not in the registry."""


def container_kind(name: str) -> ContainerKind:
    """The registry entry of kind ``name``; :class:`UnknownKind` names the known ones."""
    try:
        return CONTAINER_KINDS[name]
    except (KeyError, TypeError):
        raise UnknownKind(f"unknown container kind {name!r} (kinds: {', '.join(KINDS)})") from None
