"""Blending in the tree: which steps run on into the next without a stop, and how one hands over.

The paper chains pickup into move and move into placedown with no gripper action between them
(:data:`BLENDS`). When the tree runs such steps one after the other (its first pass, as
:mod:`executive.plan_ahead` reads it) and the planner re-times rules (``--speed``), the first
step of the chain plans the whole chain as one checked motion
(:mod:`executive.motion.blend`) and sends it; each step still owns its rule:

- a step's part ends when the trajectory passes its junction (the robot's clock since the
  command was sent); there it checks its end state B on the observed world, the arm moving. B
  that does not hold yet is checked again every tick for :data:`GRACE_S` (a robot on the wall
  clock starts the command a little after it was sent), then the step fails and stops the robot;
- a step whose B holds hands the running command over (:class:`Handover`) to the next step of
  the chain, which the tree ticks in the same tick: it checks its own start state A on the
  observed world and, instead of planning, follows the same command to its own junction (the
  last one: to the command's end, as any step does). A step that fails A, or is halted, stops
  the robot as it would after sending its own plan;
- a hand-over that no step took by the end of the tick (a pause between steps, a tree that
  ticks something else next) makes the tick loop stop the robot (:meth:`Blending.unclaimed`).

So the arm never runs on a plan that no step is watching, and every rule's A and B are checked
as without blending, only B at the junction instead of after a stop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from handloop.executive.robot import JointTrajectory
from handloop.executive.watchdog import SentPart

BLENDS = frozenset({("pickup", "move"), ("move", "placedown")})
"""Rule pairs the paper chains without a stop (issue #13: pickup into move, move into placedown)."""

GRACE_S = 0.1
"""s after a junction that a blended step's end state may take to hold (then it fails)."""


@dataclass
class Handover:
    """A running blended command, handed from the step that ended at a junction to the next one."""

    node: Any  # the step that carries on
    sent: SentPart  # the command, as the first step of the chain sent it
    trajectory: JointTrajectory
    q_from: np.ndarray  # the joints at the junction the next step starts from
    legs: list[tuple[str, float, np.ndarray]]  # the rest of the chain, ``node``'s own first: (step, end time, joints)


class Blending:
    """The tree's chains of blendable steps, and the hand-over in flight."""

    def __init__(self, order: list[Any]) -> None:
        self._next = {id(a): b for a, b in zip(order, order[1:])}
        self._pending: Handover | None = None

    def chain(self, node: Any) -> list[Any]:
        """The steps after ``node`` that its rule blends into, in order (empty: none)."""
        out, cur = [], node
        while (nxt := self._next.get(id(cur))) is not None and (cur.step, nxt.step) in BLENDS:
            out.append(nxt)
            cur = nxt
        return out

    def hand_over(self, handover: Handover) -> None:
        self._pending = handover

    def claim(self, node: Any) -> Handover | None:
        """The hand-over meant for ``node``, if there is one (it is then no longer pending)."""
        h = self._pending
        if h is None or h.node is not node:
            return None
        self._pending = None
        return h

    def unclaimed(self) -> Handover | None:
        """A hand-over that no step took (the caller stops the robot); it is dropped."""
        h, self._pending = self._pending, None
        return h
