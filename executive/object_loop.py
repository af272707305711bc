"""The loop over many objects: which object next, where it goes, and what became of each.

The paper's states are written for many objects: O(o_j) holds while the source still holds an
object o_j, I(.) while the sink has room. ``trees/empty_crate.xml`` repeats pick, move, place and
safemove for one object after another until the source is empty or the sink is full. Four nodes
drive it, all reading and writing one :class:`ObjectLoop` (the context's ``services["objects"]``):

- ``NextObject`` chooses the next object o_j and writes it to its ``object`` port: of the objects
  in the source (not given up on), nearest the source's entry (the middle of its front edge)
  first, the first one whose transfer plans (:mod:`executive.transfer_choice`): at one of its
  symmetric grasp turns the open fingers fit around it (:mod:`executive.grasp_footprint`) and its
  approach and pickup plan (reachable, collision-free), and from there move, placedown and leave
  plan into a free place of the sink at one of the place's turns. Its feedback gives the choice
  and why the nearer ones were passed over. It fails when there is no next object: the source is
  empty, or none of the objects left can be picked (each is then given up on, with its reason) or
  moved to any free place.
- ``FreePlace`` gives the object the place chosen with it (:mod:`executive.sink_places`): a free
  place of the floor's grid, or, when its ``stack`` port asks for it, on top of an object lying
  there, and only one the object's transfer into plans (:mod:`executive.place_check`); it
  fails when no place is free or every free one is refused by what is at it: the sink is full.
- ``SkipObject`` gives up on the current object after its transfer failed twice, recording the
  failure, so the loop goes on with the next one.
- ``LoopDone`` ends the loop: SUCCESS when it ended because the source is empty, the objects
  left cannot be picked, or the sink is full (its feedback says which); FAILURE when a cycle
  broke off for another reason (the last step failure is the reason).

The steps run object-relative (:mod:`executive.object_frames`): the frames read the current
object's assignment here. A failed attempt is recovered before it is retried
(:mod:`executive.recovery`: the held object put back, the hand out of the containers, the object
looked for again); the loop's segment provider, :class:`LoopSegments`, keeps the way each
attempt came for it (:mod:`executive.trail`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import py_trees
from py_trees.common import Status

from handloop.executive import causes
from handloop.executive import geometry as g
from handloop.executive.context import Context, StepRecord
from handloop.executive.grasp_footprint import GraspFootprint
from handloop.executive.object_frames import OBJECTS, Assignment, TaughtObject, pick_turn
from handloop.executive.place_check import PICK, PLACE
from handloop.executive.registry import NodeArgs, NodeModel, Port
from handloop.executive.rules import Roles
from handloop.executive.segment import Frames, GripperAction, Part, SegmentProvider
from handloop.executive.sink_places import STACK_MODES, Place, places
from handloop.executive.transfer_choice import Choice, NoChoice, SinkRefusals, choose, sink_offer, stack_mode
from handloop.executive.trail import Trail


TILTED = np.radians(2.0)  # an object held tilted by more than this casts a longer shadow than it is
GIVEN_UP = ("skipped", "not pickable", "dropped")  # an object with one of these results is not chosen again


@dataclass
class ObjectResult:
    """What became of one object of the loop, for the run's report."""

    object: str
    status: str = "waiting"  # waiting | moving | moved | skipped | not pickable | dropped
    attempts: int = 0
    t_chosen: float | None = None
    t_done: float | None = None
    place: int | None = None
    on: str | None = None  # the object it was set on (stacking)
    grasp_turn: float | None = None  # deg: the hand's turn from the taught grasp at the chosen grasp
    place_turn: float | None = None  # deg: the place's turn from the sink's grid (by the object's symmetry)
    reason: str = ""
    cause: str = ""  # the reason's cause, one of executive.causes.CAUSES ("" when nothing failed)
    lies: str | None = None  # where it was last found: a container's id, "gripper", "table", "outside", "unknown" (lost)
    failures: list[str] = field(default_factory=list)  # per failed attempt: the step and its unmet condition
    recovery: list[str] = field(default_factory=list)  # what was done after each (executive.recovery)

    def as_dict(self) -> dict:
        cycle = None if self.t_chosen is None or self.t_done is None else round(self.t_done - self.t_chosen, 3)
        return {"object": self.object, "status": self.status, "attempts": self.attempts, "place": self.place,
                "on": self.on, "grasp_turn": self.grasp_turn, "place_turn": self.place_turn, "t_chosen": None if self.t_chosen is None else round(self.t_chosen, 3),
                "cycle_s": cycle, "reason": self.reason, "cause": self.cause, "lies": self.lies, "failures": list(self.failures),
                "recovery": list(self.recovery)}


