"""The loop over many objects: which object next, where it goes, and what became of each.

The paper's states are written for many objects: O(o_j) holds while the source still holds an
object o_j, I(.) while the sink has room. ``trees/empty_crate.xml`` repeats pick, move, place and
safemove for one object after another until the source is empty or the sink is full. Four nodes
drive it, all reading and writing one :class:`ObjectLoop` (the context's ``services["objects"]``):

- ``NextObject`` chooses the next object o_j and writes it to its ``object`` port: of the objects
  in the source (not given up on), nearest the source's entry (the middle of its front edge)
  first, the first one the open fingers fit around (:mod:`executive.grasp_footprint`, at one of
  its symmetric grasp yaws) and whose approach and pickup plan (reachable, collision-free). Its feedback
  gives the choice and why the nearer ones were passed over. It fails when there is no next
  object: the source is empty, or none of the objects left can be picked (each is then given up
  on, with its reason).
- ``FreePlace`` chooses the object's place in the sink (:mod:`executive.sink_places`): a free
  place of the floor's grid, or, when its ``stack`` port asks for it, on top of an object lying
  there, and only one the object's transfer into plans (:mod:`executive.place_check`); it
  fails when no place is free or none can be reached: the sink is full.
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
from handloop.executive.context import Context
from handloop.executive.grasp_footprint import GraspFootprint, grasp_blocked
from handloop.executive.grasp_slide import slides
from handloop.executive.object_frames import OBJECTS, Assignment, TaughtObject, grasp_yaws, step_frames
from handloop.executive.registry import NodeArgs, NodeModel, Port
from handloop.executive.rules import Roles
from handloop.executive.segment import Frames, GripperAction, Part, SegmentProvider
from handloop.executive.place_check import PlaceCheck
from handloop.executive.sink_places import (STACK_MODES, Place, far_to_near, free_places, outline_in, place_taken, places,
                                            stack_places)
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
    reason: str = ""
    cause: str = ""  # the reason's cause, one of executive.causes.CAUSES ("" when nothing failed)
    lies: str | None = None  # where it was last found: a container's id, "gripper", "table", "outside", "unknown" (lost)
    failures: list[str] = field(default_factory=list)  # per failed attempt: the step and its unmet condition
    recovery: list[str] = field(default_factory=list)  # what was done after each (executive.recovery)

    def as_dict(self) -> dict:
        cycle = None if self.t_chosen is None or self.t_done is None else round(self.t_done - self.t_chosen, 3)
        return {"object": self.object, "status": self.status, "attempts": self.attempts, "place": self.place,
                "on": self.on, "t_chosen": None if self.t_chosen is None else round(self.t_chosen, 3),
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
    """Chooses the next object o_j in the source: not blocked, its approach and pickup planned, nearest the entry."""

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(args, "NextObject")

    def tick_loop(self, loop: ObjectLoop) -> Status:
        source, sink = self._port("source"), self._port("sink")
        world = self.ctx.world
        world.container(source)  # a KeyError, failing the node with its reason, if it is not there
        loop.close_current(self.ctx, sink)
        for b in world.blocks:
            loop.result(b)
        given_up = loop.given_up()
        empty = world.is_empty(source, given_up)
        if empty:
            loop.ended = f"{empty.statement} holds" + (f" (given up on: {', '.join(sorted(given_up))})" if given_up else "")
            return self._fail(loop.ended)
        candidates = sorted(world.containers[source].contents - given_up, key=lambda o: _entry_distance(world, source, o))
        passed: list[str] = []
        for obj in candidates:
            why, yaw, slide = pickable(self.ctx, loop, Roles(source, sink, obj), self._port("skill"))
            if why is None:
                loop.assignments[obj] = Assignment(obj, yaw, slide=slide)
                loop.current = obj
                r = loop.result(obj)
                r.status, r.t_chosen = "moving", r.t_chosen if r.t_chosen is not None else self.ctx.clock.now()
                self.ports["object"].set(obj)
                note = f"; passed over {'; '.join(passed)}" if passed else ""
                self.feedback_message = (f"{self.name}: {obj}, nearest the entry of the {len(candidates)} left in {source} "
                                         f"that can be picked (grasp yaw {np.degrees(yaw):.0f} deg"
                                         + (f", held {slide * 1e3:+.0f} mm along the pads" if slide else "") + f"){note}")
                return Status.SUCCESS
            passed.append(f"{obj}: {why}")
        for item in passed:
            obj, why = item.split(": ", 1)
            r = loop.result(obj)
            r.status, r.reason = "not pickable", why
        loop.ended = f"no object left in {source} can be picked ({'; '.join(passed)})"
        return self._fail(loop.ended)


def pickable(ctx: Context, loop: ObjectLoop, roles: Roles, skill: str) -> tuple[str | None, float, float]:
    """(None, grasp yaw, slide) for the first of ``roles.object``'s symmetric grasp yaws whose fingers
    fit in the source and whose pick plans from where the robot is (:func:`_pick_plans`: approach and
    pickup), held as taught or, in a top-entry source where that does not plan, slid along the
    pads (:mod:`executive.grasp_slide`); else (why not, 0, 0)."""
    world = ctx.world
    source, obj = roles.source, roles.object
    c = world.containers[source]
    T_source_world = g.inverse(c.T_world)
    fp = loop.footprint
    others = {b: outline_in(T_source_world, world.blocks[b].T_world, fp) for b in c.contents if b != obj}
    x, y, yaw_now = g.planar_of(T_source_world @ world.blocks[obj].T_world)
    floor_half = (c.spec.inner[0] / 2, c.spec.inner[1] / 2)
    reasons = []
    for yaw in grasp_yaws(loop.taught, yaw_now):
        hand = yaw + loop.taught.grasp_yaw
        # Held off its pads' centre (executive.grasp_slide) only where the centred grasp does not plan.
        for slide in slides(loop.taught.size, loop.taught.grasp_yaw) if c.spec.kind_entry.entry == "above" else (0.0,):
            at = f"at {np.degrees(yaw):.0f} deg" + (f", slid {slide * 1e3:+.0f} mm" if slide else "")
            dx, dy = slide * np.cos(hand), slide * np.sin(hand)
            blocked = grasp_blocked(fp, (x + dx, y + dy, hand), floor_half, others)
            if blocked:
                reasons.append(f"{at} {blocked}")
                if not slide:
                    break  # the fingers do not fit around it as taught: it is not held slid either
                continue
            planned = _pick_plans(ctx, loop, roles, skill, yaw, slide)
            if planned is None:
                return None, yaw, slide
            reasons.append(f"{at} not reachable: {planned}")
    return "; ".join(reasons), 0.0, 0.0


def _pick_plans(ctx: Context, loop: ObjectLoop, roles: Roles, skill: str, yaw: float, slide: float = 0.0) -> str | None:
    """None when the pick of ``roles.object`` at grasp yaw ``yaw``, held ``slide`` along the pads,
    plans from where the robot is, else why not.

    The pick is approach, then pickup from where approach ends (the object riding in the hand), as
    the steps will plan them (:class:`executive.place_check.PlaceCheck`): an approach that plans
    says nothing about the way out, which in a shelf passes the lip and the board with the object
    held. A planner that cannot plan from a predicted state (a test double) is asked for the
    approach alone.
    """
    if ctx.planner is None or ctx.segments is None:
        return None
    obj = roles.object
    before = loop.assignments.get(obj)
    loop.assignments[obj] = Assignment(obj, yaw, before.T_sink_place if before is not None else None, slide)
    try:
        check = PlaceCheck(ctx, roles, skill)
        if check.active:
            return check.pick()
        frames = step_frames(ctx, "approach", roles)
        parts = ctx.segments.parts(skill, "approach", frames, ctx.world.robot.T_world_tcp)
        def plan():
            return ctx.planner.plan_step("approach", parts, ctx.world.robot.q, ctx.world, roles)

        ctx.plan_now(plan)
    except Exception as e:  # any refusal means: not this object, not now
        return str(e) or type(e).__name__
    finally:
        if before is None:
            loop.assignments.pop(obj, None)
        else:
            loop.assignments[obj] = before
    return None


class FreePlace(_LoopNode):
    """Chooses the place in the sink where the current object goes; fails when the sink is full.

    ``stack``: never (default) side by side on the floor only; when_full on top of the objects
    lying there once no floor place is free; always on top first, on the floor when no top is free.
    With stacking, places are tried far to near from the robot's base. A place is given only when
    the object's transfer into it plans (:mod:`executive.place_check`); one that does not is
    passed over with its reason, and when none plans the sink is full for this object.
    """

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(args, "FreePlace")

    def tick_loop(self, loop: ObjectLoop) -> Status:
        sink, obj = self._port("sink"), self._port("object")
        stack = self._port("stack") or "never"
        if stack not in STACK_MODES:
            return self._fail(f"port stack is {stack!r}; expected one of {', '.join(STACK_MODES)}")
        world = self.ctx.world
        world.container(sink)  # a KeyError, failing the node with its reason, if it is not there
        a = loop.assignment(obj)
        if a is None:
            return self._fail(f"no object chosen (object is {obj!r})")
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
        if not free:
            taken = {p.index: place_taken(p, fp, lying) for p in grid}
            return self._full(loop, obj, f"full({sink}) holds: {full.detail}" if full else
                              f"full({sink}) holds: no free place of {len(grid)} "
                              f"({', '.join(f'{i} by {o}' for i, o in taken.items() if o)})"
                              + ("" if stack == "never" else ", and no object there to stack on"))
        place, passed, note = self._first_that_plans(a, free)
        if place is None:
            return self._full(loop, obj, f"full({sink}) holds for {obj}: none of the {len(free)} free places "
                                         f"can be reached ({'; '.join(passed)})")
        a.T_sink_place = place.T_sink()
        if place.on:  # the gripper setting it down there is in the sink, if above its walls
            c.above = max(c.above, place.z + loop.taught.size[2] - c.spec.inner[2])
        r = loop.result(obj)
        r.place, r.on = place.index, place.on
        self.feedback_message = (f"{self.name}: {obj} goes to {place.describe()}, {len(floor)} of {len(grid)} floor places free"
                                 + (f", {len(tops)} tops to stack on" if stack != "never" else "")
                                 + (f"; passed over {'; '.join(passed)}" if passed else "") + note)
        return Status.SUCCESS

    def _first_that_plans(self, a: Assignment, free: list[Place]) -> tuple[Place | None, list[str], str]:
        """The first of ``free`` whose move, placedown and leave plan, the places passed over (with
        why), and a note when the places could not be checked (the pick itself does not plan)."""
        check = PlaceCheck(self.ctx, Roles(self._port("source"), self._port("sink"), a.object), self._port("skill"))
        unplanned = check.pick()
        if unplanned is not None:  # not the places' fault: the transfer's steps will fail, retry or give up
            return free[0], [], f" (places not checked: {unplanned})"
        passed: list[str] = []
        for place in free:
            a.T_sink_place = place.T_sink()
            why = check.refusal()
            if why is None:
                return place, passed, ""
            passed.append(f"{place.describe()}: {why}")
        a.T_sink_place = None
        return None, passed, ""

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


def object_loop_models() -> list[NodeModel]:
    """Node models of the object loop, for the registry and Groot2."""
    src = Port("source", str, "input", True, "{source}", "id of the source container (O)")
    snk = Port("sink", str, "input", True, "{sink}", "id of the sink container (I)")
    obj_in = Port("object", str, "input", True, "{object}", "id of the object o_j being moved")
    obj_out = Port("object", str, "output", True, "{object}", "the chosen object o_j")
    skill = Port("skill", str, "input", True, "{skill}", "id of the learned skill (its rules are planned)")
    stack = Port("stack", str, "input", False, "{stack}",
                 f"stacking: {', '.join(STACK_MODES)} (unset: never; on top of another object only when asked)")
    return [
        NodeModel("NextObject", "Action", NextObject, (src, snk, obj_out, skill), NextObject.__doc__ or ""),
        NodeModel("FreePlace", "Action", FreePlace, (src, snk, obj_in, skill, stack), FreePlace.__doc__ or ""),
        NodeModel("SkipObject", "Action", SkipObject, (obj_in,), SkipObject.__doc__ or ""),
        NodeModel("LoopDone", "Action", LoopDone, (snk,), LoopDone.__doc__ or ""),
    ]
