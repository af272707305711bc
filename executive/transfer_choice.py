"""How one object of the loop is to go: the turn of its grasp and its place, at a turn, in the sink.

A block looks the same turned by its symmetry (90 deg for a square footprint, 180 for an oblong
one), and so does a place in the sink: the object set down there turned by it ends at the same
footprint. The taught transfer can therefore be replayed at any of these turns, at the pick and at
the place. As taught, a teacher who came in at a slant comes in from one side only, and next to a
wall or a neighbour that side may be blocked; turned by a half turn the same slanted path comes in
from the other side. The planner is the judge of each turn (joint limits, collisions), so the
choice runs the candidates in order and takes the first whose transfer plans
(:class:`executive.place_check.PlaceCheck`: approach and pickup from where the robot is, then move,
placedown and leave into the place, each rule from the planned end of the one before):

1. the grasp turns (:func:`executive.object_frames.grasp_yaws`), the least turn of the hand from
   the taught grasp first, each only where the open fingers fit (:mod:`executive.grasp_footprint`);
2. for a grasp turn whose pick plans, the free places in the sink's filling order
   (:class:`SinkOffer`), and at each place its turns (:func:`place_order`), the least turn of the
   wrist *during move* first: the place turned as far as the pick was, so that move joins them as
   taught. A turned floor place whose open fingers would meet a wall or an object lying there is
   not planned at all.

The places keep the sink's filling order (back to front; far to near when stacking) and the turn
is tried per place, rather than the places reordered for the slant of the taught placedown: the
filling order is what keeps room for every place still to be filled (and keeps stacks from
standing between the arm and the place), and it holds for any teacher; the slant of each taught
path is the planner's to find at every place, where one of the turns comes in over the free side.

A choice is made for the pick and the place together, so a grasp turn that no place can be joined
to is not taken (the next turn is tried), and "the sink is full" is said only of the sink: a place
refused at placedown or leave by a predicted collision is refused by what is at the place (the
object in the hand is the same at every grasp turn: it looks the same under its symmetry), so it
is kept (:class:`SinkRefusals`) and not planned again for another grasp turn or object in the
same choice. When every candidate place is refused so, the sink is full, whichever object comes.
Any other refusal (at move: the join of this pick to that place; a joint limit) is this pick's.

Cost: 2 plans per grasp turn tried (approach, pickup), 1-3 per place and turn tried (move,
placedown, leave: the chain stops at the first refusal). Straight-down teachers take the first
grasp turn and the first place at its first turn: 5 plans per object, the pick planned once.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Iterator, Protocol

import numpy as np

from handloop.executive import causes
from handloop.executive import geometry as g
from handloop.executive.context import Context
from handloop.executive.grasp_footprint import GraspFootprint, grasp_blocked
from handloop.executive.grasp_slide import slides
from handloop.executive.object_frames import (Assignment, TaughtObject, grasp_yaws, pick_turn, place_turn, step_frames,
                                              symmetry_of)
from handloop.executive.place_check import PlaceCheck, Refused
from handloop.executive.rules import Roles
from handloop.executive.sink_places import (STACK_MODES, Place, far_to_near, free_places, outline_in, place_taken,
                                            place_turns, stack_places)

SAME = 1e-4  # m, rad: a world this close to the one a choice was made in is the same world
SAME_TURN = np.radians(20.0)  # a grasp turn this near another is that turn (the object may have been nudged)
SINK_STEPS = ("placedown", "leave")  # refused there by a collision, a place is refused by what is at it


class TransferLoop(Protocol):
    """What the choice reads of the object loop (:class:`executive.object_loop.ObjectLoop`)."""

    taught: TaughtObject
    assignments: dict[str, Assignment]

    @property
    def footprint(self) -> GraspFootprint: ...

    @property
    def sink_footprint(self) -> GraspFootprint: ...

    def places(self, inner: tuple[float, float, float]) -> list[Place]: ...


@dataclass
class SinkOffer:
    """The places the sink offers the next object now, in the order they are tried.

    ``grid``: every floor place; ``floor``, ``tops``: the free floor places and the tops to stack
    on; ``free``: both, in the order of the ``stack`` mode; ``full``: why none is offered
    (``full(sink) holds: ...``), else None; ``lying``: the outline of each object in the sink, and
    ``floor_half`` its inner floor's half size, for the fingers of a turned place.
    """

    sink: str
    stack: str
    grid: list[Place]
    floor: list[Place]
    tops: list[Place]
    free: list[Place]
    full: str | None
    lying: dict[str, np.ndarray]
    floor_half: tuple[float, float]


def sink_offer(world: Any, loop: TransferLoop, sink: str, stack: str) -> SinkOffer:
    """The free places of ``sink`` for the loop's object (``stack``: one of :data:`STACK_MODES`)."""
    c = world.containers[sink]
    fp = loop.sink_footprint
    T_sink_world = g.inverse(c.T_world)
    lying = {b: outline_in(T_sink_world, world.blocks[b].T_world, fp) for b in c.contents}
    grid = loop.places(c.spec.inner)
    full = world.is_full(sink)
    floor = [] if full else free_places(grid, fp, lying)
    tops = [] if full or stack == "never" else stack_places(
        grid, {b: T_sink_world @ world.blocks[b].T_world for b in c.contents}, loop.taught.size,
        c.spec.floor_z, loop.taught.symmetry)
    if stack != "never":  # no stack between the arm and the place it reaches for
        floor, tops = far_to_near(floor, c.T_world), far_to_near(tops, c.T_world)
    free = tops + floor if stack == "always" else floor + tops
    why = None
    if full:
        why = f"full({sink}) holds: {full.detail}"
    elif not free:
        taken = {p.index: place_taken(p, fp, lying) for p in grid}
        why = (f"full({sink}) holds: no free place of {len(grid)} "
               f"({', '.join(f'{i} by {o}' for i, o in taken.items() if o)})"
               + ("" if stack == "never" else ", and no object there to stack on"))
    return SinkOffer(sink, stack, grid, floor, tops, free, why, lying, (c.spec.inner[0] / 2, c.spec.inner[1] / 2))


