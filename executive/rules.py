"""The ten rules ``pi = A --sigma--> B`` of the material handling loop: one table, read by all.

:data:`RULES` holds one :class:`Rule` per step, in the order of a full loop (paper 3.2.2). Each
says everything the rest of handloop needs to know about the step:

- ``A`` and ``B``: its start and end state, as :class:`Fact` predicates of the observed world
  (:mod:`executive.world`), checked by the step nodes before and after it moves;
- ``needs``: the roles its ports must name (the containers it reaches into, and the object);
- ``frame``: the reference frame its segment is taught and replayed in (paper 3.2.3), read by
  segmentation, learning and the skill library;
- ``contacts``: what the robot may touch during it, read by the planner's collision check
  (:func:`executive.motion.allowed.allowed_contacts`); everything else is a collision;
- ``group``: its Pi group (paper 3.3: Pi_pick = pre_source + approach + pickup, ...);
- ``node``: the tag of its step node in task trees (:mod:`executive.steps`).

The paper's essential steps (3.2.1)::

    approach : O(o) u R(.)      -> O(o, R(.))
    pickup   : O(o, R(.))       -> O(.) u R(o)
    move     : R(o)             -> R(o)
    placedown: I(.) u R(o)      -> I(R(o))
    leave    : I(R(o))          -> I(o) u R(.)

and the additional ones (3.2.2): safemove keeps the empty gripper free of every container;
pre_source/pre_sink open (unlock) their container, post_sink/post_source close it again.
A container must also be located (perception trusts its pose) before a step reaches into it.

The object loop adds two recovery rules (:data:`RECOVERY_RULES`, :mod:`executive.recovery`),
checked like the ten, for a transfer that failed half-way::

    put_back : R(o)  -> O(o) u R(.), TCP free
    retreat  : R(.)  -> R(.), TCP free

Allowed contacts, per step: approach lets hand and fingers touch the object about to be grasped
(they close around it); pickup the same until the grasp, then the held object its support (the
source floor it is lifted off); placedown the held object the sink floor it is set on, then after
the release hand and fingers the object they let go of; leave hand and fingers the object just
placed; the pre/post steps hand and fingers the container's lid and handle. The lid moves with
the robot when it is opened or closed; the planner does not model that motion (the lid stays
where the scene says), so these contacts cannot be checked. move and safemove touch nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

from handloop.executive.world import Check, WorldState

Frame = Literal["source", "sink", "world"]
PiGroup = Literal["pick", "place", "move", "post"]
Role = Literal["source", "sink", "object"]


@dataclass(frozen=True)
class Roles:
    """Which container is the source and which the sink, and which object moves."""

    source: str | None = None
    sink: str | None = None
    object: str | None = None


@dataclass(frozen=True)
class Fact:
    """One state predicate of the paper, in its notation, evaluated on the observed world."""

    notation: str  # as the paper writes it, with roles: "O(o)", "I(R(o))", "open(source)"
    check: Callable[[WorldState, Roles], Check]

    def __call__(self, world: WorldState, roles: Roles) -> Check:
        return self.check(world, roles)


Predicate = Callable[[WorldState, Roles], Check]

O_OBJ = Fact("O(o)", lambda w, r: w.contains(r.source, r.object, "O"))
O_FREE = Fact("O(.)", lambda w, r: w.lacks(r.source, r.object, "O"))
O_AROUND = Fact("O(o, R(.))", lambda w, r: w.around(r.source, r.object, "O"))
I_OBJ = Fact("I(o)", lambda w, r: w.contains(r.sink, r.object, "I"))
I_ROOM = Fact("I(.)", lambda w, r: w.has_room(r.sink, "I"))
I_LOADED = Fact("I(R(o))", lambda w, r: w.loaded_inside(r.sink, r.object, "I"))
R_EMPTY = Fact("R(.)", lambda w, r: w.gripper_empty())
R_OBJ = Fact("R(o)", lambda w, r: w.holding(r.object))
TCP_FREE = Fact("TCP free", lambda w, r: w.tcp_free())
SOURCE_LOCATED = Fact("located(source)", lambda w, r: w.is_located(r.source))
SINK_LOCATED = Fact("located(sink)", lambda w, r: w.is_located(r.sink))
SOURCE_OPEN = Fact("open(source)", lambda w, r: w.is_open(r.source))
SINK_OPEN = Fact("open(sink)", lambda w, r: w.is_open(r.sink))
SOURCE_CLOSED = Fact("closed(source)", lambda w, r: w.is_closed(r.source))
SINK_CLOSED = Fact("closed(sink)", lambda w, r: w.is_closed(r.sink))
# The object loop's predicates (trees/empty_crate.xml): no rule has them in A or B; the loop ends
# when the source is empty or the sink is full.
SOURCE_EMPTY = Fact("empty(source)", lambda w, r: w.is_empty(r.source))
SINK_FULL = Fact("full(sink)", lambda w, r: w.is_full(r.sink))


@dataclass(frozen=True)
class Contact:
    """A contact a step may make: a robot side with the object or a part of a container.

    ``side`` is ``"gripper"`` (hand and fingers) or ``"held"`` (the object in the gripper);
    ``role`` and ``part`` name what it touches: the moved object (``part=""``) or a part of the
    source's or sink's geometry (``floor``, ``lid``, ``handle``).
    """

    side: Literal["gripper", "held"]
    role: Role
    part: str = ""

    def obstacle(self, roles: Roles) -> str | None:
        """The planning scene's name of what is touched, or None when the role is not set."""
        name = getattr(roles, self.role)
        if not name:
            return None
        return f"{name}/{self.part}" if self.part else name

    def __str__(self) -> str:
        return f"{self.side}~{self.role}{'/' + self.part if self.part else ''}"