@dataclass
class ObjectLoop:
    """The state of an object loop: the taught object, each object's assignment and result."""

    taught: TaughtObject
    assignments: dict[str, Assignment] = field(default_factory=dict)
    results: dict[str, ObjectResult] = field(default_factory=dict)
    ended: str | None = None  # why the loop ended, once NextObject or FreePlace found it done
    current: str | None = None
    trail: Trail = field(default_factory=Trail)  # the way the current attempt came (executive.trail)
    choice: Choice | None = None  # NextObject's choice of grasp turn and place, for FreePlace to give

    @property
    def footprint(self) -> GraspFootprint:
        """The object and the open fingers around it, as it stands (in the source)."""
        return GraspFootprint(tuple(self.taught.size[:2]), self.taught.opening)

    @property
    def sink_footprint(self) -> GraspFootprint:
        """The object and the fingers as it was held over the sink when taught: its shadow on the
        floor. A block taken out of a shelf hangs tilted from the leaning hand (and tips onto a
        face when let go), so its shadow is longer than the block; held upright it is the block."""
        R = self.taught.T_sink_object[:3, :3]
        tilt = g.rot_z(-float(np.arctan2(R[1, 0], R[0, 0]))) @ R
        if np.arccos(np.clip(tilt[2, 2], -1.0, 1.0)) < TILTED:
            return self.footprint
        half = np.abs(tilt) @ (np.asarray(self.taught.size) / 2)
        return GraspFootprint((2 * float(half[0]), 2 * float(half[1])), self.taught.opening)

    def assignment(self, obj: str | None) -> Assignment | None:
        return self.assignments.get(obj or "")

    def result(self, obj: str) -> ObjectResult:
        return self.results.setdefault(obj, ObjectResult(obj))

    def given_up(self) -> set[str]:
        return {o for o, r in self.results.items() if r.status in GIVEN_UP}

    def places(self, inner: tuple[float, float, float]) -> list[Place]:
        """The sink's places for the taught object (its capacity in the loop)."""
        release = self.taught.release_yaw
        grasp_to_object = -self.taught.grasp_yaw
        return places(inner, self.sink_footprint, release, grasp_to_object)

    def give_grasp(self, obj: str, yaw: float, slide: float = 0.0) -> None:
        """``obj`` is grasped at yaw ``yaw`` (in the source frame), held ``slide`` along the pads
        (:mod:`executive.grasp_slide`): its assignment and its result."""
        a = self.assignments.get(obj)
        self.assignments[obj] = Assignment(obj, yaw, a.T_sink_place if a is not None else None, slide)
        self.result(obj).grasp_turn = round(float(np.degrees(pick_turn(self.taught, yaw))), 1)

    def give_place(self, world, sink: str, obj: str, place: Place) -> None:
        """``obj`` goes to ``place`` of ``sink``: its assignment, its result, and the room the gripper
        setting it down on a stack takes above the sink's walls."""
        self.assignments[obj].T_sink_place = place.T_sink()
        if place.on:  # the gripper setting it down there is in the sink, if above its walls
            c = world.containers[sink]
            c.above = max(c.above, place.z + self.taught.size[2] - c.spec.inner[2])
        r = self.result(obj)
        r.place, r.on = place.index, place.on
        r.place_turn = round(float(np.degrees(np.arctan2(np.sin(place.turn), np.cos(place.turn)))), 1)

    def close_current(self, ctx: Context, sink: str | None) -> None:
        """Settle the result of the object in hand: moved when the sink holds it now."""
        obj, self.current = self.current, None
        if obj is None:
            return
        r = self.result(obj)
        if r.status == "moving" and sink and obj in ctx.world.containers[sink].contents:
            r.status, r.t_done, r.attempts, r.lies = "moved", ctx.clock.now(), attempts(ctx, r), sink

    def summary(self) -> dict:
        rs = list(self.results.values())
        return {"moved": sum(r.status == "moved" for r in rs), "objects": len(rs), "ended": self.ended,
                "results": [r.as_dict() for r in rs]}


