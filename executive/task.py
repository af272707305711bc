"""A task run: one tree ticked against a robot until it ends, and the report of how it went.

:func:`run_task` is the executive's whole job for one task, whatever the robot is: the MuJoCo sim
(``handloop.sim.session`` adds the scene, the sim robot and the physics judge around it), a robot
on the network with the wall clock, or the kinematic stand-in of the unit tests. It knows the
robot only through :class:`~handloop.executive.robot.Robot` and :class:`~handloop.executive.robot.Clock`,
and the world only through the sensors' observations.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from py_trees.common import Status

from handloop.executive import causes
from handloop.executive.blending import Blending
from handloop.executive.context import Context, StepPlanner, StepRecord
from handloop.executive.feasibility import check_tree
from handloop.executive.log import TransitionLog
from handloop.executive.loop import TickLoop
from handloop.executive.registry import Registry
from handloop.executive.plan_ahead import PlanAhead
from handloop.executive.plan_worker import PlanWorker, plans_in_worker
from handloop.executive.robot import Clock, Robot
from handloop.executive.robot_model import PANDA, RobotModel
from handloop.executive.scene import Scene
from handloop.executive.segment import SegmentProvider
from handloop.executive.world import Observation, WorldState

RATE_HZ = 100.0


@dataclass
class TaskReport:
    """How one task run went, in the shape ``handloop run --json`` prints (the sim adds its verdict)."""

    task: str
    success: bool  # the tree ended SUCCESS: every step's start and end state held
    steps: list[dict]
    plan_ms: float
    duration_s: float  # on the robot's clock
    reasons: list[str] = field(default_factory=list)
    cause: str = ""  # why it failed, one of executive.causes.CAUSES ("" on success)
    tree_status: str = ""
    ticks: int = 0
    overruns: int = 0  # ticks whose work took longer than one period of wall time
    max_tick_ms: float = 0.0  # the longest tick's work, wall time
    plan: str = "inline"  # where the steps planned: "inline" (in the tick) or "worker" (executive.plan_worker)
    wall_s: float = 0.0
    joint_travel_rad: float = 0.0  # summed joint motion of the arm over the run (0: nothing moved)
    log: str | None = None
    feasibility: dict | None = None  # the whole-task check before motion (executive.feasibility)
    cancelled: bool = False  # ended by the caller's cancel (the running step halted, the robot stopped)
    cycle: dict | None = None  # cycle time, its time-optimal floor, their ratio, picks/h (executive.motion.floor)
    planned_ahead: dict | None = None  # with a planning worker: prepared plans used, and why others were not
    records: list[StepRecord] = field(default_factory=list, repr=False)  # the steps with exact times

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "records"}


class Watch:
    """Redraws the live tree with statuses in the terminal, a few times per wall second."""

    def __init__(self, built, every_s: float = 0.2) -> None:
        from handloop.executive.trees.render import unicode_tree

        self.render = lambda: unicode_tree(built, show_status=True)
        self.every = every_s
        self.last = 0.0

    def __call__(self, tick: int, force: bool = False) -> None:
        now = time.perf_counter()
        if force or now - self.last >= self.every:
            self.last = now
            sys.stderr.write("\x1b[H\x1b[J" + self.render())  # stdout stays clean for --json
            sys.stderr.flush()


def run_task(
    tree: str | Path,
    robot: Robot,
    clock: Clock,
    sensors: Callable[[], Observation],
    segments: SegmentProvider,
    planner: StepPlanner,
    *,
    scene: Scene,
    inputs: Mapping[str, str],
    robot_model: RobotModel = PANDA,
    registry: Registry | None = None,
    services: Mapping[str, Any] | None = None,
    containers_known: bool = True,
    rate_hz: float = RATE_HZ,
    timeout_s: float | None = 120.0,
    log_path: str | Path | None = None,
    watch: bool = False,
    on_tick: Callable[[int], None] | None = None,
    on_start: Callable[[Any], None] | None = None,
    cancel: Callable[[], bool] | None = None,
    hold: Callable[[], bool] | None = None,
    plan: str | None = None,
) -> TaskReport:
    """Tick the task tree in ``tree`` against ``robot`` until it ends; the run's report.

    Args:
        tree: the task tree file (BehaviorTree.CPP v4 XML).
        robot, clock: what moves and whose time the loop keeps (sim time, or ``WallClock``).
        sensors: a fresh observation of robot and world, read once per tick.
        segments: the learned segments (``skills.reproduce.LibraryProvider`` or another provider).
        planner: turns a step's segments into checked trajectories.
        scene: the containers' and objects' geometry (where they stand comes from the sensors).
        inputs: the main tree's blackboard entries: ``source``, ``sink``, ``object``, ``skill``.
        robot_model: the arm the world state describes (home, gripper range); the planner must
            have been built for the same model.
        registry: the node types the tree may use (default: every node of the executive).
        services: optional extras for the nodes, e.g. ``{"perception": PerceptionSource}``.
        containers_known: False when nothing is known about the containers until an Observe
            node locates them (camera perception).
        log_path: where the transition log goes (JSON lines; the caller checks it is writable).
        watch: redraw the live tree on stderr while it runs.
        timeout_s: the run's time limit on the robot's clock (None: none; the caller's ``cancel``
            may keep its own).
        on_tick: called after every tick with the tick count (video frames, progress).
        on_start: called with the built tree (``executive.trees.BuiltTree``) before the first
            tick, so a caller can follow its nodes (a supervisor's progress, the live tree).
        cancel: polled before every tick; True halts the running step (the robot stops) and
            ends the run as cancelled.
        hold: while it returns True no new step begins (a pause between steps,
            :attr:`executive.context.Context.hold`).
        plan: where steps plan: ``"worker"``, in a worker thread while the tree keeps ticking,
            and the next rule ahead (:mod:`executive.plan_worker`, :mod:`executive.plan_ahead`);
            ``"inline"``, inside the step's first tick. By default as ``clock`` is: the worker on
            the wall clock, where it keeps the tick short while a rule plans; inline on a
            lock-step clock (the sim), which waits for the tick, so planning inside it costs no
            robot time there and a run stays reproducible.
    """
    from handloop.executive.nodes import default_registry
    from handloop.executive.trees import load_tree

    wall0 = time.perf_counter()
    world = WorldState(scene, robot.joint_positions(), robot=robot_model)
    ctx = Context(world, robot, clock, sensors, planner, segments, hold=hold)
    in_worker = plans_in_worker(clock, plan)
    if in_worker:
        ctx.worker = PlanWorker()
    ctx.services.update(services or {})
    if not containers_known:
        for cid in world.containers:
            world.set_located(cid, False)
    ctx.refresh()
    built = load_tree(tree, registry or default_registry(), ctx, inputs=dict(inputs))
    from handloop.executive.steps import step_nodes

    if ctx.worker is not None and hasattr(planner, "plan_from"):
        ctx.ahead = PlanAhead(step_nodes(built.root))
    if getattr(planner, "blends", False):
        ctx.blending = Blending(step_nodes(built.root))
    # Every rule planned before the first moves; with the camera the containers are located by the
    # tree's Observe node, so only the steps' own checks remain.
    feasible = check_tree(built.root, ctx, inputs) if containers_known else None
    if feasible is not None and not feasible.ok:
        built.release()
        if ctx.worker is not None:
            ctx.worker.close()
        return TaskReport(task=Path(tree).stem, success=False, steps=[], plan_ms=round(feasible.ms, 2), duration_s=0.0,
                          reasons=[feasible.reason], cause=feasible.failed.cause or causes.OTHER, tree_status="NOT_STARTED", wall_s=round(time.perf_counter() - wall0, 2),
                          plan="worker" if in_worker else "inline",
                          feasibility=feasible.as_dict())
    log = TransitionLog(log_path)
    travel = [0.0, robot.joint_positions()]

    def measure_travel(_: int) -> None:
        q = robot.joint_positions()
        travel[0] += float(np.sum(np.abs(q - travel[1])))
        travel[1] = q

    hooks: list[Callable[[int], None]] = [measure_travel] + [h for h in (on_tick,) if h]
    watcher = Watch(built) if watch else None
    if watcher is not None:
        hooks.append(watcher)
    try:
        if on_start is not None:
            on_start(built)
        result = TickLoop(built.root, ctx, rate_hz, log=log, on_tick=lambda k: [h(k) for h in hooks]).run(timeout_s=timeout_s, cancel=cancel)
        if watcher is not None:
            watcher(result.ticks, force=True)
    finally:
        log.close()
        built.release()
        if ctx.ahead is not None:
            ctx.ahead.drop()
        if ctx.worker is not None:
            ctx.worker.close()
    from handloop.executive.motion.floor import cycle_figures, run_floor  # ruckig: only once a task ran

    limits = getattr(getattr(planner, "planner", None), "limits", None)
    floor = run_floor(ctx.records, limits) if limits is not None else None
    cycle = cycle_figures(result.duration_s, floor, int(result.status == Status.SUCCESS))
    reasons = []
    cause = ""
    if result.status != Status.SUCCESS:
        failed = [r for r in ctx.records if r.status in ("FAILURE", "HALTED")]
        cause = failed[-1].cause if failed and failed[-1].cause else causes.OTHER
        why = (f"timed out after {timeout_s:.0f} s" if result.timed_out else "cancelled" if result.cancelled
               else failed[-1].reason if failed else result.status.name)
        reasons.append(f"tree ended {result.status.name}: {why}")
    if result.stop_error and result.stop_error not in " ".join(reasons):
        reasons.append(result.stop_error)
    return TaskReport(
        task=Path(tree).stem, success=result.status == Status.SUCCESS,
        steps=[r.as_dict() for r in ctx.records],
        plan_ms=round(sum(r.plan_ms for r in ctx.records), 2),
        duration_s=round(result.duration_s, 3),
        reasons=reasons, cause=cause, tree_status=result.status.name, ticks=result.ticks, overruns=result.overruns,
        max_tick_ms=round(result.max_tick_ms, 2), plan="worker" if in_worker else "inline",
        wall_s=round(time.perf_counter() - wall0, 2), joint_travel_rad=round(travel[0], 4),
        log=str(log_path) if log_path else None, records=list(ctx.records),
        feasibility=feasible.as_dict() if feasible is not None else None, cancelled=result.cancelled, cycle=cycle,
        planned_ahead={"used": ctx.ahead.used, "refused": ctx.ahead.refused} if ctx.ahead is not None else None,
    )
