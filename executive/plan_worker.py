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

On by default where the run's clock is the wall clock (a robot over zenoh: ``handloop run
--robot``, ``handloop serve``), inline where it is lock-step (the sim, the stand-in): there a tick
costs no robot time, and a job that finishes after a number of ticks that depends on the
machine's load would make a run irreproducible (:func:`plans_in_worker`; ``--plan
inline|worker`` chooses, docs/speed.md).
"""

from __future__ import annotations

import copy
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable, TypeVar

from handloop.executive.robot import Clock
from handloop.executive.world import WorldState

T = TypeVar("T")

PLAN_MODES = ("inline", "worker")
"""Where a step plans: inside its first tick, or in the worker while the tree ticks on."""


def plans_in_worker(clock: Clock, plan: str | None = None) -> bool:
    """Whether a run on ``clock`` plans in the worker: as ``plan`` says (one of :data:`PLAN_MODES`),
    else as the clock is (the worker on the wall clock, inline on a lock-step clock)."""
    if plan is None:
        return not clock.lock_step
    if plan not in PLAN_MODES:
        raise ValueError(f"plan must be one of {', '.join(PLAN_MODES)}, got {plan!r}")
    return plan == "worker"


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