class LoopSegments:
    """The object loop's segment provider: the learned parts, with the fingers opened before every
    approach, and each step's parts kept as the way the transfer came (:attr:`ObjectLoop.trail`).

    In a single transfer the fingers are open when approach starts (the demonstration's state).
    In a loop they may not be: after a grasp that closed on nothing (the object slipped), the
    retry's approach and the next object's would come down with closed fingers onto the object.
    Opening first restores the taught state; on open fingers it costs one gripper command.
    The trail is what a recovery retraces (:mod:`executive.recovery`).
    """

    def __init__(self, inner: SegmentProvider, loop: ObjectLoop) -> None:
        self.inner = inner
        self.loop = loop

    def parts(self, skill: str, step: str, frames: Frames, tcp_now: np.ndarray) -> list[Part]:
        parts = self.inner.parts(skill, step, frames, tcp_now)
        self.loop.trail.record(step, parts)
        if step != "approach":
            return parts
        return [GripperAction("approach.open", "open", self.loop.taught.opening), *parts]


def attempts(ctx: Context, r: ObjectResult) -> int:
    """How many times the object's transfer was started (approaches since it was chosen)."""
    return sum(1 for rec in ctx.records if rec.name == "approach" and rec.t_start >= (r.t_chosen or 0.0))


def lies(world, obj: str) -> str:
    """Where ``obj`` is now, as the world observes it: in the gripper, in a container (its id), on
    the "table" (outside every container, resting on the table top, z = 0), "outside" (else), or
    "unknown" (lost: it slipped out of the hand and no observation has found it since)."""
    if world.robot.holding == obj:
        return "gripper"
    if world.blocks[obj].lost:
        return "unknown"
    inside = next((cid for cid, c in world.containers.items() if obj in c.contents), None)
    if inside is not None:
        return inside
    b = world.blocks[obj]
    return "table" if b.T_world[2, 3] < max(b.size) else "outside"


def _loop(ctx: Context) -> ObjectLoop:
    loop = ctx.services.get(OBJECTS)
    if not isinstance(loop, ObjectLoop):
        raise KeyError("no object loop in this run (services['objects'] is not set: the taught object is needed)")
    return loop


class _LoopNode(py_trees.behaviour.Behaviour):
    """A node of the object loop: reads its ports and the loop, fails with a reason."""

    def __init__(self, args: NodeArgs, default_name: str) -> None:
        super().__init__(name=args.name or default_name)
        self.ports = args.ports
        self.ctx: Context = args.context

    def _port(self, name: str):
        p = self.ports.get(name)
        return p.get() if p is not None else None

    def _fail(self, why: str) -> Status:
        self.feedback_message = f"{self.name}: {why}"
        return Status.FAILURE

    def update(self) -> Status:
        try:
            return self.tick_loop(_loop(self.ctx))
        except KeyError as e:
            return self._fail(str(e.args[0]))

    def tick_loop(self, loop: ObjectLoop) -> Status:  # pragma: no cover - every node overrides it
        raise NotImplementedError


LoopNode = _LoopNode  # the base of the loop's nodes, for those of the recovery (executive.recovery)


def _entry_distance(world, source: str, obj: str) -> float:
    """Distance of an object from the middle of the source's front edge (where a hand comes in)."""
    c = world.containers[source]
    x, y, _ = g.planar_of(g.inverse(c.T_world) @ world.blocks[obj].T_world)
    return float(np.hypot(x + c.spec.inner[0] / 2, y))