def place_order(offer: SinkOffer, loop: TransferLoop, yaw: float) -> list[Place]:
    """The places to try for a pick at grasp yaw ``yaw``: each free place in the offer's order, at
    each turn of the object's footprint in the sink, the least turn of the wrist during move first
    (the place turned as far from the taught release as the pick is from the taught grasp). A turned
    floor place whose fingers would meet a wall or an object lying there is left out."""
    taught, fp = loop.taught, loop.sink_footprint
    turn = pick_turn(taught, yaw)
    out: list[Place] = []
    for place in offer.free:
        turned = [p for p in place_turns(place, symmetry_of(fp.size))
                  if not p.turn or p.on or place_taken(p, fp, offer.lying, floor_half=offer.floor_half) is None]
        out += sorted(turned, key=lambda p: abs(g.wrap(place_turn(taught, p.T_sink()) - turn)))
    return out


class SinkRefusals:
    """The places refused by what is at them (at placedown or leave, a predicted collision) during
    one choice: not planned again for another grasp turn or object."""

    def __init__(self) -> None:
        self.refused: dict[tuple[int, int], str] = {}

    @staticmethod
    def key(place: Place) -> tuple[int, int]:
        return place.index, int(round(np.degrees(place.turn))) % 360

    def note(self, place: Place, refused: Refused) -> None:
        if refused.step in SINK_STEPS and refused.cause == causes.PREDICTED_COLLISION:
            self.refused[self.key(place)] = refused.why

    def refuse(self, index: int, turn_deg: float, why: str) -> None:
        """Refuse place ``index`` at its turn ``turn_deg`` (deg) for this choice, with ``why``."""
        self.refused[(index, int(round(turn_deg)) % 360)] = why

    def of(self, place: Place) -> str | None:
        return self.refused.get(self.key(place))

    def all(self, candidates: list[Place]) -> bool:
        """Whether every candidate place is refused by the sink."""
        return bool(candidates) and all(self.of(p) is not None for p in candidates)


