"""The ten rules ``pi = A --sigma--> B`` of the material handling loop, as predicates.

Each entry lists the start state A and end state B of one step as functions of the world
state (see :mod:`executive.world`). The paper's essential steps (3.2.1)::

    approach : O(o) u R(.)      -> O(o, R(.))
    pickup   : O(o, R(.))       -> O(.) u R(o)
    move     : R(o)             -> R(o)
    placedown: I(.) u R(o)      -> I(R(o))
    leave    : I(R(o))          -> I(o) u R(.)

and the additional ones (3.2.2): safemove keeps the empty gripper free of every container;
pre_source/pre_sink open (unlock) their container, post_sink/post_source close it again.
A container must also be located (perception trusts its pose) before a step reaches into it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from handloop.executive.world import Check, WorldState


@dataclass(frozen=True)
class Roles:
    """Which container is the source and which the sink, and which object moves."""

    source: str | None = None
    sink: str | None = None
    object: str | None = None


Predicate = Callable[[WorldState, Roles], Check]


def _o(w: WorldState, r: Roles) -> Check:
    return w.contains(r.source, r.object, "O")


def _i_obj(w: WorldState, r: Roles) -> Check:
    return w.contains(r.sink, r.object, "I")


def _o_free(w: WorldState, r: Roles) -> Check:
    return w.lacks(r.source, r.object, "O")


def _i_room(w: WorldState, r: Roles) -> Check:
    return w.has_room(r.sink, "I")


def _r_empty(w: WorldState, r: Roles) -> Check:
    return w.gripper_empty()


def _r_obj(w: WorldState, r: Roles) -> Check:
    return w.holding(r.object)


def _o_around(w: WorldState, r: Roles) -> Check:
    return w.around(r.source, r.object, "O")


def _i_loaded(w: WorldState, r: Roles) -> Check:
    return w.loaded_inside(r.sink, r.object, "I")


def _tcp_free(w: WorldState, r: Roles) -> Check:
    return w.tcp_free()


def _source_open(w: WorldState, r: Roles) -> Check:
    return w.is_open(r.source)


def _sink_open(w: WorldState, r: Roles) -> Check:
    return w.is_open(r.sink)


def _source_closed(w: WorldState, r: Roles) -> Check:
    return w.is_closed(r.source)


def _sink_closed(w: WorldState, r: Roles) -> Check:
    return w.is_closed(r.sink)


def _source_located(w: WorldState, r: Roles) -> Check:
    return w.is_located(r.source)


def _sink_located(w: WorldState, r: Roles) -> Check:
    return w.is_located(r.sink)


@dataclass(frozen=True)
class Rule:
    """Start state A and end state B of one step; ``needs`` are the roles its ports must name."""

    step: str
    A: tuple[Predicate, ...]
    B: tuple[Predicate, ...]
    needs: tuple[str, ...]


RULES: dict[str, Rule] = {
    r.step: r
    for r in (
        Rule("pre_sink", (_sink_located, _r_empty), (_sink_open,), ("sink",)),
        Rule("pre_source", (_source_located, _r_empty), (_source_open,), ("source",)),
        Rule("approach", (_source_located, _source_open, _o, _r_empty), (_o_around,), ("source", "object")),
        Rule("pickup", (_o_around,), (_o_free, _r_obj), ("source", "object")),
        Rule("move", (_r_obj,), (_r_obj,), ("source", "sink", "object")),
        Rule("placedown", (_sink_located, _sink_open, _i_room, _r_obj), (_i_loaded,), ("sink", "object")),
        Rule("leave", (_i_loaded,), (_i_obj, _r_empty, _tcp_free), ("sink", "object")),
        Rule("post_sink", (_sink_located, _r_empty), (_sink_closed,), ("sink",)),
        Rule("post_source", (_source_located, _r_empty), (_source_closed,), ("source",)),
        Rule("safemove", (_r_empty,), (_r_empty, _tcp_free), ()),
    )
}


def first_unmet(predicates: tuple[Predicate, ...], world: WorldState, roles: Roles) -> Check | None:
    """The first predicate that does not hold, or None when all hold."""
    for p in predicates:
        c = p(world, roles)
        if not c.holds:
            return c
    return None
