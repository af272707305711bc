"""Planning off the tick: a step's planning runs in a worker thread while the tree ticks.

A step node that starts rolls out its parts (the skill's segments, on the tick's thread: a skill
library need not be thread-safe) and hands the planning job to :class:`PlanWorker`; it is
RUNNING until the job is done; meanwhile
every tick of the tree stays short (observe, check statuses, return), so a robot on the wall
clock is watched at the tick rate while a rule is planned. Nothing is sent before the job has
returned a plan: a failed job fails the step before anything moves, as inline planning does.

The job works on a snapshot of the world state taken when the step started (the tick loop
updates the live one every tick). One worker thread: jobs run one after the other, in the order
the steps asked. The planner is not thread-safe (one pinocchio ``Data``, one collision world), so
while a run has a worker only the worker's thread plans: the forward kinematics that planning
ahead asks for on the tick's thread has kinematics of its own
(:meth:`executive.planning.WorldStepPlanner.fk`), and a node that needs a plan at once (the
object loop's reachability check) runs it on the worker (:meth:`PlanWorker.run`).

Off by default (``run_task(plan_in_worker=True)`` turns it on): docs/speed.md says why.
"""

from __future__ import annotations

import copy
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable, TypeVar

from handloop.executive.world import WorldState

T = TypeVar("T")


class PlanWorker:
    """One background thread that runs planning jobs; ``close()`` when the run ends."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="handloop-plan")

    def submit(self, job: Callable[[], T]) -> Future:
        return self._pool.submit(job)

    def run(self, job: Callable[[], T]) -> T:
        """Run ``job`` on the worker's thread and wait for its result (or exception): for a caller
        on the tick's thread that needs the planner now, which must not run beside a job (a
        planner is not thread-safe: one pinocchio ``Data``, one collision world)."""
        return self._pool.submit(job).result()

    def close(self) -> None:
        """Stop taking jobs; a job still running finishes in the background, its result unused."""
        self._pool.shutdown(wait=False, cancel_futures=True)


def snapshot(world: WorldState) -> WorldState:
    """A copy of ``world`` the tick loop will not change under a planning job (the scene, which
    nothing changes, is shared)."""
    return copy.deepcopy(world, {id(world.scene): world.scene})