class NextObject(_LoopNode):
    """Chooses the next object o_j in the source, nearest the entry first: the first whose fingers fit
    at one of its grasp turns and whose transfer plans at it, into a free place of the sink at one of
    the place's turns (:mod:`executive.transfer_choice`); FreePlace then gives that place.

    ``stack``: as FreePlace's (which places the sink offers).
    """

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(args, "NextObject")

    def tick_loop(self, loop: ObjectLoop) -> Status:
        source, sink = self._port("source"), self._port("sink")
        world = self.ctx.world
        world.container(source)  # a KeyError, failing the node with its reason, if it is not there
        loop.close_current(self.ctx, sink)
        loop.choice = None
        for b in world.blocks:
            loop.result(b)
        given_up = loop.given_up()
        empty = world.is_empty(source, given_up)
        if empty:
            loop.ended = f"{empty.statement} holds" + (f" (given up on: {', '.join(sorted(given_up))})" if given_up else "")
            return self._fail(loop.ended)
        candidates = sorted(world.containers[source].contents - given_up, key=lambda o: _entry_distance(world, source, o))
        stack = stack_mode(self._port("stack"))
        offer = sink_offer(world, loop, sink, stack) if sink in world.containers and stack is not None else None
        refusals = SinkRefusals()
        passed: list[NoChoice] = []
        for obj in candidates:
            chosen = choose(self.ctx, loop, Roles(source, sink, obj), self._port("skill"), offer, refusals)
            if isinstance(chosen, NoChoice):
                passed.append(chosen)
                continue
            loop.assignments.pop(obj, None)
            loop.give_grasp(obj, chosen.yaw, chosen.slide)
            loop.current, loop.choice = obj, chosen
            r = loop.result(obj)
            r.status, r.t_chosen = "moving", r.t_chosen if r.t_chosen is not None else self.ctx.clock.now()
            self.ports["object"].set(obj)
            turn = np.degrees(pick_turn(loop.taught, chosen.yaw))
            notes = [f"passed over {'; '.join(f'{p.object}: {p.why}' for p in passed)}"] if passed else []
            notes += [f"grasp turns passed over: {'; '.join(chosen.turns_passed)}"] if chosen.turns_passed else []
            self.feedback_message = (f"{self.name}: {obj}, nearest the entry of the {len(candidates)} left in {source} "
                                     f"that can be {'picked' if offer is None or not offer.free else 'moved'} "
                                     f"(grasp yaw {np.degrees(chosen.yaw):.0f} deg, {turn:.0f} deg from the taught grasp"
                                     + (f", held {chosen.slide * 1e3:+.0f} mm along the pads" if chosen.slide else "")
                                     + ")" + "".join(f"; {n}" for n in notes))
            return Status.SUCCESS
        for p in passed:
            r = loop.result(p.object)
            r.status, r.reason = ("waiting" if p.picks else "not pickable"), p.why
        if any(p.picks for p in passed):  # each could be picked; no free place could be joined to it
            loop.ended = f"no object left in {source} can be moved to a free place of {sink} (" + "; ".join(
                f"{p.object}: {p.why}" for p in passed) + ")"
        else:
            loop.ended = f"no object left in {source} can be picked ({'; '.join(f'{p.object}: {p.why}' for p in passed)})"
        return self._fail(loop.ended)


class FreePlace(_LoopNode):
    """Gives the current object its place in the sink; fails when the sink is full.

    The place is the one NextObject chose with the object's grasp turn, while nothing has moved
    since; else it is chosen here the same way (:mod:`executive.transfer_choice`): the first free
    place, at the first of its turns, that the object's transfer into plans, at the first of the
    object's grasp turns that has one (the grasp turn may change with it).

    ``stack``: never (default) side by side on the floor only; when_full on top of the objects
    lying there once no floor place is free; always on top first, on the floor when no top is free.
    With stacking, places are tried far to near from the robot's base. A place that does not plan
    is passed over with its reason; when none plans, by what is at each place, the sink is full.
    """

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(args, "FreePlace")

    def tick_loop(self, loop: ObjectLoop) -> Status:
        sink, obj = self._port("sink"), self._port("object")
        stack = stack_mode(self._port("stack"))
        if stack is None:
            return self._fail(f"port stack is {self._port('stack')!r}; expected one of {', '.join(STACK_MODES)}")
        world = self.ctx.world
        world.container(sink)  # a KeyError, failing the node with its reason, if it is not there
        a = loop.assignment(obj)
        if a is None:
            return self._fail(f"no object chosen (object is {obj!r})")
        offer = sink_offer(world, loop, sink, stack)
        if offer.full:
            return self._full(loop, obj, offer.full)
        chosen = loop.choice
        if chosen is None or not chosen.stands(world, obj, stack):
            chosen = choose(self.ctx, loop, Roles(self._port("source"), sink, obj), self._port("skill"), offer)
        loop.choice = None
        if isinstance(chosen, NoChoice) and chosen.picks:  # not the sink's fault, but nowhere to go from here
            return self._full(loop, obj, f"no free place of {sink} can be reached from {obj}'s pick at any of its "
                                         f"grasp turns ({chosen.why})")
        if isinstance(chosen, Choice) and chosen.full:
            return self._full(loop, obj, chosen.full)
        place, note = (chosen.place, "") if isinstance(chosen, Choice) else (None, f" (places not checked: {chosen.why})")
        if place is None:  # not checked: the transfer's own steps will fail, retry or give the object up
            place = offer.free[0]
        if isinstance(chosen, Choice):
            loop.give_grasp(obj, chosen.yaw, chosen.slide)
        loop.give_place(world, sink, obj, place)
        self.feedback_message = (f"{self.name}: {obj} goes to {place.describe()}, {len(offer.floor)} of {len(offer.grid)} "
                                 f"floor places free" + (f", {len(offer.tops)} tops to stack on" if stack != "never" else "")
                                 + (f"; passed over {'; '.join(chosen.passed)}" if isinstance(chosen, Choice) and chosen.passed
                                    else "") + note)
        return Status.SUCCESS

    def _full(self, loop: ObjectLoop, obj: str, why: str) -> Status:
        """The loop ends: the sink is full (for ``obj``, which stays where it is)."""
        loop.ended = why
        loop.result(obj).status = "waiting"
        loop.current = None
        return self._fail(why)