def _gripper(*targets: str) -> tuple[Contact, ...]:
    return tuple(Contact("gripper", *t.split("/")) for t in targets)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Rule:
    """One rule of the loop (see the module doc for what each field is for)."""

    step: str
    node: str
    A: tuple[Fact, ...]
    B: tuple[Fact, ...]
    needs: tuple[Role, ...]
    frame: Frame
    contacts: tuple[Contact, ...]
    group: PiGroup

    def text(self) -> str:
        """``A -> B`` in the paper's notation, e.g. ``R(o) -> R(o)``."""
        return f"{', '.join(f.notation for f in self.A)} -> {', '.join(f.notation for f in self.B)}"


RULES: dict[str, Rule] = {
    r.step: r
    for r in (
        Rule("pre_sink", "PreSink", (SINK_LOCATED, R_EMPTY), (SINK_OPEN,), ("sink",),
             "sink", _gripper("sink/lid", "sink/handle"), "place"),
        Rule("pre_source", "PreSource", (SOURCE_LOCATED, R_EMPTY), (SOURCE_OPEN,), ("source",),
             "source", _gripper("source/lid", "source/handle"), "pick"),
        Rule("approach", "Approach", (SOURCE_LOCATED, SOURCE_OPEN, O_OBJ, R_EMPTY), (O_AROUND,), ("source", "object"),
             "source", _gripper("object"), "pick"),
        Rule("pickup", "Pickup", (O_AROUND,), (O_FREE, R_OBJ), ("source", "object"),
             "source", (*_gripper("object"), Contact("held", "source", "floor")), "pick"),
        Rule("move", "Move", (R_OBJ,), (R_OBJ,), ("source", "sink", "object"),
             "world", (), "move"),
        Rule("placedown", "Placedown", (SINK_LOCATED, SINK_OPEN, I_ROOM, R_OBJ), (I_LOADED,), ("sink", "object"),
             "sink", (*_gripper("object"), Contact("held", "sink", "floor")), "place"),
        Rule("leave", "Leave", (I_LOADED,), (I_OBJ, R_EMPTY, TCP_FREE), ("sink", "object"),
             "sink", _gripper("object"), "place"),
        Rule("post_sink", "PostSink", (SINK_LOCATED, R_EMPTY), (SINK_CLOSED,), ("sink",),
             "sink", _gripper("sink/lid", "sink/handle"), "post"),
        Rule("post_source", "PostSource", (SOURCE_LOCATED, R_EMPTY), (SOURCE_CLOSED,), ("source",),
             "source", _gripper("source/lid", "source/handle"), "post"),
        Rule("safemove", "SafeMove", (R_EMPTY,), (R_EMPTY, TCP_FREE), (),
             "world", (), "move"),
    )
}

