"""The runtime services a tree's nodes use, handed to every node when the tree is built.

Injecting them (rather than reaching for globals) is what lets the same tree run against the
MuJoCo sim, a zenoh robot or the kinematic stand-in of the unit tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, TypeVar

import numpy as np

from handloop.executive.robot import Clock, JointTrajectory, Robot
from handloop.executive.rules import Roles
from handloop.executive.segment import GripperAction, Part, SegmentProvider
from handloop.executive.world import Observation, WorldState

T = TypeVar("T")


@dataclass
class StepPlan:
    """What one step will send: joint trajectories and gripper actions, in order."""

    items: list[JointTrajectory | GripperAction]
    plan_ms: float = 0.0
    figures: dict[str, float] = field(default_factory=dict)
    repairs: list[str] = field(default_factory=list)  # what a repair changed to make it plan (executive.motion.repair)
    q_end: np.ndarray | None = None  # where the plan ends, and the planning scene after it:
    scene: Any = None  # what the next rule can be planned from ahead (executive.plan_ahead)
    # A blended chain (executive.blending): per rule of the chain, (step, time into the plan's
    # last trajectory at which that rule ends, joints there). Empty: the plan is this step's alone.
    legs: list[tuple[str, float, np.ndarray]] = field(default_factory=list)


class StepPlanner(Protocol):
    """Turns a step's world-frame parts into a checked, time-parametrized plan.

    Raises ``executive.motion.planner.PlanningError`` (or any exception with a readable
    message) when a part is unreachable, in collision or beyond the robot's limits.
    """

    def plan_step(self, step: str, parts: list[Part], q_start: np.ndarray, world: WorldState, roles: Roles) -> StepPlan: ...


@dataclass
class StepRecord:
    """How one step went, for reports (``handloop run --json``)."""

    name: str
    node: str
    status: str
    t_start: float
    t_end: float
    reason: str = ""
    plan_ms: float = 0.0
    cause: str = ""  # why it failed, one of executive.causes.CAUSES ("" when it succeeded)
    # The joint points the step's plan passes, in order: ("via", q) where a trajectory ends,
    # ("rest", q) where the gripper acts; the first is where it started. For the time-optimal
    # floor (executive.motion.floor).
    chain: list = field(default_factory=list, repr=False)
    gripper_s: float = 0.0  # robot time its gripper actions took

    def as_dict(self) -> dict:
        return {
            "name": self.name, "node": self.node, "status": self.status,
            "t_start": round(self.t_start, 3), "duration_s": round(self.t_end - self.t_start, 3),
            "reason": self.reason, "plan_ms": round(self.plan_ms, 2), "cause": self.cause,
        }


@dataclass
class Context:
    """World, robot, clock, planner and skills, as the nodes of one run see them."""

    world: WorldState
    robot: Robot
    clock: Clock
    observe: Callable[[], Observation]
    planner: StepPlanner | None = None
    segments: SegmentProvider | None = None
    records: list[StepRecord] = field(default_factory=list)
    services: dict[str, Any] = field(default_factory=dict)  # optional extras: perception, teach-in, library
    stop_errors: list[str] = field(default_factory=list)  # every error the robot's stop() raised
    hold: Callable[[], bool] | None = None  # True while no new step may begin (a supervisor's pause)
    worker: Any = None  # executive.plan_worker.PlanWorker: steps plan off the tick; None: inside it
    ahead: Any = None  # executive.plan_ahead.PlanAhead: the next rule planned while this one runs
    blending: Any = None  # executive.blending.Blending: chained rules run on without a stop; None: never

    def held(self) -> bool:
        """Whether a step that is about to begin must wait (the run is paused between steps)."""
        return self.hold is not None and self.hold()

    def plan_now(self, job: Callable[[], T]) -> T:
        """Run planning ``job`` now and return its result: on the worker's thread when the run has
        one (the planner is not thread-safe, so it never runs beside a worker's job), else here."""
        return job() if self.worker is None else self.worker.run(job)

    def refresh(self) -> None:
        """Re-derive the world state from a fresh observation."""
        self.world.update(self.observe())

    def stop_robot(self) -> str:
        """Stop the robot now; an error while stopping is recorded and returned as text, not raised.

        Whoever stops the robot is already ending something (a failed step, a halt, the loop) and
        must still end it with a consistent record.
        """
        try:
            self.robot.stop()
        except Exception as e:
            error = f"stopping the robot failed: {type(e).__name__}: {e}"
            self.stop_errors.append(error)
            return error
        return ""
