"""Recovery of the object loop: after a transfer failed half-way, back to a state the retry can start from.

A transfer can fail anywhere between approach and leave: a rule refused before it moves (not
planned, a start state that does not hold), a grasp that closed on nothing, the object slipping
out of the hand in transit, an end state that does not hold. The retry's approach needs
``O(o_j) u R(.)`` and the hand where an approach may start; the loop's next cycle needs ``R(.)``.
``trees/empty_crate.xml`` therefore runs, after a failed attempt, its subtree ``Recover``:

- ``PutBack`` (rule ``put_back: R(o) -> O(o) u R(.), TCP free``), only while the object is still
  held: the way it came since the grasp (pickup, and move and placedown as far as they went),
  backwards, to the grasp pose, where it stood; there the fingers open to the taught width (the
  object stands on the source floor again, never released in mid air); then approach backwards,
  out of the source. Every path is the failed transfer's own (:mod:`executive.trail`), planned
  and collision-checked like any segment before anything moves; a way back that does not plan
  fails the node with nothing sent, and the object stays in the hand (the loop then breaks off).
- ``Retreat`` (rule ``retreat: R(.) -> R(.), TCP free``): the empty hand opened to the taught
  width and, when the TCP is in a container, taken out of it along the way it came in, back to
  the first point of the trail :data:`CLEAR` outside every container.
- ``SafeMove``, the paper's safe transition, so the retry's approach starts where every approach
  of the loop starts; ``Observe`` (with the camera: a new picture).
- ``ObjectGone`` looks where the object lies now. Still in the source: its grasp is chosen again
  for its pose now (it may have moved), and the node FAILS, so ``RetryUntilSuccessful`` runs the
  transfer again. Fallen into the sink, onto the table, lost (not found anywhere by the camera),
  or no longer pickable: its result says so (status ``dropped`` / ``not pickable``, where it
  lies, the failure), and the node SUCCEEDS:
  there is nothing left to retry. An object the sink now holds counts in its occupancy
  (observed, as every object there).

Every failed attempt, the step that failed with its unmet condition, and what the recovery did,
go into the object's result (:class:`executive.object_loop.ObjectResult`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from handloop.executive import causes
from handloop.executive import geometry as g
from handloop.executive.context import StepRecord
from handloop.executive.object_loop import STACK_PORT, LoopNode, ObjectLoop, ObjectResult, attempts, lies, retry_choice
from handloop.executive.transfer_choice import NoChoice
from handloop.executive.registry import NodeModel
from handloop.executive.rules import RECOVERY_RULES, Roles
from handloop.executive.segment import Frames, GripperAction, Part
from handloop.executive.steps import StepNode, role_ports, step_model
from handloop.executive.object_frames import OBJECTS
from handloop.executive.trail import TRANSFER, OffTrail, first_before, nearest, retrace, samples
from handloop.executive.world import INSIDE_MARGIN

CLEAR = 0.03  # m: a retreat ends where the TCP is this far outside every container's inner space
OPEN_TOL = 0.005  # m: fingers opened at least this close to the taught width need no opening
AT_PLACE = 0.02  # m: an object that ends up this close to its place in the sink was set down there


class _Recovery(StepNode):
    """A recovery rule: its parts are the failed transfer's way retraced (``_way``), not a learned
    segment; planned, sent and checked as any step. What it did goes into the object's result.

    A recovery runs only after a failure and retraces the trail recorded until then, from where
    the robot is: it is never planned ahead from a predicted state."""

    plans_ahead = False

    def _parts(self, skill: str, frames: Frames, tcp: np.ndarray) -> tuple[str, Any]:
        loop = self.ctx.services.get(OBJECTS)
        if not isinstance(loop, ObjectLoop):
            return "fail", "no object loop in this run: there is no way back to retrace"
        try:
            parts, self._note = self._way(loop, tcp)
        except OffTrail as e:
            return "fail", str(e)
        return "parts", parts

    def _way(self, loop: ObjectLoop, tcp: np.ndarray) -> tuple[list[Part], str]:  # pragma: no cover - overridden
        raise NotImplementedError

    def terminate(self, new_status: Status) -> None:
        super().terminate(new_status)
        loop, obj = self.ctx.services.get(OBJECTS), self._port("object")
        if new_status == Status.SUCCESS and isinstance(loop, ObjectLoop) and obj and getattr(self, "_note", ""):
            loop.result(obj).recovery.append(self._note)


class PutBack(_Recovery):
    """Puts the held object back where it was picked: the way since the grasp backwards, open, approach backwards."""

    rule = RECOVERY_RULES["put_back"]

    def _way(self, loop: ObjectLoop, tcp: np.ndarray) -> tuple[list[Part], str]:
        held = loop.trail.held()
        if not held:
            raise OffTrail("no path since the grasp was recorded, so the way back to the grasp pose is not known")
        grasp = held[0].T[0]
        back = retrace("put_back.back", held, tcp)  # None: the hand is still at the grasp pose
        out = retrace("put_back.out", loop.trail.paths(("approach",)), grasp)
        if out is None:
            raise OffTrail("approach's path was not recorded, so the way out of the source is not known")
        parts: list[Part] = [p for p in (back,) if p is not None]
        parts += [GripperAction("put_back.release", "release", loop.taught.opening), out]
        return parts, (f"put back into {self._port('source')} where it was picked (the way since the grasp "
                       "backwards, released on the floor, approach backwards)")


class Retreat(_Recovery):
    """Opens the empty hand and takes it out of the container it is in, the way it came in."""

    rule = RECOVERY_RULES["retreat"]

    def _way(self, loop: ObjectLoop, tcp: np.ndarray) -> tuple[list[Part], str]:
        world = self.ctx.world
        parts: list[Part] = []
        notes = []
        if world.robot.gripper_width < loop.taught.opening - OPEN_TOL:
            parts.append(GripperAction("retreat.open", "open", loop.taught.opening))
            notes.append("hand opened")
        containers = list(world.containers.values())
        inside = next((c.id for c in containers if c.holds_tcp(tcp[:3, 3], INSIDE_MARGIN)), None)
        if inside is not None:
            paths = loop.trail.paths()
            _, T = samples(paths)
            if not len(T):
                raise OffTrail(f"the hand is in {inside} but no path of this transfer was recorded, "
                               "so the way out is not known")
            i, _ = nearest(T, tcp)
            clear = first_before(T, i, lambda p: not any(c.holds_tcp(p, CLEAR) for c in containers))
            way = retrace("retreat.out", paths, tcp, back_to=clear)
            if way is not None:
                parts.append(way)
                notes.append(f"out of {inside} the way it came in")
        return parts, ", ".join(notes)


class ObjectGone(LoopNode):
    """After a failed attempt and its recovery: SUCCESS when there is nothing to retry (the object
    fell into the sink or out of both containers, or cannot be picked where it lies now: its
    result says so); FAILURE when it lies in the source, chosen again at its pose now: retry it."""

    def __init__(self, args) -> None:
        super().__init__(args, "ObjectGone")

    def tick_loop(self, loop: ObjectLoop) -> Status:
        source, sink, obj = self._port("source"), self._port("sink"), self._port("object")
        if not obj:
            return self._fail("port object not set")
        ctx, world = self.ctx, self.ctx.world
        world.container(source)  # a KeyError, failing the node with its reason, if it is not there
        r = loop.result(obj)
        failed = last_failure(ctx, r)
        failure = failed.reason if failed is not None else "its transfer failed"
        cause = failed.cause if failed is not None else causes.OTHER
        r.attempts = attempts(ctx, r)
        r.failures.append(f"attempt {r.attempts}: {failure}")
        r.lies = where = lies(world, obj)
        if where == source:
            chosen = retry_choice(ctx, loop, Roles(source, sink, obj), self._port("skill"), self._port("stack"), failed)
            if isinstance(chosen, NoChoice):  # not pickable now, or picked it could go to no free place
                status = "skipped" if chosen.picks else "not pickable"
                return self._settle(loop, r, status, f"{failure}; then, where it lies now in {source}: {chosen.why}", cause)
            if chosen.full:
                return self._settle(loop, r, "skipped", f"{failure}; then {chosen.full}", cause)
            r.recovery.append(f"still in {source}: its grasp chosen again where it lies now ({np.degrees(chosen.yaw):.0f} deg)")
            self.feedback_message = f"{self.name}: {obj} lies in {source} again; retried from there"
            return Status.FAILURE
        if where == sink and failed is not None and failed.name == "leave" and self._at_place(loop, sink, obj):
            return self._settle(loop, r, "moved", "")  # let go at its place; what failed came after
        T = world.blocks[obj].T_world
        at = f"({T[0, 3]:.3f}, {T[1, 3]:.3f}, {T[2, 3]:.3f}) m"
        fell = (f"it fell into {sink}" if where == sink else f"it fell onto the table, at {at}" if where == "table"
                else f"it slipped out of the hand, and the camera does not see it in {source}, {sink} or on the table"
                if where == "unknown" else f"it fell out of {source} and {sink}, to {at}")
        r.recovery.append(fell)
        return self._settle(loop, r, "dropped", f"{failure}; {fell}", cause)

    def _at_place(self, loop: ObjectLoop, sink: str, obj: str) -> bool:
        """Whether ``obj`` lies at the place in the sink it was given."""
        a = loop.assignment(obj)
        if a is None or a.T_sink_place is None:
            return False
        T = g.inverse(self.ctx.world.containers[sink].T_world) @ self.ctx.world.blocks[obj].T_world
        return bool(np.hypot(*(T[:2, 3] - a.T_sink_place[:2, 3])) < AT_PLACE)

    def _settle(self, loop: ObjectLoop, r: ObjectResult, status: str, reason: str, cause: str = "") -> Status:
        r.status, r.reason, r.cause, r.t_done = status, reason, cause, self.ctx.clock.now()
        loop.current = None
        self.feedback_message = f"{self.name}: {r.object} {status}" + (f": {reason}" if reason else "")
        return Status.SUCCESS


def last_failure(ctx, r: ObjectResult) -> StepRecord | None:
    """The failure of the object's latest attempt: the record of the first transfer step that
    failed since its approach began (its reason names the step and the unmet condition)."""
    records = [rec for rec in ctx.records if rec.t_start >= (r.t_chosen or 0.0)]
    starts = [i for i, rec in enumerate(records) if rec.name == "approach"]
    since = records[starts[-1]:] if starts else records
    failed = [rec for rec in since if rec.name in TRANSFER and rec.status in ("FAILURE", "HALTED")]
    return failed[0] if failed else None


RECOVERY_STEPS: dict[str, type[StepNode]] = {cls.rule.step: cls for cls in (PutBack, Retreat)}


def recovery_models() -> list[NodeModel]:
    """Node models of the recovery, for the registry and Groot2."""
    return [*(step_model(cls) for cls in RECOVERY_STEPS.values()),
            NodeModel("ObjectGone", "Action", ObjectGone, (*role_ports(), STACK_PORT), ObjectGone.__doc__ or "")]