RECOVERY_RULES: dict[str, Rule] = {
    r.step: r
    for r in (
        # The held object back where it was picked: the way it came since the grasp, backwards
        # (pickup, and move and placedown as far as they went), released on the source floor, then
        # approach backwards out of the source. The held object may touch the floor it is set on,
        # hand and fingers the object they let go of.
        Rule("put_back", "PutBack", (SOURCE_LOCATED, SOURCE_OPEN, R_OBJ), (O_OBJ, R_EMPTY, TCP_FREE), ("source", "object"),
             "world", (Contact("held", "source", "floor"), *_gripper("object")), "pick"),
        # The empty hand opened and, if it is in a container, out of it the way it came in.
        Rule("retreat", "Retreat", (R_EMPTY,), (R_EMPTY, TCP_FREE), (),
             "world", _gripper("object"), "move"),
    )
}
"""The recovery rules of the object loop (:mod:`executive.recovery`): not taught, not part of the
paper's loop; their trajectories are the way the failed transfer came, retraced."""

STEPS: tuple[str, ...] = tuple(RULES)
"""The ten steps in the order of a full loop (paper 3.2.2)."""

STEP_FRAME: dict[str, Frame] = {s: r.frame for s, r in RULES.items()}
"""The reference frame each step's segment is taught and replayed in (paper 3.2.3)."""

PI_GROUPS: dict[str, tuple[str, ...]] = {
    g: tuple(s for s, r in RULES.items() if r.group == g) for g in ("pick", "place", "move", "post")
}
"""Pi_pick = approach + sum(pre_source) + pickup (paper 3.3), Pi_place likewise, Pi_move, and the
post-processing rules."""


def rule(step: str) -> Rule:
    """The rule of ``step`` (one of the ten, or a recovery); a ValueError names them for anything else."""
    found = RULES.get(step) or RECOVERY_RULES.get(step)
    if found is None:
        raise ValueError(f"unknown step {step!r} (expected one of the ten steps of the loop: {', '.join(STEPS)}; "
                         f"or a recovery: {', '.join(RECOVERY_RULES)})")
    return found


def first_unmet(predicates: tuple[Predicate, ...], world: WorldState, roles: Roles) -> Check | None:
    """The first predicate that does not hold, or None when all hold."""
    for p in predicates:
        c = p(world, roles)
        if not c.holds:
            return c
    return None


def rule_table(rules: dict[str, Rule] = RULES) -> str:
    """The rule table as Markdown, for docs/trees.md (a test keeps the two equal); ``rules``:
    another table (:data:`RECOVERY_RULES`, for docs/objects.md)."""
    rows = ["| step | node | A (start state) | B (end state) | needs | frame | allowed contacts | Pi group |",
            "|---|---|---|---|---|---|---|---|"]
    for r in rules.values():
        rows.append(f"| {r.step} | `{r.node}` | {', '.join(f.notation for f in r.A)} | "
                    f"{', '.join(f.notation for f in r.B)} | {', '.join(r.needs) or '-'} | {r.frame} | "
                    f"{', '.join(str(c) for c in r.contacts) or 'none'} | {r.group} |")
    return "\n".join(rows)
