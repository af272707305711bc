"""Whether the object chosen can be set down at a place of the sink: its transfer there plans.

The sink's grid (:mod:`executive.sink_places`) spaces its places for the open fingers around a
block one high. A place can be free by that measure and still out of the hand's reach: beside a
stack two high, the hand (20.4 cm across its fingers' axis) comes down over the stacked block;
a tall neighbour, a wall of a turned sink or the arm's own links may be in the way elsewhere.
So ``FreePlace`` gives a place only when the object's transfer into it plans, as the steps will
plan it: the pick (approach, pickup) from where the robot is now, once per object, then move,
placedown and leave into each place tried, each rule from the planned end of the one before
(the object riding in the gripper after the grasp, left where the hand lets go), against the
world as observed (every block lying in the sink, stacks included) with the planner's clearance.

The check plans with the planner's ``plan_from``/``scene_of``/``fk`` (those planning ahead uses,
:class:`executive.planning.WorldStepPlanner`); a planner without them (a test double that
models nothing to chain) is not asked, and every free place passes. On the wall clock with the
planning worker, every plan runs on the worker (:meth:`executive.plan_worker.PlanWorker.run`),
never beside one of its jobs; the parts are rolled out here, on the tick's thread, as the steps
do (a skill library need not be thread-safe).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from handloop.executive import causes
from handloop.executive.context import Context
from handloop.executive.object_frames import step_frames
from handloop.executive.rules import Roles

PICK = ("approach", "pickup")
"""The transfer's rules before the place matters: planned once per object."""
PLACE = ("move", "placedown", "leave")
"""The rules that run into the place (move's goal is placedown's start): planned per place."""


class ChainPlanner(Protocol):
    """A step planner that can plan a rule from a predicted state (as planning ahead does)."""

    def plan_from(self, step: str, parts: list, q_start: np.ndarray, scene: Any, roles: Roles) -> Any: ...

    def scene_of(self, world: Any) -> Any: ...

    def fk(self, q: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Refused:
    """Why a chain of rules does not plan: the ``step`` refused, ``why`` (beginning with the step),
    and its ``cause`` (:mod:`executive.causes`: a predicted collision, unreachable, ...)."""

    step: str
    why: str
    cause: str

    def __str__(self) -> str:
        return self.why


def chains(planner: Any) -> bool:
    """Whether ``planner`` can plan a chain of rules (``plan_from``, ``scene_of``, ``fk``)."""
    return all(callable(getattr(planner, name, None)) for name in ("plan_from", "scene_of", "fk"))


class PlaceCheck:
    """One object's transfer planned up to its place: the pick once, then the place rules per place.

    The place tried is the one the loop's assignment of the object holds (``step_frames`` maps
    move, placedown and leave into it): set it, then ask :meth:`refusal`.
    """

    def __init__(self, ctx: Context, roles: Roles, skill: str) -> None:
        self.ctx = ctx
        self.roles = roles
        self.skill = skill
        self.planner: ChainPlanner | None = ctx.planner if ctx.segments is not None and chains(ctx.planner) else None
        self._picked: tuple[np.ndarray, Any] | None = None

    @property
    def active(self) -> bool:
        """Whether places are checked at all (a planner that chains and the skill's segments)."""
        return self.planner is not None

    def pick(self) -> str | None:
        """Plan approach and pickup from where the robot is; why they do not plan, else None.

        A pick that does not plan says nothing about the places: the caller gives the place
        unchecked, and the transfer's own steps fail (and the loop retries or gives up) as ever.
        """
        if self.planner is None:
            return None
        world = self.ctx.world
        state = (np.asarray(world.robot.q, float).copy(), self.planner.scene_of(world))
        refused, state = self._chain(PICK, state)
        self._picked = state if refused is None else None
        return None if refused is None else refused.why

    def refusal(self) -> Refused | None:
        """Why move, placedown and leave into the assigned place do not plan (None: they do, or
        nothing is checked)."""
        if self.planner is None or self._picked is None:
            return None
        return self._chain(PLACE, self._picked)[0]

    def _chain(self, steps: tuple[str, ...], state: tuple[np.ndarray, Any]) -> tuple[Refused | None, tuple[np.ndarray, Any]]:
        """Plan ``steps`` in order from ``state`` (joints, planning scene); (why not, end state)."""
        planner, ctx = self.planner, self.ctx
        assert planner is not None and ctx.segments is not None
        q, scene = state
        for step in steps:
            try:
                parts = ctx.segments.parts(self.skill, step, step_frames(ctx, step, self.roles), planner.fk(q))

                def job(step=step, parts=parts, q=q, scene=scene):
                    return planner.plan_from(step, parts, q, scene, self.roles)

                plan = ctx.plan_now(job)
            except Exception as e:  # any refusal means: not this place
                why = str(e) or type(e).__name__
                return Refused(step, why if why.startswith(f"{step}:") else f"{step}: {why}", causes.of_planning(e)), state
            q, scene = np.asarray(plan.q_end, float), plan.scene
        return None, (q, scene)