@dataclass
class Choice:
    """How ``object`` goes: its grasp ``yaw`` (source frame), held ``slide`` along the pads, and
    ``place`` (None: the places were not checked, or the sink is ``full``, the reason); the places
    passed over (with why) and the grasp turns passed over. ``stack`` and the world it was made in say whether it still
    stands (:meth:`stands`)."""

    object: str
    yaw: float
    place: Place | None
    stack: str = "never"
    passed: list[str] = field(default_factory=list)
    slide: float = 0.0  # m along the pads the hand holds it (executive.grasp_slide)
    turns_passed: list[str] = field(default_factory=list)
    full: str | None = None
    made: tuple[np.ndarray, dict[str, np.ndarray]] | None = None

    def stands(self, world: Any, obj: str, stack: str) -> bool:
        """Whether this choice holds for ``obj`` now: made for it and the stack mode, and nothing
        moved since (the robot's joints, every object), so every plan it rests on still holds."""
        if self.made is None or obj != self.object or stack != self.stack:
            return False
        q, poses = self.made
        now = robot_and_objects(world)
        return (bool(np.allclose(q, now[0], atol=SAME)) and poses.keys() == now[1].keys()
                and all(np.allclose(T, now[1][b], atol=SAME) for b, T in poses.items()))


@dataclass
class NoChoice:
    """``object`` cannot go now: ``why`` (per grasp turn); ``picks``: its pick planned at some grasp
    turn, so it is the places that refused (no place could be joined to it)."""

    object: str
    why: str
    picks: bool


def robot_and_objects(world: Any) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The robot's joints and every object's pose: what a choice's plans rest on."""
    return np.array(world.robot.q, float).copy(), {b: np.array(s.T_world, float).copy() for b, s in world.blocks.items()}


def choose(ctx: Context, loop: TransferLoop, roles: Roles, skill: str, offer: SinkOffer | None,
           refusals: SinkRefusals | None = None, refused_turn: tuple[float, str] | None = None) -> Choice | NoChoice:
    """The first grasp turn of ``roles.object`` whose fingers fit and whose pick plans, with the first
    place of ``offer`` (at its first turn) that the pick's transfer plans into (see the module).

    ``offer`` None, or one with no free place: the pick alone is chosen (``place`` None; the sink's
    full reason carried as ``full`` when the offer has one); so is it with a planner that cannot
    chain (the places are not checked).
    ``refusals``: the places the sink refused so far in this choice (shared over objects);
    ``refused_turn``: a grasp turn (deg from the taught grasp) not to take, and why (a retry's: its
    step was just refused there).
    """
    world = ctx.world
    obj = roles.object
    refusals = refusals if refusals is not None else SinkRefusals()
    c = world.containers[roles.source]
    T_source_world = g.inverse(c.T_world)
    fp = loop.footprint
    others = {b: outline_in(T_source_world, world.blocks[b].T_world, fp) for b in c.contents if b != obj}
    x, y, yaw_now = g.planar_of(T_source_world @ world.blocks[obj].T_world)
    floor_half = (c.spec.inner[0] / 2, c.spec.inner[1] / 2)
    made = robot_and_objects(world)
    reasons: list[str] = []
    picks = False
    # Held off its pads' centre (executive.grasp_slide) only in a top-entry source, and only where
    # the centred grasp does not plan.
    slid = slides(loop.taught.size, loop.taught.grasp_yaw) if c.spec.kind_entry.entry == "above" else (0.0,)
    for yaw in grasp_yaws(loop.taught, yaw_now):
        hand = yaw + loop.taught.grasp_yaw
        again = refused_turn is not None and abs(g.wrap(pick_turn(loop.taught, yaw) - np.radians(refused_turn[0]))) < SAME_TURN
        for slide in slid:
            at = f"at {np.degrees(yaw):.0f} deg" + (f", slid {slide * 1e3:+.0f} mm" if slide else "")
            blocked = (f"refused before: {refused_turn[1]}" if again and refused_turn is not None else
                       grasp_blocked(fp, (x + slide * np.cos(hand), y + slide * np.sin(hand), hand), floor_half, others))
            if blocked:
                reasons.append(f"{at} {blocked}")
                if not slide:
                    break  # the fingers do not fit around it as taught: it is not held slid either
                continue
            chosen, why, picked = _try_grasp(ctx, loop, roles, skill, offer, refusals, yaw, slide)
            picks = picks or picked
            if chosen is not None:
                chosen.turns_passed, chosen.made = reasons, made
                return chosen
            reasons.append(f"{at} {why}")
    return NoChoice(obj, "; ".join(reasons), picks)