class SkipObject(_LoopNode):
    """Gives up on the current object after its transfer failed, so the loop goes on."""

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(args, "SkipObject")

    def tick_loop(self, loop: ObjectLoop) -> Status:
        obj = self._port("object")
        if not obj:
            return self._fail("port object not set")
        failed = [r for r in self.ctx.records if r.status in ("FAILURE", "HALTED")]
        r = loop.result(obj)
        r.status, r.t_done = "skipped", self.ctx.clock.now()
        r.attempts, r.lies = attempts(self.ctx, r), lies(self.ctx.world, obj)
        r.reason = failed[-1].reason if failed else "its transfer failed"
        r.cause = failed[-1].cause if failed else causes.OTHER
        loop.current = None
        self.feedback_message = f"{self.name}: gave up on {obj} after {r.attempts} attempt(s): {r.reason}"
        return Status.SUCCESS


class LoopDone(_LoopNode):
    """SUCCESS when the loop ended because the source is empty (or what is left cannot be picked)
    or the sink is full; FAILURE naming the last failure when a cycle broke off otherwise."""

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(args, "LoopDone")

    def tick_loop(self, loop: ObjectLoop) -> Status:
        loop.close_current(self.ctx, self._port("sink"))
        if loop.ended:
            s = loop.summary()
            self.feedback_message = f"{self.name}: {s['moved']} of {s['objects']} objects moved; {loop.ended}"
            return Status.SUCCESS
        failed = [r for r in self.ctx.records if r.status in ("FAILURE", "HALTED")]
        return self._fail("the loop broke off: " + (failed[-1].reason if failed else "a cycle failed"))


STACK_PORT = Port("stack", str, "input", False, "{stack}",
                  f"stacking: {', '.join(STACK_MODES)} (unset: never; on top of another object only when asked)")


def retry_choice(ctx: Context, loop: ObjectLoop, roles: Roles, skill: str, stack: object,
                 refused: StepRecord | None = None) -> Choice | NoChoice:
    """The object's grasp turn and place chosen again where it lies now (after a failed attempt), as
    NextObject chooses them; a choice is applied to its assignment and result.

    ``refused``: the failed step's record. When the planner refused it before it moved (a predicted
    collision, out of reach), the attempt's grasp turn (a pick step's) or place at its turn (a place
    step's) is not chosen again: planned from where the robot really was, it did not plan, whatever
    the choice predicted (a held object a fraction of a millimetre off its predicted grasp, against
    a clearance met by a tenth of a millimetre).
    """
    mode = stack_mode(stack) or "never"
    refusals, turn = SinkRefusals(), None
    r = loop.result(roles.object)
    if refused is not None and refused.cause in (causes.PREDICTED_COLLISION, causes.UNREACHABLE):
        if refused.name in PICK and r.grasp_turn is not None:
            turn = (r.grasp_turn, refused.reason)
        elif refused.name in PLACE and r.place is not None:
            refusals.refuse(r.place, r.place_turn or 0.0, refused.reason)
    chosen = choose(ctx, loop, roles, skill, sink_offer(ctx.world, loop, roles.sink, mode), refusals, turn)
    if isinstance(chosen, Choice) and not chosen.full:
        loop.give_grasp(roles.object, chosen.yaw, chosen.slide)
        if chosen.place is not None:
            loop.give_place(ctx.world, roles.sink, roles.object, chosen.place)
    return chosen


def object_loop_models() -> list[NodeModel]:
    """Node models of the object loop, for the registry and Groot2."""
    src = Port("source", str, "input", True, "{source}", "id of the source container (O)")
    snk = Port("sink", str, "input", True, "{sink}", "id of the sink container (I)")
    obj_in = Port("object", str, "input", True, "{object}", "id of the object o_j being moved")
    obj_out = Port("object", str, "output", True, "{object}", "the chosen object o_j")
    skill = Port("skill", str, "input", True, "{skill}", "id of the learned skill (its rules are planned)")
    stack = STACK_PORT
    return [
        NodeModel("NextObject", "Action", NextObject, (src, snk, obj_out, skill, stack), NextObject.__doc__ or ""),
        NodeModel("FreePlace", "Action", FreePlace, (src, snk, obj_in, skill, stack), FreePlace.__doc__ or ""),
        NodeModel("SkipObject", "Action", SkipObject, (obj_in,), SkipObject.__doc__ or ""),
        NodeModel("LoopDone", "Action", LoopDone, (snk,), LoopDone.__doc__ or ""),
    ]