def _try_grasp(ctx: Context, loop: TransferLoop, roles: Roles, skill: str, offer: SinkOffer | None,
               refusals: SinkRefusals, yaw: float, slide: float) -> tuple[Choice | None, str, bool]:
    """(the choice at grasp ``yaw`` held ``slide`` along the pads, or None; why not: ``not reachable:
    ...`` or ``no free place can be reached from its pick (...)``; whether the pick planned)."""
    obj = roles.object
    stack = offer.stack if offer is not None else "never"
    with _trying(loop, obj, yaw, slide):
        check = PlaceCheck(ctx, roles, skill)
        unplanned = _plan_pick(ctx, check, roles, skill)
        if unplanned is not None:
            return None, f"not reachable: {unplanned}", False
        if offer is None or not offer.free or not check.active:
            return Choice(obj, yaw, None, stack, slide=slide, full=offer.full if offer else None), "", True
        candidates = place_order(offer, loop, yaw)
        passed: list[str] = []
        if not refusals.all(candidates):
            place, passed = _first_place(loop, obj, check, candidates, refusals)
            if place is not None:
                return Choice(obj, yaw, place, stack, passed, slide=slide), "", True
        if refusals.all(candidates):  # nothing another pick could change: the sink is full for any object
            return Choice(obj, yaw, None, stack, slide=slide, full=_sink_full(offer, obj, candidates, refusals)), "", True
        return None, f"no free place can be reached from its pick ({'; '.join(passed)})", True


def _first_place(loop: TransferLoop, obj: str, check: PlaceCheck, candidates: list[Place],
                 refusals: SinkRefusals) -> tuple[Place | None, list[str]]:
    """The first candidate whose move, placedown and leave plan after the planned pick, and the
    places passed over before it (with why; one the sink refused before is not planned again)."""
    a = loop.assignments[obj]
    passed: list[str] = []
    for place in candidates:
        before = refusals.of(place)
        if before is not None:
            passed.append(f"{place.describe()}: {before}")
            continue
        a.T_sink_place = place.T_sink()
        refused = check.refusal()
        if refused is None:
            return place, passed
        refusals.note(place, refused)
        passed.append(f"{place.describe()}: {refused}")
    a.T_sink_place = None
    return None, passed


def _sink_full(offer: SinkOffer, obj: str, candidates: list[Place], refusals: SinkRefusals) -> str:
    reasons = "; ".join(f"{p.describe()}: {refusals.of(p)}" for p in candidates)
    return (f"full({offer.sink}) holds for {obj}: none of the {len(offer.free)} free places can be reached "
            f"at any of its turns ({reasons})")


def _plan_pick(ctx: Context, check: PlaceCheck, roles: Roles, skill: str) -> str | None:
    """None when the pick at the yaw being tried plans from where the robot is, else why not.

    The pick is approach, then pickup from where approach ends (the object riding in the hand), as
    the steps will plan them: an approach that plans says nothing about the way out, which in a
    shelf passes the lip and the board with the object held. A planner that cannot plan from a
    predicted state (a test double) is asked for the approach alone.
    """
    if ctx.planner is None or ctx.segments is None:
        return None
    try:
        if check.active:
            return check.pick()
        frames = step_frames(ctx, "approach", roles)
        parts = ctx.segments.parts(skill, "approach", frames, ctx.world.robot.T_world_tcp)
        ctx.plan_now(lambda: ctx.planner.plan_step("approach", parts, ctx.world.robot.q, ctx.world, roles))
    except Exception as e:  # any refusal means: not this object, not now
        return str(e) or type(e).__name__
    return None


@contextmanager
def _trying(loop: TransferLoop, obj: str, yaw: float, slide: float) -> Iterator[Assignment]:
    """The object assigned grasp yaw ``yaw`` held ``slide`` along the pads (and no place) while its
    transfer is planned; its assignment as it was afterwards."""
    before = loop.assignments.get(obj)
    a = loop.assignments[obj] = Assignment(obj, yaw, None, slide)
    try:
        yield a
    finally:
        if before is None:
            loop.assignments.pop(obj, None)
        else:
            loop.assignments[obj] = before


def stack_mode(value: Any) -> str | None:
    """The stack mode a port gives (unset: never), or None when it is not one of :data:`STACK_MODES`."""
    mode = value or "never"
    return mode if mode in STACK_MODES else None
